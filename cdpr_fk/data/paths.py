"""Reference paths in Cartesian space (paper §6, Fig. 4a): ``(N, 6)`` tensors of poses.

:mod:`cdpr_fk.data.ground_truth` turns a path into what the solvers see (unstrained cable
lengths and the external wrench) together with the true tensions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from ..model import CableRobot

__all__ = ["frame_centre", "line", "spiral"]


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
