# Levenberg-Marquardt (damped Gauss-Newton) on the output layer V, on which y depends linearly.
# Pair with a tight threshold for exact answers: ufknn/optimizer=gauss_newton ufknn.threshold=1e-12
_target_: cdpr_fk.solvers.GaussNewton
_partial_: true
damping: 1.0e-6
max_tries: 20
