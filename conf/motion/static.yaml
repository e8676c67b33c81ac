# @package _global_
# motion=static (the default): the platform is taken at rest, eq. 10 with the run's mu
# (conf/objective/default.yaml): the paper's geometrico-static FK.
