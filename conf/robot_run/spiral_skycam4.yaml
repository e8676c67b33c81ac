# @package _global_
# What `python scripts/track.py robot=skycam4` (path=spiral) needs beyond the defaults, applied
# after the experiment (conf/track.yaml: robot_run=${path}_${robot}); the command line still wins
# (path.radius=20, solvers=[lm], ...). A robot <name> with sagging cables of your own gets the
# same by a conf/robot_run/spiral_<name>.yaml beside it.
path:
  mode: gravity              # a sagging robot has only the gravity ground truth (the sag IK)
  radius: 10.0               # [m]: a spiral of 10 m radius about the field's centre,
  z_start: 10.0              # [m]  from 10 m up
  z_end: 25.0                # [m]  to 25 m (the exits are 40 m up)
# UFKNN runs with Gauss-Newton on its output layer (ufknn_gn, the 2m forces (H, V) as its
# output); its SGD rows (Algorithm 1, lr 1e-4) are left out: on this robot's 100 m cables SGD at
# that rate diverges (docs/sagging_cables.md).
solvers:
  ufknn: null
  ufknn_closed_form: null
