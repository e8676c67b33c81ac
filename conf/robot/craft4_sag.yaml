# craft4 (the paper's simulated robot, conf/robot/craft4.yaml) with its cables' weight: the same
# geometry, platform and cable (E0 = 45 GPa, d0 = 0.7 mm: the paper's), modelled as elastic
# catenaries (cdpr_fk.SaggingCable). Linear density ASSUMED 3.7e-4 kg/m: 45 GPa over a 0.7 mm
# section fits a braided UHMWPE (Dyneema) line, not a steel rope (>= 100 GPa); UHMWPE's
# 970 kg/m^3 over the full 0.7 mm section (3.85e-7 m^2) gives 0.37 g/m (a braid weighs less: an
# upper bound). A solid steel section would be 3.0e-3 kg/m (the heaviest a 0.7 mm cable can be):
# robot=craft4_sag robot.cable.linear_density=3.0e-3.
defaults:
  - craft4
  - _self_

name: craft4_sag
cable:
  _target_: cdpr_fk.SaggingCable
  linear_density: 3.7e-4     # [kg/m] (ASSUMED, above)
