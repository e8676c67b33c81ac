# @package _global_
# The LM in the paper's regime: stopped as soon as L_hat <= 1e-3, the objective level the paper's
# lsqnonlin reached (Fig. 5b, and the threshold "chosen such that UFKNN marginally reaches" it,
# §6.1), not at roundoff. Its other settings follow lm.
defaults:
  - /lm@solvers.lm_paper_regime: default

solvers:
  lm_paper_regime:
    name: lm_paper_regime
    max_iters: ${lm.max_iters}
    tol: ${lm.tol}
    compile: ${lm.compile}
    damping: ${lm.damping}
    stopping:
      residual_tol: 1.0e-3
      gradient_tol: ${lm.stopping.gradient_tol}
      unreachable_loss: ${lm.stopping.unreachable_loss}
      loss_rtol: ${lm.stopping.loss_rtol}
      time_limit_s: ${lm.stopping.time_limit_s}
