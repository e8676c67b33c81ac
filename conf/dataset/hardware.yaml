# A recording of the real robot (paper §7), tracked instead of `path`:
#   python scripts/track.py dataset=hardware dataset.path=recording.csv robot=craft8_measured
# Columns: l_1..l_m [m] (required); optional f_x..tau_z [N, N·m], x, y, z, phi, theta, psi or
# x, y, z, a, b, c [m, rad] or marker_<k>_x/y/z [m] (with the robot's `markers:`), the same pose
# columns with suffix _ref (a reference estimate, not ground truth), sensors swivel_i [rad]
# (pulley cables), incl_roll, incl_pitch, incl_yaw [rad], t_1..t_m [N], time [s], sample
# (see cdpr_fk.data.load_recording). Ground truth is optional: without it the report has the
# length errors and wrench residuals only. Make one with scripts/simulate_hardware.py.
_target_: cdpr_fk.data.load_recording
path: ???          # .csv or .parquet
init_pose: null    # first initial guess [x, y, z, phi, theta, psi]; null: first ground-truth row, else LM cold start
sensors: null      # sensors read into PathData.sensors: null = every one present in the file (swivels only
                   # on a robot with pulleys), or a list, e.g. [swivels, inclinometer, load_cells]
pose_convention: null  # angles of the pose columns: null = by their names (phi/theta/psi: zyx, a/b/c: xyz);
                       # xyz = columns named phi, theta, psi that hold R = Rx Ry Rz angles
