# @package _global_
# The LM in the paper's regime: stopped as soon as L_hat <= 1e-3, the objective level the paper's
# lsqnonlin reached (Fig. 5b, and the threshold "chosen such that UFKNN marginally reaches" it,
# §6.1), not at roundoff. A variant of lm (cdpr_fk.cli.merge_variants): every other setting,
# with your lm.* overrides, is lm's.
solvers:
  lm_paper_regime:
    _target_: cdpr_fk.cli.unmerged_variant
    _base_: lm
    name: lm_paper_regime
    stopping:
      residual_tol: 1.0e-3
