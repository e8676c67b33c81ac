# scripts/simulate_hardware.py: a realistic recording (paper §7 set-up) for any robot config,
# written as CSV into the run dir; track it with
#   python scripts/track.py robot=<same robot> dataset=hardware dataset.path=<that file>
# Examples:
#   python scripts/simulate_hardware.py robot=craft8_measured simulate.calibration_error=0.003
#   python scripts/simulate_hardware.py simulate.drum_length=1.5 output=outputs/rec_h.csv
#     (then track with robot.cable.drum_length=1.5 to model eq. 23)
#   python scripts/simulate_hardware.py robot=irma4u simulate.ground_truth=pose
#     (a swivel-pulley robot without markers: swivel_i, incl_roll/incl_pitch and t_i columns)
defaults:
  - robot: craft4_measured
  - hydra: default              # run directories (outputs/simulate_hardware/<date_time>)
  - _self_

output: ${hydra:runtime.output_dir}/recording.csv   # .csv or .parquet

simulate:
  _target_: cdpr_fk.data.simulate.simulate_recording
  _partial_: true
  num_poses: 10                 # like the paper
  region: 0.3                   # random positions fill 30 % of the frame's x / y extent ...
  z_range: [0.7, 1.5]           # ... at these heights [m]
  yaw_range: 0.0                # random yaw in [-yaw_range, yaw_range] [rad]
  calibration_error: 0.0        # std of the true exit points' error [m], e.g. 0.003
  drum_length: 0.0              # drum-to-exit length H of the true cables [m] (eq. 23)
  tracker_noise: [10.0e-6, 5.0e-6]  # laser tracker std a + b d [m, m/m]: Leica AT901 +-(10 um + 5 um/m)
  tracker_position: [0.0, 0.0, 0.0] # where the tracker stands (base frame) [m]
  tension_noise: 2.0            # load cells std [N]: FUTEK LSB205 +-2 N
  sensors: null                 # sensor columns written: null = load_cells, inclinometer, swivels (pulley
                                # robots only); or a list of swivels, inclinometer, yaw, load_cells
  swivel_noise: 3.4906585039886593e-04       # swivel encoders std [rad] (0.02 deg)
  inclinometer_noise: 3.4906585039886593e-04 # inclinometer roll / pitch std [rad] (0.02 deg)
  yaw_noise: 3.4906585039886593e-04          # yaw (incl_yaw, written when sensors lists yaw) std [rad] (0.02 deg)
  encoder_resolution: 0.0       # lengths rounded to multiples of this [m]; 0: off
  ground_truth: markers         # markers | pose | none
  pose_convention: zyx          # pose columns: zyx = phi, theta, psi (ours) | xyz = a, b, c (R = Rx Ry Rz)
  sample_period: 1.0            # time column step [s]
  seed: 0
