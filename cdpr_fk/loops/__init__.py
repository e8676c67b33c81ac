"""Lightning-style loops: path tracking with hooks, callbacks and loggers."""

from .callbacks import Callback, CallbackList, WaypointRecord

__all__ = ["Callback", "CallbackList", "WaypointRecord"]
