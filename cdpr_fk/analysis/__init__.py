"""Evaluation: accuracy metrics, reports and figures (all computed with the one model)."""

from .metrics import orientation_error, waypoint_metrics

__all__ = ["orientation_error", "waypoint_metrics"]
