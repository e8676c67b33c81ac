"""Shared types: results, statuses, the callback protocol and the solver / tracker protocols.

Above the model, below the solvers: every solver returns these types and every loop, report and
logger reads them.
"""

from .callbacks import Callback, CallbackList, WaypointRecord
from .protocols import StepCallback, Tracker, WaypointSolver
from .results import FKResult, PathResult, Status

__all__ = [
    "Callback",
    "CallbackList",
    "FKResult",
    "PathResult",
    "Status",
    "StepCallback",
    "Tracker",
    "WaypointRecord",
    "WaypointSolver",
]
