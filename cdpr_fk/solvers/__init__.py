"""FK solvers: the batched Levenberg–Marquardt baseline and the shared result types."""

from .result import FKResult, PathResult, Status

__all__ = ["FKResult", "PathResult", "Status"]
