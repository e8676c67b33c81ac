"""Evaluation: accuracy metrics, reports and figures (all computed with the one model)."""

from .equilibria import Equilibria, enumerate_equilibria
from .figures import make_figures, save_figures
from .metrics import orientation_error, waypoint_metrics
from .report import (
    PAPER_FIGURES,
    RunTables,
    cable_table,
    format_summary,
    latest_run,
    load_run,
    summary_table,
    waypoint_table,
    write_tables,
)
from .validity import PhysicalFlags, flag_result, physical_flags

__all__ = [
    "Equilibria",
    "PAPER_FIGURES",
    "PhysicalFlags",
    "RunTables",
    "cable_table",
    "flag_result",
    "enumerate_equilibria",
    "format_summary",
    "latest_run",
    "load_run",
    "make_figures",
    "orientation_error",
    "physical_flags",
    "save_figures",
    "summary_table",
    "waypoint_metrics",
    "waypoint_table",
    "write_tables",
]
