# UFKNN (paper §5, Algorithm 1; Table 1 values), a waypoint solver of the path loop. The objective
# (conf/objective/: the robot and mu) is passed at instantiate time:
# PathTracker(instantiate(cfg.ufknn, objective=objective)).track(lengths, ...)
# Pick the weight update from the command line: ufknn/optimizer=sgd|adam|lbfgs|gauss_newton
defaults:
  - optimizer: sgd
  - _self_

_target_: cdpr_fk.UFKNNSolver
hidden: 160                 # Table 1: h, sigmoid hidden units
threshold: 0.0015           # Table 1: stop a waypoint once L_hat <= threshold
max_steps: 5000             # optimizer steps per waypoint k >= 1 (then flagged MAX_ITERATIONS)
warmup_max_steps: 20000     # L_hat steps at waypoint 0 after the closed-form output fit
seed: ${seed}               # weight initialisation
normalize: true             # fixed input scaling / output de-scaling around eq. 18; false = literal eq. 18
compile: auto               # auto: plain-SGD steps in a compiled kernel kept on disk (cdpr_fk.solvers.kernels); false: eager
warmup: closed_form         # closed_form (ours: fit the output layer to the first pose, then L_hat steps) | algorithm1 (the paper: L_hat steps from random weights)
