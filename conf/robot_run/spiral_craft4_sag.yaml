# @package _global_
# What `python scripts/track.py robot=craft4_sag` (path=spiral) needs beyond the defaults, applied
# after the experiment (conf/track.yaml: robot_run=${path}_${robot}); the command line still wins.
# The paper's spiral as it is (radius 0.5 m, z 0.8 -> 1.6 m).
path:
  mode: gravity              # a sagging robot has only the gravity ground truth (the sag IK)
# UFKNN runs with Gauss-Newton on its output layer (ufknn_gn, the 2m forces (H, V) as its
# output); its SGD rows (Algorithm 1, lr 1e-4) are left out: with the force's direction an unknown
# the objective is stiffer than the straight one's and SGD at that rate fails 21 of 50 waypoints,
# in 20 minutes (docs/sagging_cables.md).
solvers:
  ufknn: null
  ufknn_closed_form: null
