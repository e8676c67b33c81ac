# @package _global_
# What `python scripts/track.py robot=expo2015` (path=spiral) needs beyond the defaults, applied
# after the experiment (conf/track.yaml: robot_run=${path}_${robot}); the command line still wins.
path:
  mode: gravity              # a sagging robot has only the gravity ground truth (the sag IK)
  radius: 0.5                # [m]: the paper's spiral about the frame's centre,
  z_start: 2.5               # [m]  at the height of the middle of its workspace
  z_end: 3.5                 # [m]  (the exits are 6-7 m up, the top anchors 1.15 m above P)
solvers:                     # UFKNN has no sag model (its output is m tensions): left out
  ufknn: null
  ufknn_closed_form: null
  ufknn_gn: null
