# scripts/sag_effect.py: what sag changes, measured (cdpr_fk.analysis.sag_effect). Per case, the
# robot and path of `scripts/track.py <overrides>` (a sagging robot's path: conf/robot_run/), its
# gravity ground truth solved by the sag model and by the straight-cable model (massless elastic
# cables of the same E A) at the same unstrained lengths; prints the table of docs/sagging_cables.md.
#   python scripts/sag_effect.py
#   python scripts/sag_effect.py num_waypoints=10 only=[skycam4]
#   python scripts/sag_effect.py "+cases={mine: ['robot=my_robot']}" only=[mine]
defaults:
  - _self_
  - hydra: default          # run directories (outputs/sag_effect/<date_time>)

num_waypoints: 50           # waypoints of each case's path
only: null                  # a list of case labels to run alone; null: every case
cases:                      # label -> scripts/track.py overrides (robot, path)
  craft4_sag: [robot=craft4_sag]
  craft4_sag, solid steel 3.0 g/m: [robot=craft4_sag, robot.cable.linear_density=3.0e-3]
  expo2015: [robot=expo2015]
  skycam4: [robot=skycam4]
