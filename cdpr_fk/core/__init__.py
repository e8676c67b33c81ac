"""Shared types: results, statuses, the callback protocol and the solver / tracker protocols;
the atomic file write every run directory uses.

Above the model, below the solvers: every solver returns these types and every loop, report and
logger reads them.
"""

from .callbacks import Callback, CallbackList, WaypointRecord
from .files import write_atomic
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
    "write_atomic",
]
