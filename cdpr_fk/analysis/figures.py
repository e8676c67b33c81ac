"""Figures of a tracking run, the analogues of the paper's Fig. 5–7 plus pose errors and the path.

Drawn from the run's tables (:mod:`cdpr_fk.analysis.tables`), so a run directory read back with
:func:`cdpr_fk.analysis.load_run` gives the same figures. Figures are
:class:`matplotlib.figure.Figure` objects on an Agg canvas, made without pyplot: nothing here
changes matplotlib's global backend, so it works headless, in worker processes and in notebooks.
Lengths are shown in mm, angles in degrees.
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

__all__ = ["make_figures", "save_figures"]


def _figure(ncols: int = 1, nrows: int = 1, width: float = 6.4, height: float = 4.0, **kw):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * ncols, height * nrows))
    FigureCanvasAgg(fig)  # the Agg canvas, attached to this figure only
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    # fixed margins (in inches, whatever the number of panels): constrained layout would
    # triple the drawing time, and the figures are drawn twice (PNG and TensorBoard)
    w, h = fig.get_size_inches()
    fig.subplots_adjust(
        left=0.9 / w, right=1 - 0.2 / w, bottom=0.6 / h, top=1 - 0.4 / h, wspace=0.25
    )
    return fig, axes


def _clip_log_axis(axis, values: pd.Series) -> None:
    """Limit a log axis to the positive finite ``values`` (a decade of margin each side)."""
    v = values[(values > 0) & values.map(math.isfinite)]
    if not v.empty:
        axis.set_ylim(float(v.min()) / 10.0, float(v.max()) * 10.0)


def _solvers(waypoints: pd.DataFrame) -> list[str]:
    return list(dict.fromkeys(waypoints["solver"]))


def moving_spans(waypoints: pd.DataFrame) -> list[tuple[float, float]]:
    """The waypoint ranges ``(first - 0.5, last + 0.5)`` where the first solver's answers are
    flagged ``moving`` (not at rest), contiguous runs merged; none without the column."""
    if "moving" not in waypoints:
        return []
    w = waypoints[waypoints["solver"] == _solvers(waypoints)[0]]
    spans: list[tuple[float, float]] = []
    for k, flag in zip(w["waypoint"].to_numpy(), w["moving"].to_numpy(), strict=True):
        if not bool(flag):
            continue
        if spans and k - 0.5 <= spans[-1][1]:
            spans[-1] = (spans[-1][0], k + 0.5)
        else:
            spans.append((k - 0.5, k + 0.5))
    return spans


def _shade_moving(axes, waypoints: pd.DataFrame) -> None:
    """Grey bands on ``axes`` (an iterable of axes) where the platform is flagged ``moving``."""
    spans = moving_spans(waypoints)
    for a in axes:
        for k, (low, high) in enumerate(spans):
            a.axvspan(low, high, color="0.85", lw=0, zorder=0, label="moving" if k == 0 else None)


def fig_time_and_objective(waypoints: pd.DataFrame):
    """Fig. 5 analogue: (a) wall time per waypoint [ms] (waypoint 0 = warm-up), (b) objective L_hat."""
    fig, ax = _figure(2)
    for solver in _solvers(waypoints):
        w = waypoints[waypoints["solver"] == solver]
        ax[0, 0].semilogy(w["waypoint"], w["time_s"] * 1e3, "o-", ms=3, label=solver)
        positive = w[w["loss"] > 0]  # an exact zero (e.g. a warm-up fit) has no place on a log axis
        ax[0, 1].semilogy(positive["waypoint"], positive["loss"], "o-", ms=3, label=solver)
    _clip_log_axis(ax[0, 1], waypoints["loss"])
    ax[0, 0].set(xlabel="waypoint", ylabel="time [ms]", title="(a) solve time per waypoint")
    ax[0, 1].set(xlabel="waypoint", ylabel="objective L_hat (eq. 10)", title="(b) objective")
    for a in ax[0]:
        a.grid(True, which="both", alpha=0.3)
        a.legend()
    return fig


def _per_cable(cables: pd.DataFrame, column: str, scale: float, ylabel: str, title: str):
    solvers = list(dict.fromkeys(cables["solver"]))
    fig, ax = _figure(len(solvers), 1, width=5.0, sharey=True)
    for j, solver in enumerate(solvers):
        c = cables[cables["solver"] == solver]
        a = ax[0, j]
        for cable, cc in c.groupby("cable"):
            a.plot(cc["waypoint"], cc[column] * scale, "o-", ms=2, label=f"cable {cable}")
        a.set(xlabel="waypoint", title=f"{title}: {solver}")
        a.grid(True, alpha=0.3)
        a.legend(fontsize="small", ncols=2)
    ax[0, 0].set_ylabel(ylabel)
    return fig


def fig_length_errors(cables: pd.DataFrame):
    """Fig. 6 analogue: cable-length error ``xi_i(s, t) - l_hat_i`` per cable [mm], per solver."""
    return _per_cable(cables, "length_error_m", 1e3, "length error [mm]", "cable-length error")


def fig_tension_errors(cables: pd.DataFrame):
    """Fig. 7 analogue: tension error ``t_i - t_true_i`` per cable [N], per solver."""
    return _per_cable(cables, "tension_error_n", 1.0, "tension error [N]", "tension error")


def fig_load_cell_residuals(cables: pd.DataFrame):
    """A recording's answer against its load cells: ``t_i - t_load_cell_i`` per cable [N], per
    solver (a measurement, not ground truth; a fit residual when the load cells are in the
    objective)."""
    return _per_cable(
        cables, "load_cell_residual_n", 1.0, "answer - load cell [N]", "answer - load cells"
    )


def fig_pose_errors(waypoints: pd.DataFrame):
    """Position error |p - p_true| [mm] and orientation error [deg] per waypoint, both solvers
    (grey: the samples flagged ``moving``)."""
    fig, ax = _figure(2)
    for solver in _solvers(waypoints):
        w = waypoints[waypoints["solver"] == solver]
        ax[0, 0].plot(w["waypoint"], w["position_error_m"] * 1e3, "o-", ms=3, label=solver)
        ax[0, 1].plot(w["waypoint"], w["orientation_error_deg"], "o-", ms=3, label=solver)
    ax[0, 0].set(xlabel="waypoint", ylabel="position error [mm]", title="position error")
    ax[0, 1].set(xlabel="waypoint", ylabel="orientation error [deg]", title="orientation error")
    _shade_moving(ax[0], waypoints)
    for a in ax[0]:
        a.grid(True, alpha=0.3)
        a.legend()
    return fig


def fig_axis_errors(waypoints: pd.DataFrame):
    """Fig. 11 analogue: position error per axis ``p - p_true`` [mm] and orientation error per
    angle ``(phi, theta, psi) - true`` wrapped to [-180, 180) [deg], per waypoint, per solver
    (the ``position_error_<axis>_m`` / ``orientation_error_<angle>_deg`` columns of
    ``waypoints.csv``, from :func:`cdpr_fk.analysis.hardware.hardware_errors`)."""
    solvers = _solvers(waypoints)
    fig, ax = _figure(2, len(solvers), height=3.2, sharex=True)
    for i, solver in enumerate(solvers):
        w = waypoints[waypoints["solver"] == solver]
        for axis in ("x", "y", "z"):
            err = w[f"position_error_{axis}_m"] * 1e3
            ax[i, 0].plot(w["waypoint"], err, "o-", ms=2, label=axis)
        for angle in ("phi", "theta", "psi"):
            d = w[f"orientation_error_{angle}_deg"]
            ax[i, 1].plot(w["waypoint"], d, "o-", ms=2, label=angle)
        ax[i, 0].set(ylabel="position error [mm]", title=f"position error per axis: {solver}")
        ax[i, 1].set(ylabel="orientation error [deg]", title=f"orientation error: {solver}")
        for a in ax[i]:
            a.grid(True, alpha=0.3)
            a.legend(fontsize="small", ncols=3)
    for a in ax[-1]:
        a.set_xlabel("waypoint")
    return fig


def fig_path_3d(waypoints: pd.DataFrame):
    """The 3-D path: the reference positions (if known) and each solver's positions [m]."""
    fig, ax = _figure(1, 1, width=6.4, height=5.6, subplot_kw={"projection": "3d"})
    a = ax[0, 0]
    solvers = _solvers(waypoints)
    first = waypoints[waypoints["solver"] == solvers[0]]
    if "x_true" in first:
        a.plot(first["x_true"], first["y_true"], first["z_true"], "k-", lw=1, label="reference")
    markers = "o^sdv<>"
    for j, solver in enumerate(solvers):
        w = waypoints[waypoints["solver"] == solver]
        style = {"color": f"C{j}"} if j == 0 else {"facecolors": "none", "edgecolors": f"C{j}"}
        a.scatter(
            w["x"],
            w["y"],
            w["z"],
            s=12 + 20 * j,
            marker=markers[j % len(markers)],
            label=solver,
            **style,
        )
    a.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", title="path")
    a.legend()
    return fig


def fig_pose_track(waypoints: pd.DataFrame):
    """The pose along the path, per coordinate (position [m], angles [deg]), each solver, with
    the ground truth or the reference estimate where the run has one (grey: the samples flagged
    ``moving``)."""
    fig, ax = _figure(3, 2, width=4.2, height=3.0)
    names = ("x", "y", "z", "phi", "theta", "psi")
    for j, name in enumerate(names):
        a = ax[j // 3, j % 3]
        scale = 1.0 if j < 3 else 180 / math.pi
        for solver in _solvers(waypoints):
            w = waypoints[waypoints["solver"] == solver]
            a.plot(w["waypoint"], w[name] * scale, "-", lw=1, label=solver)
        first = waypoints[waypoints["solver"] == _solvers(waypoints)[0]]
        for suffix, label in (("_true", "truth"), ("_ref", "reference")):
            if name + suffix in first:
                a.plot(first["waypoint"], first[name + suffix] * scale, "k.", ms=2, label=label)
        a.set(xlabel="waypoint", ylabel=f"{name} [{'m' if j < 3 else 'deg'}]")
        a.grid(True, alpha=0.3)
    _shade_moving(ax.flat, waypoints)
    ax[0, 0].legend(fontsize="small")
    return fig


def fig_sensor_fit(waypoints: pd.DataFrame):
    """Each sensor's RMS residual along the path (model minus reading, in its unit), each solver:
    which sensor disagrees with the answer, and where (red crosses: the answers flagged
    ``sensor_misfit`` with that sensor the worst; grey: the samples flagged ``moving``)."""
    columns = [c for c in waypoints.columns if c.startswith("rms_")]
    fig, ax = _figure(len(columns), 1, width=3.6, height=3.2)
    for a, column in zip(ax[0], columns, strict=True):
        _, *stem, unit = column.split("_")
        for solver in _solvers(waypoints):
            w = waypoints[waypoints["solver"] == solver]
            a.plot(w["waypoint"], w[column], "-", lw=1, label=solver)
            if "misfit_sensor" in w:  # the answers this sensor misfits (sensor_misfit)
                bad = w[w["misfit_sensor"] == "_".join(stem)]
                a.plot(bad["waypoint"], bad[column], "x", color="red", ms=5)
        a.set(
            xlabel="waypoint", ylabel=f"RMS [{'N' if unit == 'n' else unit}]", title="_".join(stem)
        )
        a.grid(True, alpha=0.3)
    _shade_moving(ax[0], waypoints)
    ax[0, 0].legend(fontsize="small")
    return fig


def make_figures(waypoints: pd.DataFrame, cables: pd.DataFrame) -> dict:
    """All figures of a run, by name (the PNG file stem and TensorBoard tag).

    ``time_objective`` (Fig. 5), ``length_errors`` (Fig. 6), ``path_3d``, and with ground truth
    ``tension_errors`` (Fig. 7; for a recording with load cells ``load_cell_residuals``),
    ``pose_errors`` and ``axis_errors`` (Fig. 11: errors per axis, for recordings); ``pose_track`` (the pose along the path) and, for a multi-sensor FK,
    ``sensor_fit`` (each sensor's residual along the path).

    Args:
        waypoints: ``waypoints.csv`` rows; cables: ``cables.csv`` rows (one or more solvers).

    Returns:
        dict name → :class:`matplotlib.figure.Figure`.
    """
    figs = {
        "time_objective": fig_time_and_objective(waypoints),
        "length_errors": fig_length_errors(cables),
    }
    if "tension_error_n" in cables and cables["tension_error_n"].notna().any():
        figs["tension_errors"] = fig_tension_errors(cables)
    if "load_cell_residual_n" in cables and cables["load_cell_residual_n"].notna().any():
        figs["load_cell_residuals"] = fig_load_cell_residuals(cables)
    if "position_error_m" in waypoints:
        figs["pose_errors"] = fig_pose_errors(waypoints)
    if "position_error_x_m" in waypoints:
        figs["axis_errors"] = fig_axis_errors(waypoints)
    figs["path_3d"] = fig_path_3d(waypoints)
    figs["pose_track"] = fig_pose_track(waypoints)
    if any(c.startswith("rms_") for c in waypoints.columns):
        figs["sensor_fit"] = fig_sensor_fit(waypoints)
    return figs


def save_figures(figures: dict, directory: str | Path, dpi: int = 110) -> dict[str, Path]:
    """Save each figure as ``directory/<name>.png``.

    Returns:
        ``"figures/<name>.png"`` → path.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    files = {}
    for name, fig in figures.items():
        path = d / f"{name}.png"
        fig.savefig(path, dpi=dpi)
        files[f"figures/{name}.png"] = path
    return files
