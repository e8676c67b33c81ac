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
solvers:                     # UFKNN has no sag model (its output is m tensions): left out
  ufknn: null
  ufknn_closed_form: null
  ufknn_gn: null
