"""The differentiable CDPR model: geometry, cable models, statics and the FK objective."""

from .cables import CableModel, ElasticCable, RigidCable
from .robot import CableRobot
from .rotation import rotation_and_derivatives, rotation_matrix, wrap_angle

__all__ = [
    "CableModel",
    "CableRobot",
    "ElasticCable",
    "RigidCable",
    "rotation_and_derivatives",
    "rotation_matrix",
    "wrap_angle",
]
