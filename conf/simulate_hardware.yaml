# scripts/simulate_hardware.py: a realistic recording (paper §7 set-up) for any robot config,
# written as CSV into the run dir; track it with
#   python scripts/track.py robot=<same robot> dataset=hardware dataset.path=<that file>
# Examples:
#   python scripts/simulate_hardware.py robot=craft8_measured simulate.calibration_error=0.003
#   python scripts/simulate_hardware.py simulate.drum_length=1.5 output=outputs/rec_h.csv
#     (then track with robot.cable.drum_length=1.5 to model eq. 23)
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
  encoder_resolution: 0.0       # lengths rounded to multiples of this [m]; 0: off
  ground_truth: markers         # markers | pose | none
  sample_period: 1.0            # time column step [s]
  seed: 0
