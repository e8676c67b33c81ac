"""The tables of a tracking run (paper §6): per waypoint, per cable and the summary per solver.

Files in a run directory (SI units; millimetres and degrees only where a column name says so):

* ``waypoints.csv`` — one row per solver × waypoint: ``solver, waypoint, time_s`` (the solve),
  ``check_time_s`` (the path loop's trust test of the answer, when it ran one), ``iterations,
  loss, converged, status, x, y, z, phi, theta, psi, t_1..t_m``; where ground truth exists
  ``x_true..psi_true, t_true_1..t_true_m, position_error_m, orientation_error_deg``, and
  ``tension_error_max_n`` (for a recording, whose tensions are load-cell readings — a
  measurement, and an input of the objective when the load cells are one of its sensors —
  ``t_load_cell_1..t_load_cell_m`` and ``load_cell_residual_max_n`` instead); always ``length_error_max_m, wrench_residual`` (eq. 4, homogenized
  newtons); the flags ``in_bounds`` (ground-truth tensions within the bounds), and ``slack,
  over_tension, stable`` when the solver filled them.
* ``cables.csv`` — one row per solver × waypoint × cable: ``length_error_m`` (``xi_i(s, t) -
  l_hat_i``), ``tension_n`` and ``tension_error_n`` (``t_i - t_true_i``; for a recording
  ``load_cell_residual_n``, ``t_i - t_load_cell_i``).
* ``summary.csv`` — one row per solver (see :func:`summary_table`).

Waypoint 0 is the warm-up (the first pose's ground truth is fed to the solvers); per-waypoint
times are taken over waypoints ``k >= 1``. The summary's printed form is
:mod:`cdpr_fk.analysis.paper`; writing and reading a run directory, :mod:`cdpr_fk.analysis.rundir`.
"""

from __future__ import annotations

import math

import pandas as pd
import torch

from ..core.results import PathResult
from ..model import CableRobot, as_objective, orientation_error, sensor_fit
from ..model.sag_evaluation import sag_misfit
from .hardware import hardware_errors, hardware_summary
from .metrics import waypoint_metrics
from .motion import MOVING_RESIDUAL, rest_residual

__all__ = [
    "MISFIT_CHI2",
    "MOVING_RESIDUAL",
    "SENSOR_DISPLAY",
    "cable_table",
    "summary_table",
    "waypoint_table",
]

POSE_COLUMNS = ("x", "y", "z", "phi", "theta", "psi")

SENSOR_DISPLAY = {
    "lengths": ("mm", 1e3),
    "equilibrium": ("n", 1.0),
    "swivels": ("deg", 180 / math.pi),
    "inclinometer": ("deg", 180 / math.pi),
    "yaw": ("deg", 180 / math.pi),
    "load_cells": ("n", 1.0),
}
"""Sensor → (unit suffix of its ``rms_<sensor>_<unit>`` column, factor from SI)."""


MISFIT_CHI2 = 16.0
"""A sensor's ``chi^2 / k`` above which an answer is flagged ``sensor_misfit``: its residuals'
RMS is beyond 4 standard deviations of that sensor (``sensors:`` of the robot). A right answer
with right units and offsets gives ``chi^2 / k`` of order 1 (at most 1.7 on the real IRMA4U's
eight static poses, at most 4.4 over its 1 280-sample recording); a reading or an offset in the
wrong unit (degrees for radians, kg for N) gives hundreds to thousands. For one channel (``k = 1``) a Gaussian reading exceeds it with
probability 6e-5. The equilibrium block is not a sensor and is left out."""


def _recorded(data) -> bool:
    """Whether ``data``'s tensions are load-cell readings of a recording (not ground truth)."""
    return bool(getattr(data, "recorded", False))


def _compared_tensions(data, res) -> torch.Tensor:
    """The answer's tensions (N, m) [N] set against ``data.tensions``: those at the exit for a
    recording of a sagging robot (its load cells read the exit), else ``res.tensions``."""
    if _recorded(data) and res.exit_tensions is not None:
        return res.exit_tensions
    return res.tensions


def _np(x: torch.Tensor):
    return x.detach().cpu().numpy()


def _multisensor_columns(objective, data, res) -> dict:
    """A multi-sensor FK's columns: ``rms_<sensor>_<unit>`` and ``chi2_<sensor>`` per sensor
    (:func:`cdpr_fk.model.sensors.sensor_fit`), the flag ``sensor_misfit`` and its
    ``misfit_sensor`` (:func:`_misfit_columns`), with a kinematic sensor the static residual
    ``static_residual_n`` [N] at the pose those sensors see and the flag ``moving``
    (:func:`~cdpr_fk.analysis.motion.rest_residual`, :data:`MOVING_RESIDUAL`), the reference
    pose ``<coordinate>_ref`` and the distance to it ``reference_position_m`` / ``reference_orientation_deg``, and the smallest
    tension ``tension_min_n``; none without sensor readings or a reference pose."""
    cols: dict[str, object] = {}
    robot = objective.robot
    readings = getattr(data, "sensors", None)
    if readings:  # a multi-sensor FK: how well each answer fits each sensor
        fit = sensor_fit(
            objective,
            res.pose,
            res.tensions,
            data.lengths,
            readings,
            data.wrenches,
            forces=res.cable_forces,
        )
        for name, (residual, chi2) in fit.items():
            unit, scale = SENSOR_DISPLAY[name]
            rms = torch.sqrt((residual * residual).mean(-1)) * scale
            cols[f"rms_{name}_{unit}"] = _np(rms)
            cols[f"chi2_{name}"] = _np(chi2)
        cols.update(_misfit_columns(fit))
        args = (res.pose, res.tensions, data.lengths, data.wrenches, readings)
        residual = rest_residual(objective, *args)  # rest or motion (None: not tested)
        if residual is not None:
            cols["static_residual_n"] = _np(residual)
            cols["moving"] = _np(residual > MOVING_RESIDUAL)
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


def _misfit_columns(fit: dict) -> dict:
    """``sensor_misfit`` (some sensor's ``chi^2 / k`` above :data:`MISFIT_CHI2`) and
    ``misfit_sensor`` (the sensor with the largest ``chi^2 / k`` of a flagged answer, else "")."""
    names = [name for name in fit if name != "equilibrium"]
    if not names:
        return {}
    chi2 = torch.stack([fit[name][1] for name in names], dim=-1)
    chi2 = torch.where(torch.isnan(chi2), torch.inf, chi2)  # a non-finite fit fits nothing
    worst, which = chi2.max(dim=-1)
    flagged = _np(worst > MISFIT_CHI2)
    return {
        "sensor_misfit": flagged,
        "misfit_sensor": [
            names[j] if f else "" for j, f in zip(which.tolist(), flagged, strict=True)
        ],
    }


def waypoint_table(model, data, solver: str, path: PathResult) -> pd.DataFrame:
    """One row per waypoint of one solver's path (the ``waypoints.csv`` rows).

    Accuracy measures come from :func:`cdpr_fk.analysis.waypoint_metrics` (the model, once):
    ``length_error_max_m`` = max_i |xi_i(s, t) - l_hat_i| [m], ``wrench_residual`` =
    |W(s) t - w_e| (eq. 4, homogenized N), and with ground truth ``position_error_m`` [m],
    ``orientation_error_deg`` [deg], ``tension_error_max_n`` [N].

    Args:
        model: the solver's :class:`~cdpr_fk.model.FKObjective` (its ``mu`` weighs the
            equilibrium's ``chi2``) or the robot; data: a :class:`cdpr_fk.data.PathData`.
        solver: the solver's name (the ``solver`` column).
        path: its :class:`~cdpr_fk.PathResult` (``N`` rows).

    Returns:
        DataFrame with ``N`` rows.
    """
    objective = as_objective(model)
    robot = objective.robot
    res = path.result
    cols = _answer_columns(solver, path)
    cols.update(_accuracy_columns(robot, data, res))
    cols.update(_multisensor_columns(objective, data, res))
    if data.in_bounds is not None:
        cols["in_bounds"] = _np(torch.as_tensor(data.in_bounds).to(torch.bool))
    for flag in ("slack", "over_tension", "stable"):
        value = getattr(res, flag)
        if value is not None:
            cols[flag] = _np(value.to(torch.bool))
    return pd.DataFrame(cols)


def _answer_columns(solver: str, path: PathResult) -> dict:
    """The answer of each waypoint: solver, times, steps, loss, status, pose and tensions."""
    res = path.result
    n = len(path)
    cols: dict[str, object] = {
        "solver": [solver] * n,
        "waypoint": range(n),
        "time_s": _np(path.time_s.to(torch.float64)),
    }
    if path.check_time_s is not None:
        cols["check_time_s"] = _np(path.check_time_s.to(torch.float64))
    cols.update(
        iterations=_np(res.iterations.to(torch.int64)),
        loss=_np(res.loss),
        converged=_np(res.converged.to(torch.bool)),
        status=res.status_names,
    )
    pose, t = _np(res.pose), _np(res.tensions)
    for j, name in enumerate(POSE_COLUMNS):
        cols[name] = pose[:, j]
    for i in range(t.shape[-1]):
        cols[f"t_{i + 1}"] = t[:, i]
    return cols


def _accuracy_columns(robot: CableRobot, data, res) -> dict:
    """The model's fit of each answer and, with ground truth (or load cells), its errors."""
    m = robot.num_cables
    metrics = waypoint_metrics(
        robot,
        res.pose,
        _compared_tensions(data, res),
        data.lengths,
        data.wrenches,
        true_pose=data.poses,
        true_tensions=data.tensions,
        forces=res.cable_forces,
    )
    cols: dict[str, object] = {}
    if data.poses is not None:
        tp = _np(torch.as_tensor(data.poses))
        for j, name in enumerate(POSE_COLUMNS):
            cols[f"{name}_true"] = tp[:, j]
    if data.tensions is not None:
        tt = _np(torch.as_tensor(data.tensions))
        stem = "t_load_cell_" if _recorded(data) else "t_true_"
        for i in range(m):
            cols[f"{stem}{i + 1}"] = tt[:, i]
    if _recorded(data) and "tension_error_max_n" in metrics:  # load cells are no ground truth
        metrics["load_cell_residual_max_n"] = metrics.pop("tension_error_max_n")
    for key in (
        "position_error_m",
        "orientation_error_deg",
        "length_error_max_m",
        "tension_error_max_n",
        "load_cell_residual_max_n",
        "wrench_residual",
    ):
        if key in metrics:
            cols[key] = _np(metrics[key])
    cols["wrench_residual_normalized"] = _np(metrics["wrench_residual"] / robot.weight)
    if data.poses is not None:  # the per-axis errors of Fig. 11 (cdpr_fk.analysis.hardware)
        errors = hardware_errors(
            robot, res.pose, res.tensions, data.lengths, data.poses, res.cable_forces
        )
        dp, da = _np(errors["position_error_xyz_m"]), _np(errors["orientation_error_xyz_deg"])
        for j, axis in enumerate("xyz"):
            cols[f"position_error_{axis}_m"] = dp[:, j]
        for j, angle in enumerate(POSE_COLUMNS[3:]):
            cols[f"orientation_error_{angle}_deg"] = da[:, j]
        cols["position_error_rel_max"] = _np(errors["position_error_rel"].amax(-1))
    return cols


def cable_table(robot: CableRobot, data, solver: str, path: PathResult) -> pd.DataFrame:
    """One row per waypoint × cable of one solver's path (``cables.csv``; Fig. 6 and 7).

    ``length_error_m`` = ``xi_i(s, t) - l_hat_i`` [m] (eq. 7 + 3, signed), ``tension_n`` the
    answer's ``t_i`` [N], ``tension_error_n`` = ``t_i - t_true_i`` [N] (NaN without ground truth;
    for a recording ``load_cell_residual_n`` = ``t_i - t_load_cell_i``, the load cells being a
    measurement, not ground truth). For sagging cables ``tension_n`` is the tension at the
    platform end and ``length_error_m`` the catenary's chord miss; ``horizontal_force_n`` /
    ``vertical_force_n`` are the cable's force ``(H, V)`` on the platform [N] and
    ``exit_tension_n`` its tension at the exit [N].

    Returns:
        DataFrame with ``N * m`` rows: ``solver, waypoint, cable`` (1-based) and the values.
    """
    res = path.result
    n, m = res.tensions.shape
    lengths = robot.as_tensor(data.lengths, "lengths")
    if res.cable_forces is not None:  # sagging cables: the catenaries' chord miss
        length_err = sag_misfit(robot, res.pose, res.cable_forces, lengths, data.wrenches)[0]
    else:
        length_err = robot.unstrained_lengths(res.pose, res.tensions) - lengths
    if data.tensions is not None:
        tension_err = _compared_tensions(data, res) - robot.as_tensor(data.tensions, "tensions")
    else:
        tension_err = torch.full_like(res.tensions, math.nan)
    difference = "load_cell_residual_n" if _recorded(data) else "tension_error_n"
    columns = {
        "solver": [solver] * (n * m),
        "waypoint": torch.arange(n).repeat_interleave(m).numpy(),
        "cable": torch.arange(1, m + 1).repeat(n).numpy(),
        "length_error_m": _np(length_err).reshape(-1),
        "tension_n": _np(res.tensions).reshape(-1),
        difference: _np(tension_err).reshape(-1),
    }
    if res.cable_forces is not None:  # a catenary's force on the platform and its exit tension
        columns["horizontal_force_n"] = _np(res.cable_forces[..., 0]).reshape(-1)
        columns["vertical_force_n"] = _np(res.cable_forces[..., 1]).reshape(-1)
        if res.exit_tensions is not None:
            columns["exit_tension_n"] = _np(res.exit_tensions).reshape(-1)
    return pd.DataFrame(columns)


def _stat(series: pd.Series, how: str) -> float:
    s = series.dropna()
    if s.empty:
        return math.nan
    return float(getattr(s, how)())


def _abs_stat(frame: pd.DataFrame, name: str, how: str) -> float:
    return _stat(frame[name].abs(), how) if name in frame else math.nan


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
    ``time_mean_s`` (the solve), ``check_time_median_s`` (the path loop's trust test of each
    answer: slack, over-tension, stability; not in the solve's time), ``iterations_mean`` (waypoints ``k >= 1``), ``loss_mean``,
    ``length_error_mean_m`` / ``length_error_max_m`` (|xi - l_hat| over all cables and
    waypoints), ``tension_error_mean_n`` / ``tension_error_max_n`` (|t - t_true| over all
    cables and waypoints; for a recording ``load_cell_residual_mean_n`` / ``_max_n``,
    |t - t_load_cell|), ``position_error_mean_m`` / ``position_error_max_m``,
    ``orientation_error_mean_deg``, ``wrench_residual_mean`` / ``wrench_residual_max`` [N],
    ``wrench_residual_normalized_mean`` (``|W t - w_e| / (m_E g)``, dimensionless),
    counts ``converged``, ``num_waypoints``, ``out_of_bounds`` (ground truth), ``slack``,
    ``over_tension``, ``unstable`` (NaN where not evaluated), ``sensor_misfit`` (a multi-sensor
    FK's answers that some sensor's ``chi^2 / k`` puts beyond :data:`MISFIT_CHI2`; NaN without
    sensor readings), ``moving`` (answers whose static residual is above :data:`MOVING_RESIDUAL`:
    not at rest; NaN without a kinematic sensor), and with ground-truth poses the
    hardware measures of §7 / Fig. 11 (as :func:`cdpr_fk.analysis.hardware.hardware_summary`
    names them): ``position_error_rel_max_pct``, ``position_error_{max,mean}_m_<x|y|z>``,
    ``orientation_error_{max,mean}_deg_<x|y|z>``. Measures that need ground truth are NaN
    without it.

    Returns:
        DataFrame indexed by ``solver``, in the order the solvers appear.
    """
    rows = {
        solver: _summary_row(w, cables[cables["solver"] == solver])
        for solver, w in waypoints.groupby("solver", sort=False)
    }
    summary = pd.DataFrame.from_dict(rows, orient="index")
    summary.index.name = "solver"
    return summary


def _summary_row(w: pd.DataFrame, c: pd.DataFrame) -> dict:
    """One solver's row of :func:`summary_table` from its waypoint and cable rows."""
    first = w[w["waypoint"] == 0]
    later = w[w["waypoint"] >= 1]
    if later.empty:
        later = w

    def col(name, how, frame=w):
        return _stat(frame[name], how) if name in frame else math.nan

    row = {
        "warmup_time_s": col("time_s", "sum", first),
        "warmup_steps": col("iterations", "sum", first),
        "time_median_s": col("time_s", "median", later),
        "time_mean_s": col("time_s", "mean", later),
        "check_time_median_s": col("check_time_s", "median", later),
        "iterations_mean": col("iterations", "mean", later),
        "loss_mean": col("loss", "mean"),
        "length_error_mean_m": _stat(c["length_error_m"].abs(), "mean"),
        "length_error_max_m": _stat(c["length_error_m"].abs(), "max"),
        "tension_error_mean_n": _abs_stat(c, "tension_error_n", "mean"),
        "tension_error_max_n": _abs_stat(c, "tension_error_n", "max"),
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
        "sensor_misfit": _count(w, "sensor_misfit"),
        "moving": _count(w, "moving"),
    }
    for key in w.columns:  # a multi-sensor FK (waypoint_table): medians and maxima
        for how in ("median", "max"):
            if key.startswith(("rms_", "chi2_")):
                row[f"{key}_{how}"] = col(key, how)
            elif key.startswith("reference_"):
                stem, unit = key.rsplit("_", 1)
                row[f"{stem}_{how}_{unit}"] = col(key, how)
    if "load_cell_residual_n" in c:  # a recording's answer against its load cells
        for how in ("mean", "max"):
            value = _abs_stat(c, "load_cell_residual_n", how)
            row[f"load_cell_residual_{how}_n"] = value
    if "tension_min_n" in w:
        row["tension_min_n"] = col("tension_min_n", "min")
    if "position_error_x_m" in w:  # the hardware measures of §7 / Fig. 11
        hw = hardware_summary(_axis_errors(w))
        row["position_error_rel_max_pct"] = hw["position_error_rel_max_pct"]
        for axis in "xyz":  # summary.csv's column order
            for key in ("position_error_max_m", "position_error_mean_m"):
                row[f"{key}_{axis}"] = hw[f"{key}_{axis}"]
            for key in ("orientation_error_max_deg", "orientation_error_mean_deg"):
                row[f"{key}_{axis}"] = hw[f"{key}_{axis}"]
    return row
