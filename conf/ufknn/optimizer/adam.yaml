# Adam on all weights (W, B, V).
_target_: torch.optim.Adam
_partial_: true
lr: 1.0e-3
