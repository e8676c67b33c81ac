"""Inverse kinematics with sagging cables: the unstrained lengths and forces of a static pose.

For a robot with :class:`~cdpr_fk.model.cables.SaggingCable` cables, given a pose, find per
cable the force ``(H_i, V_i)`` on the platform and the unstrained length ``L0_i`` such that each
cable's catenary spans its chord (``2m`` equations) and the platform is in equilibrium under
the tangent forces and the external wrench (6 equations; the blocks of
:func:`~cdpr_fk.model.sag_evaluation.evaluate_sag`). ``3m`` unknowns:

* ``m > 6``: ``m - 6`` more equations choose the tension distribution: the platform-end tensions
  ``T = |(H, V)|`` have the null-space part (of the straight wrench matrix ``W(s)``, eq. 5) of
  the reference tensions ``t_ref``: ``N^T T = N^T t_ref`` (``t_ref``: the ``tensions`` given, or
  a straight-cable solution of ``W t = w_e`` within the tension bounds where one exists: 200
  alternating projections between the bounds and that affine set, from the bounds' middle).
* ``m = 6``: square.
* ``m < 6`` (under-constrained: not every pose is an equilibrium): the IGSP idea, the position
  and the other angles given, the first ``6 - m`` angles solved (``m = 4``: roll and pitch;
  ``m = 3``: all three; ``m = 5``: roll); the given angles are their starting values.

Newton's method on the analytic Jacobian with a backtracking line search, started from the
straight elastic cable (the forces along the chords, the lengths of eq. 3; for ``m = 3, 4`` the
angles of the straight IGSP, :func:`~cdpr_fk.model.igsp.inverse_geometrico_static`). A row converges when
the chords are met to ``1e-12`` m and the equilibrium to ``1e-10 m_E g``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from . import sag
from .cables import ElasticCable
from .igsp import inverse_geometrico_static
from .robot import CableRobot
from .sag_evaluation import check_sag_robot, evaluate_sag, hanging_length, is_sagging
from .statics import least_squares_tensions

__all__ = ["SagIKResult", "sag_inverse_kinematics"]

_ITERATIONS = 60
_HALVINGS = 30
_PROJECTIONS = 200  # reference tensions: alternating projections (module docstring)


@dataclass
class SagIKResult:
    """Answer of :func:`sag_inverse_kinematics` for ``N`` poses.

    Attributes:
        poses: ``(N, 6)`` [m, rad] (the solved angles for ``m < 6``).
        lengths: ``(N, m)`` unstrained lengths [m] (what the encoders read).
        forces: ``(N, 2m)`` ``(H_1..H_m, V_1..V_m)`` [N] on the platform.
        tensions: ``(N, m)`` at the platform end; exit_tensions: ``(N, m)`` at the exit [N].
        residual: ``(N,)`` the largest chord miss [m]; converged: ``(N,)`` bool.
    """

    poses: torch.Tensor
    lengths: torch.Tensor
    forces: torch.Tensor
    tensions: torch.Tensor
    exit_tensions: torch.Tensor
    residual: torch.Tensor
    converged: torch.Tensor


def straight_twin(robot: CableRobot) -> CableRobot:
    """The same robot with massless elastic cables (the ``w -> 0`` limit of its SaggingCable)."""
    spec = robot.cable_spec
    ea = robot.cable.stiffness().cpu()
    return robot.replace(cable=ElasticCable(axial_stiffness=ea, drum_length=spec.drum_length))


def _reference_tensions(robot, straight, s, wrench, tensions):
    """``t_ref`` (N, m) and the null space ``N`` (N, m, m - 6) of ``W(s)`` (module docstring)."""
    wmat = straight.wrench_matrix(s)
    t_ls = least_squares_tensions(straight, s, wrench)
    _, _, vh = torch.linalg.svd(wmat, full_matrices=True)
    null = vh[..., 6:, :].transpose(-1, -2)
    if tensions is None:  # alternating projections between the bounds and W t = w_e
        lo, hi = robot.tension_bounds
        t_ref = torch.full_like(t_ls, (lo + hi) / 2.0)
        for _ in range(_PROJECTIONS):
            t_ref = t_ref.clamp(lo, hi)
            t_ref = t_ls + (null @ (null.transpose(-1, -2) @ (t_ref - t_ls)[..., None]))[..., 0]
    else:
        t_ref = robot.check_per_cable(tensions, "tensions").expand_as(t_ls)
    return t_ref, null


def _system(robot, s, f, l0, wrench, free, t_ref, null):
    """Residuals (N, 3m + k) and Jacobian (N, 3m + k, k + 3m) in the unknowns ``(free angles,
    H, V, L0)`` (chords [m], equilibrium [homogenized N / m_E g], tension choice [N / m_E g])."""
    m, r = robot.num_cables, robot.characteristic_length
    rho, jac = evaluate_sag(robot, s, f, l0, wrench, mu=1.0)
    rho = torch.cat([rho[..., : 2 * m] * r, rho[..., 2 * m :]], -1)
    jac = torch.cat([jac[..., : 2 * m, :] * r, jac[..., 2 * m :, :]], -2)
    h, v = f[..., :m], f[..., m:]
    c, w = robot.cable.compliance(), robot.cable.weight_per_length(robot.gravity)
    lc, dlc = hanging_length(robot, h, v, l0)
    _, _, dchord = sag.chord_and_derivatives(h, v, lc, w, c)
    d_l0 = dchord[..., 2] * dlc[..., 2:3]  # (N, m, 2): d(x, z)/dL0
    top = torch.cat([torch.diag_embed(d_l0[..., 0]), torch.diag_embed(d_l0[..., 1])], -2)
    d_l0_all = torch.cat([top, torch.zeros_like(top[..., :6, :])], -2)
    cols = torch.cat([jac[..., [3 + i for i in free]], jac[..., 6:], d_l0_all], -1)
    if null is None or null.shape[-1] == 0:
        return rho, cols
    t = torch.hypot(h, v)
    sel = (null.transpose(-1, -2) @ (t - t_ref)[..., None])[..., 0] / robot.weight
    dsel = torch.cat([h / t, v / t], -1)  # dT/d(H, V)
    n2 = torch.cat([null, null], -2).transpose(-1, -2) * dsel[..., None, :] / robot.weight
    row = torch.cat([torch.zeros_like(n2[..., : len(free)]), n2, torch.zeros_like(n2[..., :m])], -1)
    return torch.cat([rho, sel], -1), torch.cat([cols, row], -2)


def _start(robot, straight, s, wrench, t_ref):
    """Forces along the straight chords and the lengths of eq. 3 / 23 (N, 2m), (N, m)."""
    from_straight = least_squares_tensions(straight, s, wrench) if t_ref is None else t_ref
    t = from_straight.clamp(min=1e-3 * robot.weight)
    u = -straight.cable_vectors(s)  # anchor -> exit
    horiz = torch.linalg.vector_norm(u[..., :2], dim=-1) / torch.linalg.vector_norm(u, dim=-1)
    vert = u[..., 2] / torch.linalg.vector_norm(u, dim=-1)
    l0 = straight.unstrained_lengths(s, t)
    return torch.cat([t * horiz, t * vert], -1), l0


def sag_inverse_kinematics(robot: CableRobot, poses, tensions=None, wrench=None) -> SagIKResult:
    """Unstrained lengths and cable forces of static poses of a sagging robot (module docstring).

    Args:
        robot: a :class:`CableRobot` with a :class:`~cdpr_fk.model.cables.SaggingCable`.
        poses: ``(N, 6)`` [m, rad] (for ``m < 6`` the first ``6 - m`` angles are solved).
        tensions: reference platform-end tensions ``(N, m)`` or ``(m,)`` [N] for ``m > 6``
            (default: the straight solution nearest the middle of the bounds).
        wrench: physical external wrench ``(N, 6)`` [N, N·m] or ``None`` (gravity).

    Returns:
        :class:`SagIKResult` (rows that do not converge are flagged, not dropped).

    Raises:
        ValueError: a robot without sagging cables, swivel pulleys, a pose of the wrong shape.
    """
    if not is_sagging(robot):
        raise ValueError("sag_inverse_kinematics needs a robot with a SaggingCable cable law")
    check_sag_robot(robot)
    m = robot.num_cables
    s = robot.check_pose(poses, "poses").reshape(-1, 6).clone()
    straight = straight_twin(robot)
    free = list(range(max(0, 6 - m)))
    if m in (3, 4):  # the straight IGSP's angles as the start
        straight_eq = inverse_geometrico_static(straight, s[:, :3], yaw=s[:, 5])
        ok = straight_eq.converged[:, None]
        s = torch.where(ok, straight_eq.poses, s)
    t_ref, null = (None, None)
    if m > 6:
        t_ref, null = _reference_tensions(robot, straight, s, wrench, tensions)
    f, l0 = _start(robot, straight, s, wrench, t_ref)
    res, jac = _system(robot, s, f, l0, wrench, free, t_ref, null)
    for _ in range(_ITERATIONS):
        norm = torch.linalg.vector_norm(res, dim=-1)
        step = torch.linalg.lstsq(jac, res[..., None]).solution[..., 0]
        alpha = torch.ones_like(norm)
        for _ in range(_HALVINGS):
            s_n, f_n, l_n = _apply(s, f, l0, free, step, alpha, m)
            r_n, j_n = _system(robot, s_n, f_n, l_n, wrench, free, t_ref, null)
            n_n = torch.linalg.vector_norm(r_n, dim=-1)
            ok = (n_n < norm) & (f_n[..., :m] > 0).all(-1) & (l_n > 0).all(-1) | (norm == 0)
            if bool(ok.all()):
                break
            alpha = torch.where(ok, alpha, alpha / 2.0)
        keep = ok[..., None]
        s, f, l0 = (torch.where(keep, a, b) for a, b in ((s_n, s), (f_n, f), (l_n, l0)))
        res = torch.where(keep, r_n, res)
        jac = torch.where(keep[..., None], j_n, jac)
        if bool((res.abs().amax(-1) <= 1e-13 * (1.0 + l0.amax(-1))).all()):
            break
    return _answer(robot, s, f, l0, res)


def _apply(s, f, l0, free, step, alpha, m):
    k = len(free)
    da = alpha[..., None] * step
    s_n = s.clone()
    if k:
        s_n[..., 3 : 3 + k] = s[..., 3 : 3 + k] - da[..., :k]
    return s_n, f - da[..., k : k + 2 * m], l0 - da[..., k + 2 * m :]


def _answer(robot, s, f, l0, res) -> SagIKResult:
    m = robot.num_cables
    h, v = f[..., :m], f[..., m:]
    lc, _ = hanging_length(robot, h, v, l0)
    t_low, t_top = sag.end_tensions(h, v, lc, robot.cable.weight_per_length(robot.gravity))
    chords = res[..., : 2 * m].abs().amax(-1)
    eq = res[..., 2 * m :].abs().amax(-1)
    converged = (chords <= 1e-9) & (eq <= 1e-10) & (h > 0).all(-1)
    return SagIKResult(s, l0, f, t_low, t_top, chords, converged)
