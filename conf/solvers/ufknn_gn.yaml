# @package _global_
# UFKNN with the output layer updated by damped Gauss-Newton (ours) and the closed-form warm-up.
# A variant of ufknn (cdpr_fk.cli.merge_variants): every other setting, with your ufknn.*
# overrides, is ufknn's; its optimizer (another class) replaces ufknn's whole.
defaults:
  - /ufknn/optimizer@solvers.ufknn_gn.optimizer: gauss_newton

solvers:
  ufknn_gn:
    _base_: ufknn
    name: ufknn_gn
    warmup: closed_form
