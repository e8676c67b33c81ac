"""Analysis: accuracy metrics, physical validity flags, equilibria, whether the platform is at
rest (``motion``), a run's tables (``tables``),
their printed form beside the paper's figures (``paper``), its run directory (``rundir``) and
figures.

All computed with the one model; the flags are applied here, once, to what is reported
(:func:`flag_result`), never inside a solver.
"""

from .equilibria import Equilibria, enumerate_equilibria
from .figures import make_figures, save_figures
from .hardware import frame_size, hardware_errors, hardware_summary
from .metrics import LoggedMetrics, waypoint_metrics
from .motion import MOVING_RESIDUAL, at_rest_testable, kinematic_poses, rest_residual
from .paper import PAPER_FIGURES, PAPER_ROBOTS, format_summary, paper_figures_for
from .rundir import RunTables, latest_run, load_run, write_tables
from .tables import MISFIT_CHI2, cable_table, summary_table, waypoint_table
from .validity import PhysicalFlags, flag_result, physical_flags, stiffness_matrix, trustworthy

__all__ = [
    "Equilibria",
    "MISFIT_CHI2",
    "MOVING_RESIDUAL",
    "at_rest_testable",
    "kinematic_poses",
    "rest_residual",
    "LoggedMetrics",
    "PAPER_FIGURES",
    "PhysicalFlags",
    "RunTables",
    "cable_table",
    "enumerate_equilibria",
    "flag_result",
    "format_summary",
    "paper_figures_for",
    "PAPER_ROBOTS",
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
