# The Levenberg-Marquardt baseline (the paper's lsqnonlin, Table 1), cdpr_fk.LevenbergMarquardt.
# The objective (conf/objective/: the robot and mu) is passed at instantiate time:
# instantiate(cfg.lm, objective=objective).
#   python scripts/track.py lm.tol=1e-12 lm.max_iters=50 lm.compile=false
_target_: cdpr_fk.LevenbergMarquardt
max_iters: 2000           # cap on trial steps per waypoint (bounds a hopeless problem); experiment=paper: Table 1's 2e5
tol: 1.0e-10              # Table 1: tol^lsq, relative accepted-step tolerance |h| <= tol (|y| + tol)
compile: auto             # auto: B = 1 solves in compiled kernels kept on disk (cdpr_fk.solvers.kernels); false: eager; true: torch.compile in-process
damping:
  _target_: cdpr_fk.solvers.NielsenDamping   # or cdpr_fk.solvers.FactorDamping (x10 / /10)
  initial: 1.0e-8         # lambda_0 of warm starts (previous waypoint), Marquardt-scaled
  cold_initial: 1.0e-3    # lambda_0 of cold starts (no initial pose)
stopping:
  _target_: cdpr_fk.solvers.StoppingRule
  residual_tol: 1.0e-24   # L_hat at which a solve stops at once (roundoff is ~1e-28)
  gradient_tol: 1.0e-14   # |J^T rho|_inf
  unreachable_loss: 1.0e-8  # above this L_hat a stationary point is LOCAL_MINIMUM, a plateau UNREACHABLE
  loss_rtol: 1.0e-6       # plateau: an accepted step lowers L_hat by less than this fraction
  time_limit_s: null      # optional wall-time limit of one solve [s] (then status TIME_LIMIT)
