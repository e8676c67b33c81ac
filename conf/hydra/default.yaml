# Run directories of every script, once: outputs/<script>/<date_time_microseconds> (two runs
# started in the same second get their own), sweeps under multirun/
run:
  dir: outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S-%f}
sweep:
  dir: outputs/${hydra.job.name}/multirun/${now:%Y-%m-%d_%H-%M-%S-%f}
  subdir: ${hydra.job.num}
job:
  chdir: false
