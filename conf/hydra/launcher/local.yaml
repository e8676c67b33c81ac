# Local parallel sweeps with joblib (hydra-joblib-launcher), one process per job:
#   python scripts/track.py -m hydra/launcher=local ufknn.hidden=40,80,160
# Each job runs its torch ops on torch_threads threads (scripts/track.py sets it), so
# n_jobs x threads should not exceed the cores.
defaults:
  - joblib

n_jobs: 2
backend: loky
prefer: processes
