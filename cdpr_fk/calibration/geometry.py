"""Derivatives of the objective's residuals with respect to the robot's geometry.

For the geometry parameters of a calibration (exit points or pulley entry points ``a_i``,
anchors ``b_i``, centre of mass ``c``, mass ``m_E``), by the chain rule through the quantities the
model already computes (:func:`cdpr_fk.model.kinematics.pose_geometry`): every per-cable residual
depends on ``a_i`` and ``b_i`` through the anchor ``A_i = p + R b_i`` relative to ``a_i`` (a
pulley's exit point moves with ``A_i - D_i``), plus the moment arm ``R b_i`` of the wrench column:

* lengths row ``i``: ``d rho / d A_i = -(d xi / d l_i) t_i^T / r``;
* equilibrium rows: ``c_w tau_i [G_i ; [R b_i]_x G_i / r]`` with ``G_i = dt_i / dA_i``, and the
  moment arm ``-c_w tau_i [t_i]_x / r`` (``c_w = sqrt(mu) / (m_E g)``);
* swivel row of a pulley cable: ``c_s d sigma_i / dA_i``;

``d / d a_i = -d / d A_i``, ``d / d b_i = (d / d A_i + moment arm) R``; the centre of mass enters
the gravity torque ``(R c) x f`` (``d rho / d c = c_w [f]_x R / r`` in the moment rows) and the mass
the equilibrium rows (``d rho / d m_E = -c_w W t / m_E``: the weight and its normalisation).
"""

from __future__ import annotations

import torch

from ..model.kinematics import pose_geometry

__all__ = ["GEOMETRY", "geometry_columns"]

GEOMETRY = ("exit_points", "anchor_points", "com", "mass")
"""The geometry parameter groups: ``(m, 3)`` [m], ``(m, 3)`` [m], ``(3,)`` [m], ``(1,)`` [kg]."""


def _skew(v: torch.Tensor) -> torch.Tensor:
    """``[v]_x`` (..., 3, 3) with ``[v]_x u = v x u``."""
    z = torch.zeros_like(v[..., 0])
    x, y, w = v.unbind(-1)
    rows = [torch.stack(r, -1) for r in ((z, -w, y), (w, z, -x), (-y, x, z))]
    return torch.stack(rows, -2)


def geometry_columns(objective, y: torch.Tensor, groups) -> dict[str, torch.Tensor]:
    """``d rho / d (geometry)`` of the objective's residuals at ``y = (s, t)`` (K, 6 + m).

    Args:
        objective: the :class:`~cdpr_fk.model.FKObjective` (its robot's geometry is the point).
        y: ``(K, 6 + m)`` poses and tensions.
        groups: which of :data:`GEOMETRY` to return.

    Returns:
        group → ``(K, n, k)``: ``exit_points`` / ``anchor_points`` with ``k = 3 m`` (cable-major,
        ``x, y, z`` per cable), ``com`` ``k = 3``, ``mass`` ``k = 1``.
    """
    robot = objective.robot
    s, tau = y[:, :6], y[:, 6:]
    m, r = robot.num_cables, robot.characteristic_length
    rots, rb, routing, _ = pose_geometry(robot, s, derivatives=True)
    rot = rots[:, 0]
    t, turn = routing.direction, routing.turn
    cw = objective.mu**0.5 / robot.weight
    slices = objective.block_slices
    n, k_len, k_eq = objective.num_residuals, slices["lengths"], slices["equilibrium"]
    dxi_dl, _ = robot.cable.derivatives(routing.length, tau)
    # d rho / d A_i: (K, n, m, 3)
    d_a = torch.zeros(y.shape[0], n, m, 3, dtype=y.dtype, device=y.device)
    cables = torch.arange(m, device=y.device)
    d_a[:, k_len.start + cables, cables, :] = -(dxi_dl / r)[..., None] * t
    w = cw * tau[..., None, None]  # (K, m, 1, 1)
    d_a[:, k_eq.start : k_eq.start + 3] = (w * turn).permute(0, 2, 1, 3)
    d_a[:, k_eq.start + 3 : k_eq.stop] = (w * (_skew(rb) @ turn) / r).permute(0, 2, 1, 3)
    swivel = next((b for b in objective.extra_blocks if b.name == "swivels"), None)
    if swivel is not None:
        rows = slices["swivels"].start + torch.arange(len(robot.pulleys.index), device=y.device)
        d_a[:, rows, robot.pulleys.index, :] = swivel.weight(robot) * routing.swivel_grad
    out = {}
    if "exit_points" in groups:
        out["exit_points"] = -d_a.flatten(-2)
    if "anchor_points" in groups:
        arm = torch.zeros_like(d_a)
        arm[:, k_eq.start + 3 : k_eq.stop] = (-w * _skew(t) / r).permute(0, 2, 1, 3)
        out["anchor_points"] = ((d_a + arm) @ rot[:, None]).flatten(-2)
    if "com" in groups:
        f = torch.zeros(3, dtype=y.dtype, device=y.device)
        f[2] = -robot.weight
        col = torch.zeros(y.shape[0], n, 3, dtype=y.dtype, device=y.device)
        col[:, k_eq.start + 3 : k_eq.stop] = cw / r * (_skew(f) @ rot)
        out["com"] = col
    if "mass" in groups:
        rho_eq = objective.equilibrium(s, tau, jacobian=False)[0]  # (W t - w_e) / (m_E g)
        wt = rho_eq + objective.equilibrium(s, torch.zeros_like(tau), jacobian=False)[0] * -1.0
        col = torch.zeros(y.shape[0], n, 1, dtype=y.dtype, device=y.device)
        col[:, k_eq, 0] = -(objective.mu**0.5) * wt / robot.mass
        out["mass"] = col
    return out
