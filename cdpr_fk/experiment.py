"""The paper's tracking experiment end to end (§6): a path, the solvers, the flags, the report.

``scripts/track.py`` composes the configs, instantiates the robot, the :class:`PathData` and
the waypoint solvers, and calls :func:`run_tracking` with those typed objects; everything after
that (each solver along the path in the one path loop, the physical flags applied once, the
tables ``waypoints.csv`` / ``cables.csv`` / ``summary.csv``, figures, TensorBoard) happens here,
without any knowledge of Hydra. What the scripts do around it (checking the command line and the
configs, torch's settings, the run's hparams, building its kernels ahead) is :mod:`cdpr_fk.cli`.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import torch

from .analysis import (
    MISFIT_CHI2,
    LoggedMetrics,
    at_rest_testable,
    cable_table,
    flag_result,
    format_summary,
    make_figures,
    paper_figures_for,
    save_figures,
    summary_table,
    trustworthy,
    waypoint_table,
    write_tables,
)
from .core import PathResult, Tracker, WaypointSolver
from .data import PathData
from .loops import PathTracker
from .loops.progress import WaypointWriter
from .model import MOVING_FORCE_STD, CableRobot, equilibrium_std

__all__ = ["TrackingRun", "kernel_note", "run_tracking"]

log = logging.getLogger(__name__)

LoggerFactory = Callable[..., object]
"""``factory(log_dir=..., metrics=..., hparams=...)`` -> a callback with ``close()``."""


@dataclass
class TrackingRun:
    """Everything one tracking experiment produced.

    Attributes:
        results: solver name → :class:`~cdpr_fk.PathResult` (flagged), in the order run.
        waypoints: one row per solver × waypoint (``waypoints.csv``).
        cables: one row per solver × waypoint × cable (``cables.csv``).
        summary: one row per solver, the §6 measures (``summary.csv``).
        output_dir: where the files were written.
        files: name → path of every file written (tables and figures).
        kernels: what became of the compiled kernels the run's solvers looked for, by kernel
            (``"used"``, or why not: missing, building in the background, failed): see
            :attr:`kernel_note`.
        paper: the figures of the table's first columns (``None``: the paper's §6 figures,
            :data:`cdpr_fk.analysis.paper.PAPER_FIGURES`; ``{}``, for a recording: none, the
            paper's are of a simulated robot and path).
    """

    results: dict[str, PathResult]
    waypoints: pd.DataFrame
    cables: pd.DataFrame
    summary: pd.DataFrame
    output_dir: Path
    files: dict[str, Path] = field(default_factory=dict)
    groups: dict[str, list[str]] | None = None
    kernels: dict[str, str] = field(default_factory=dict)
    paper: dict | None = None

    @property
    def kernel_note(self) -> str:
        """The lines of ``summary.txt`` on the run's compiled kernels (empty when every one was
        used): the kernels that were not there, so that their solvers ran eagerly."""
        return kernel_note(self.kernels)

    @property
    def table(self) -> str:
        """The summary in the layout of the paper's §6: the paper's figures, then our solvers
        in their column groups (:func:`cdpr_fk.analysis.format_summary`)."""
        return format_summary(self.summary, self.paper, self.groups)

    def metric(self, name: str, solver: str | None = None) -> float | None:
        """One summary value (``None`` when it is not available, e.g. no ground truth).

        Args:
            name: a ``summary.csv`` column, e.g. ``"position_error_mean_m"``.
            solver: the solver's row; ``None`` is the last solver run.
        """
        solver = list(self.results)[-1] if solver is None else solver
        if solver not in self.summary.index:
            raise ValueError(f"metric solver {solver!r} did not run (ran: {list(self.results)})")
        if name not in self.summary.columns:
            raise ValueError(
                f"unknown metric {name!r}; summary columns: {', '.join(self.summary.columns)}"
            )
        value = self.summary.loc[solver, name]
        return None if pd.isna(value) else float(value)


def kernel_note(activity: Mapping[str, str]) -> str:
    """One line per kernel a run's solvers looked for and did not use (``activity``: kernel ->
    state, the solvers' ``kernel_states()``); empty if every one was used."""
    lines = [f"  {what}: {state}" for what, state in activity.items() if state != "used"]
    if not lines:
        return ""
    head = (
        "Compiled kernels: not all were on disk, so those solvers ran their eager code (the"
        " times above are of those solves, no compile or load is in them):"
    )
    return "\n".join([head, *lines])


def _tracker(solver, trust) -> Tracker:
    if isinstance(solver, WaypointSolver):
        return PathTracker(solver, trust=trust)
    if hasattr(solver, "track"):
        return solver
    raise ValueError(
        f"a solver must be a waypoint solver or a tracker, got {type(solver).__name__}"
    )


def run_tracking(
    robot: CableRobot,
    data: PathData,
    solvers: Mapping[str, WaypointSolver | Tracker],
    output_dir: str | Path,
    loggers: Mapping[str, LoggerFactory] | Sequence = (),
    figures: bool = True,
    flags: bool = True,
    hparams: Mapping | None = None,
    groups: Mapping[str, Sequence[str]] | None = None,
    trust: bool | Sequence[str] = True,
) -> TrackingRun:
    """Track one path with each solver (paper §6 protocol) and write the report.

    Each solver runs in the one path loop (:class:`cdpr_fk.loops.PathTracker`) on the same
    lengths and wrenches; waypoint 0 starts from ``data.initial_pose`` /
    ``data.initial_tensions`` (the first pose's ground truth, as in the paper), every later one
    from the previous good answer. With ``flags`` the physical flags (slack, over-tension,
    stability; :func:`cdpr_fk.analysis.flag_result`) are applied once to each path, and only a
    physical answer (:func:`cdpr_fk.analysis.trustworthy`) is warm-started from (``trust``):
    another is retried from the cold start and flagged, so one bad row costs one row. Then
    ``waypoints.csv``, ``cables.csv``, ``summary.csv``, ``summary.txt`` and, with ``figures``,
    ``figures/*.png`` in ``output_dir``.

    Nothing is lost: every finished waypoint is appended to ``waypoints.partial.csv`` at once
    (flushed); a run interrupted by Ctrl-C, SIGTERM or an error in a later solver still writes
    the tables of every finished waypoint, with ``summary.txt`` headed ``PARTIAL RUN`` and a
    ``partial`` column in ``summary.csv``, and then re-raises. A run directory that already
    holds a run (``waypoints.csv``) is refused, never overwritten.

    Args:
        robot: the robot the solvers were built for.
        data: the :class:`~cdpr_fk.data.PathData` (ground truth optional).
        solvers: name → waypoint solver (or an object with ``track``, e.g. a ``PathTracker``).
        output_dir: the run directory (created if missing).
        loggers: name → factory ``(log_dir, metrics, hparams) -> callback`` (e.g.
            ``TensorBoardLogger``; written to ``output_dir / name``), or ready callbacks.
            Callbacks with ``add_figure(tag, figure)`` also receive the figures.
        figures: draw and save the figures.
        flags: fill ``slack``, ``over_tension``, ``stable`` of every answer.
        hparams: the run's settings for the loggers (see :func:`cdpr_fk.cli.run_hparams`).
        groups: column groups of the printed table, ``{label: [solver name, ...]}`` (e.g. the
            faithful reproduction and our improvements); ``None``: one group.
        trust: which solvers warm-start only from physical answers (retrying others from the
            cold start): ``True`` all, ``False`` none (the paper's protocol: always from the
            previous output), or a list of solver names (names that do not run are ignored).

    Returns:
        :class:`TrackingRun`.
    """
    trackers = _trackers(robot, data, solvers, trust)
    groups = None if groups is None else {k: list(v) for k, v in groups.items()}
    out = _run_dir(output_dir)
    owned = isinstance(loggers, Mapping)
    callbacks = _callbacks(robot, data, out, loggers, hparams) if owned else list(loggers)
    writer = WaypointWriter(out / "waypoints.partial.csv")
    results: dict[str, PathResult] = {}
    try:
        with _sigterm_as_interrupt():
            for n, t in trackers.items():
                results[n] = _track(robot, data, n, t, [writer, *callbacks], flags)
        states = {}
        for solver in solvers.values():  # this run's solvers: whether each used its kernel
            states.update(getattr(solver, "kernel_states", dict)())
        models = _models(robot, solvers)
        run = _report(robot, models, data, results, out, callbacks, figures, groups, states)
        writer.close()
        writer.path.unlink(missing_ok=True)
        return run
    except BaseException as exc:
        try:
            models = _models(robot, solvers)
            _partial_report(robot, models, data, results, writer, trackers, out, groups, flags, exc)
        except Exception:  # never hide the original error behind one of the report's
            log.exception("the partial report of the interrupted run failed")
        raise
    finally:
        writer.close()
        for cb in callbacks if owned else ():
            cb.close()


def _trackers(robot, data, solvers, trust) -> dict:
    """Each solver in the path loop (those in ``trust`` warm-started only from physical
    answers), checked."""
    if not isinstance(data, PathData):
        raise ValueError(f"data must be a PathData, got {type(data).__name__}")
    if data.num_cables != robot.num_cables:
        raise ValueError(
            f"the path has {data.num_cables} cables but the robot has {robot.num_cables}"
        )
    if not solvers:
        raise ValueError("no solver to run: solvers is empty")
    test = trustworthy(robot, data.lengths, data.wrenches)
    trusted = set(solvers) if trust is True else set() if trust is False else set(trust)
    trackers = {n: _tracker(s, test if n in trusted else None) for n, s in solvers.items()}
    _warn_moving_without_sensors(robot, data, solvers)
    for name, tracker in trackers.items():
        if getattr(tracker, "name", name) != name:
            raise ValueError(
                f"solver {name!r} calls itself {tracker.name!r} (its name= setting): the results"
                " and the logs would disagree; give it name={name!r}"
            )
    return trackers


def _run_dir(output_dir) -> Path:
    out = Path(output_dir)
    if (out / "waypoints.csv").exists():
        raise ValueError(
            f"run directory {out} already holds a tracking run (waypoints.csv): pick another one"
            " (scripts/track.py makes a new one per run)"
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"run directory {out} cannot be created: {exc.strerror}") from None
    return out


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM raises KeyboardInterrupt here (main thread only), so the run is reported."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


def _warn_moving_without_sensors(robot: CableRobot, data: PathData, solvers: Mapping) -> None:
    """A warning per solver in the moving mode (an equilibrium as soft as
    :func:`~cdpr_fk.model.moving_objective`'s) on data without a kinematic sensor: the lengths
    then fix the pose only through the statics, and its answers are the static mode's."""
    if at_rest_testable(getattr(data, "sensors", None)):
        return
    for name, objective in _models(robot, solvers).items():
        mu = getattr(objective, "mu", None)
        if mu is not None and equilibrium_std(robot, mu) >= MOVING_FORCE_STD * (1.0 - 1e-12):
            log.warning(
                "%s: the moving mode (the equilibrium a %.3g N force prior) needs a kinematic"
                " sensor (swivels, inclinometer, yaw) among the readings; without one the"
                " lengths fix the pose through the statics alone and its answers are the static"
                " mode's (use motion=static, or give the recording those sensors)",
                name,
                equilibrium_std(robot, mu),
            )


def _models(robot: CableRobot, solvers: Mapping) -> dict:
    """``{solver name: the objective it minimised}`` (a tracker's solver's; the robot, for its
    default objective, where a solver has none): what the tables evaluate its answers with."""
    return {
        name: getattr(getattr(solver, "solver", solver), "objective", robot)
        for name, solver in solvers.items()
    }


def _partial_report(
    robot, models, data, results, writer, trackers, out, groups, flags, exc
) -> None:
    """Write the tables of every finished waypoint, marked partial (the run was interrupted)."""
    partial = dict(results)
    for name in trackers:
        if name not in partial and (path := writer.path_result(name)) is not None:
            if flags:
                rows = data[: len(path)]
                with torch.no_grad():
                    path.result = flag_result(robot, path.result, rows.lengths, rows.wrenches)
            partial[name] = path
    if not partial:
        return
    reason = f"{type(exc).__name__}: {exc}".rstrip(": ")
    done = ", ".join(f"{n} {len(p)}/{len(data)}" for n, p in partial.items())
    note = f"PARTIAL RUN ({reason}); waypoints finished: {done}"
    _report(robot, models, data, partial, out, [], False, groups, note=note)
    log.warning("%s; the tables of the finished waypoints are in %s", note, out)


def _callbacks(robot, data, out: Path, loggers: Mapping, hparams) -> list:
    truth = None if data.recorded else data.tensions  # load cells are no ground truth
    metrics = LoggedMetrics(robot, data.lengths, data.wrenches, data.poses, truth)
    return [
        factory(log_dir=out / name, metrics=metrics, hparams=dict(hparams or {}))
        for name, factory in loggers.items()
    ]


def _track(robot, data: PathData, name: str, tracker, callbacks, flags: bool) -> PathResult:
    log.info("tracking %d waypoints with %s", len(data), name)
    path = tracker.track(
        data.lengths,
        data.wrenches,
        init_pose=data.initial_pose,
        init_tensions=data.initial_tensions,
        callbacks=tuple(callbacks),
        sensors=getattr(data, "sensors", None),
    )
    if len(path) != len(data):
        raise ValueError(
            f"solver {name!r} returned {len(path)} waypoints for a path of {len(data)}"
        )
    if flags:
        with torch.no_grad():
            path.result = flag_result(robot, path.result, data.lengths, data.wrenches)
    return path


def _report(
    robot, models, data, results, out, callbacks, figures, groups, kernels=None, note=None
) -> TrackingRun:
    tables = [(name, r, data[: len(r)]) for name, r in results.items()]
    waypoints = pd.concat(
        [waypoint_table(models.get(name, robot), d, name, r) for name, r, d in tables],
        ignore_index=True,
    )
    cables = pd.concat([cable_table(robot, d, name, r) for name, r, d in tables], ignore_index=True)
    summary = summary_table(waypoints, cables)
    _warn_misfits(waypoints)
    if note is not None:
        summary["partial"] = True
    kernels = dict(kernels or {})
    paper = paper_figures_for(robot.name, data.recorded)  # §6's figures: CRAFT, simulated
    files = write_tables(out, waypoints, cables, summary, groups, note, kernel_note(kernels), paper)
    if figures:
        figs = make_figures(waypoints, cables)
        files.update(save_figures(figs, out / "figures"))
        for cb in callbacks:
            if hasattr(cb, "add_figure"):
                for tag, fig in figs.items():
                    cb.add_figure(f"figures/{tag}", fig)
    return TrackingRun(results, waypoints, cables, summary, out, files, groups, kernels, paper)


def _warn_misfits(waypoints: pd.DataFrame) -> None:
    """A warning per solver whose answers a sensor misfits (``sensor_misfit``), naming the worst."""
    if "sensor_misfit" not in waypoints:
        return
    for solver, w in waypoints.groupby("solver", sort=False):
        bad = w[w["sensor_misfit"].astype(bool)]
        if bad.empty:
            continue
        chi2 = bad.apply(lambda row: row[f"chi2_{row['misfit_sensor']}"], axis=1)
        worst = bad.loc[chi2.idxmax()]
        log.warning(
            "%s: %d of %d answers misfit a sensor (chi^2/k > %g; worst: %s, chi^2/k %.3g at"
            " waypoint %d): check that its readings and the robot's sensor_offsets are in the"
            " documented units (radians, metres, newtons) and its sensors: deviations",
            solver,
            len(bad),
            len(w),
            MISFIT_CHI2,
            worst["misfit_sensor"],
            float(chi2.max()),
            int(worst["waypoint"]),
        )
