# skycam4: a 4-cable under-constrained stadium camera robot (Skycam / Spidercam type), numbers
# ASSUMED, chosen to be typical (no maker publishes a complete set): a football field of
# 120 m x 80 m with one winch-fed exit pulley on a mast or the roof at each corner, 40 m up; a
# 25 kg camera platform (gyro-stabilised head and camera); fibre cables (a synthetic-fibre rope
# with optical fibres inside it, which carry the video). Treated as fixed exit points (the pulleys'
# radii are small beside 150 m spans). SI units (m, kg, Pa, kg/m, N).
_target_: cdpr_fk.CableRobot
name: skycam4
exit_points:
  - [60.0, -40.0, 40.0]
  - [60.0, 40.0, 40.0]
  - [-60.0, 40.0, 40.0]
  - [-60.0, -40.0, 40.0]
# The cables meet the platform at the corners of a 0.6 m x 0.6 m frame 0.3 m above P (ASSUMED).
anchor_points:
  - [0.3, -0.3, 0.3]
  - [0.3, 0.3, 0.3]
  - [-0.3, 0.3, 0.3]
  - [-0.3, -0.3, 0.3]
mass: 25.0                   # camera, head and platform [kg] (ASSUMED)
com: null                    # at P, below the anchors (ASSUMED)
cable:
  _target_: cdpr_fk.SaggingCable
  # ASSUMED 8 mm aramid/fibre-optic rope: an effective rope modulus of 50 GPa (aramid fibre is
  # 70-110 GPa, a laid rope less) gives E A = 2.5 MN; 0.06 kg/m with its jacket.
  youngs_modulus: 50.0e+9
  diameter: 0.008
  linear_density: 0.06
  drum_length: 0.0
# t_min 50 N: ASSUMED (a fibre rope that carries video is never let go slack); t_max 10 kN: about
# a fifth of such a rope's breaking load (ASSUMED).
tension_bounds: [50.0, 10000.0]
characteristic_length: null
gravity: 9.81
