"""The model layer: geometry, cable laws, statics, the FK objective and the IGSP, in torch, once.

Modules, bottom up: :mod:`~cdpr_fk.model.shapes`, :mod:`~cdpr_fk.model.checks` (input checks,
once), :mod:`~cdpr_fk.model.rotation` (angle
conventions), :mod:`~cdpr_fk.model.cables` (cable laws, eq. 2–3 / 23; the elastic catenary of
:mod:`~cdpr_fk.model.sag`),
:mod:`~cdpr_fk.model.geometry` (eqs. 1, 5–7), :mod:`~cdpr_fk.model.pulleys` (cable routing:
fixed exit points and swivel pulleys), :mod:`~cdpr_fk.model.kinematics` (the pose geometry and
its derivatives, shared by the evaluation, the sensors and the calibration),
:mod:`~cdpr_fk.model.evaluation` (the fast
residual + Jacobian of eq. 10), :mod:`~cdpr_fk.model.robot` (the immutable
:class:`CableRobot`) and :mod:`~cdpr_fk.model.robot_yaml` (its config written back as YAML),
:mod:`~cdpr_fk.model.statics` (least-squares tensions, bounds, cold
start), :mod:`~cdpr_fk.model.objective` (:class:`FKObjective`, named residual blocks),
:mod:`~cdpr_fk.model.sensors` (the sensor blocks of a multi-sensor FK),
:mod:`~cdpr_fk.model.igsp` (inverse geometrico-static problem) and
:mod:`~cdpr_fk.model.dynamics` (Newton–Euler of a moving platform, with the robot's inertia).
"""

from .cables import CableModel, ElasticCable, RigidCable, SaggingCable
from .dynamics import inertial_wrench, net_wrench, platform_accelerations, pose_rates
from .evaluation import DEFAULT_MU
from .igsp import IGSPResult, inverse_geometrico_static
from .kinematics import anchor_derivatives, pose_geometry, shared_pose_geometry
from .objective import (
    MOVING_FORCE_STD,
    FKObjective,
    ResidualBlock,
    as_objective,
    equilibrium_std,
    moving_objective,
    mu_for_force_std,
)
from .pulleys import Routing
from .robot import CableRobot
from .robot_yaml import robot_yaml
from .rotation import (
    POSE_CONVENTIONS,
    canonical_angles,
    convert_angles,
    euler_from_rotation,
    orientation_error,
    rotation_and_derivatives,
    rotation_matrix,
    wrap_angle,
)
from .sensors import SENSOR_DEFAULTS, SENSORS, sensor_blocks, sensor_fit
from .statics import (
    cold_start_pose,
    geometrically_unreachable,
    hanging_height,
    least_squares_tensions,
    static_residual,
    tension_bound_violations,
)

__all__ = [
    "inertial_wrench",
    "net_wrench",
    "platform_accelerations",
    "pose_rates",
    "DEFAULT_MU",
    "POSE_CONVENTIONS",
    "SENSORS",
    "SENSOR_DEFAULTS",
    "Routing",
    "as_objective",
    "equilibrium_std",
    "moving_objective",
    "mu_for_force_std",
    "MOVING_FORCE_STD",
    "anchor_derivatives",
    "pose_geometry",
    "shared_pose_geometry",
    "convert_angles",
    "sensor_blocks",
    "sensor_fit",
    "CableModel",
    "CableRobot",
    "ElasticCable",
    "FKObjective",
    "IGSPResult",
    "ResidualBlock",
    "RigidCable",
    "SaggingCable",
    "canonical_angles",
    "cold_start_pose",
    "euler_from_rotation",
    "geometrically_unreachable",
    "hanging_height",
    "inverse_geometrico_static",
    "least_squares_tensions",
    "static_residual",
    "orientation_error",
    "rotation_and_derivatives",
    "robot_yaml",
    "rotation_matrix",
    "tension_bound_violations",
    "wrap_angle",
]
