# scripts/workspace.py: the workspace map of a robot (cdpr_fk.analysis.workspace_map).
#   python scripts/workspace.py robot=irma4u workspace.num_points=100000
#   python scripts/workspace.py hydra.run.dir=DIR resume=true             (continue a killed map)
#   python scripts/workspace.py -m hydra/launcher=local workspace.num_parts=2 workspace.part=0,1
#   python scripts/workspace.py workspace.merge=outputs/workspace/multirun/DATE   (merge the parts)
defaults:
  - _self_
  - robot: craft4
  - hydra: default            # run directories (outputs/workspace/<date_time>)

workspace:
  num_points: 10000           # Sobol points (x, y, z, yaw)
  seed: 0                     # of the scrambled Sobol sequence
  chunk_size: 10000           # points per chunk: memory, and what a killed run keeps
  bounds:                     # [low, high]; null: the exit points' box (a flat box extends down by its larger side)
    x: null                   # [m]
    y: null                   # [m]
    z: null                   # [m]
    yaw_deg: [-5.0, 5.0]      # [deg]
  sensors: null               # the sensors of the *_sensors columns; null = every sensor the robot can carry
  mu: 50.0                    # equilibrium weight of the FK objective (eq. 10, Table 1)
  igsp_restart: false         # true: restart the IGSP from its angle grid where Newton from the level pose fails (~10 ms a point)
  equilibria_points: 32       # about how many valid points get other_equilibria (enumerate_equilibria); 0: none
  equilibria_starts: 64       # starts of each enumeration
  part: 0                     # this job's part of a split map (every num_parts-th chunk) ...
  num_parts: 1                # ... of num_parts; > 1 writes its chunks only (merge them)
  merge: null                 # a sweep dir (or a list of job dirs) of a split map: merge it into this run's map
resume: false                 # true: continue the unfinished map in hydra.run.dir
tensorboard: true             # figures and summary also in <run dir>/tensorboard
progress: null                # progress bar: null = on a terminal only
torch_threads: 1              # torch.set_num_threads; 1 per job (small batched matrices: 2 threads made a map 10x slower; two jobs for two cores)
