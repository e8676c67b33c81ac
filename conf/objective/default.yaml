# The FK objective of eq. 10 (cdpr_fk.FKObjective), built once per run and handed to every solver:
#   objective = instantiate(cfg.objective, robot=robot)
#   solver = instantiate(cfg.lm, objective=objective)
# Its one weight mu (Table 1: 50) is the run's top-level `mu`: python scripts/track.py mu=10
_target_: cdpr_fk.FKObjective
mu: ${mu}
