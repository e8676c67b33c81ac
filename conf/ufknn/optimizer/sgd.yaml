# Algorithm 1 / eqs. 15-17: plain gradient descent, Table 1: alpha = 1e-4.
_target_: torch.optim.SGD
_partial_: true
lr: 1.0e-4
