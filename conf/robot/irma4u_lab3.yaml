# IRMA4U as it was for the FreeMotion02 motion-capture run of 2024-03-20 (a person swinging the
# platform by hand, winches locked): the University of Bologna's suspended 4-cable robot, each cable
# routed over a swivel pulley. Source: the group's public repository fzoffoli/UACDPR_SelfCalibration,
# file libs/config/UACDPR_LAB3.mat (the configuration the authors' scripts load with that log).
# Numbers copied unchanged (SI units). Differs from irma4u (their 2025 configuration, IRMA4U_Mar25.mat):
# pulley entry points at x = +-1.068 m (not 1.065 / 1.066), anchors 0.280 m above P (not 0.266),
# mass 12.966 kg (not 12.992). Poses and angle conventions as in irma4u.yaml:
# cdpr_fk's (x, y, z, phi, theta, psi), R = Rz(psi) Ry(theta) Rx(phi).
_target_: cdpr_fk.CableRobot
name: irma4u_lab3
# For a cable on a swivel pulley the exit-point row is the pulley's cable entry point D.
exit_points:
  - [1.068, -1.155, 1.839]
  - [1.068, 1.155, 1.839]
  - [-1.068, 1.155, 1.839]
  - [-1.068, -1.155, 1.839]
anchor_points:
  - [0.075, -0.075, 0.28]
  - [0.075, 0.075, 0.28]
  - [-0.075, 0.075, 0.28]
  - [-0.075, -0.075, 0.28]
# Swivel axis k, reference directions i, j (swivel angle 0 along i, atan2(j.d, i.d)), radius [m].
pulleys:
  - {axis: [1.0, 0.0, 0.0], i: [0.0, 0.0, -1.0], j: [0.0, 1.0, 0.0], radius: 0.03}
  - {axis: [1.0, 0.0, 0.0], i: [0.0, 0.0, -1.0], j: [0.0, 1.0, 0.0], radius: 0.03}
  - {axis: [-1.0, 0.0, 0.0], i: [0.0, 0.0, -1.0], j: [0.0, -1.0, 0.0], radius: 0.03}
  - {axis: [-1.0, 0.0, 0.0], i: [0.0, 0.0, -1.0], j: [0.0, -1.0, 0.0], radius: 0.03}
mass: 12.966
com: [0.0, 0.0, 0.173]
# Inertia (EndEffector.Platform.InertialMatrix of the .mat file) [kg m^2], platform axes; the file
# does not say about which point: taken about the centre of mass, as the model reads it. Only the
# dynamics (cdpr_fk.model.dynamics, the swing simulator) use it; FK does not.
inertia: [[0.18396111, 0.0, 0.0], [0.0, 0.11544751, 0.0], [0.0, 0.0, 0.1864344]]
cable:
  _target_: cdpr_fk.RigidCable   # the source has no cable elasticity (the run suggests ~2 mm per 100 N)
# As irma4u: t_min 1 N (below it a cable is slack); t_max 400 N, about three times the platform
# weight (127 N), above the run's load cells (max 132 N). The source gives no motor rating.
tension_bounds: [1.0, 400.0]
characteristic_length: null
gravity: 9.81
# The sensors' standard deviations of irma4u (the same instruments): m, rad (0.5 deg, 0.3 deg, 1 deg), N.
sensors:
  lengths: 0.002
  swivels: 0.008727
  inclinometer: 0.005236
  yaw: 0.017453
  load_cells: 15.0
