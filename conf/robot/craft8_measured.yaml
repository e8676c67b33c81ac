# CRAFT, measured: all eight cables (the paper's hardware, §7).
# Source: calibrated geometry of the CRAFT robot (LS2N, Nantes), suspended 8-cable layout, from the
# public repository GaoHanbang/CDPR_dynamic_simulator (commit d111ab0, file CRAFT_configuration.mat,
# struct CRAFT_S_UC3_PARA_CENTER_STAND_C). Exit points come in pairs near each frame corner
# ((1,2), (3,4), (5,6), (7,8)); odd anchors lie on the platform's lower face, even ones on its upper face.
# Home pose: position (1.783945, 2.229656, 0.868886) m, orientation (-0.025, -0.05, 0.032) rad.
# Frame box 3.96 x 4.55 x 2.879 m, platform box 0.28 x 0.28 x 0.20 m. Mass and cables: Table 1.
_target_: cdpr_fk.CableRobot
name: craft8_measured
exit_points:
  - [0.379246, 0.010343, 2.779730]
  - [0.057851, 0.313433, 2.777398]
  - [0.053163, 3.934676, 2.781767]
  - [0.365283, 4.251911, 2.784644]
  - [3.372919, 4.249848, 2.785986]
  - [3.689033, 3.950239, 2.783866]
  - [3.698086, 0.315394, 2.787400]
  - [3.385817, 0.008684, 2.782139]
anchor_points:
  - [0.121099, -0.171834, -0.082869]
  - [-0.172986, 0.112785, 0.095558]
  - [-0.170257, -0.111372, -0.072766]
  - [0.113989, 0.172110, 0.093705]
  - [-0.117773, 0.172287, -0.072966]
  - [0.173139, -0.109110, 0.089804]
  - [0.171870, 0.117390, -0.074034]
  - [-0.109729, -0.172672, 0.091097]
mass: 7.515
com: null
cable:
  _target_: cdpr_fk.ElasticCable
  youngs_modulus: 45.0e+9
  diameter: 0.7e-3
  drum_length: 0.0
tension_bounds: [1.0, 86.0]
characteristic_length: null
gravity: 9.81
# Laser-tracker markers (paper §7, Fig. 8: three markers on one face of the platform), platform
# frame [m]. ASSUMED positions on the top face (z = 0.095 m): the paper does not give them; replace
# them with your calibrated ones. Used by cdpr_fk.data.load_recording (marker_<k>_x/y/z columns).
markers:
  - [0.10, 0.00, 0.095]
  - [-0.08, 0.10, 0.095]
  - [-0.08, -0.10, 0.095]
