# The paper's simulated spatial CDPR (§6, Fig. 4a, Table 1): a 4.24 m x 3.67 m x 2.76 m frame,
# four cables from the top corners to the top-face corners of a 0.28 x 0.28 x 0.20 m platform.
# Lengths in m, mass in kg, E0 in Pa, d0 in m, tensions in N.
_target_: cdpr_fk.CableRobot
name: craft4
exit_points:
  - [2.12, -1.835, 2.76]
  - [2.12, 1.835, 2.76]
  - [-2.12, 1.835, 2.76]
  - [-2.12, -1.835, 2.76]
anchor_points:
  - [0.14, -0.14, 0.10]
  - [0.14, 0.14, 0.10]
  - [-0.14, 0.14, 0.10]
  - [-0.14, -0.14, 0.10]
mass: 7.515
com: null
cable:
  _target_: cdpr_fk.ElasticCable
  youngs_modulus: 45.0e+9
  diameter: 0.7e-3
  drum_length: 0.0
tension_bounds: [1.0, 86.0]
characteristic_length: null   # null: r^2 = (1/m) sum |b_i|^2 (eq. 5); the paper's 0.396 m is set by experiment=paper
gravity: 9.81
# Laser-tracker markers (paper §7, Fig. 8: three markers on one face of the platform), platform
# frame [m]. ASSUMED positions on the top face (z = 0.10 m): the paper does not give them; replace
# them with your calibrated ones. Used by cdpr_fk.data.load_recording (marker_<k>_x/y/z columns).
markers:
  - [0.10, 0.00, 0.10]
  - [-0.08, 0.10, 0.10]
  - [-0.08, -0.10, 0.10]
