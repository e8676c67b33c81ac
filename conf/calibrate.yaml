# scripts/calibrate.py: self-calibration of a robot's sensor offsets from its own static samples.
#   python scripts/calibrate.py dataset.path=static.csv                        (swivel offsets of irma4u)
#   python scripts/calibrate.py robot=irma4u dataset=hardware dataset.path=FILE calibrate.parameters=[swivel_offsets,length_offsets]
#   python scripts/calibrate.py dataset.path=recording.csv calibrate.samples=static    (one sample per rest: every reading still)
#   python scripts/calibrate.py dataset.path=FILE calibrate.parameters=[length_offsets] calibrate.prior={length_offsets:0.005}
defaults:
  - _self_
  - robot: irma4u
  - dataset: hardware       # a recording or a file of static poses: dataset.path=FILE is required
  - objective: default      # the FK objective (eq. 10) of every sample, weight mu (below)
  - hydra: default          # run directories (outputs/calibrate/<date_time>)

calibrate:
  parameters: [swivel_offsets]  # any of length_offsets [m], swivel_offsets [rad], inclinometer_offsets (roll, pitch) [rad], load_cell_gains [-], exit_points, anchor_points, com [m], mass [kg], cable_compliance (per cable) or common_cable_compliance 1/(E0 A0) [1/N]
  sensors: null             # the sensors in the objective: null = every sensor of the data; [] = lengths and equilibrium only
  samples: null             # null = every row (consecutive samples' correlation counts in the deviations; a row repeating an earlier one's readings counts once); static = one sample per rest of a recording (static_samples: lengths and every sensor below their rates); or a list of row indices
  static_speed: 2.0e-3      # samples=static: largest cable speed of a static sample [m/s]
  static_window_s: 1.0      # samples=static: half-width of the window the rates are taken over [s]
  static_rates:             # samples=static: largest rate of each sensor of a static sample (every one present must be below; cdpr_fk.calibration.samples)
    swivels: 2.0e-3         # [rad/s] 0.11 deg/s: a swivel follows the platform's lateral speed over ~1 m, the cables' 2 mm/s
    inclinometer: 0.02      # [rad/s] 1.1 deg/s: above a resting platform's sway and noise (0.5 deg), below a hand swing's
    yaw: 0.02               # [rad/s] the same for the inclinometer's yaw
    load_cells: 5.0         # [N/s] 10 N over the window: ~4x the load cells' noise at a rest, 8 % of IRMA4U's weight
  force: false              # true: write robot.yaml even when the data cannot separate the parameters from the pose (refused otherwise, exit 2)
  prior: null               # {group: deviation in its unit}: a zero-mean prior that decides what the data cannot, e.g. {length_offsets: 0.005} [m]; not a single number
  max_iters: 100            # of the joint Levenberg-Marquardt
  tol: 1.0e-10              # its relative step tolerance
mu: 50.0                    # weight of the equilibrium block of the objective (eq. 10), as in track.py
tensorboard: true           # TensorBoard scalars in <run dir>/tensorboard
torch_threads: 1            # torch.set_num_threads for this run; null = torch's default
