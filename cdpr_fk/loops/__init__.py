"""Lightning-style loops: path tracking with hooks, callbacks and loggers."""

from .callbacks import Callback, CallbackList, WaypointRecord
from .loggers import TensorBoardLogger
from .trainer import Trainer

__all__ = ["Callback", "CallbackList", "TensorBoardLogger", "Trainer", "WaypointRecord"]
