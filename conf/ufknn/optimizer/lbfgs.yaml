# L-BFGS (quasi-Newton, paper §5) on all weights; one trainer step = up to max_iter inner iterations.
_target_: torch.optim.LBFGS
_partial_: true
lr: 1.0
max_iter: 20
history_size: 20
line_search_fn: strong_wolfe
