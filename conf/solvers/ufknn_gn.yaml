# @package _global_
# UFKNN with the output layer updated by damped Gauss-Newton (ours) and the closed-form warm-up;
# the other settings follow ufknn.
defaults:
  - /ufknn@solvers.ufknn_gn: default
  - override /ufknn/optimizer@solvers.ufknn_gn.optimizer: gauss_newton

solvers:
  ufknn_gn:
    name: ufknn_gn
    warmup: closed_form
    hidden: ${ufknn.hidden}
    threshold: ${ufknn.threshold}
    max_steps: ${ufknn.max_steps}
    warmup_max_steps: ${ufknn.warmup_max_steps}
    mu: ${ufknn.mu}
    seed: ${ufknn.seed}
    normalize: ${ufknn.normalize}
