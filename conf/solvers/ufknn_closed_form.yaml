# @package _global_
# Algorithm 1's per-waypoint SGD after our closed-form warm-up (the output layer fitted to the
# first pose and tensions); the other settings follow ufknn.
defaults:
  - /ufknn@solvers.ufknn_closed_form: default

solvers:
  ufknn_closed_form:
    name: ufknn_closed_form
    warmup: closed_form
    hidden: ${ufknn.hidden}
    threshold: ${ufknn.threshold}
    max_steps: ${ufknn.max_steps}
    warmup_max_steps: ${ufknn.warmup_max_steps}
    mu: ${ufknn.mu}
    seed: ${ufknn.seed}
    normalize: ${ufknn.normalize}
    optimizer: ${ufknn.optimizer}
