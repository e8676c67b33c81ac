"""The loops layer: the one path loop (any waypoint solver) and its loggers."""

from ..core.callbacks import Callback, CallbackList, WaypointRecord
from .loggers import TensorBoardLogger, WaypointMetrics
from .path import PathTracker, UFKNNTracker, path_inputs

__all__ = [
    "Callback",
    "CallbackList",
    "PathTracker",
    "TensorBoardLogger",
    "UFKNNTracker",
    "WaypointMetrics",
    "WaypointRecord",
    "path_inputs",
]
