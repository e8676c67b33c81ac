"""The paper's tracking experiment end to end (§6): a path, the solvers, the flags, the report.

``scripts/track.py`` composes the configs, instantiates the robot, the :class:`PathData` and
the waypoint solvers, and calls :func:`run_tracking` with those typed objects; everything after
that (each solver along the path in the one path loop, the physical flags applied once, the
tables ``waypoints.csv`` / ``cables.csv`` / ``summary.csv``, figures, TensorBoard) happens here,
without any knowledge of Hydra.
"""

from __future__ import annotations

import contextlib
import logging
import re
import signal
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import torch
import yaml

from .analysis import (
    LoggedMetrics,
    cable_table,
    flag_result,
    format_summary,
    make_figures,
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
from .model import CableRobot
from .solvers import LevenbergMarquardt, UFKNNSolver
from .solvers.kernels import stiffness_kernel_for

__all__ = [
    "TrackingRun",
    "build_kernels",
    "check_config_files",
    "check_overrides",
    "checked_robot",
    "configure_torch",
    "kernel_note",
    "one_line",
    "run_hparams",
    "run_tracking",
]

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
    """

    results: dict[str, PathResult]
    waypoints: pd.DataFrame
    cables: pd.DataFrame
    summary: pd.DataFrame
    output_dir: Path
    files: dict[str, Path] = field(default_factory=dict)
    groups: dict[str, list[str]] | None = None
    kernels: dict[str, str] = field(default_factory=dict)

    @property
    def kernel_note(self) -> str:
        """The lines of ``summary.txt`` on the run's compiled kernels (empty when every one was
        used): the kernels that were not there, so that their solvers ran eagerly."""
        return kernel_note(self.kernels)

    @property
    def table(self) -> str:
        """The summary in the layout of the paper's §6: the paper's figures, then our solvers
        in their column groups (:func:`cdpr_fk.analysis.format_summary`)."""
        return format_summary(self.summary, groups=self.groups)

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


def configure_torch(threads, seed) -> None:
    """Set torch's intra-op threads (``None``: torch's default) and its global seed.

    Raises:
        ValueError: a thread count that is not an integer >= 1, a seed that is not an integer.
    """
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"torch_threads must be null or an integer >= 1, got {threads!r}")
        torch.set_num_threads(threads)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    torch.manual_seed(seed)


def checked_robot(robot) -> CableRobot:
    """``robot`` if it is a :class:`~cdpr_fk.CableRobot`; else a ``ValueError`` that says why."""
    if not isinstance(robot, CableRobot):
        raise ValueError(
            "the robot config must make a CableRobot (does it have '_target_: cdpr_fk.CableRobot'?)"
            f", got {type(robot).__name__}"
        )
    return robot


def check_overrides(overrides: Sequence[str], known: Sequence[str] | None = None) -> None:
    """Refuse a ``solvers=[...]`` command-line override that names a solver twice (its results
    would silently be kept once) or, given the ``known`` solver configs, one that has none."""
    for item in overrides:
        key, _, value = item.partition("=")
        if key.lstrip("+~") != "solvers":
            continue
        for group in re.findall(r"\[([^\]]*)\]", value):  # a sweep has several lists
            names = [n.strip() for n in group.split(",") if n.strip()]
            twice = sorted({n for n in names if names.count(n) > 1})
            if twice:
                raise ValueError(f"solvers names {twice} more than once: {item}")
            missing = [] if known is None else [n for n in names if n not in known]
            if missing:
                raise ValueError(
                    f"solvers: no solver config {missing} (the solvers are {', '.join(known)})"
                )


def one_line(exc: BaseException) -> str:
    """The innermost message of an exception chain on one line, with the config key a
    composition or instantiation error names (``full_key: ...``) as ``(config: key)``."""
    key = re.search(r"full_key: (\S+)", str(exc))
    while exc.__cause__ is not None:
        exc = exc.__cause__
    text = " ".join(str(exc).split())
    text = text if isinstance(exc, ValueError) else f"{type(exc).__name__}: {text}"
    return f"{text} (config: {key.group(1)})" if key and key.group(1) not in text else text


class _UniqueKeys(yaml.SafeLoader):
    """A YAML loader that refuses a key given twice in one mapping (plain YAML keeps the last)."""


def _mapping(loader: _UniqueKeys, node, deep: bool = False):
    seen: dict = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        line = key_node.start_mark.line + 1
        if key in seen:
            raise ValueError(f"key {key!r} appears twice (lines {seen[key]} and {line})")
        seen[key] = line
    return loader.construct_mapping(node, deep)


_UniqueKeys.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)


def check_config_files(argv: Sequence[str], conf_dir: str | Path) -> None:
    """Refuse, before Hydra composes, a command line that names an unknown solver or a solver
    twice (:func:`check_overrides`), and a config file with a key given twice.

    Checks every ``*.yaml`` under ``conf_dir`` and under the ``--config-dir`` / ``-cd`` of the
    command line ``argv``.

    Raises:
        ValueError: ``<file>: key 'mass' appears twice (lines 4 and 33)``, or a YAML syntax
            error with its file.
    """
    dirs = [Path(conf_dir)]
    for i, arg in enumerate(argv):
        if arg in ("--config-dir", "-cd") and i + 1 < len(argv):
            dirs.append(Path(argv[i + 1]))
        elif arg.startswith("--config-dir="):
            dirs.append(Path(arg.split("=", 1)[1]))
    known = sorted({p.stem for d in dirs for p in (d / "solvers").glob("*.yaml")})
    check_overrides(argv, known)
    for folder in dirs:
        for path in sorted(folder.rglob("*.yaml")):
            try:
                yaml.load(path.read_text(), Loader=_UniqueKeys)  # a SafeLoader subclass
            except (ValueError, yaml.YAMLError) as exc:
                raise ValueError(f"{path}: {' '.join(str(exc).split())}") from None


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


def build_kernels(robot: CableRobot, solvers: Mapping, data: PathData) -> dict:
    """Build (or find on disk) the compiled kernels that tracking ``data`` with ``solvers``
    will use (:mod:`cdpr_fk.solvers.kernels`), so that the run itself compiles nothing.

    Returns ``{solver name: kernel file, or None where it could not be built}`` for every
    :class:`~cdpr_fk.solvers.LevenbergMarquardt` with ``compile="auto"`` (for the sensors
    of ``data``, a recording's multi-sensor FK) and every
    :class:`~cdpr_fk.UFKNNSolver` with ``compile="auto"`` and plain SGD or Gauss–Newton (the
    others: none), and under ``"flags"`` the stiffness kernel of ``robot`` that the path loop's
    trust check (the physical flags of each answer) uses.
    """
    out = {}
    wrench = data.wrenches is not None
    for name, solver in solvers.items():
        if getattr(solver, "compile", None) != "auto":
            continue
        if isinstance(solver, LevenbergMarquardt):
            kernel = solver.kernel(wrench, build=True, sensors=tuple(data.sensors or {}))
        elif isinstance(solver, UFKNNSolver):
            applies, kernel = solver.build_kernel(data.lengths, data.wrenches)
            if not applies:  # another optimizer: no kernel to build
                continue
        else:
            continue
        out[name] = None if kernel is None else kernel.path
    ref = stiffness_kernel_for(robot, wrench)
    if ref is not None:
        out["flags"] = None if ref.get(build=True) is None else ref.path
    return out


def run_hparams(robot: CableRobot, data: PathData, settings: Mapping) -> dict:
    """The hparams of a run for TensorBoard: robot, source, size and every scalar setting.

    Args:
        robot, data: the run's robot and path.
        settings: plain nested mappings (e.g. ``{"mu": 50, "lm": {"tol": 1e-10}}``); scalars
            are kept under dotted keys (``lm.tol``), a nested component (an optimizer) as its
            class name (``ufknn.optimizer: SGD``).

    Returns:
        ``{name: number | str | bool}``.
    """
    out: dict = {"robot": robot.name or "robot", "source": data.source, "num_waypoints": len(data)}

    def walk(prefix: str, node: Mapping) -> None:
        for key, value in node.items():
            name = f"{prefix}{key}"
            if isinstance(value, Mapping):
                if "_target_" in value and prefix:  # a nested component: its class name
                    out[name] = str(value["_target_"]).rsplit(".", 1)[-1]
                walk(f"{name}.", value)
            elif isinstance(value, (int, float, str, bool)) and not key.startswith("_"):
                out[name] = value

    walk("", settings)
    return out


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
        hparams: the run's settings for the loggers (see :func:`run_hparams`).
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
        run = _report(robot, data, results, out, callbacks, figures, groups, kernels=states)
        writer.close()
        writer.path.unlink(missing_ok=True)
        return run
    except BaseException as exc:
        try:
            _partial_report(robot, data, results, writer, trackers, out, groups, flags, exc)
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


def _partial_report(robot, data, results, writer, trackers, out, groups, flags, exc) -> None:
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
    log.warning("%s; the tables of the finished waypoints are in %s", note, out)
    _report(robot, data, partial, out, [], False, groups, note)


def _callbacks(robot, data, out: Path, loggers: Mapping, hparams) -> list:
    metrics = LoggedMetrics(robot, data.lengths, data.wrenches, data.poses, data.tensions)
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
    robot, data, results, out, callbacks, figures, groups, note=None, kernels=None
) -> TrackingRun:
    tables = [(name, r, data[: len(r)]) for name, r in results.items()]
    waypoints = pd.concat(
        [waypoint_table(robot, d, name, r) for name, r, d in tables], ignore_index=True
    )
    cables = pd.concat([cable_table(robot, d, name, r) for name, r, d in tables], ignore_index=True)
    summary = summary_table(waypoints, cables)
    if note is not None:
        summary["partial"] = True
    kernels = dict(kernels or {})
    files = write_tables(out, waypoints, cables, summary, groups, note, kernel_note(kernels))
    if figures:
        figs = make_figures(waypoints, cables)
        files.update(save_figures(figs, out / "figures"))
        for cb in callbacks:
            if hasattr(cb, "add_figure"):
                for tag, fig in figs.items():
                    cb.add_figure(f"figures/{tag}", fig)
    return TrackingRun(results, waypoints, cables, summary, out, files, groups, kernels)
