"""Tables of a tracking run (paper §6): per waypoint, per cable, the summary and its printed form.

Files in a run directory (SI units; millimetres and degrees only where a column name says so):

* ``waypoints.csv`` — one row per solver × waypoint: ``solver, waypoint, time_s, iterations,
  loss, converged, status, x, y, z, phi, theta, psi, t_1..t_m``; where ground truth exists
  ``x_true..psi_true, t_true_1..t_true_m, position_error_m, orientation_error_deg``, and
  ``tension_error_max_n``; always ``length_error_max_m, wrench_residual`` (eq. 4, homogenized
  newtons); the flags ``in_bounds`` (ground-truth tensions within the bounds), and ``slack,
  over_tension, stable`` when the solver filled them.
* ``cables.csv`` — one row per solver × waypoint × cable: ``length_error_m`` (``xi_i(s, t) -
  l_hat_i``), ``tension_n`` and ``tension_error_n`` (``t_i - t_true_i``).
* ``summary.csv`` — one row per solver (see :func:`summary_table`).

Waypoint 0 is the warm-up (the first pose's ground truth is fed to the solvers); per-waypoint
times are taken over waypoints ``k >= 1``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import torch

from ..core.results import PathResult
from ..model import CableRobot, orientation_error, sensor_fit
from .hardware import hardware_errors, hardware_summary
from .metrics import waypoint_metrics

__all__ = [
    "PAPER_FIGURES",
    "RunTables",
    "cable_table",
    "format_summary",
    "latest_run",
    "load_run",
    "summary_table",
    "waypoint_table",
    "write_tables",
]

POSE_COLUMNS = ("x", "y", "z", "phi", "theta", "psi")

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
SENSOR_DISPLAY = {
    "lengths": ("mm", 1e3),
    "equilibrium": ("n", 1.0),
    "swivels": ("deg", 180 / math.pi),
    "inclinometer": ("deg", 180 / math.pi),
    "yaw": ("deg", 180 / math.pi),
    "load_cells": ("n", 1.0),
}
"""Sensor → (unit suffix of its ``rms_<sensor>_<unit>`` column, factor from SI)."""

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
    ("time_median_s", "time per waypoint, median [ms]", 1e3, "{:.4g}"),
    ("time_mean_s", "time per waypoint, mean [ms]", 1e3, "{:.4g}"),
    ("iterations_mean", "steps per waypoint, mean", 1.0, "{:.3g}"),
    ("loss_mean", "objective L_hat (eq. 10), mean", 1.0, "{:.2e}"),
    ("length_error_mean_m", "cable-length error, mean [mm]", 1e3, "{:.3g}"),
    ("length_error_max_m", "cable-length error, max [mm]", 1e3, "{:.3g}"),
    ("tension_error_mean_n", "tension error, mean [N]", 1.0, "{:.3g}"),
    ("tension_error_max_n", "tension error, max [N]", 1.0, "{:.3g}"),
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
)


def _np(x: torch.Tensor):
    return x.detach().cpu().numpy()


def _multisensor_columns(robot: CableRobot, data, res) -> dict:
    """A multi-sensor FK's columns: ``rms_<sensor>_<unit>`` and ``chi2_<sensor>`` per sensor
    (:func:`cdpr_fk.model.sensors.sensor_fit`), the reference pose ``<coordinate>_ref`` and the
    distance to it ``reference_position_m`` / ``reference_orientation_deg``, and the smallest
    tension ``tension_min_n``; none without sensor readings or a reference pose."""
    cols: dict[str, object] = {}
    readings = getattr(data, "sensors", None)
    if readings:  # a multi-sensor FK: how well each answer fits each sensor
        fit = sensor_fit(robot, res.pose, res.tensions, data.lengths, readings, data.wrenches)
        for name, (residual, chi2) in fit.items():
            unit, scale = SENSOR_DISPLAY[name]
            rms = torch.sqrt((residual * residual).mean(-1)) * scale
            cols[f"rms_{name}_{unit}"] = _np(rms)
            cols[f"chi2_{name}"] = _np(chi2)
    reference = getattr(data, "reference_poses", None)
    if reference is not None:  # another estimate of the pose (not ground truth)
        ref = robot.as_tensor(reference, "reference_poses")
        for j, name in enumerate(POSE_COLUMNS):
            cols[f"{name}_ref"] = _np(ref[:, j])
        cols["reference_position_m"] = _np(
            torch.linalg.vector_norm(res.pose[:, :3] - ref[:, :3], dim=-1)
        )
        cols["reference_orientation_deg"] = _np(
            orientation_error(res.pose[:, 3:], ref[:, 3:]) * (180 / math.pi)
        )
    if readings or reference is not None:
        cols["tension_min_n"] = _np(res.tensions.amin(-1))
    return cols


def waypoint_table(robot: CableRobot, data, solver: str, path: PathResult) -> pd.DataFrame:
    """One row per waypoint of one solver's path (the ``waypoints.csv`` rows).

    Accuracy measures come from :func:`cdpr_fk.analysis.waypoint_metrics` (the model, once):
    ``length_error_max_m`` = max_i |xi_i(s, t) - l_hat_i| [m], ``wrench_residual`` =
    |W(s) t - w_e| (eq. 4, homogenized N), and with ground truth ``position_error_m`` [m],
    ``orientation_error_deg`` [deg], ``tension_error_max_n`` [N].

    Args:
        robot: the robot.
        data: a :class:`cdpr_fk.data.PathData` (``lengths``, ``wrenches``, optional
            ``poses``, ``tensions``, ``in_bounds``).
        solver: the solver's name (the ``solver`` column).
        path: its :class:`~cdpr_fk.PathResult` (``N`` rows).

    Returns:
        DataFrame with ``N`` rows.
    """
    res = path.result
    m = robot.num_cables
    n = len(path)
    metrics = waypoint_metrics(
        robot,
        res.pose,
        res.tensions,
        data.lengths,
        data.wrenches,
        true_pose=data.poses,
        true_tensions=data.tensions,
    )
    cols: dict[str, object] = {
        "solver": [solver] * n,
        "waypoint": range(n),
        "time_s": _np(path.time_s.to(torch.float64)),
        "iterations": _np(res.iterations.to(torch.int64)),
        "loss": _np(res.loss),
        "converged": _np(res.converged.to(torch.bool)),
        "status": res.status_names,
    }
    pose = _np(res.pose)
    for j, name in enumerate(POSE_COLUMNS):
        cols[name] = pose[:, j]
    t = _np(res.tensions)
    for i in range(m):
        cols[f"t_{i + 1}"] = t[:, i]
    if data.poses is not None:
        tp = _np(torch.as_tensor(data.poses))
        for j, name in enumerate(POSE_COLUMNS):
            cols[f"{name}_true"] = tp[:, j]
    if data.tensions is not None:
        tt = _np(torch.as_tensor(data.tensions))
        for i in range(m):
            cols[f"t_true_{i + 1}"] = tt[:, i]
    for key in (
        "position_error_m",
        "orientation_error_deg",
        "length_error_max_m",
        "tension_error_max_n",
        "wrench_residual",
    ):
        if key in metrics:
            cols[key] = _np(metrics[key])
    cols["wrench_residual_normalized"] = _np(metrics["wrench_residual"] / robot.weight)
    cols.update(_multisensor_columns(robot, data, res))
    if data.poses is not None:  # the per-axis errors of Fig. 11 (cdpr_fk.analysis.hardware)
        errors = hardware_errors(robot, res.pose, res.tensions, data.lengths, data.poses)
        dp, da = _np(errors["position_error_xyz_m"]), _np(errors["orientation_error_xyz_deg"])
        for j, axis in enumerate("xyz"):
            cols[f"position_error_{axis}_m"] = dp[:, j]
        for j, angle in enumerate(POSE_COLUMNS[3:]):
            cols[f"orientation_error_{angle}_deg"] = da[:, j]
        cols["position_error_rel_max"] = _np(errors["position_error_rel"].amax(-1))
    if data.in_bounds is not None:
        cols["in_bounds"] = _np(torch.as_tensor(data.in_bounds).to(torch.bool))
    for flag in ("slack", "over_tension", "stable"):
        value = getattr(res, flag)
        if value is not None:
            cols[flag] = _np(value.to(torch.bool))
    return pd.DataFrame(cols)


def cable_table(robot: CableRobot, data, solver: str, path: PathResult) -> pd.DataFrame:
    """One row per waypoint × cable of one solver's path (``cables.csv``; Fig. 6 and 7).

    ``length_error_m`` = ``xi_i(s, t) - l_hat_i`` [m] (eq. 7 + 3, signed), ``tension_n`` the
    answer's ``t_i`` [N], ``tension_error_n`` = ``t_i - t_true_i`` [N] (NaN without ground truth).

    Returns:
        DataFrame with ``N * m`` rows: ``solver, waypoint, cable`` (1-based) and the three values.
    """
    res = path.result
    n, m = res.tensions.shape
    lengths = robot.as_tensor(data.lengths, "lengths")
    length_err = robot.unstrained_lengths(res.pose, res.tensions) - lengths
    if data.tensions is not None:
        tension_err = res.tensions - robot.as_tensor(data.tensions, "tensions")
    else:
        tension_err = torch.full_like(res.tensions, math.nan)
    return pd.DataFrame(
        {
            "solver": [solver] * (n * m),
            "waypoint": torch.arange(n).repeat_interleave(m).numpy(),
            "cable": torch.arange(1, m + 1).repeat(n).numpy(),
            "length_error_m": _np(length_err).reshape(-1),
            "tension_n": _np(res.tensions).reshape(-1),
            "tension_error_n": _np(tension_err).reshape(-1),
        }
    )


def _stat(series: pd.Series, how: str) -> float:
    s = series.dropna()
    if s.empty:
        return math.nan
    return float(getattr(s, how)())


def _count(frame: pd.DataFrame, name: str, negate: bool = False) -> float:
    if name not in frame:
        return math.nan
    v = frame[name].astype(bool)
    return float((~v if negate else v).sum())


def _axis_errors(w: pd.DataFrame) -> dict[str, torch.Tensor]:
    """The per-axis error columns of a waypoint table as :func:`hardware_errors` returns them."""

    def cols(names):
        return torch.tensor(w[list(names)].to_numpy(dtype=float))

    return {
        "position_error_xyz_m": cols(f"position_error_{a}_m" for a in "xyz"),
        "orientation_error_xyz_deg": cols(f"orientation_error_{a}_deg" for a in POSE_COLUMNS[3:]),
        "position_error_rel": cols(["position_error_rel_max"]),
    }


def summary_table(waypoints: pd.DataFrame, cables: pd.DataFrame) -> pd.DataFrame:
    """The §6 measures per solver, from the per-waypoint and per-cable tables.

    Columns (SI): ``warmup_time_s`` / ``warmup_steps`` (waypoint 0), ``time_median_s``,
    ``time_mean_s``, ``iterations_mean`` (waypoints ``k >= 1``), ``loss_mean``,
    ``length_error_mean_m`` / ``length_error_max_m`` (|xi - l_hat| over all cables and
    waypoints), ``tension_error_mean_n`` / ``tension_error_max_n`` (|t - t_true| over all
    cables and waypoints), ``position_error_mean_m`` / ``position_error_max_m``,
    ``orientation_error_mean_deg``, ``wrench_residual_mean`` / ``wrench_residual_max`` [N],
    ``wrench_residual_normalized_mean`` (``|W t - w_e| / (m_E g)``, dimensionless),
    counts ``converged``, ``num_waypoints``, ``out_of_bounds`` (ground truth), ``slack``,
    ``over_tension``, ``unstable`` (NaN where not evaluated), and with ground-truth poses the
    hardware measures of §7 / Fig. 11 (as :func:`cdpr_fk.analysis.hardware.hardware_summary`
    names them): ``position_error_rel_max_pct``, ``position_error_{max,mean}_m_<x|y|z>``,
    ``orientation_error_{max,mean}_deg_<x|y|z>``. Measures that need ground truth are NaN
    without it.

    Returns:
        DataFrame indexed by ``solver``, in the order the solvers appear.
    """
    rows = {}
    for solver, w in waypoints.groupby("solver", sort=False):
        c = cables[cables["solver"] == solver]
        first = w[w["waypoint"] == 0]
        later = w[w["waypoint"] >= 1]
        if later.empty:
            later = w

        def col(name, how, frame=w):
            return _stat(frame[name], how) if name in frame else math.nan

        rows[solver] = {
            "warmup_time_s": col("time_s", "sum", first),
            "warmup_steps": col("iterations", "sum", first),
            "time_median_s": col("time_s", "median", later),
            "time_mean_s": col("time_s", "mean", later),
            "iterations_mean": col("iterations", "mean", later),
            "loss_mean": col("loss", "mean"),
            "length_error_mean_m": _stat(c["length_error_m"].abs(), "mean"),
            "length_error_max_m": _stat(c["length_error_m"].abs(), "max"),
            "tension_error_mean_n": _stat(c["tension_error_n"].abs(), "mean"),
            "tension_error_max_n": _stat(c["tension_error_n"].abs(), "max"),
            "position_error_mean_m": col("position_error_m", "mean"),
            "position_error_max_m": col("position_error_m", "max"),
            "orientation_error_mean_deg": col("orientation_error_deg", "mean"),
            "wrench_residual_mean": col("wrench_residual", "mean"),
            "wrench_residual_max": col("wrench_residual", "max"),
            "wrench_residual_normalized_mean": col("wrench_residual_normalized", "mean"),
            "converged": _count(w, "converged"),
            "num_waypoints": float(len(w)),
            "out_of_bounds": _count(w, "in_bounds", negate=True),
            "slack": _count(w, "slack"),
            "over_tension": _count(w, "over_tension"),
            "unstable": _count(w, "stable", negate=True),
        }
        for key in w.columns:  # a multi-sensor FK (waypoint_table): medians and maxima
            for how in ("median", "max"):
                if key.startswith(("rms_", "chi2_")):
                    rows[solver][f"{key}_{how}"] = col(key, how)
                elif key.startswith("reference_"):
                    stem, unit = key.rsplit("_", 1)
                    rows[solver][f"{stem}_{how}_{unit}"] = col(key, how)
        if "tension_min_n" in w:
            rows[solver]["tension_min_n"] = col("tension_min_n", "min")
        if "position_error_x_m" in w:  # the hardware measures of §7 / Fig. 11
            hw = hardware_summary(_axis_errors(w))
            rows[solver]["position_error_rel_max_pct"] = hw["position_error_rel_max_pct"]
            for axis in "xyz":  # summary.csv's column order
                for key in ("position_error_max_m", "position_error_mean_m"):
                    rows[solver][f"{key}_{axis}"] = hw[f"{key}_{axis}"]
                for key in ("orientation_error_max_deg", "orientation_error_mean_deg"):
                    rows[solver][f"{key}_{axis}"] = hw[f"{key}_{axis}"]
    summary = pd.DataFrame.from_dict(rows, orient="index")
    summary.index.name = "solver"
    return summary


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


def write_tables(
    output_dir: str | Path,
    waypoints: pd.DataFrame,
    cables: pd.DataFrame,
    summary: pd.DataFrame,
    groups=None,
    note: str | None = None,
    footer: str = "",
) -> dict[str, Path]:
    """Write ``waypoints.csv``, ``cables.csv``, ``summary.csv`` and ``summary.txt`` (the table,
    headed by ``note`` when given, e.g. that the run was interrupted, and followed by
    ``footer``, e.g. what happened to the compiled kernels).

    Returns:
        file name → path.
    """
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "waypoints.csv": out / "waypoints.csv",
        "cables.csv": out / "cables.csv",
        "summary.csv": out / "summary.csv",
        "summary.txt": out / "summary.txt",
    }
    head = "" if note is None else note + "\n\n"
    tail = f"\n{footer}\n" if footer else ""
    writers = {
        "waypoints.csv": lambda f: waypoints.to_csv(f, index=False),
        "cables.csv": lambda f: cables.to_csv(f, index=False),
        "summary.csv": lambda f: summary.to_csv(f),
        "summary.txt": lambda f: f.write_text(
            head + format_summary(summary, groups=groups) + "\n" + tail
        ),
    }
    for name, write in writers.items():  # each file complete or absent, never truncated
        tmp = files[name].with_name(name + ".tmp")
        write(tmp)
        os.replace(tmp, files[name])
    return files


@dataclass
class RunTables:
    """The tables of a run directory, read back (:func:`load_run`)."""

    run_dir: Path
    waypoints: pd.DataFrame
    cables: pd.DataFrame
    summary: pd.DataFrame

    @property
    def table(self) -> str:
        """The §6-layout text table as the run printed it (``summary.txt``, with its column
        groups), else :func:`format_summary` of the summary."""
        text = self.run_dir / "summary.txt"
        return text.read_text().rstrip("\n") if text.is_file() else format_summary(self.summary)

    @property
    def figure_files(self) -> list[Path]:
        """The PNG files under ``figures/``, sorted."""
        return sorted((self.run_dir / "figures").glob("*.png"))


def load_run(run_dir: str | Path) -> RunTables:
    """Read ``waypoints.csv``, ``cables.csv`` and ``summary.csv`` of a tracking run directory.

    Raises:
        ValueError: the directory or one of the files is missing.
    """
    d = Path(run_dir)
    missing = [f for f in ("waypoints.csv", "cables.csv", "summary.csv") if not (d / f).is_file()]
    if missing:
        raise ValueError(f"{d} is not a tracking run directory: missing {', '.join(missing)}")
    return RunTables(
        d,
        pd.read_csv(d / "waypoints.csv"),
        pd.read_csv(d / "cables.csv"),
        pd.read_csv(d / "summary.csv", index_col="solver"),
    )


def latest_run(root: str | Path) -> Path:
    """The most recently written tracking run directory under ``root`` (searched recursively).

    Raises:
        ValueError: no ``summary.csv`` under ``root``.
    """
    runs = sorted(Path(root).glob("**/summary.csv"), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise ValueError(f"no tracking run (summary.csv) under {Path(root).resolve()}")
    return runs[-1].parent
