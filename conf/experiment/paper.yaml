# @package _global_
# The paper's §6 experiment, Table 1: craft4, the fixed-tension spiral, both solvers.
#   python scripts/track.py experiment=paper
# The solvers' default configs already hold the Table 1 values; this file pins them (so a change
# of a default cannot silently change "the paper's experiment") and picks robot=craft4_paper, craft4
# with r = 0.396 m (Table 1). It is the default of scripts/track.py; another robot on the command
# line (robot=craft8_measured) replaces craft4_paper and keeps its own r.
defaults:
  - override /robot: craft4_paper   # craft4 with Table 1's r = 0.396 m
  - override /path: spiral
  - override /ufknn/optimizer: sgd   # Algorithm 1: plain gradient descent, Table 1's alpha = 1e-4
  # (set in conf/ufknn/optimizer/sgd.yaml, not here: another optimizer has its own step size)

seed: 1234
mu: 50.0                             # Table 1: mu
solvers: [lm, ufknn]

path:
  num_waypoints: 50                  # §6.1: 50 pose instances
  mode: fixed_tension                # §6: one fixed tension vector for all poses

lm:
  max_iters: 200000                  # Table 1: itr_max^lsq
  tol: 1.0e-10                       # Table 1: tol^lsq

ufknn:
  hidden: 160                        # Table 1: h
  threshold: 0.0015                  # Table 1: L_hat threshold
