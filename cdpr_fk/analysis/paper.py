"""The summary of a tracking run printed in the layout of the paper's §6, beside the paper's own
figures (:data:`PAPER_FIGURES`) as its first columns.
"""

from __future__ import annotations

import math

import pandas as pd

from .motion import MOVING_RESIDUAL
from .tables import MISFIT_CHI2, SENSOR_DISPLAY

__all__ = ["PAPER_FIGURES", "PAPER_ROBOTS", "format_summary", "paper_figures_for"]

PAPER_ROBOTS = ("craft4", "craft4_paper", "craft4_table1", "craft4_measured")
"""The robots whose runs the paper's §6 figures describe: the 4-cable CRAFT (its configs). The
table of another robot (a larger one, a sagging one, a user's own) has no paper columns: the
paper's figures would sit beside numbers of another robot."""


def paper_figures_for(robot_name: str | None, recorded: bool) -> dict | None:
    """The ``paper`` argument of the run's tables: ``None`` (the §6 figures,
    :data:`PAPER_FIGURES`) for a simulated path of one of :data:`PAPER_ROBOTS`, else ``{}``
    (none: a recording, or another robot)."""
    return None if robot_name in PAPER_ROBOTS and not recorded else {}


# The paper's §6 figures (craft4-like simulated robot, fixed-tension spiral, MATLAB on an
# i7-7500U), keyed like summary.csv. The per-waypoint times are read off Fig. 5a (about 1 s for
# lsqnonlin, UFKNN about half of it: "twice on average", §6.1); the 5 mm length error is the
# maximum over both solvers (§6.2.1); the wrench residual |-W t + w_e| ≈ 1e-3 is stated for both
# without a unit (§6.2.2): it matches our residual divided by m_E g, so it is compared with that.
PAPER_FIGURES: dict[str, dict[str, float]] = {
    "lsqnonlin": {
        "warmup_time_s": 10.0,
        "time_mean_s": 1.0,
        "length_error_max_m": 5e-3,
        "tension_error_mean_n": 0.17,
        "tension_error_max_n": 0.25,
        "position_error_mean_m": 6.7e-3,
        "wrench_residual_normalized_mean": 1e-3,
    },
    "UFKNN": {
        "warmup_time_s": 60.0,
        "time_mean_s": 0.5,
        "length_error_max_m": 5e-3,
        "tension_error_mean_n": 0.10,
        "tension_error_max_n": 0.20,
        "position_error_mean_m": 5.7e-3,
        "wrench_residual_normalized_mean": 1e-3,
    },
}
PAPER_GROUP = "paper §6 (MATLAB)"

# (summary column, printed label, scale to the printed unit, number format)
_SENSOR_ROWS = tuple(
    row
    for name, (unit, _) in SENSOR_DISPLAY.items()
    for row in (
        (
            f"rms_{name}_{unit}_median",
            f"{name} residual, RMS, median [{unit.upper() if unit == 'n' else unit}]",
            1.0,
            "{:.3g}",
        ),
        (f"chi2_{name}_median", f"{name} chi^2 / k, median", 1.0, "{:.3g}"),
    )
)

_ROWS = (
    ("warmup_time_s", "warm-up time [s]", 1.0, "{:.3g}"),
    ("warmup_steps", "warm-up steps / iterations", 1.0, "{:.0f}"),
    ("time_median_s", "solve time per waypoint, median [ms]", 1e3, "{:.4g}"),
    ("time_mean_s", "solve time per waypoint, mean [ms]", 1e3, "{:.4g}"),
    ("check_time_median_s", "trust test per waypoint, median [ms]", 1e3, "{:.4g}"),
    ("iterations_mean", "steps per waypoint, mean", 1.0, "{:.3g}"),
    ("loss_mean", "objective L_hat (eq. 10), mean", 1.0, "{:.2e}"),
    ("length_error_mean_m", "cable-length error, mean [mm]", 1e3, "{:.3g}"),
    ("length_error_max_m", "cable-length error, max [mm]", 1e3, "{:.3g}"),
    ("tension_error_mean_n", "tension error, mean [N]", 1.0, "{:.3g}"),
    ("tension_error_max_n", "tension error, max [N]", 1.0, "{:.3g}"),
    ("load_cell_residual_mean_n", "answer - load cells, mean [N]", 1.0, "{:.3g}"),
    ("load_cell_residual_max_n", "answer - load cells, max [N]", 1.0, "{:.3g}"),
    ("position_error_mean_m", "position error, mean [mm]", 1e3, "{:.3g}"),
    ("position_error_max_m", "position error, max [mm]", 1e3, "{:.3g}"),
    ("orientation_error_mean_deg", "orientation error, mean [deg]", 1.0, "{:.3g}"),
    ("wrench_residual_mean", "wrench residual |W t - w_e|, mean [N]", 1.0, "{:.2e}"),
    ("wrench_residual_normalized_mean", "wrench residual / (m_E g), mean [-]", 1.0, "{:.2e}"),
    # the hardware measures of §7 / Fig. 11 (whenever ground-truth poses exist)
    ("position_error_rel_max_pct", "position error / frame size, max [%]", 1.0, "{:.3g}"),
    ("orientation_error_max_deg_x", "orientation error about x, max [deg]", 1.0, "{:.3g}"),
    ("orientation_error_max_deg_y", "orientation error about y, max [deg]", 1.0, "{:.3g}"),
    ("orientation_error_max_deg_z", "orientation error about z, max [deg]", 1.0, "{:.3g}"),
    # a multi-sensor FK: the distance to a reference estimate and the fit of each sensor
    ("reference_position_median_m", "distance to the reference pose, median [mm]", 1e3, "{:.3g}"),
    ("reference_position_max_m", "distance to the reference pose, max [mm]", 1e3, "{:.3g}"),
    (
        "reference_orientation_median_deg",
        "angle to the reference pose, median [deg]",
        1.0,
        "{:.3g}",
    ),
    ("reference_orientation_max_deg", "angle to the reference pose, max [deg]", 1.0, "{:.3g}"),
    *_SENSOR_ROWS,
    ("tension_min_n", "smallest tension [N]", 1.0, "{:.3g}"),
    ("converged", "converged waypoints", 1.0, "{:.0f}"),
    ("num_waypoints", "waypoints", 1.0, "{:.0f}"),
    ("out_of_bounds", "ground truth out of tension bounds", 1.0, "{:.0f}"),
    ("slack", "slack answers", 1.0, "{:.0f}"),
    ("over_tension", "over-tension answers", 1.0, "{:.0f}"),
    ("unstable", "unstable answers", 1.0, "{:.0f}"),
    ("sensor_misfit", f"answers a sensor misfits (chi^2/k > {MISFIT_CHI2:g})", 1.0, "{:.0f}"),
    ("moving", f"answers not at rest (static residual > {MOVING_RESIDUAL:g} N)", 1.0, "{:.0f}"),
)


def _groups(solvers: list[str], groups) -> dict[str, list[str]]:
    """Column groups of the solvers that ran: the given ones in order, the rest as ``other``."""
    if not groups:
        return {"ours": solvers}
    out = {label: [s for s in members if s in solvers] for label, members in groups.items()}
    out = {label: members for label, members in out.items() if members}
    rest = [s for s in solvers if not any(s in m for m in out.values())]
    return {**out, **({"other": rest} if rest else {})}


def format_summary(summary: pd.DataFrame, paper: dict | None = None, groups=None) -> str:
    """The summary as a text table: the paper's §6 figures, then our solvers in column groups.

    One row per measure; the first columns are the paper's (:data:`PAPER_FIGURES`: lsqnonlin
    and UFKNN, prefixed ``≈``), then one column per solver, grouped under a second header line
    (``groups``: ``{label: [solver, ...]}``, e.g. the faithful reproduction and our
    improvements; solvers in no group come last as ``other``). Lengths in mm, times of a
    waypoint in ms. Measures nobody has (all NaN) are left out.

    Args:
        summary: :func:`summary_table` output.
        paper: figures of the first columns; default :data:`PAPER_FIGURES`; ``{}`` for none.
        groups: the column groups; ``None`` puts every solver in one group, ``ours``.

    Returns:
        The table (no trailing newline).
    """
    paper = PAPER_FIGURES if paper is None else paper
    column_groups = {PAPER_GROUP: list(paper)} if paper else {}
    column_groups.update(_groups(list(summary.index), groups))

    def fmt(value, scale, spec):
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return "-"
        return spec.format(value * scale)

    def cell(name, key, scale, spec):
        if paper and name in paper and name not in summary.index:
            ref = paper[name].get(key)
            return "-" if ref is None else "≈ " + fmt(ref, scale, spec)
        return fmt(float(summary.loc[name, key]), scale, spec)

    names = [n for members in column_groups.values() for n in members]
    lines = [["measure", *names]]
    for key, label, scale, spec in _ROWS:
        if key in summary.columns and not summary[key].isna().all():
            lines.append([label, *(cell(n, key, scale, spec) for n in names)])
    widths = [max(len(r[j]) for r in lines) for j in range(len(names) + 1)]
    bounds, j = [], 1
    for members in column_groups.values():
        bounds.append((j, j + len(members)))
        j += len(members)

    def render(row):
        parts = [row[0].ljust(widths[0])]
        for a, b in bounds:
            parts.append("  ".join(row[k].rjust(widths[k]) for k in range(a, b)))
        return " | ".join(parts)

    spans = [len("  ".join(" " * widths[k] for k in range(a, b))) for a, b in bounds]
    top = " | ".join(
        [" " * widths[0], *(g.ljust(w) for g, w in zip(column_groups, spans, strict=True))]
    )
    return "\n".join(
        [top.rstrip(), render(lines[0]), "-" * len(render(lines[0]))]
        + [render(r) for r in lines[1:]]
    )
