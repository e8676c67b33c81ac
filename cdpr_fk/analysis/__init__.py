"""Analysis: accuracy metrics, physical validity flags, equilibria, reports and figures.

All computed with the one model; the flags are applied here, once, to what is reported
(:func:`flag_result`), never inside a solver.
"""

from .equilibria import Equilibria, enumerate_equilibria
from .figures import make_figures, save_figures
from .hardware import frame_size, hardware_errors, hardware_summary
from .metrics import LoggedMetrics, waypoint_metrics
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
from .validity import PhysicalFlags, flag_result, physical_flags, stiffness_matrix, trustworthy

__all__ = [
    "Equilibria",
    "LoggedMetrics",
    "PAPER_FIGURES",
    "PhysicalFlags",
    "RunTables",
    "cable_table",
    "enumerate_equilibria",
    "flag_result",
    "format_summary",
    "frame_size",
    "hardware_errors",
    "hardware_summary",
    "latest_run",
    "load_run",
    "make_figures",
    "physical_flags",
    "save_figures",
    "stiffness_matrix",
    "trustworthy",
    "summary_table",
    "waypoint_metrics",
    "waypoint_table",
    "write_tables",
]
