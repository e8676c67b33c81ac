# @package _global_
# Algorithm 1's per-waypoint SGD after our closed-form warm-up (the output layer fitted to the
# first pose and tensions). A variant of ufknn (cdpr_fk.cli.merge_variants): every other
# setting, with your ufknn.* overrides, is ufknn's.
solvers:
  ufknn_closed_form:
    _target_: cdpr_fk.cli.unmerged_variant
    _base_: ufknn
    name: ufknn_closed_form
    warmup: closed_form
