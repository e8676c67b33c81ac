# A recording of the real robot (paper §7), tracked instead of `path`:
#   python scripts/track.py dataset=hardware dataset.path=recording.csv robot=craft8_measured
# Columns: l_1..l_m [m] (required); optional f_x..tau_z [N, N·m], x..psi [m, rad] or
# marker_<k>_x/y/z [m] (with the robot's `markers:`), t_1..t_m [N], time [s]
# (see cdpr_fk.data.load_recording). Ground truth is optional: without it the report has the
# length errors and wrench residuals only. Make one with scripts/simulate_hardware.py.
_target_: cdpr_fk.data.load_recording
path: ???          # .csv or .parquet
init_pose: null    # first initial guess [x, y, z, phi, theta, psi]; null: first ground-truth row, else LM cold start
