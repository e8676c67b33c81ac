"""Paths, ground truth and (later) recorded data."""

from .paths import (
    GroundTruthPath,
    fixed_tension_ground_truth,
    frame_centre,
    least_squares_tensions,
    line,
    spiral,
)

__all__ = [
    "GroundTruthPath",
    "fixed_tension_ground_truth",
    "frame_centre",
    "least_squares_tensions",
    "line",
    "spiral",
]
