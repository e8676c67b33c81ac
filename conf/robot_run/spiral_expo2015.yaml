# @package _global_
# What `python scripts/track.py robot=expo2015` (path=spiral) needs beyond the defaults, applied
# after the experiment (conf/track.yaml: robot_run=${path}_${robot}); the command line still wins.
path:
  mode: gravity              # a sagging robot has only the gravity ground truth (the sag IK)
  radius: 0.5                # [m]: the paper's spiral about the frame's centre,
  z_start: 2.5               # [m]  at the height of the middle of its workspace
  z_end: 3.5                 # [m]  (the exits are 6-7 m up, the top anchors 1.15 m above P)
# UFKNN runs with Gauss-Newton on its output layer (ufknn_gn, the 2m forces (H, V) as its
# output); its SGD rows (Algorithm 1, lr 1e-4) are left out: on this robot SGD needs thousands of
# steps a waypoint, minutes a run in the eager sag model (docs/sagging_cables.md).
solvers:
  ufknn: null
  ufknn_closed_form: null
