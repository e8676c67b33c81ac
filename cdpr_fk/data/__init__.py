"""Paths, ground truth (fixed-tension and gravity/IGSP) and recorded data."""

from .igsp import IGSPResult, gravity_ground_truth, inverse_geometrico_static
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
    "IGSPResult",
    "fixed_tension_ground_truth",
    "frame_centre",
    "gravity_ground_truth",
    "inverse_geometrico_static",
    "least_squares_tensions",
    "line",
    "spiral",
]
