# @package _global_
# motion=moving: a platform in motion (swung, accelerating): the equilibrium becomes a soft
# force prior of objective.force_std = 50 N (conf/objective/moving.yaml), the kinematic sensors
# decide the pose. Use it with a recording that has swivels, an inclinometer or a yaw sensor;
# the `moving` column says which samples were not at rest.
defaults:
  - override /objective: moving
