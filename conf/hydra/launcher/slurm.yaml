# SLURM clusters with submitit (hydra-submitit-launcher): one job per sweep point.
#   python scripts/track.py -m hydra/launcher=slurm hydra.launcher.partition=cpu ufknn.hidden=40,80,160
#   python scripts/track.py hparams_search=ufknn_optuna hydra/launcher=slurm hydra.sweeper.n_jobs=8
# Logs and pickles of each job go to the sweep dir (.submitit/). Adjust the resources below (or on
# the command line) to your cluster; everything else is the plugin's submitit_slurm defaults.
defaults:
  - submitit_slurm

timeout_min: 30        # wall-time limit per job [min]
cpus_per_task: 2       # the solvers are small dense problems: 1-4 cores per job is plenty
gpus_per_node: 0
tasks_per_node: 1
mem_gb: 4
nodes: 1
partition: null        # your cluster's partition, e.g. cpu
qos: null
comment: null
constraint: null
exclude: null
array_parallelism: 64  # max jobs of a sweep running at once
setup: null            # shell lines run before each job, e.g. ["source .venv/bin/activate"]
