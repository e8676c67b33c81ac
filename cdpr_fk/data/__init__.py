"""Paths, ground truth (fixed-tension and gravity/IGSP) and recorded data."""

from .hardware import DatasetError, Recording, load_recording, register_markers
from .igsp import IGSPResult, gravity_ground_truth, inverse_geometrico_static
from .paths import (
    GroundTruthPath,
    fixed_tension_ground_truth,
    frame_centre,
    least_squares_tensions,
    line,
    spiral,
)
from .simulate import SimulatedRecording, simulate_recording

__all__ = [
    "DatasetError",
    "Recording",
    "SimulatedRecording",
    "GroundTruthPath",
    "IGSPResult",
    "fixed_tension_ground_truth",
    "frame_centre",
    "gravity_ground_truth",
    "inverse_geometrico_static",
    "least_squares_tensions",
    "line",
    "load_recording",
    "register_markers",
    "simulate_recording",
    "spiral",
]
