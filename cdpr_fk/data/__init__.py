"""Data: one shape for a path (:class:`PathData`), reference paths and their ground truth,
hardware recordings (their columns, their reading, marker registration) and their simulation."""

from .columns import DatasetError
from .dataset import PathData
from .ground_truth import (
    GROUND_TRUTH_MODES,
    fixed_tension_ground_truth,
    gravity_ground_truth,
    ground_truth,
    line_ground_truth,
    spiral_ground_truth,
)
from .hardware import load_recording
from .markers import register_markers
from .paths import frame_centre, line, spiral
from .simulate import SimulatedRecording, perturbed_robot, simulate_recording
from .swing import simulate_swing

__all__ = [
    "DatasetError",
    "GROUND_TRUTH_MODES",
    "PathData",
    "SimulatedRecording",
    "fixed_tension_ground_truth",
    "frame_centre",
    "gravity_ground_truth",
    "ground_truth",
    "line",
    "line_ground_truth",
    "load_recording",
    "perturbed_robot",
    "register_markers",
    "simulate_recording",
    "simulate_swing",
    "spiral",
    "spiral_ground_truth",
]
