# @package _global_
# Optuna (TPE) search over the UFKNN hyperparameters, minimising its mean position error:
#   python scripts/track.py hparams_search=ufknn_optuna
#   python scripts/track.py hparams_search=ufknn_optuna hydra.sweeper.n_trials=50 hydra/launcher=joblib
# Each trial is one run (its own folder under outputs/track/multirun/...); main() returns the
# metric below; the best parameters land in optimization_results.yaml of the sweep dir.
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe
  - override /solvers: [ufknn]

figures: false
optimized_metric:
  name: position_error_mean_m
  solver: ufknn

hydra:
  mode: MULTIRUN
  sweeper:
    direction: minimize
    study_name: ufknn
    storage: null              # e.g. sqlite:///outputs/optuna.db to resume / share a study
    n_trials: 20
    n_jobs: 1
    sampler:
      seed: ${seed}
      n_startup_trials: 5
    params:
      ufknn.hidden: choice(20, 40, 80, 160, 320)
      ufknn.optimizer.lr: tag(log, interval(1e-5, 1e-2))
      ufknn.threshold: tag(log, interval(1e-6, 1e-2))
