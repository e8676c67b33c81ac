# Run directories of every script, once: outputs/<script>/<date_time_microseconds> (two runs
# started in the same second get their own), sweeps under multirun/
run:
  dir: outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S-%f}
sweep:
  dir: outputs/${hydra.job.name}/multirun/${now:%Y-%m-%d_%H-%M-%S-%f}
  subdir: ${hydra.job.num}
job:
  chdir: false
# A run's (a sweep's) directory is claimed before Hydra writes to it: one in use by a running run
# or holding the results of an earlier one is refused, never written over (cdpr_fk.cli.ClaimRunDirectory)
callbacks:
  claim_run_directory:
    _target_: cdpr_fk.cli.ClaimRunDirectory
