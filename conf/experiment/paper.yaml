# @package _global_
# The paper's §6 experiment, Table 1: craft4, the fixed-tension spiral, both solvers.
#   python scripts/track.py experiment=paper
# The defaults already hold Table 1 (mu 50, h 160, alpha 1e-4 via ufknn/optimizer=sgd, threshold
# 0.0015, itr_max 2e5, tol 1e-10, 50 waypoints, one fixed tension vector); this experiment adds
# Table 1's r = 0.396 m (robot=craft4_paper). Another robot on the command line keeps its own r.
defaults:
  - override /robot: craft4_paper
