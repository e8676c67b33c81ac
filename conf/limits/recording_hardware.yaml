# @package _global_
# The solvers' caps when tracking a recording (dataset=hardware), whatever the experiment: the
# per-waypoint caps of conf/lm/ and conf/ufknn/, not experiment=paper's Table 1 2e5, which is
# for the simulated §6 path (a glitch row of a recording, e.g. lengths in millimetres, would run
# minutes per solver). It is applied after the experiment (it replaces an experiment's caps):
# set other caps on the command line as usual (lm.max_iters=...). Selected by the dataset
# config's name (conf/track.yaml: limits=recording_${dataset}): a recording config of your own,
# dataset=NAME, gets the caps of a limits/recording_NAME.yaml if you give one (else none).
lm:
  max_iters: 2000
ufknn:
  max_steps: 5000
  warmup_max_steps: 20000
