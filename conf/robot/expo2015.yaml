# EXPO2015 "Lucia": the left one of the two 8-cable suspended robots ISW (University of Stuttgart)
# built with Milla & Partner for the German pavilion of EXPO 2015, Milan (erected 2015-03, in
# operation 2015-05-01 to 2015-10-31). Source of every number below unless noted: its WireX robot
# file EXPO2015_Lucia.wcrfx (Fraunhofer IPA / ISW cable robot library WireX, public repository
# gldkhoward/WireX, folder wirex-master/config/robots/, commit 487bb83): <base> points = exits,
# <platform> points = anchors, z up; SI units (m, kg, Pa, kg/m, N).
_target_: cdpr_fk.CableRobot
name: expo2015
exit_points:
  - [2.026688, -6.930677, 7.081188]
  - [-3.229333, -6.170118, 7.049287]
  - [-3.113135, 6.154541, 7.044752]
  - [2.150712, 6.851648, 7.065373]
  - [2.099647, -6.919821, 6.080703]
  - [-3.272491, -6.128587, 6.044045]
  - [-3.157662, 6.106954, 6.045984]
  - [2.218637, 6.84668, 6.070718]
anchor_points:
  - [0.433029, -0.218309, 1.149945]
  - [-0.441023, -0.222854, 1.147]
  - [-0.440439, 0.221128, 1.144934]
  - [0.43251, 0.226811, 1.148399]
  - [0.681845, -0.436781, 0.275]
  - [-0.677165, -0.436807, 0.269534]
  - [-0.676626, 0.434815, 0.266007]
  - [0.682028, 0.439835, 0.272427]
mass: 130.0                  # the file's platform mass [kg]
# Centre of mass: ASSUMED the platform's geometric centre, the centroid of its 8 anchors
# (-0.0007, 0.0010, 0.7092) rounded. The file's (0, 1, 0.2) is the tool's default (the same stands
# in its CoGiRo file), not a measurement.
com: [0.0, 0.0, 0.709]
cable:
  _target_: cdpr_fk.SaggingCable
  youngs_modulus: 1.77e+9    # the file's elasticity [Pa]
  diameter: 0.014            # the file's radius 7 mm, doubled [m]: E A = 272 kN
  linear_density: 0.198      # the file's weight [kg/m] (its format documents kg/m)
  drum_length: 0.0           # not in the file
# t_min 10 N: ASSUMED (below it a cable counts as slack); t_max 720 N: the file's winch f_max [N]
# (its cable's breaking load is 21.9 kN).
tension_bounds: [10.0, 720.0]
characteristic_length: null  # r^2 = (1/m) sum |b_i|^2 (eq. 5)
gravity: 9.81
