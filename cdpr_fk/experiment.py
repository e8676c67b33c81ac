"""The paper's tracking experiment end to end (§6): reference path → ground truth → solvers → report.

``scripts/track.py`` composes the configs, instantiates the robot, the tracking input and the
trackers, and calls :func:`run_tracking` with those typed objects; everything after that
(tracking each solver along the path, ``waypoints.csv`` / ``cables.csv`` / ``summary.csv``,
figures, TensorBoard figures) happens here, without any knowledge of Hydra.

The reference paths of the configs (``conf/path/*.yaml``) are :func:`spiral_ground_truth` and
:func:`line_ground_truth`: a path of poses from :mod:`cdpr_fk.data.paths` turned into solver
input by one of two ground-truth modes (:func:`ground_truth`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import pandas as pd
import torch

from .analysis.report import (
    cable_table,
    format_summary,
    summary_table,
    waypoint_table,
    write_tables,
)
from .data.paths import GroundTruthPath, fixed_tension_ground_truth, frame_centre, line, spiral
from .model import CableRobot
from .solvers.result import PathResult

__all__ = [
    "GROUND_TRUTH_MODES",
    "Tracker",
    "TrackingInput",
    "TrackingRun",
    "as_tracking_input",
    "ground_truth",
    "line_ground_truth",
    "run_tracking",
    "spiral_ground_truth",
]

log = logging.getLogger(__name__)

GROUND_TRUTH_MODES = ("fixed_tension", "gravity")


class Tracker(Protocol):
    """What :func:`run_tracking` needs of a solver (the team-wide tracker protocol)."""

    def track(
        self, lengths, wrenches=None, init_pose=None, init_tensions=None, callbacks=()
    ) -> PathResult: ...


# ---------------------------------------------------------------------------- tracking input
@dataclass
class TrackingInput:
    """What the solvers are given along a path, and (optionally) what they should find.

    Attributes:
        lengths: ``(N, m)`` unstrained cable lengths ``l_hat_a`` [m] (solver input).
        wrenches: ``(N, 6)`` physical external wrench [N, N·m], base frame, about ``P``, or
            ``None`` (gravity alone; solver input).
        poses: ``(N, 6)`` true poses [m, rad] or ``None`` (no ground truth, e.g. a recording
            without a laser tracker).
        tensions: ``(N, m)`` true tensions [N] or ``None``.
        in_bounds: ``(N,)`` bool, true tensions within the robot's bounds, or ``None``.
        init_pose: ``(6,)`` initial guess of waypoint 0 [m, rad]; ``None`` takes ``poses[0]``
            when there is ground truth (the paper's protocol), else the tracker's cold start.
        init_tensions: ``(m,)`` [N]; ``None`` takes ``tensions[0]`` when known, else the
            tracker's default (least-squares tensions at the initial pose).
        source: a short description (``"fixed_tension"``, ``"gravity"``, a file name).
    """

    lengths: torch.Tensor
    wrenches: torch.Tensor | None = None
    poses: torch.Tensor | None = None
    tensions: torch.Tensor | None = None
    in_bounds: torch.Tensor | None = None
    init_pose: torch.Tensor | None = None
    init_tensions: torch.Tensor | None = None
    source: str = ""

    def __post_init__(self) -> None:
        lengths = torch.as_tensor(self.lengths)
        if lengths.ndim != 2 or lengths.shape[0] < 1:
            raise ValueError(
                f"TrackingInput.lengths must have shape (N, m) with N >= 1, got {tuple(lengths.shape)}"
            )
        n, m = lengths.shape
        expected = {
            "wrenches": (n, 6),
            "poses": (n, 6),
            "tensions": (n, m),
            "in_bounds": (n,),
            "init_pose": (6,),
            "init_tensions": (m,),
        }
        for name, shape in expected.items():
            value = getattr(self, name)
            if value is not None and tuple(torch.as_tensor(value).shape) != shape:
                raise ValueError(
                    f"TrackingInput.{name} must have shape {shape} for {n} waypoints of {m} "
                    f"cables, got {tuple(torch.as_tensor(value).shape)}"
                )

    def __len__(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def num_cables(self) -> int:
        return int(self.lengths.shape[1])

    @property
    def has_ground_truth(self) -> bool:
        """True when the true poses are known (position and orientation errors can be measured)."""
        return self.poses is not None

    @property
    def initial_pose(self) -> torch.Tensor | None:
        """The initial guess of waypoint 0: ``init_pose``, else the first true pose, else None."""
        if self.init_pose is not None:
            return self.init_pose
        return None if self.poses is None else self.poses[0]

    @property
    def initial_tensions(self) -> torch.Tensor | None:
        """``init_tensions``, else the first true tensions, else None."""
        if self.init_tensions is not None:
            return self.init_tensions
        return None if self.tensions is None else self.tensions[0]

    @classmethod
    def from_ground_truth(cls, gt: GroundTruthPath) -> TrackingInput:
        """The solver input and ground truth of a :class:`~cdpr_fk.data.GroundTruthPath`."""
        return cls(
            lengths=gt.lengths,
            wrenches=gt.wrenches,
            poses=gt.poses,
            tensions=gt.tensions,
            in_bounds=gt.in_bounds,
            source=gt.mode,
        )


def as_tracking_input(data) -> TrackingInput:
    """Any path-like object as a :class:`TrackingInput`.

    Accepts a :class:`TrackingInput`, a :class:`~cdpr_fk.data.GroundTruthPath`, or any object
    with a ``lengths`` attribute and optionally ``wrenches`` (or ``wrench``), ``poses``,
    ``tensions``, ``in_bounds``, ``init_pose``, ``init_tensions`` (e.g. a hardware recording,
    whose ground truth may be missing). Missing attributes are ``None``.
    """
    if isinstance(data, TrackingInput):
        return data
    if isinstance(data, GroundTruthPath):
        return TrackingInput.from_ground_truth(data)
    if not hasattr(data, "lengths"):
        raise ValueError(
            f"tracking input must have cable lengths (a 'lengths' attribute), got {type(data).__name__}"
        )

    def get(*names):
        for name in names:
            value = getattr(data, name, None)
            if value is not None:
                return value
        return None

    return TrackingInput(
        lengths=data.lengths,
        wrenches=get("wrenches", "wrench"),
        poses=get("poses"),
        tensions=get("tensions"),
        in_bounds=get("in_bounds"),
        init_pose=get("init_pose"),
        init_tensions=get("init_tensions"),
        source=str(get("source", "mode", "path") or type(data).__name__),
    )


# ---------------------------------------------------------------------------- reference paths
def ground_truth(robot: CableRobot, poses, mode: str = "fixed_tension", tensions=None):
    """Solver input and ground truth for a path of poses, in one of two modes.

    * ``"fixed_tension"`` — the paper's §6 set-up: one tension vector ``t`` for every pose, the
      external wrench ``w_e = W(s) t`` (eq. 4) and the lengths ``xi(s, t)`` (eq. 7 + 3);
      ``tensions=None`` takes the least-squares tensions balancing gravity at the first pose
      (:func:`cdpr_fk.data.fixed_tension_ground_truth`).
    * ``"gravity"`` — physical: for each position and yaw ``psi`` of ``poses``, roll, pitch and
      tensions solve the inverse geometrico-static problem ``W(s) t = w_gravity``
      (:func:`cdpr_fk.data.gravity_ground_truth`); the roll and pitch of ``poses`` are ignored.

    Waypoints whose tensions leave the robot's bounds are kept and flagged (``in_bounds``,
    with a warning), never dropped.

    Args:
        poses: ``(N, 6)`` [m, rad]. tensions: ``(m,)`` [N] (fixed_tension only).

    Returns:
        :class:`~cdpr_fk.data.GroundTruthPath`.
    """
    if mode == "fixed_tension":
        return fixed_tension_ground_truth(robot, poses, tensions)
    if mode == "gravity":
        if tensions is not None:
            raise ValueError(
                "path.tensions: the gravity mode solves for the tensions; leave tensions null"
            )
        from .data import gravity_ground_truth  # the hardware issue's IGSP

        s = robot.as_tensor(poses, "poses")
        return gravity_ground_truth(robot, s[:, :3], s[:, 5])
    raise ValueError(f"path.mode must be one of {GROUND_TRUTH_MODES}, got {mode!r}")


def _centre(robot: CableRobot, centre) -> tuple[float, float]:
    if centre is None:
        return frame_centre(robot)
    try:
        cx, cy = (float(v) for v in centre)
    except (TypeError, ValueError):
        raise ValueError(f"path.centre must be null or (x, y) [m], got {centre!r}") from None
    return cx, cy


def _floats(value, name: str) -> tuple[float, ...] | None:
    if value is None:
        return None
    try:
        return tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a list of numbers, got {value!r}") from None


def spiral_ground_truth(
    robot: CableRobot,
    num_waypoints: int = 50,
    radius: float = 0.5,
    z_start: float = 0.8,
    z_end: float = 1.6,
    turns: float = 2.0,
    centre: Sequence[float] | None = None,
    orientation: Sequence[float] = (0.0, 0.0, 0.0),
    mode: str = "fixed_tension",
    tensions: Sequence[float] | None = None,
) -> GroundTruthPath:
    """The paper's reference path (§6, Fig. 4a): a vertical spiral, with its ground truth.

    The spiral is :func:`cdpr_fk.data.spiral` (angle ``2 pi turns k / (N - 1)``, height linear
    from ``z_start`` to ``z_end``) about the vertical axis through ``centre``; the ground truth is
    :func:`ground_truth` in ``mode``.

    Args:
        robot: the robot.
        num_waypoints: ``N`` >= 2. radius, z_start, z_end [m]. turns: number of turns.
        centre: ``(x, y)`` [m] of the axis; ``None`` is the frame centre
            (:func:`cdpr_fk.data.frame_centre`, the centroid of the exit points).
        orientation: ``(phi, theta, psi)`` [rad], constant (``gravity`` keeps only ``psi``).
        mode: ``"fixed_tension"`` (the paper) or ``"gravity"``.
        tensions: ``(m,)`` [N] fixed tensions, ``None`` = least-squares gravity tensions at the
            first pose.

    Returns:
        :class:`~cdpr_fk.data.GroundTruthPath` with ``N`` waypoints.
    """
    poses = spiral(
        num_waypoints=num_waypoints,
        radius=float(radius),
        z_start=float(z_start),
        z_end=float(z_end),
        turns=float(turns),
        centre=_centre(robot, centre),
        orientation=_floats(orientation, "path.orientation"),
        dtype=robot.dtype,
    ).to(robot.device)
    return ground_truth(robot, poses, mode, _floats(tensions, "path.tensions"))


def line_ground_truth(
    robot: CableRobot,
    start: Sequence[float] = (-0.5, 0.0, 0.8),
    end: Sequence[float] = (0.5, 0.0, 1.6),
    num_waypoints: int = 50,
    centre: Sequence[float] | None = None,
    orientation: Sequence[float] = (0.0, 0.0, 0.0),
    mode: str = "fixed_tension",
    tensions: Sequence[float] | None = None,
) -> GroundTruthPath:
    """A straight line at constant orientation (:func:`cdpr_fk.data.line`), with its ground truth.

    ``start`` and ``end`` are ``(x, y, z)`` [m] relative to ``(cx, cy, 0)``, the point below
    ``centre`` on the floor, so the same config fits every frame.

    Args:
        robot, num_waypoints, orientation, mode, tensions: as :func:`spiral_ground_truth`.
        start, end: ``(3,)`` [m] offsets from ``(cx, cy, 0)``.
        centre: ``(x, y)`` [m]; ``None`` is the frame centre.

    Returns:
        :class:`~cdpr_fk.data.GroundTruthPath` with ``N`` waypoints.
    """
    cx, cy = _centre(robot, centre)
    offset = torch.tensor([cx, cy, 0.0], dtype=robot.dtype)
    p0 = _floats(start, "path.start")
    p1 = _floats(end, "path.end")
    if len(p0) != 3 or len(p1) != 3:
        raise ValueError(f"path.start and path.end must be 3 coordinates [m], got {p0}, {p1}")
    poses = line(
        torch.tensor(p0, dtype=robot.dtype) + offset,
        torch.tensor(p1, dtype=robot.dtype) + offset,
        num_waypoints=num_waypoints,
        orientation=_floats(orientation, "path.orientation"),
        dtype=robot.dtype,
    ).to(robot.device)
    return ground_truth(robot, poses, mode, _floats(tensions, "path.tensions"))


# ---------------------------------------------------------------------------- the experiment
@dataclass
class TrackingRun:
    """Everything one tracking experiment produced.

    Attributes:
        results: solver name → :class:`~cdpr_fk.PathResult`, in the order run.
        waypoints: one row per solver × waypoint (``waypoints.csv``).
        cables: one row per solver × waypoint × cable (``cables.csv``).
        summary: one row per solver, the §6 measures (``summary.csv``).
        output_dir: where the files were written.
        files: name → path of every file written (tables and figures).
    """

    results: dict[str, PathResult]
    waypoints: pd.DataFrame
    cables: pd.DataFrame
    summary: pd.DataFrame
    output_dir: Path
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def table(self) -> str:
        """The summary in the layout of the paper's §6, with the paper's figures beside ours."""
        return format_summary(self.summary)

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


def run_tracking(
    robot: CableRobot,
    data,
    trackers: Mapping[str, Tracker],
    output_dir: str | Path,
    loggers: Sequence = (),
    figures: bool = True,
) -> TrackingRun:
    """Track one path with each solver (paper §6 protocol) and write the report.

    Each tracker gets the same lengths and wrenches; waypoint 0 starts from
    ``data.initial_pose`` / ``data.initial_tensions`` (the first pose's ground truth, as in the
    paper), every later one from the previous good solution (the tracker's job). Then:
    ``waypoints.csv``, ``cables.csv``, ``summary.csv`` and, with ``figures``, ``figures/*.png``
    (Fig. 5–7 analogues, pose errors, 3-D path) in ``output_dir``.

    Args:
        robot: the robot the trackers were built for.
        data: a :class:`TrackingInput`, a :class:`~cdpr_fk.data.GroundTruthPath` or any object
            :func:`as_tracking_input` accepts (ground truth optional).
        trackers: solver name → object with ``track(lengths, wrenches, init_pose,
            init_tensions, callbacks) -> PathResult``.
        output_dir: the run directory (created if missing).
        loggers: callbacks passed to every tracker (e.g.
            :class:`cdpr_fk.loops.loggers.TensorBoardLogger`); those with an
            ``add_figure(tag, figure)`` method also receive the figures.
        figures: draw and save the figures.

    Returns:
        :class:`TrackingRun`.
    """
    data = as_tracking_input(data)
    if data.num_cables != robot.num_cables:
        raise ValueError(
            f"the tracking input has {data.num_cables} cables but the robot has {robot.num_cables}"
        )
    if not trackers:
        raise ValueError("no solver to run: trackers is empty")
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)

    results: dict[str, PathResult] = {}
    for name, tracker in trackers.items():
        log.info("tracking %d waypoints with %s", len(data), name)
        result = tracker.track(
            data.lengths,
            data.wrenches,
            init_pose=data.initial_pose,
            init_tensions=data.initial_tensions,
            callbacks=tuple(loggers),
        )
        if len(result) != len(data):
            raise ValueError(
                f"solver {name!r} returned {len(result)} waypoints for a path of {len(data)}"
            )
        results[name] = result

    waypoints = pd.concat(
        [waypoint_table(robot, data, name, r) for name, r in results.items()], ignore_index=True
    )
    cables = pd.concat(
        [cable_table(robot, data, name, r) for name, r in results.items()], ignore_index=True
    )
    summary = summary_table(waypoints, cables)
    files = write_tables(out, waypoints, cables, summary)

    if figures:
        from .analysis.figures import make_figures, save_figures

        figs = make_figures(waypoints, cables)
        files.update(save_figures(figs, out / "figures"))
        for logger in loggers:
            if hasattr(logger, "add_figure"):
                for tag, fig in figs.items():
                    logger.add_figure(f"figures/{tag}", fig)
    return TrackingRun(results, waypoints, cables, summary, out, files)
