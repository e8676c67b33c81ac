"""Statics helpers on the model: least-squares tensions (eq. 4), tension bounds, cold starts.

Used by the solvers (initial tensions, the documented cold start), the IGSP, the ground-truth
builders, the validity flags and the equilibria enumeration; each idea exists once here.
"""

from __future__ import annotations

import torch

from .robot import CableRobot

__all__ = [
    "cold_start_pose",
    "geometrically_unreachable",
    "hanging_height",
    "least_squares_tensions",
    "static_residual",
    "tension_bound_violations",
]


def least_squares_tensions(robot: CableRobot, poses, wrench=None) -> torch.Tensor:
    """Least-squares (minimum-norm) tensions of ``W(s) t = w_e`` (eq. 4) at each pose.

    .. math:: t = W(s)^+ w_e

    Args:
        robot: the model.
        poses: ``(..., 6)`` [m, rad]; wrench: physical ``(..., 6)`` [N, N·m] or ``None``
            (gravity, from the pose).

    Returns:
        ``(..., m)`` [N].
    """
    s = robot.check_pose(poses, "poses")
    w = robot.gravity_wrench(s) if wrench is None else robot.check_wrench(wrench)
    wmat = robot.wrench_matrix(s)
    w_e = robot.homogenize(w)
    batch = torch.broadcast_shapes(wmat.shape[:-2], w_e.shape[:-1])
    wmat, w_e = wmat.expand(batch + wmat.shape[-2:]), w_e.expand(batch + (6,))
    return torch.linalg.lstsq(wmat, w_e[..., None]).solution[..., 0]


def static_residual(robot: CableRobot, poses, wrench=None) -> torch.Tensor:
    """How far from a static equilibrium a pose is, whatever the tensions: the wrench no
    tensions can balance, ``min_t |W(s) t - w_e|`` (eq. 4 with the least-squares tensions of
    :func:`least_squares_tensions`, unbounded) [N, homogenized: torques divided by ``r``].

    Zero (to roundoff) at every static equilibrium; a platform that accelerates needs the
    inertial wrench ``m (a - g), I alpha + omega x I omega``, which the cables of an
    under-constrained robot cannot in general give at its pose: the part outside the span of
    ``W(s)`` is this residual (the flag ``moving`` of a multi-sensor FK).

    Args:
        robot: the model; poses: ``(..., 6)`` [m, rad]; wrench: physical ``(..., 6)`` or
            ``None`` (gravity).

    Returns:
        ``(...)`` [N].
    """
    s = robot.check_pose(poses, "poses")
    w = robot.gravity_wrench(s) if wrench is None else robot.check_wrench(wrench)
    t = least_squares_tensions(robot, s, w)
    imbalance = (robot.wrench_matrix(s) @ t[..., None])[..., 0] - robot.homogenize(w)
    return torch.linalg.vector_norm(imbalance, dim=-1)


def tension_bound_violations(
    robot: CableRobot, tensions: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Which rows need a tension below ``t_min`` (slack) or above ``t_max`` (over-tension).

    A row with a non-finite tension is both (nothing about it can be trusted).

    Args:
        robot: the model (its ``tension_bounds`` [N]).
        tensions: ``(..., m)`` [N].

    Returns:
        ``(slack, over_tension)``, each ``(...)`` bool.
    """
    t_min, t_max = robot.tension_bounds
    finite = torch.isfinite(tensions).all(-1)
    slack = (tensions < t_min).any(-1) | ~finite
    over = (tensions > t_max).any(-1) | ~finite
    return slack, over


def hanging_height(robot: CableRobot, lengths: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Height ``z`` at which a platform of the given ``(x, y)`` and orientation hangs on cables
    of lengths ``l_i``: the mean over cables of

    .. math:: z_i = a_{i,z} - (R b_i)_z - \\sqrt{\\max(\\ell_i^2 - h_i^2, (0.1 \\ell_i)^2)}

    with ``h_i`` the horizontal distance from ``a_i`` to the anchor ``p + R b_i`` at ``z = 0``
    (eq. 6–7 solved for ``z`` cable by cable; the floor at ``0.1 l_i`` keeps a cable shorter
    than its horizontal reach usable).

    Args:
        robot: the model.
        lengths: ``(..., m)`` [m].
        pose: ``(..., 6)`` [m, rad]; its ``z`` is ignored.

    Returns:
        ``(...)`` [m].
    """
    flat = torch.cat([pose[..., :2], torch.zeros_like(pose[..., 2:3]), pose[..., 3:]], -1)
    anchors = robot.anchors_in_base(flat)  # (..., m, 3)
    a = robot.exit_points
    horizontal = ((a[:, :2] - anchors[..., :2]) ** 2).sum(-1)
    l2 = lengths**2
    drop = torch.sqrt(torch.maximum(l2 - horizontal, 0.01 * l2))
    return (a[:, 2] - anchors[..., 2] - drop).mean(-1)


def cold_start_pose(robot: CableRobot, lengths: torch.Tensor) -> torch.Tensor:
    """The documented cold start: a level platform below the centroid of the exit points.

    Position ``(c_x, c_y, z)``, ``(c_x, c_y)`` the centroid of the exit points and ``z`` from
    :func:`hanging_height`; orientation ``(0, 0, 0)``.

    Args:
        robot: the model.
        lengths: ``(..., m)`` unstrained lengths [m].

    Returns:
        ``(..., 6)`` poses [m, rad].
    """
    pose = torch.zeros(lengths.shape[:-1] + (6,), dtype=lengths.dtype, device=lengths.device)
    pose[..., :2] = robot.exit_points[:, :2].mean(0)
    pose[..., 2] = hanging_height(robot, lengths, pose)
    return pose


def geometrically_unreachable(robot: CableRobot, lengths: torch.Tensor) -> torch.Tensor:
    """Rows of lengths that no pose of a rigid-cable robot can reach, decided up front.

    Two cables meet the platform at anchors ``|b_i - b_j|`` apart, so any reachable lengths satisfy
    the triangle inequality through the platform (eqs. 6–7):

    .. math:: |a_i - a_j| \\le \\ell_i + \\ell_j + |b_i - b_j| \\quad \\forall i, j

    Elastic cables stretch (eq. 3), so for them nothing is decided here (all ``False``).

    Args:
        robot: the model.
        lengths: ``(..., m)`` [m].

    Returns:
        ``(...)`` bool, ``True`` where some pair of cables cannot reach each other.
    """
    if robot.cable.stiffness() is not None:
        return torch.zeros(lengths.shape[:-1], dtype=torch.bool, device=lengths.device)
    gap = robot.reach_gap
    reach = lengths[..., :, None] + lengths[..., None, :]
    return (reach < gap * (1.0 - 1e-12)).flatten(-2).any(-1)
