"""The solvers of the one objective (eq. 10): the batched Levenberg–Marquardt and UFKNN.

Both are waypoint solvers of the path loop (:class:`cdpr_fk.loops.PathTracker`); both return
raw typed results (:class:`~cdpr_fk.core.FKResult`), flagged afterwards by the analysis layer.
"""

from .damping import DampingStrategy, FactorDamping, NielsenDamping
from .lm import LevenbergMarquardt
from .stopping import StoppingRule
from .ufknn import UFKNN, GaussNewton, UFKNNModule, UFKNNSolver

__all__ = [
    "DampingStrategy",
    "FactorDamping",
    "GaussNewton",
    "LevenbergMarquardt",
    "NielsenDamping",
    "StoppingRule",
    "UFKNN",
    "UFKNNModule",
    "UFKNNSolver",
]
