"""FK solvers: the batched Levenberg–Marquardt baseline and the shared result types."""

from .damping import DampingStrategy, FactorDamping, NielsenDamping
from .lm import LevenbergMarquardt, cold_start_pose
from .result import FKResult, PathResult, Status
from .stopping import StoppingRule

__all__ = [
    "DampingStrategy",
    "FKResult",
    "FactorDamping",
    "LevenbergMarquardt",
    "NielsenDamping",
    "PathResult",
    "Status",
    "StoppingRule",
    "cold_start_pose",
]
