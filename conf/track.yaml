# scripts/track.py: the paper's tracking experiment (§6). `make track` runs it with these defaults.
# Override anything on the command line, e.g.
#   python scripts/track.py robot=craft8_measured path.mode=gravity solvers=[lm]
#   python scripts/track.py ufknn.hidden=40 lm.tol=1e-12 path=line
#   python scripts/track.py -m ufknn.hidden=40,160                  (a sweep; add hydra/launcher=joblib)
#   python scripts/track.py hparams_search=ufknn_optuna             (Optuna over UFKNN hyperparameters)
defaults:
  - _self_
  - robot: craft4
  - path: spiral            # the reference path and its ground truth (conf/path/)
  - objective: default      # the FK objective (eq. 10) every solver minimises, weight mu
  - motion: static          # static: the platform at rest (eq. 10); moving: the equilibrium a 50 N force prior (swinging platforms)
  - lm: default             # the Levenberg-Marquardt baseline's settings (lsqnonlin in the paper)
  - ufknn: default          # the unsupervised FK network's settings (Algorithm 1)
  - solvers: [lm, ufknn]    # which solvers run, in order (a mapping name -> solver); e.g. solvers=[lm]
  - logger: tensorboard     # callbacks of the path loop, each in <run dir>/<name>
  - experiment: paper       # the faithful §6 reproduction beside our rows (r = 0.198 m, eq. 5); ~experiment: lm + ufknn, the robot's own r
  - dataset: null           # dataset=hardware dataset.path=FILE tracks a recording instead of path
  - optional limits: recording_${dataset}  # a recording's solver caps (conf/limits/recording_hardware.yaml), after the experiment's
  - optional robot_run: ${path}_${robot}  # what a robot needs on a path (conf/robot_run/, e.g. spiral_skycam4: gravity mode, its size, UFKNN by Gauss-Newton only), after the experiment
  - hparams_search: null    # hparams_search=ufknn_optuna: an Optuna sweep
  - hydra: default          # run directories (outputs/track/<date_time>)

seed: 1234                  # UFKNN initialisation (read by ufknn.seed)
mu: 50.0                    # weight of the wrench term in the objective (eq. 10, conf/objective/), every solver
init_pose: null             # (6,) [m, rad] first initial guess; null = first ground-truth pose (the paper), else the cold start
torch_threads: 1            # torch.set_num_threads for this run (1: fastest for one waypoint at a time); null = torch's default
flags: true                 # fill slack / over_tension / stable of every answer (cdpr_fk.analysis.flag_result)
trust: true                 # warm-start only from physical answers, retry others from the cold start: true | false | [solver, ...]
figures: true               # draw figures/*.png (and log them to TensorBoard)
tensorboard: true           # run the logger callbacks (TensorBoard event files in the run dir)
report_groups: null         # {group label: [solver, ...]}: column groups of the printed table; null = one group
# The value main() returns (for sweepers): a summary.csv column of one solver's row
# (solver null = the last solver run).
optimized_metric:
  name: position_error_mean_m
  solver: null
