# IRMA4U: the University of Bologna's suspended 4-cable robot, each cable routed over a swivel pulley.
# Source: the group's public repository fzoffoli/UACDPR_SelfCalibration (commit d6f1681), file
# libs/config/IRMA4U_Mar25.mat (see also F. Zoffoli, E. Ida, M. Carricato, Robotica 2025, on the
# initial-pose self-calibration of under-actuated CDPRs). Numbers copied unchanged (SI units).
# Their poses are (x, y, z, a, b, c) with R = Rx(a) Ry(b) Rz(c); cdpr_fk's are (x, y, z, phi, theta, psi)
# with R = Rz(psi) Ry(theta) Rx(phi): cdpr_fk.model.convert_angles(abc, "xyz", "zyx"), or a recording's
# a, b, c columns (read as that convention by cdpr_fk.data.load_recording).
# Home pose (their convention = ours at zero angles): (0, 0, -0.119, 0, 0, 0).
_target_: cdpr_fk.CableRobot
name: irma4u
# For a cable on a swivel pulley the exit-point row is the pulley's cable entry point D.
exit_points:
  - [1.065, -1.155, 1.839]
  - [1.066, 1.155, 1.839]
  - [-1.066, 1.155, 1.839]
  - [-1.065, -1.155, 1.839]
anchor_points:
  - [0.075, -0.075, 0.266]
  - [0.075, 0.075, 0.266]
  - [-0.075, 0.075, 0.266]
  - [-0.075, -0.075, 0.266]
# Swivel axis k, reference directions i, j (swivel angle 0 along i, atan2(j.d, i.d)), radius [m].
pulleys:
  - {axis: [1.0, 0.0, 0.0], i: [0.0, 0.0, -1.0], j: [0.0, 1.0, 0.0], radius: 0.03}
  - {axis: [1.0, 0.0, 0.0], i: [0.0, 0.0, -1.0], j: [0.0, 1.0, 0.0], radius: 0.03}
  - {axis: [-1.0, 0.0, 0.0], i: [0.0, 0.0, -1.0], j: [0.0, -1.0, 0.0], radius: 0.03}
  - {axis: [-1.0, 0.0, 0.0], i: [0.0, 0.0, -1.0], j: [0.0, -1.0, 0.0], radius: 0.03}
mass: 12.992
com: [0.0, 0.0, 0.173]
cable:
  _target_: cdpr_fk.RigidCable   # the source models its cables as inextensible
# t_min 1 N: a cable below it is treated as slack. t_max 400 N: about three times the platform weight
# (127 N), above every tension of the authors' target equilibria (max 117 N) and of the real recording's
# load cells (max 189 N). The source gives no motor rating; set your winches' limit here.
tension_bounds: [1.0, 400.0]
characteristic_length: null
gravity: 9.81
# Standard deviations weighting each sensor in a multi-sensor FK: the size of each sensor's systematic
# disagreement with the model at the authors' own pose estimates (it dominates the noise: 0.2-0.8 mm,
# 0.01-0.04 deg, 0.8 N over +-1 s at a static pose). Units m, rad (0.5 deg, 0.3 deg, 1 deg), N.
sensors:
  lengths: 0.002
  swivels: 0.008727
  inclinometer: 0.005236
  yaw: 0.017453
  load_cells: 15.0
