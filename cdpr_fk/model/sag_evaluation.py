"""The forward geometrico-static problem with sagging cables: residuals and analytic Jacobian.

A robot whose cable law is :class:`~cdpr_fk.model.cables.SaggingCable` has, per cable, the two
components ``(H_i, V_i)`` of the force it exerts on the platform (:mod:`cdpr_fk.model.sag`: ``H``
horizontal toward the exit, in the vertical plane through exit and anchor, ``V`` up) as unknowns
instead of one tension: ``y = (s, H_1..H_m, V_1..V_m)``, ``6 + 2m`` unknowns. The residual is
eq. 10 with the catenary in place of the straight cable:

.. math::
    \\rho = \\Big[\\frac{x_h(H, V, \\hat L_0) - \\rho_i(s)}{r} ;\\;
    \\frac{z_h(H, V, \\hat L_0) - h_i(s)}{r} ;\\;
    \\sqrt{\\mu}\\, \\frac{-\\sum_i [f_i ; R b_i \\times f_i / r] - w_e}{m_E g}\\Big],
    \\qquad f_i = H_i e_i + V_i e_z,

``2m + 6`` residuals: the chord equations of each cable (its exit ``a_i`` is ``rho_i``
horizontally and ``h_i`` vertically from the anchor ``B_i = p + R b_i``, ``e_i`` the horizontal
unit vector from ``B_i`` toward ``a_i``), homogenised like eq. 10's length block (the block
``"lengths"``, rows ``x`` of cables 1..m then ``z`` of cables 1..m), and the equilibrium with the
tangent forces at the platform (the block ``"equilibrium"``, the sign of eq. 10: ``-f_i = t_i
u_i`` for a straight cable, which this is at ``w = 0``). With a drum-to-exit length the hanging
part's unstrained length is ``L_c = L0 + c T_d H_d / (1 + c T_d)``
(:class:`~cdpr_fk.model.cables.SaggingCable`).

Swivel pulleys with sagging cables are refused (:func:`check_sag_robot`). A one-problem LM
solve of a sagging robot runs this same evaluation inside its compiled kernel
(:mod:`cdpr_fk.solvers.kernels`; the robot's numbers, cable densities and ``g`` among the
kernel's inputs, :mod:`cdpr_fk.model.structure`).
"""

from __future__ import annotations

import torch

from . import sag
from .cables import SaggingCable
from .evaluation import _sqrt
from .geometry import gravity_torque
from .kinematics import anchor_derivatives, pose_geometry
from .linalg import matmul

__all__ = [
    "check_sag_robot",
    "evaluate_sag",
    "exit_tensions",
    "hanging_length",
    "is_sagging",
    "sag_geometry",
    "sag_misfit",
    "split_forces",
]


def is_sagging(robot) -> bool:
    """Whether ``robot``'s cables sag (:class:`~cdpr_fk.model.cables.SaggingCable`)."""
    return isinstance(robot.cable, SaggingCable)


def check_sag_robot(robot) -> None:
    """``ValueError`` for a combination the sag model does not cover: swivel pulleys."""
    if is_sagging(robot) and robot.pulleys is not None:
        raise ValueError(
            "swivel pulleys with a SaggingCable: not supported (the catenary would leave each"
            " pulley tangent to it); use fixed exit points (pulleys: null) or an ElasticCable"
        )


def split_forces(robot, forces: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(H, V)`` (..., m) [N] of the force unknowns ``(..., 2m)`` (``H_1..H_m, V_1..V_m``)."""
    m = robot.num_cables
    return forces[..., :m], forces[..., m:]


def hanging_length(robot, h, v, l0):
    """The hanging part's unstrained length ``L_c`` (..., m) [m] and ``dL_c/d(H, V, L0)``
    (..., m, 3) (:class:`~cdpr_fk.model.cables.SaggingCable`: ``L0`` itself without a drum)."""
    cable = robot.cable
    c, drum, w = cable.compliance(), cable.drum(), cable.weight_per_length(robot.gravity)
    big_w = v + w * l0
    t_d = torch.hypot(h, big_w)
    t_s = torch.where(t_d > 0, t_d, torch.ones_like(t_d))
    lc = l0 + c * t_d * drum / (1.0 + c * t_d)
    slope = c * drum / (1.0 + c * t_d) ** 2  # dL_c / dT_d
    dt = torch.stack(torch.broadcast_tensors(h / t_s, big_w / t_s, w * big_w / t_s), -1)
    grad = slope[..., None] * dt
    grad = grad + torch.tensor([0.0, 0.0, 1.0], dtype=grad.dtype, device=grad.device)
    return lc, grad


def exit_tensions(robot, forces, lengths, jacobian: bool = True):
    """The tension at each exit ``T_top = |(H, V + w L_c)|`` (..., m) [N] (what a load cell at
    the exit reads; ``L_c`` the hanging part, :func:`hanging_length`) and, with ``jacobian``,
    ``d T_top / d(s, H, V)`` (..., m, 6 + 2m) (no pose dependence at fixed ``(H, V)``).

    Args:
        robot: a sagging robot; forces: ``(..., 2m)`` ``(H_1..H_m, V_1..V_m)`` [N];
            lengths: unstrained lengths ``(..., m)`` [m].
    """
    h, v = split_forces(robot, forces)
    w = robot.cable.weight_per_length(robot.gravity)
    lc, dlc = hanging_length(robot, h, v, lengths)
    big_w = v + w * lc
    top = torch.hypot(h, big_w)
    if not jacobian:
        return top, None
    top_s = torch.where(top > 0, top, torch.ones_like(top))
    d_h = (h + big_w * w * dlc[..., 0]) / top_s
    d_v = big_w * (1.0 + w * dlc[..., 1]) / top_s
    zeros = torch.zeros(top.shape + (6,), dtype=top.dtype, device=top.device)
    return top, torch.cat([zeros, torch.diag_embed(d_h), torch.diag_embed(d_v)], -1)


def sag_geometry(robot, s: torch.Tensor, derivatives: bool = True):
    """The per-cable plane at poses ``s`` (..., 6): ``(rb, rho, height, e, drho, dheight, de,
    rots, drb)``: lever arms ``R b_i`` (..., m, 3), horizontal distance ``rho_i`` and height
    ``h_i`` of the exit above the anchor (..., m) [m], the horizontal unit vector ``e_i`` toward
    the exit (..., m, 3) and, with ``derivatives``, their derivatives (..., m, 6) and
    (..., m, 6, 3) with respect to ``q = (x, y, z, phi, theta, psi)``. A vertical cable
    (``rho_i = 0``) gets ``e_i = (1, 0, 0)`` and finite derivatives."""
    rots, rb, _, drb = pose_geometry(robot, s, derivatives)
    d = robot.exit_points - (s[..., None, :3] + rb)  # anchor -> exit (..., m, 3)
    rho = torch.linalg.vector_norm(d[..., :2], dim=-1)
    flat = rho > 0
    rho_s = torch.where(flat, rho, torch.ones_like(rho))
    e2 = torch.where(flat[..., None], d[..., :2] / rho_s[..., None], torch.zeros_like(d[..., :2]))
    e2 = e2 + (~flat)[..., None] * torch.tensor([1.0, 0.0], dtype=d.dtype, device=d.device)
    e = torch.cat([e2, torch.zeros_like(rho[..., None])], -1)
    if not derivatives:
        return rb, rho, d[..., 2], e, None, None, None, rots, None
    da = anchor_derivatives(drb)  # dB_i/dq (..., m, 6, 3)
    drho = -(da[..., :2] * e2[..., None, :]).sum(-1)
    dheight = -da[..., 2]
    # de/dq = (I - e e^T) d(d_xy)/dq / rho
    dd = -da[..., :2]
    de2 = (dd - (dd * e2[..., None, :]).sum(-1, keepdim=True) * e2[..., None, :]) / rho_s[
        ..., None, None
    ]
    de = torch.cat([de2, torch.zeros_like(de2[..., :1])], -1)
    return rb, rho, d[..., 2], e, drho, dheight, de, rots, drb


def _external(robot, wrench, rots):
    """The homogenized external wrench ``w_e`` (..., 6) [N] and ``d w_e / dq`` (..., 6, 6) or
    ``None`` when it does not depend on the pose (a given wrench, or the centre of mass at P)."""
    r = robot.characteristic_length
    rot = rots[..., 0, :, :]
    if wrench is not None:
        w = robot.check_wrench(wrench)
        return torch.cat([w[..., :3], w[..., 3:] / r], -1), None
    f = torch.zeros(rot.shape[:-2] + (3,), dtype=rot.dtype, device=rot.device)
    f[..., 2] = -robot.weight
    if robot.com_at_origin:
        return torch.cat([f, torch.zeros_like(f)], -1), None
    tau = gravity_torque(rot, robot.com, robot.weight) / r
    rc = matmul(robot.com, rots[..., 1:, :, :].transpose(-1, -2))  # d(R c)/d angles (..., 3, 3)
    dtau = torch.linalg.cross(rc, f[..., None, :].expand_as(rc), dim=-1).transpose(-1, -2) / r
    dw = torch.nn.functional.pad(dtau, (3, 0, 3, 0))  # torque rows, angle columns
    return torch.cat([f, tau], -1), dw


def evaluate_sag(robot, pose, forces, lengths, wrench=None, mu: float = 50.0, jacobian=True):
    """Residuals (module docstring) and their analytic Jacobian for a sagging robot.

    Args:
        robot: a :class:`~cdpr_fk.model.robot.CableRobot` with a
            :class:`~cdpr_fk.model.cables.SaggingCable`.
        pose: ``(..., 6)`` [m, rad]; forces: ``(..., 2m)`` ``(H_1..H_m, V_1..V_m)`` [N];
        lengths: measured unstrained lengths ``(..., m)`` [m], or ``None`` for the equilibrium
            rows alone; wrench: physical ``(..., 6)`` [N, N·m] or ``None`` (gravity).
        mu: weight of the equilibrium rows (eq. 10); jacobian: also return ``J``.

    Returns:
        ``(rho (..., 2m + 6), J (..., 2m + 6, 6 + 2m) or None)``; without lengths ``(..., 6)``
        and ``(..., 6, 6 + 2m)``.
    """
    check_sag_robot(robot)
    m, r = robot.num_cables, robot.characteristic_length
    s = robot.check_pose(pose)
    f = robot.as_tensor(forces, "forces")
    if f.ndim == 0 or f.shape[-1] != 2 * m:
        raise ValueError(f"forces must have shape (..., {2 * m}) (H then V), got {tuple(f.shape)}")
    h, v = split_forces(robot, f)
    geo = sag_geometry(robot, s, jacobian)
    rb, rho, height, e = geo[:4]
    ez = torch.zeros_like(e)
    ez[..., 2] = 1.0
    force = h[..., None] * e + v[..., None] * ez  # on the platform (..., m, 3)
    moment = torch.linalg.cross(rb.expand_as(force), force, dim=-1)
    w_e, dw_e = _external(robot, wrench, geo[7])
    cw = _sqrt(mu) / robot.weight  # (mu may be a kernel's input)
    rho_eq = cw * (-torch.cat([force.sum(-2), moment.sum(-2) / r], -1) - w_e)
    jac_eq = None
    if jacobian:
        jac_eq = _equilibrium_jacobian(robot, geo, h, v, force, e, ez, dw_e, cw)
    if lengths is None:
        return _broadcast(rho_eq, jac_eq)
    lhat = robot.check_per_cable(lengths, "lengths")
    cable = robot.cable
    c, w = cable.compliance(), cable.weight_per_length(robot.gravity)
    lc, dlc = hanging_length(robot, h, v, lhat)
    x_h, z_h, dchord = sag.chord_and_derivatives(h, v, lc, w, c)
    rho_len = torch.cat([(x_h - rho) / r, (z_h - height) / r], -1)
    batch = torch.broadcast_shapes(rho_len.shape[:-1], rho_eq.shape[:-1])
    rho_all = torch.cat([rho_len.expand(batch + (2 * m,)), rho_eq.expand(batch + (6,))], -1)
    if not jacobian:
        return rho_all, None
    # d chord / d(H, V) through L_c too: (..., m, 2, 2)
    dhv = dchord[..., :2] + dchord[..., 2:3] * dlc[..., None, :2]
    top_pose = torch.cat([-geo[4], -geo[5]], -2) / r  # (..., 2m, 6)
    top_f = (
        torch.cat(
            [
                torch.cat([torch.diag_embed(dhv[..., 0, 0]), torch.diag_embed(dhv[..., 0, 1])], -1),
                torch.cat([torch.diag_embed(dhv[..., 1, 0]), torch.diag_embed(dhv[..., 1, 1])], -1),
            ],
            -2,
        )
        / r
    )
    tb = torch.broadcast_shapes(top_pose.shape[:-2], top_f.shape[:-2], batch)
    top = torch.cat([top_pose.expand(tb + (2 * m, 6)), top_f.expand(tb + (2 * m, 2 * m))], -1)
    return rho_all, torch.cat([top, jac_eq.expand(tb + jac_eq.shape[-2:])], -2)


def _broadcast(rho, jac):
    if jac is None:
        return rho, None
    batch = torch.broadcast_shapes(rho.shape[:-1], jac.shape[:-2])
    return rho.expand(batch + rho.shape[-1:]), jac.expand(batch + jac.shape[-2:])


def _equilibrium_jacobian(robot, geo, h, v, force, e, ez, dw_e, cw):
    """``d rho_eq / d(q, H, V)`` (..., 6, 6 + 2m) of :func:`evaluate_sag`."""
    r = robot.characteristic_length
    rb, de, drb = geo[0], geo[6], geo[8]
    # pose: d f_i/dq = H_i de_i/dq; d(Rb x f)/dq = d(Rb)/dq x f + Rb x df/dq
    df = h[..., None, None] * de  # (..., m, 6, 3)
    dmom = torch.linalg.cross(drb, force[..., None, :].expand_as(drb), dim=-1)
    dmom = dmom + torch.linalg.cross(rb[..., None, :].expand_as(df), df, dim=-1)
    d_pose = -torch.cat([df.sum(-3), dmom.sum(-3) / r], -1).transpose(-1, -2)  # (..., 6, 6)
    if dw_e is not None:
        d_pose = d_pose - dw_e
    # forces: the columns [e_i ; Rb x e_i / r] for H_i and [e_z ; Rb x e_z / r] for V_i
    col_h = torch.cat([e, torch.linalg.cross(rb.expand_as(e), e, dim=-1) / r], -1)
    col_v = torch.cat([ez, torch.linalg.cross(rb.expand_as(ez), ez, dim=-1) / r], -1)
    d_f = -torch.cat([col_h, col_v], -2).transpose(-1, -2)  # (..., 6, 2m)
    batch = torch.broadcast_shapes(d_pose.shape[:-2], d_f.shape[:-2])
    return cw * torch.cat([d_pose.expand(batch + (6, 6)), d_f.expand(batch + d_f.shape[-2:])], -1)


def sag_misfit(robot, pose, forces, lengths, wrench=None):
    """How well an answer of a sagging robot fits its measurement: ``(chord_miss, wrench)``,
    the catenaries' chord length minus the geometric one (..., m) [m] (the analogue of
    ``xi(s, t) - l_hat`` of straight cables) and ``|sum_i f_i^h + w_e|`` (...) [N, homogenized].

    Args:
        robot: a sagging robot; pose ``(..., 6)``; forces ``(..., m, 2)`` (an
            :class:`~cdpr_fk.FKResult`'s ``cable_forces``) or ``(..., 2m)`` [N]; lengths
            ``(..., m)`` [m]; wrench: physical ``(..., 6)`` or ``None`` (gravity).
    """
    m = robot.num_cables
    f = robot.as_tensor(forces, "forces")
    if f.shape[-2:] == (m, 2):
        f = torch.cat([f[..., 0], f[..., 1]], -1)
    rho, _ = evaluate_sag(robot, pose, f, lengths, wrench, mu=1.0, jacobian=False)
    r = robot.characteristic_length
    s = robot.check_pose(pose)
    _, dist, height, *_ = sag_geometry(robot, s, derivatives=False)
    x_h, z_h = dist + r * rho[..., :m], height + r * rho[..., m : 2 * m]
    miss = torch.hypot(x_h, z_h) - torch.hypot(dist, height)
    return miss, robot.weight * torch.linalg.vector_norm(rho[..., 2 * m :], dim=-1)
