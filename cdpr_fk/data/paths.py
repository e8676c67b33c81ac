"""Reference paths in Cartesian space (paper §6, Fig. 4a) and their ground truth.

A path is a ``(N, 6)`` tensor of poses. Ground truth turns it into what the solvers see
(unstrained cable lengths and the external wrench) together with the true tensions.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ..model import CableRobot

__all__ = ["GroundTruthPath", "spiral", "line", "frame_centre", "fixed_tension_ground_truth"]

log = logging.getLogger(__name__)


@dataclass
class GroundTruthPath:
    """A reference path with everything a solver needs and what it should find.

    Attributes:
        poses: ``(N, 6)`` true poses [m, rad].
        tensions: ``(N, m)`` true tensions [N].
        lengths: ``(N, m)`` unstrained cable lengths ``xi(s, t)`` [m] (solver input).
        wrenches: ``(N, 6)`` physical external wrench [N, N·m] (solver input), base frame, about P.
        in_bounds: ``(N,)`` bool, tensions within the robot's bounds.
        mode: how it was made (``"fixed_tension"``, ``"gravity"``).
    """

    poses: torch.Tensor
    tensions: torch.Tensor
    lengths: torch.Tensor
    wrenches: torch.Tensor
    in_bounds: torch.Tensor
    mode: str

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    def __getitem__(self, index) -> GroundTruthPath:
        return GroundTruthPath(
            self.poses[index],
            self.tensions[index],
            self.lengths[index],
            self.wrenches[index],
            self.in_bounds[index],
            self.mode,
        )


def frame_centre(robot: CableRobot) -> tuple[float, float]:
    """``(x, y)`` of the centroid of the exit points [m]: the centre of the frame."""
    c = robot.exit_points[:, :2].mean(0)
    return float(c[0]), float(c[1])


def _orientation(orientation: Sequence[float], n: int, dtype) -> torch.Tensor:
    o = torch.as_tensor(orientation, dtype=dtype)
    if o.shape != (3,) or not torch.isfinite(o).all():
        raise ValueError(
            f"orientation must be 3 finite angles (phi, theta, psi) [rad], got {o.tolist()}"
        )
    return o.expand(n, 3)


def spiral(
    num_waypoints: int = 50,
    radius: float = 0.5,
    z_start: float = 0.8,
    z_end: float = 1.6,
    turns: float = 2.0,
    centre: Sequence[float] = (0.0, 0.0),
    orientation: Sequence[float] = (0.0, 0.0, 0.0),
    dtype: torch.dtype = torch.float64,
) -> torch.Tensor:
    """A vertical spiral (helix) about a vertical axis (paper §6, Fig. 4a).

    Waypoint ``k`` of ``N``: angle ``a_k = 2 pi turns k / (N - 1)``, position
    ``(cx + radius cos a_k, cy + radius sin a_k, z_start + (z_end - z_start) k / (N - 1))``,
    constant orientation.

    Args:
        num_waypoints: ``N`` >= 2.
        radius [m], z_start / z_end [m], turns, centre ``(cx, cy)`` [m],
        orientation ``(phi, theta, psi)`` [rad].

    Returns:
        ``(N, 6)`` poses.
    """
    if int(num_waypoints) != num_waypoints or num_waypoints < 2:
        raise ValueError(f"num_waypoints must be an integer >= 2, got {num_waypoints!r}")
    if not (math.isfinite(radius) and radius >= 0):
        raise ValueError(f"radius must be finite and >= 0 [m], got {radius!r}")
    for name, value in (("z_start", z_start), ("z_end", z_end), ("turns", turns)):
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")
    if len(centre) != 2 or not all(math.isfinite(float(v)) for v in centre):
        raise ValueError(f"centre must be 2 finite coordinates (cx, cy) [m], got {centre!r}")
    n = int(num_waypoints)
    k = torch.arange(n, dtype=dtype) / (n - 1)
    a = 2 * math.pi * turns * k
    cx, cy = (float(v) for v in centre)
    pos = torch.stack(
        [cx + radius * torch.cos(a), cy + radius * torch.sin(a), z_start + (z_end - z_start) * k],
        -1,
    )
    return torch.cat([pos, _orientation(orientation, n, dtype)], -1)


def line(
    start: Sequence[float],
    end: Sequence[float],
    num_waypoints: int = 50,
    orientation: Sequence[float] = (0.0, 0.0, 0.0),
    dtype: torch.dtype = torch.float64,
) -> torch.Tensor:
    """A straight line from ``start`` to ``end`` (positions [m]) at constant orientation.

    Returns:
        ``(N, 6)`` poses.
    """
    if int(num_waypoints) != num_waypoints or num_waypoints < 2:
        raise ValueError(f"num_waypoints must be an integer >= 2, got {num_waypoints!r}")
    p0 = torch.as_tensor(start, dtype=dtype)
    p1 = torch.as_tensor(end, dtype=dtype)
    if p0.shape != (3,) or p1.shape != (3,):
        raise ValueError(
            f"start and end must be 3 coordinates [m], got {p0.tolist()}, {p1.tolist()}"
        )
    for name, p in (("start", p0), ("end", p1)):
        if not torch.isfinite(p).all():
            raise ValueError(f"{name} must be finite [m], got {p.tolist()}")
    k = torch.linspace(0.0, 1.0, int(num_waypoints), dtype=dtype)[:, None]
    pos = p0 + k * (p1 - p0)
    return torch.cat([pos, _orientation(orientation, int(num_waypoints), dtype)], -1)


def _bounds_flags(robot: CableRobot, tensions: torch.Tensor, mode: str) -> torch.Tensor:
    t_min, t_max = robot.tension_bounds
    ok = ((tensions >= t_min) & (tensions <= t_max)).all(-1)
    if not bool(ok.all()):
        bad = (~ok).nonzero().flatten().tolist()
        log.warning(
            "%s ground truth: tensions leave the bounds [%g, %g] N at waypoints %s (kept, flagged)",
            mode,
            t_min,
            t_max,
            bad,
        )
    return ok


def least_squares_tensions(robot: CableRobot, poses, wrench=None) -> torch.Tensor:
    """Least-squares (minimum-norm) tensions of ``W(s) t = w_e`` (eq. 4) at each pose.

    Args:
        poses: ``(..., 6)`` [m, rad]; wrench: physical ``(..., 6)`` or ``None`` (gravity).

    Returns:
        ``(..., m)`` [N].
    """
    s = robot.as_tensor(poses, "poses")
    w = robot.gravity_wrench(s) if wrench is None else robot.as_tensor(wrench, "wrench")
    return torch.linalg.lstsq(robot.wrench_matrix(s), robot.homogenize(w)[..., None]).solution[
        ..., 0
    ]


def fixed_tension_ground_truth(robot: CableRobot, poses, tensions=None) -> GroundTruthPath:
    """The paper's §6 ground truth: one fixed tension vector ``t`` for every pose.

    The external wrench is whatever those tensions balance, ``w_e = W(s) t`` (returned
    de-homogenized, [N, N·m]), and the solver input is ``l_a = xi(s, t)`` (eq. 7 + 3).

    Args:
        poses: ``(N, 6)`` [m, rad].
        tensions: ``(m,)`` [N]. The paper says its values are in Table 1 but the table omits
            them; ``None`` takes the least-squares tensions balancing gravity at the first pose.

    Returns:
        :class:`GroundTruthPath` with ``mode="fixed_tension"``.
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
    return GroundTruthPath(
        poses=s,
        tensions=t,
        lengths=robot.unstrained_lengths(s, t),
        wrenches=robot.dehomogenize(w_h),
        in_bounds=_bounds_flags(robot, t, "fixed_tension"),
        mode="fixed_tension",
    )
