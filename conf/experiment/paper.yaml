# @package _global_
# The paper's §6 experiment, Table 1: craft4, the fixed-tension spiral, both solvers.
#   python scripts/track.py experiment=paper
# The solvers' default configs already hold the Table 1 values; this file pins them (so a change
# of a default cannot silently change "the paper's experiment") and adds r = 0.396 m, which the
# paper uses (r^2 = sum |b_i|^2 for its anchors) in place of eq. 5's default r^2 = (1/m) sum |b_i|^2.
defaults:
  - override /robot: craft4
  - override /path: spiral
  - override /ufknn/optimizer: sgd   # Algorithm 1: plain gradient descent

seed: 1234
mu: 50.0                             # Table 1: mu
solvers: [lm, ufknn]

robot:
  characteristic_length: 0.396       # Table 1: r [m]

path:
  num_waypoints: 50                  # §6.1: 50 pose instances
  mode: fixed_tension                # §6: one fixed tension vector for all poses

lm:
  max_iters: 200000                  # Table 1: itr_max^lsq
  tol: 1.0e-10                       # Table 1: tol^lsq

ufknn:
  hidden: 160                        # Table 1: h
  threshold: 0.0015                  # Table 1: L_hat threshold
  optimizer:
    lr: 1.0e-4                       # Table 1: alpha
