# @package _global_
# UFKNN with the output layer updated by damped Gauss-Newton (ours) and the closed-form warm-up.
# A variant of ufknn (cdpr_fk.cli.merge_variants): every other setting, with your ufknn.*
# overrides, is ufknn's. Its optimizer is cdpr_fk.solvers.GaussNewton with that class's defaults
# (damping 1e-6, max_tries 20: conf/ufknn/optimizer/gauss_newton.yaml); when ufknn's own optimizer
# is Gauss-Newton too (ufknn/optimizer=gauss_newton), its settings (ufknn.optimizer.damping=...)
# reach this row as well.
solvers:
  ufknn_gn:
    _target_: cdpr_fk.cli.unmerged_variant
    _base_: ufknn
    name: ufknn_gn
    warmup: closed_form
    optimizer:
      _target_: cdpr_fk.solvers.GaussNewton
      _partial_: true
