# @package _global_
# What `python scripts/track.py robot=craft4_sag` (path=spiral) needs beyond the defaults, applied
# after the experiment (conf/track.yaml: robot_run=${path}_${robot}); the command line still wins.
# The paper's spiral as it is (radius 0.5 m, z 0.8 -> 1.6 m).
path:
  mode: gravity              # a sagging robot has only the gravity ground truth (the sag IK)
solvers:                     # UFKNN has no sag model (its output is m tensions): left out
  ufknn: null
  ufknn_closed_form: null
  ufknn_gn: null
