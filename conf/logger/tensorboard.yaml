# TensorBoard event files in <run dir>/tensorboard: per-waypoint scalars, figures, hparams.
# The experiment calls it with log_dir, metrics and hparams. tensorboard=false turns it off.
tensorboard:
  _target_: cdpr_fk.loops.TensorBoardLogger
  _partial_: true
