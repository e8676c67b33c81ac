# @package _global_
# The paper's §6 experiment, reproduced faithfully, beside our improvements (make track):
#   python scripts/track.py experiment=paper
# Table 1 (mu 50, h 160, alpha 1e-4, threshold 0.0015, tol 1e-10, 50 waypoints, one fixed tension
# vector) is the defaults. This adds Table 1's itr_max = 2e5 (the default cap is 2000) and:
# - r from eq. 5's formula on the paper's anchor square, 0.198 m (robot=craft4_paper; Table 1
#   prints 0.396 m: experiment=paper_table1_r);
# - ufknn = Algorithm 1: the warm-up runs SGD from the random initial weights until the threshold;
# - lm_paper_regime: the LM stopped at the objective level the paper's lsqnonlin reached (1e-3);
# - our improvements as their own rows: lm (exact, to roundoff), ufknn_closed_form (closed-form
#   warm-up, then Algorithm 1's SGD), ufknn_gn (Gauss-Newton on the output layer).
defaults:
  - override /robot: craft4_paper
  - override /solvers: [lm_paper_regime, ufknn, lm, ufknn_closed_form, ufknn_gn]

lm:
  max_iters: 200000          # Table 1: itr_max^lsq

ufknn:
  warmup: algorithm1
  warmup_max_steps: 200000   # high enough for Algorithm 1's warm-up to reach the threshold

# The paper's protocol warm-starts from the previous output whatever it is: the faithful rows do;
# our rows warm-start only from physical answers (retrying others from the cold start).
trust: [lm, ufknn_closed_form, ufknn_gn]

report_groups:
  faithful reproduction: [lm_paper_regime, ufknn]
  our improvements: [lm, ufknn_closed_form, ufknn_gn]
