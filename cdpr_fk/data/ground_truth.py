"""Ground truth of a reference path: what the solvers see and what they should find (paper §6).

Two modes turn a path of poses (:mod:`cdpr_fk.data.paths`) into a :class:`PathData`:

* ``"fixed_tension"`` — the paper's §6 set-up: one tension vector for every pose, the external
  wrench that those tensions balance (eq. 4) and the lengths ``xi(s, t)`` (eq. 7 + 3);
* ``"gravity"`` — physical: roll, pitch and tensions in gravity equilibrium at each position and
  yaw (the IGSP, :func:`cdpr_fk.model.inverse_geometrico_static`).

:func:`spiral_ground_truth` and :func:`line_ground_truth` are the targets of the path configs.
Waypoints whose tensions leave the robot's bounds are kept and flagged, never dropped.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import torch

from ..model import (
    CableRobot,
    inverse_geometrico_static,
    least_squares_tensions,
    tension_bound_violations,
)
from ..model.sag_evaluation import is_sagging
from .dataset import PathData
from .paths import frame_centre, line, spiral
from .sag_ground_truth import sag_ground_truth

__all__ = [
    "GROUND_TRUTH_MODES",
    "fixed_tension_ground_truth",
    "gravity_ground_truth",
    "ground_truth",
    "line_ground_truth",
    "spiral_ground_truth",
]

log = logging.getLogger(__name__)

GROUND_TRUTH_MODES = ("fixed_tension", "gravity")


def _bounds_flags(robot: CableRobot, tensions: torch.Tensor, source: str) -> torch.Tensor:
    """``(N,)`` bool: tensions within the robot's bounds; a warning names the rows outside."""
    slack, over = tension_bound_violations(robot, tensions)
    ok = ~slack & ~over
    if not bool(ok.all()):
        bad = (~ok).nonzero().flatten().tolist()
        t_min, t_max = robot.tension_bounds
        log.warning(
            "%s ground truth: tensions leave the bounds [%g, %g] N at waypoints %s (kept, flagged)",
            source,
            t_min,
            t_max,
            bad,
        )
    return ok


def fixed_tension_ground_truth(robot: CableRobot, poses, tensions=None) -> PathData:
    """The paper's §6 ground truth: one fixed tension vector ``t`` for every pose.

    The external wrench is whatever those tensions balance, ``w_e = W(s) t`` (returned
    de-homogenized, [N, N·m]), and the solver input is ``l_a = xi(s, t)`` (eq. 7 + 3).

    Args:
        poses: ``(N, 6)`` [m, rad].
        tensions: ``(m,)`` [N]. The paper says its values are in Table 1 but the table omits
            them; ``None`` takes the least-squares tensions balancing gravity at the first pose.

    Returns:
        :class:`~cdpr_fk.data.PathData` with ``source="fixed_tension"``.
    """
    s = robot.as_tensor(poses, "poses")
    if s.ndim != 2 or s.shape[-1] != 6:
        raise ValueError(f"poses must have shape (N, 6), got {tuple(s.shape)}")
    if not torch.isfinite(s).all():
        row = int((~torch.isfinite(s)).any(-1).nonzero()[0])
        raise ValueError(f"poses must be finite, waypoint {row} is {s[row].tolist()}")
    if tensions is None:
        t0 = least_squares_tensions(robot, s[0])
    else:
        t0 = robot.as_tensor(tensions, "tensions")
        if t0.shape != (robot.num_cables,):
            raise ValueError(
                f"tensions must have {robot.num_cables} values for this robot, got {tuple(t0.shape)}"
            )
        if not torch.isfinite(t0).all():
            raise ValueError(f"tensions must be finite [N], got {t0.tolist()}")
    t = t0.expand(s.shape[0], -1).clone()
    w_h = (robot.wrench_matrix(s) @ t[..., None])[..., 0]
    return PathData(
        poses=s,
        tensions=t,
        lengths=robot.unstrained_lengths(s, t),
        wrenches=robot.dehomogenize(w_h),
        in_bounds=_bounds_flags(robot, t, "fixed_tension"),
        source="fixed_tension",
    )


def gravity_ground_truth(robot: CableRobot, positions, yaw=0.0, **igsp_options) -> PathData:
    """Physical ground truth: gravity equilibrium at each position and yaw (IGSP, eq. 4).

    Roll, pitch and tensions come from :func:`inverse_geometrico_static`; the solver input is
    ``l_a = xi(s, t)`` (eq. 7 + 3/23, :meth:`CableRobot.unstrained_lengths`) and the wrench is
    the physical gravity wrench (:meth:`CableRobot.gravity_wrench`). Waypoints whose tensions
    leave ``robot.tension_bounds`` are kept, flagged in ``in_bounds`` and logged as a warning.

    Args:
        robot: the robot.
        positions: ``(N, 3)`` [m].
        yaw: ``psi`` [rad], float or ``(N,)`` (for ``m = 3`` only the starting value).
        **igsp_options: ``tol``, ``max_iters``, ``init_tensions`` of the IGSP solver.

    Returns:
        :class:`~cdpr_fk.data.PathData` with ``source="gravity"``.

    Raises:
        ValueError: when the equilibrium cannot be found at some waypoint (named in the
            message): no lengths are made up for a pose that is not in equilibrium.
    """
    sol = inverse_geometrico_static(robot, positions, yaw, **igsp_options)
    if not bool(sol.converged.all()):
        bad = (~sol.converged).nonzero().flatten().tolist()
        raise ValueError(
            f"gravity ground truth: no static equilibrium found at waypoints {bad} "
            f"(positions {sol.poses[bad, :3].tolist()}); {sol.message}"
        )
    return PathData(
        poses=sol.poses,
        tensions=sol.tensions,
        lengths=robot.unstrained_lengths(sol.poses, sol.tensions),
        wrenches=robot.gravity_wrench(sol.poses),
        in_bounds=_bounds_flags(robot, sol.tensions, "gravity"),
        source="gravity",
    )


def ground_truth(robot: CableRobot, poses, mode: str = "fixed_tension", tensions=None):
    """Solver input and ground truth for a path of poses, in one of two modes.

    * ``"fixed_tension"`` — the paper's §6 set-up: one tension vector ``t`` for every pose, the
      external wrench ``w_e = W(s) t`` (eq. 4) and the lengths ``xi(s, t)`` (eq. 7 + 3);
      ``tensions=None`` takes the least-squares tensions balancing gravity at the first pose
      (:func:`fixed_tension_ground_truth`).
    * ``"gravity"`` — physical: for each position and yaw ``psi`` of ``poses``, roll, pitch and
      tensions solve the inverse geometrico-static problem ``W(s) t = w_gravity``
      (:func:`gravity_ground_truth`); the roll and pitch of ``poses`` are ignored.

    Waypoints whose tensions leave the robot's bounds are kept and flagged (``in_bounds``,
    with a warning), never dropped.

    Args:
        poses: ``(N, 6)`` [m, rad]. tensions: ``(m,)`` [N] (fixed_tension only).

    Returns:
        :class:`~cdpr_fk.data.PathData`.
    """
    if is_sagging(robot):  # the catenary's own ground truth (gravity)
        return sag_ground_truth(robot, poses, mode, tensions)
    if mode == "fixed_tension":
        return fixed_tension_ground_truth(robot, poses, tensions)
    if mode == "gravity":
        if tensions is not None:
            raise ValueError("tensions: the gravity mode solves for the tensions; leave it None")
        s = robot.check_pose(poses, "poses")
        return gravity_ground_truth(robot, s[:, :3], s[:, 5])
    raise ValueError(f"mode must be one of {GROUND_TRUTH_MODES}, got {mode!r}")


def _centre(robot: CableRobot, centre) -> tuple[float, float]:
    if centre is None:
        return frame_centre(robot)
    try:
        cx, cy = (float(v) for v in centre)
    except (TypeError, ValueError):
        raise ValueError(f"centre must be None or (x, y) [m], got {centre!r}") from None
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
) -> PathData:
    """The paper's reference path (§6, Fig. 4a): a vertical spiral, with its ground truth.

    The spiral is :func:`cdpr_fk.data.paths.spiral` (angle ``2 pi turns k / (N - 1)``, height linear
    from ``z_start`` to ``z_end``) about the vertical axis through ``centre``; the ground truth is
    :func:`ground_truth` in ``mode``.

    Args:
        robot: the robot.
        num_waypoints: ``N`` >= 2. radius, z_start, z_end [m]. turns: number of turns.
        centre: ``(x, y)`` [m] of the axis; ``None`` is the frame centre
            (:func:`cdpr_fk.data.paths.frame_centre`, the centroid of the exit points).
        orientation: ``(phi, theta, psi)`` [rad], constant (``gravity`` keeps only ``psi``).
        mode: ``"fixed_tension"`` (the paper) or ``"gravity"``.
        tensions: ``(m,)`` [N] fixed tensions, ``None`` = least-squares gravity tensions at the
            first pose.

    Returns:
        :class:`~cdpr_fk.data.PathData` with ``N`` waypoints.
    """
    poses = spiral(
        num_waypoints=num_waypoints,
        radius=float(radius),
        z_start=float(z_start),
        z_end=float(z_end),
        turns=float(turns),
        centre=_centre(robot, centre),
        orientation=_floats(orientation, "orientation"),
        dtype=robot.dtype,
    ).to(robot.device)
    return ground_truth(robot, poses, mode, _floats(tensions, "tensions"))


def line_ground_truth(
    robot: CableRobot,
    start: Sequence[float] = (-0.5, 0.0, 0.8),
    end: Sequence[float] = (0.5, 0.0, 1.6),
    num_waypoints: int = 50,
    centre: Sequence[float] | None = None,
    orientation: Sequence[float] = (0.0, 0.0, 0.0),
    mode: str = "fixed_tension",
    tensions: Sequence[float] | None = None,
) -> PathData:
    """A straight line at constant orientation (:func:`cdpr_fk.data.paths.line`), with its ground truth.

    ``start`` and ``end`` are ``(x, y, z)`` [m] relative to ``(cx, cy, 0)``, the point below
    ``centre`` on the floor, so the same config fits every frame.

    Args:
        robot, num_waypoints, orientation, mode, tensions: as :func:`spiral_ground_truth`.
        start, end: ``(3,)`` [m] offsets from ``(cx, cy, 0)``.
        centre: ``(x, y)`` [m]; ``None`` is the frame centre.

    Returns:
        :class:`~cdpr_fk.data.PathData` with ``N`` waypoints.
    """
    cx, cy = _centre(robot, centre)
    offset = torch.tensor([cx, cy, 0.0], dtype=robot.dtype)
    p0 = _floats(start, "start")
    p1 = _floats(end, "end")
    if len(p0) != 3 or len(p1) != 3:
        raise ValueError(f"start and end must be 3 coordinates [m], got {p0}, {p1}")
    poses = line(
        torch.tensor(p0, dtype=robot.dtype) + offset,
        torch.tensor(p1, dtype=robot.dtype) + offset,
        num_waypoints=num_waypoints,
        orientation=_floats(orientation, "orientation"),
        dtype=robot.dtype,
    ).to(robot.device)
    return ground_truth(robot, poses, mode, _floats(tensions, "tensions"))
