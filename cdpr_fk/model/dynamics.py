"""Rigid-body dynamics of the platform: what a moving platform needs beyond the statics.

The paper's model is geometrico-static (eq. 4: ``W(s) t = w_e``). A platform that moves obeys
Newton–Euler about its centre of mass ``C`` (base frame, ``c = R com`` from ``P`` to ``C``):

.. math::
    f = m_E\\, a_C, \\qquad
    \\tau_C = I\\, \\alpha + \\omega \\times I \\omega, \\qquad
    \\tau_P = \\tau_C + c \\times f, \\qquad I = R\\, I_{body} R^T

with ``(f, tau_P)`` the net wrench on the platform about ``P``: the external wrench (gravity by
default) plus the cables' pull ``-W(s) t`` (dehomogenized; ``W`` of eq. 5 has its columns along
the cables from the exit points towards the platform). At a static equilibrium the net wrench
is zero. ``I_body`` is the robot's ``inertia`` (about the centre of mass, platform axes
[kg m^2]). Used by the swing simulator (:func:`cdpr_fk.data.simulate_swing`); the FK itself
stays static (its moving mode softens the equilibrium instead,
:func:`~cdpr_fk.model.objective.moving_objective`).
"""

from __future__ import annotations

import torch

from .robot import CableRobot
from .rotation import rotation_matrix
from .stiffness import _angular_velocity_map

__all__ = [
    "inertial_wrench",
    "net_wrench",
    "platform_accelerations",
    "pose_rates",
]


def _inertia(robot: CableRobot, rotation: torch.Tensor) -> torch.Tensor:
    """``R I_body R^T`` (..., 3, 3) [kg m^2]; ``ValueError`` for a robot without inertia."""
    if robot.inertia is None:
        name = f"robot {robot.name!r}" if robot.name else "the robot"
        raise ValueError(
            f"{name} has no inertia: give it 'inertia:' (about the centre of mass, platform"
            " axes, kg m^2) in its config or CableRobot(inertia=...)"
        )
    return rotation @ robot.inertia @ rotation.transpose(-1, -2)


def net_wrench(robot: CableRobot, pose, tensions, wrench=None) -> torch.Tensor:
    """The net wrench on the platform about ``P``, base frame: ``w_e - W(s) t`` dehomogenized.

    Zero at a static equilibrium (eq. 4); else what accelerates the platform.

    Args:
        robot: the model; pose: ``(..., 6)`` [m, rad]; tensions: ``(..., m)`` [N];
        wrench: the physical external wrench ``(..., 6)`` [N, N m] or ``None`` (gravity).

    Returns:
        ``(..., 6)``: force [N] and moment about ``P`` [N m], base frame.
    """
    s = robot.check_pose(pose)
    t = robot.check_per_cable(tensions, "tensions")
    w = robot.gravity_wrench(s) if wrench is None else robot.check_wrench(wrench)
    pull = (robot.wrench_matrix(s) @ t[..., None])[..., 0]
    return w - robot.dehomogenize(pull)


def platform_accelerations(robot: CableRobot, pose, omega, wrench) -> torch.Tensor:
    """Newton–Euler solved for the accelerations: ``(a_C, alpha)`` from the net wrench.

    Args:
        robot: the model, with ``inertia``; pose: ``(..., 6)`` [m, rad]; omega: angular
            velocity ``(..., 3)`` [rad/s], base frame; wrench: net wrench about ``P``
            ``(..., 6)`` [N, N m] (:func:`net_wrench`).

    Returns:
        ``(..., 6)``: ``a_C`` the centre of mass's acceleration [m/s^2] and ``alpha`` the
        angular acceleration [rad/s^2], base frame.

    Raises:
        ValueError: a robot without ``inertia``.
    """
    s = robot.check_pose(pose)
    rot = rotation_matrix(s[..., 3:])
    inertia = _inertia(robot, rot)
    w = torch.as_tensor(wrench, dtype=s.dtype, device=s.device)
    om = torch.as_tensor(omega, dtype=s.dtype, device=s.device)
    c = rot @ robot.com
    f = w[..., :3]
    tau_c = w[..., 3:] - torch.linalg.cross(c, f)
    gyro = torch.linalg.cross(om, (inertia @ om[..., None])[..., 0])
    alpha = torch.linalg.solve(inertia, (tau_c - gyro)[..., None])[..., 0]
    return torch.cat([f / robot.mass, alpha], dim=-1)


def inertial_wrench(robot: CableRobot, pose, omega, accelerations) -> torch.Tensor:
    """The wrench about ``P`` that gives the platform these accelerations (the inverse of
    :func:`platform_accelerations`): ``f = m a_C``, ``tau_P = I alpha + omega x I omega + c x f``.

    Args:
        robot: the model, with ``inertia``; pose: ``(..., 6)`` [m, rad]; omega: ``(..., 3)``
            [rad/s]; accelerations: ``(a_C, alpha)`` ``(..., 6)`` [m/s^2, rad/s^2], base frame.

    Returns:
        ``(..., 6)`` [N, N m], base frame.
    """
    s = robot.check_pose(pose)
    rot = rotation_matrix(s[..., 3:])
    inertia = _inertia(robot, rot)
    acc = torch.as_tensor(accelerations, dtype=s.dtype, device=s.device)
    om = torch.as_tensor(omega, dtype=s.dtype, device=s.device)
    f = robot.mass * acc[..., :3]
    c = rot @ robot.com
    tau = (inertia @ acc[..., 3:, None])[..., 0] + torch.linalg.cross(
        om, (inertia @ om[..., None])[..., 0]
    )
    return torch.cat([f, tau + torch.linalg.cross(c, f)], dim=-1)


def pose_rates(pose, omega) -> torch.Tensor:
    """The rates of the pose's angles from the angular velocity: ``d(phi, theta, psi)/dt =
    E(angles)^-1 omega`` (``omega = E d(angles)/dt``, ``R = Rz(psi) Ry(theta) Rx(phi)``;
    singular at ``theta = +-90 deg``).

    Args:
        pose: ``(..., 6)`` [m, rad]; omega: ``(..., 3)`` [rad/s], base frame.

    Returns:
        ``(..., 3)`` [rad/s].
    """
    s = torch.as_tensor(pose)
    om = torch.as_tensor(omega, dtype=s.dtype, device=s.device)
    return torch.linalg.solve(_angular_velocity_map(s[..., 3:]), om[..., None])[..., 0]
