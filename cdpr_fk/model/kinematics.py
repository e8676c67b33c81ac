"""The pose kinematics the model's evaluation, the sensor blocks and the calibration share.

At a pose ``s = (x, y, z, phi, theta, psi)`` (``R = Rz(psi) Ry(theta) Rx(phi)``, paper §4.2):
the rotation and its angle derivatives, the lever arms ``R b_i``, the anchors
``A_i = p + R b_i`` (eq. 1) and the cable routing from each exit point or swivel pulley
(:func:`~cdpr_fk.model.pulleys.route_cables`), with their derivatives with respect to ``s``.
One objective evaluation asks for the same pose's geometry several times (the core blocks, then
each sensor block): inside :func:`shared_pose_geometry` it is computed once.
"""

from __future__ import annotations

import contextlib
import contextvars

import torch

from .linalg import matmul as _mm
from .pulleys import route_cables
from .rotation import rotation_and_derivatives

__all__ = ["anchor_derivatives", "pose_geometry", "shared_pose_geometry"]

_SCOPE: contextvars.ContextVar[dict | None] = contextvars.ContextVar(
    "cdpr_fk_pose_geometry", default=None
)


def pose_geometry(robot, s: torch.Tensor, derivatives: bool = True):
    """Anchors, lever arms and cable routing at poses ``s`` with their pose derivatives.

    The general form of the model (any cable routing, :func:`~cdpr_fk.model.pulleys.route_cables`):
    robots with swivel pulleys are evaluated with it, and the sensor blocks read it.

    Args:
        robot: a :class:`~cdpr_fk.model.robot.CableRobot`; s: ``(..., 6)`` poses [m, rad].
        derivatives: also the derivatives with respect to ``q = (x, y, z, phi, theta, psi)``.

    Returns:
        ``(rots, rb, routing, drb)``: ``rots`` (..., 4, 3, 3) ``[R, dR/dphi, dR/dtheta, dR/dpsi]``,
        ``rb`` (..., m, 3) ``R b_i`` [m], the :class:`~cdpr_fk.model.pulleys.Routing`
        (with ``turn``) and ``drb`` (..., m, 6, 3) ``d(R b_i)/dq`` (zero position rows), or
        ``None`` without derivatives.
    """
    scope = _SCOPE.get()
    if scope is None or s.is_inference():
        return _pose_geometry(robot, s, derivatives)
    # inside shared_pose_geometry(): the same robot and pose tensor again (the sensor blocks of
    # one objective evaluation) reuse the geometry
    key = (id(robot), id(s), s._version, torch.is_grad_enabled())
    for k, (_, _, held, out) in scope.items():
        if k == key and held >= derivatives:
            return out
    out = _pose_geometry(robot, s, derivatives)
    scope[key] = (robot, s, derivatives, out)  # kept alive for the scope: no id is reused
    return out


@contextlib.contextmanager
def shared_pose_geometry():
    """Within this block, :func:`pose_geometry` computes the geometry of one robot at one pose
    tensor once (one objective evaluation: the core blocks and the sensor blocks); nothing is
    kept after it (the scope is this thread's or task's, not the robot's)."""
    if _SCOPE.get() is not None:  # nested: the outer scope holds it
        yield
        return
    token = _SCOPE.set({})
    try:
        yield
    finally:
        _SCOPE.reset(token)


def _pose_geometry(robot, s: torch.Tensor, derivatives: bool):
    rots = rotation_and_derivatives(s[..., 3:])
    rb_all = _mm(robot.anchor_points, rots.transpose(-1, -2))  # (..., 4, m, 3)
    rb = rb_all[..., 0, :, :]
    routing = route_cables(
        s[..., None, :3] + rb, robot.exit_points, robot.pulleys, turn=derivatives
    )
    if not derivatives:
        return rots, rb, routing, None
    drb = torch.cat([torch.zeros_like(rb_all[..., :3, :, :]), rb_all[..., 1:, :, :]], -3).movedim(
        -3, -2
    )  # (..., m, 6, 3)
    return rots, rb, routing, drb


def anchor_derivatives(drb: torch.Tensor) -> torch.Tensor:
    """``dA_i/dq`` (..., m, 6, 3) from ``d(R b_i)/dq``: ``A_i = p + R b_i`` (eq. 1)."""
    eye = torch.eye(3, dtype=drb.dtype, device=drb.device)
    return drb + torch.cat([eye, torch.zeros_like(eye)], 0)
