# The FK objective for a moving platform (motion=moving selects it): eq. 10 with the
# equilibrium block a soft force prior of deviation force_std [N] (cdpr_fk.model.moving_objective;
# mu = (m_E g sigma_l / (r force_std))^2), so that a swinging platform's inertial wrench does not
# pull the answer off what the swivels, inclinometer and yaw measure. Needs those sensors.
_target_: cdpr_fk.model.moving_objective
force_std: 50.0
