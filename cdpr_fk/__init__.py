"""cdpr_fk: forward kinematics of suspended under-constrained CDPRs with elastic cables.

Implements Mishra et al., "Forward Kinematics for Suspended Under-Actuated Cable-Driven Parallel
Robots with Elastic Cables: A Neural Network Approach" (UFKNN), and a batched
Levenberg–Marquardt baseline, on one differentiable torch model.

Layers, bottom up (no module imports from a layer above it):

``model`` (geometry, cables, statics, the objective, the IGSP) → ``core`` (results, statuses,
callback and solver protocols) → ``solvers`` (LM, UFKNN) → ``loops`` (the one path loop,
loggers) → ``analysis`` (metrics, flags, equilibria, reports, figures) → ``data`` (paths,
ground truth, recordings) → ``calibration`` → ``experiment`` (the tracking run) → ``cli`` (the
scripts' layer: solver variants merged onto their base).
"""

from .analysis import Equilibria, enumerate_equilibria, flag_result, physical_flags
from .core import FKResult, PathResult, Status
from .loops import PathTracker, UFKNNTracker
from .model import CableRobot, ElasticCable, FKObjective, RigidCable
from .solvers import UFKNN, LevenbergMarquardt, UFKNNSolver

__all__ = [
    "CableRobot",
    "ElasticCable",
    "Equilibria",
    "FKObjective",
    "FKResult",
    "LevenbergMarquardt",
    "PathResult",
    "PathTracker",
    "RigidCable",
    "Status",
    "UFKNN",
    "UFKNNSolver",
    "UFKNNTracker",
    "enumerate_equilibria",
    "flag_result",
    "physical_flags",
]
__version__ = "0.1.0"
