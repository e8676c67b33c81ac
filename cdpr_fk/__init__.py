"""cdpr_fk: forward kinematics of suspended under-constrained CDPRs with elastic cables.

Implements Mishra et al., "Forward Kinematics for Suspended Under-Actuated Cable-Driven
Parallel Robots with Elastic Cables: A Neural Network Approach" (UFKNN), and a batched
Levenberg–Marquardt baseline, on one differentiable torch model.
"""

from .analysis.equilibria import Equilibria, enumerate_equilibria
from .analysis.validity import flag_result, physical_flags
from .model import CableRobot, ElasticCable, RigidCable
from .solvers import FKResult, LevenbergMarquardt, PathResult, Status
from .ufknn import UFKNN, UFKNNTracker

__all__ = [
    "CableRobot",
    "ElasticCable",
    "Equilibria",
    "FKResult",
    "LevenbergMarquardt",
    "PathResult",
    "RigidCable",
    "Status",
    "UFKNN",
    "UFKNNTracker",
    "enumerate_equilibria",
    "flag_result",
    "physical_flags",
]
__version__ = "0.1.0"
