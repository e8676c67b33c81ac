# scripts/benchmark.py: speed and accuracy of the solvers beside scipy, in one process.
# Writes benchmark.csv and benchmark.md to the run dir and prints the table. The defaults take
# minutes (a one-time compilation of lm_compiled among them). Examples:
#   python scripts/benchmark.py
#   python scripts/benchmark.py parts=[latency,batched] batched.batch_sizes=[1,100,10000]
#   python scripts/benchmark.py torch_threads=1
#   python scripts/benchmark.py load=true       # latency and batched again beside one busy core
#   python scripts/benchmark.py load=true thread_policy=off   # the same without the thread rule
# A tiny run (the test uses these overrides; a few seconds of benchmarking):
#   python scripts/benchmark.py path.num_waypoints=4 latency.repeats=1 \
#     batched.batch_sizes=[1,8] batched.repeats=1 batched.scipy_batch_sizes=[2] \
#     batched.large_batch_sizes=[100] batched.workspace_sizes=[64] \
#     bench_ufknn.optimizers=[adam] bench_ufknn.thresholds=[0.0015] \
#     bench_ufknn.max_steps=[null] cuda.batch_sizes=[8] cuda.repeats=1 '~lm_variants.lm_compiled' \
#     sag.robots=[skycam4] sag.num_waypoints=3 sag.repeats=1 sag.batch_sizes=[2] \
#     sag.batch_repeats=1 sag.scipy_batch=2
#   python scripts/benchmark.py parts=[sag]     # the sagging-cable part alone
defaults:
  - _self_
  - robot: craft4
  - path: spiral            # part 1 and 3 path: the paper's spiral, fixed-tension ground truth
  - objective: default
  - lm: default
  - ufknn: default
  - solvers: [lm, ufknn]    # not used here; experiment=paper selects its solver rows in it
  - experiment: paper       # as make track: robot=craft4_paper (r = 0.198 m), ufknn = Algorithm 1
  - hydra: default          # run directories (outputs/benchmark/<date_time>)

seed: 1234                  # UFKNN initialisation and the random problems of parts 2 and 5
mu: 50.0                    # eq. 10 weight, both solvers and scipy
torch_threads: null         # null: torch's default (all cores); an int sets torch.set_num_threads
b1_threads: null            # torch threads in the B = 1 parts (1 and 3); null: as above
thread_policy: auto         # the solvers' own threads (cdpr_fk.solvers.set_thread_policy): auto
                            # (1 at small B, the free cores at large B), off (torch's), or an int
kernels: ${oc.env:CDPR_FK_KERNELS,build}  # kernel policy (cdpr_fk.solvers.set_kernel_policy) while benchmarking: build
                            # (a missing kernel is built before its part times anything), cached, off
load: false                 # true: load_parts again beside one busy process (a Python loop)
load_parts: [latency, batched]
load_max_s: 1800            # the busy process ends itself after this long [s]; killed after each part
parts: [latency, batched, ufknn, cuda, real_robot, sag, first_call]

# The project's LM variants: name -> {flags, overrides[, fused]}; part 1 times all but `fused: false`.
# flags: cdpr_fk.flag_result (slack, over-tension, stability) on every answer, inside the timing;
# overrides: of the lm config above (LevenbergMarquardt arguments); fused: false: part 2's
# batches on the batch-last eager path (no fused kernel).
lm_variants:
  lm: {flags: false, overrides: {}}
  lm+flags: {flags: true, overrides: {}}
  lm_eager: {flags: false, overrides: {compile: false}}     # the eager loop, the reference (no kernel)
  lm_batch_last: {flags: false, overrides: {}, fused: false}  # batches: the batch-last eager path, no fused kernel
  lm_compiled: {flags: false, overrides: {compile: true}}   # torch.compile in-process; a one-time compilation

latency:                    # part 1: B = 1 along the path, project LM vs scipy least_squares
  repeats: 5                # passes over the path; a waypoint's time is its median over passes
  scipy_methods: [lm, trf]
scipy_tol: ${lm.tol}        # scipy ftol = xtol = gtol (xtol has the meaning of the LM's step tol)

problems:                   # parts 2 and 5: random feasible poses about the frame centre
  half_extent_xy: [1.0, 0.8]  # [m]
  z_range: [0.6, 1.8]         # [m]
  max_angle_deg: 10.0
  perturb_m: 0.03             # initial guess: +- 3 cm per coordinate
  perturb_deg: 3.0            # and +- 3 deg per angle

batched:                    # part 2
  batch_sizes: [1, 10, 100, 1000, 10000]
  repeats: 3                # best of
  large_batch_sizes: [1000000]      # one pass each over fresh problems: the solver works on a
                                    # bounded set at once (its peak memory in the note)
  scipy_batch_sizes: [1, 10, 100]   # scipy lm, a Python loop over the problems (one pass)
  workspace_sizes: [10000]  # the IGSP and the physical flags of this many workspace points
                            # (scripts/workspace.py's Sobol points; points/s)
  lm_variant: lm            # which of lm_variants solves the batches (also part 5)
  reference_variant: [lm_batch_last, lm_eager]  # timed in turn with it at B >= 1000 (the
                            # batch-last eager path without the fused kernel; the eager loop); null: none

bench_ufknn:                # part 3 (the tracker itself is configured by ufknn above)
  optimizers: [sgd, adam, lbfgs, gauss_newton]   # conf/ufknn/optimizer/*.yaml
  thresholds: [0.0015, 1.0e-12]                  # the paper's, and roundoff
  # step cap per waypoint for each threshold (null: ufknn.max_steps; a cap also caps the warm-up
  # at ten times it). SGD / Adam / L-BFGS
  # stall far above 1e-12; the cap keeps the default run short, the rows show who got there.
  max_steps: [null, 100]

cuda:                       # part 5, when torch.cuda.is_available() (else one note row)
  dtypes: [float64, float32]
  batch_sizes: ${batched.batch_sizes}
  repeats: 3

real_robot:                 # part 6: a swivel-pulley robot with sensors (simulated, seeded)
  robot: irma4u             # conf/robot/<robot>.yaml
  samples: 100              # waypoints of the multi-sensor FK path
  calibration_samples: 1000 # static samples of the timed self-calibration

sag:                        # part 8: sagging cables (SaggingCable), the LM beside scipy on the same equations
  robots: [skycam4, expo2015]   # conf/robot/<name>.yaml with their spiral conf/robot_run/spiral_<name>.yaml
  num_waypoints: 50         # B = 1 along the spiral, warm-started
  repeats: 5                # passes (LM and scipy alternate); a waypoint's time is its median
  batch_sizes: [1, 100, 10000]  # batched: random static poses about the spiral, one solve each B
  batch_repeats: 3          # best of
  scipy_batch: 100          # scipy's loop over the first of them (time per problem)
