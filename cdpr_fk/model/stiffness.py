"""The platform's stiffness at an equilibrium (the physics the stability flag reads).

.. math::
    \\tilde K = D\\, G(s)^T \\Big( -\\frac{\\partial w_{net}}{\\partial s} \\Big) D,
    \\qquad D = \\mathrm{diag}(1, 1, 1, 1/r, 1/r, 1/r)

from the model's own Jacobian of the equilibrium block (eq. 4–5, 10) and, for elastic cables,
the implicit-function derivative of the tensions (eq. 3). :func:`cdpr_fk.analysis.physical_flags`
reads its eigenvalues; a one-problem call can run it in a compiled kernel
(:func:`cdpr_fk.solvers.kernels.stiffness_kernel_for`), the same code.
"""

from __future__ import annotations

import torch

from .evaluation import batch_last_size, evaluate_flat, homogenizing_scale
from .linalg import matmul
from .objective import FKObjective
from .robot import CableRobot
from .rotation import rotation_and_derivatives

__all__ = ["stiffness_matrix"]


def _angular_velocity_map(angles: torch.Tensor) -> torch.Tensor:
    """``E(angles)`` (..., 3, 3): ``omega = E d(phi, theta, psi)/dt``, column j = vee(dR_j R^T)."""
    rots = rotation_and_derivatives(angles)  # (..., 4, 3, 3)
    omega = matmul(rots[..., 1:, :, :], rots[..., :1, :, :].transpose(-1, -2))  # (..., 3, 3, 3)
    vee = torch.stack([omega[..., 2, 1], omega[..., 0, 2], omega[..., 1, 0]], dim=-1)
    return vee.transpose(-1, -2)  # columns: angle j


def _block_jacobians(objective: FKObjective, s, t, lengths, wrench):
    """The Jacobians ``(..., m, 6 + m)`` of the length block and ``(..., 6, 6 + m)`` of the
    equilibrium block (``(1 / m g) d(W t - w_e)/d(s, t)``, no ``sqrt(mu)``) at ``(s, t)``; a
    large flat batch of tensors (``(N, 6)`` poses, ``(N, m)`` or ``(m,)`` tensions and lengths,
    ``(N, 6)`` or ``(6,)`` wrench) by the batch-last closed form (eq. 4-6, 10); anything else
    by the general evaluation, which checks and broadcasts its inputs."""
    robot, m = objective.robot, objective.robot.num_cables
    n = 0 if objective.extra_blocks else batch_last_size(robot, s, (t, lengths), wrench)
    if not n:  # (the general evaluation checks and broadcasts its inputs)
        blocks = objective.blocks(s, t, lengths, wrench)
        return blocks["lengths"][1], blocks["equilibrium"][1]
    _, jac = evaluate_flat(robot, s, t, lengths, wrench, 1.0, objective.tables)  # (N, m + 6, 6 + m)
    return jac[:, :m], jac[:, m:]


def stiffness_matrix(
    robot: CableRobot, pose, tensions, lengths, wrench=None, objective: FKObjective | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Scaled stiffness matrices of the platform in generalized (pose) coordinates.

    .. math::
        \\tilde K = D\\, G(s)^T \\Big( -\\frac{\\partial w_{net}}{\\partial s} \\Big) D,
        \\qquad D = \\mathrm{diag}(1, 1, 1, 1/r, 1/r, 1/r)

    Non-taut cables (``t <= 0``) are left out (a slack cable exerts nothing).

    Args:
        robot: the model.
        pose: ``(..., 6)`` [m, rad]; tensions ``(..., m)`` [N]; lengths ``(..., m)`` unstrained
            [m]; wrench: physical ``(..., 6)`` [N, N·m] or ``None`` (gravity, recomputed from
            the pose).
        objective: the :class:`~cdpr_fk.model.objective.FKObjective` of ``robot`` whose
            blocks are differentiated (its evaluation tables), or ``None`` for the default.

    Returns:
        ``(K_fixed, K, A)``: ``K_fixed`` (..., 6, 6) the stiffness at fixed tensions (the
        Hessian of the Lagrangian for rigid cables); ``K`` (..., 6, 6) with the cables' axial
        stiffness added (elastic cables; equal to ``K_fixed`` for rigid ones); ``A`` (..., m, 6)
        the scaled gradients of the taut cables' lengths (zero rows for the others), returned for
        rigid cables only (``None`` otherwise). Not symmetrized; units N/m.
    """
    s = robot.as_tensor(pose, "pose")
    t = robot.as_tensor(tensions, "tensions")
    r = robot.characteristic_length
    taut = t > 0
    t_used = torch.where(taut, t, torch.zeros_like(t))
    objective = FKObjective(robot) if objective is None else objective
    j_len, j_eq = _block_jacobians(objective, s, t_used, lengths, wrench)
    weight = robot.weight  # J_eq = (1 / (m g)) d(W t - w_e)/d(s, t)
    j_ls = j_len[..., :6]  # d rho_len / d s = -(d xi / d l) grad l / r
    j_lt = j_len[..., 6:].diagonal(dim1=-2, dim2=-1)  # d rho_len / d t_i = -(d xi/d t_i) / r
    k_fixed = weight * j_eq[..., :6]  # homogenized: rows (f, tau / r), columns s
    wmat = weight * j_eq[..., 6:]  # W(s) (..., 6, m)
    rigid = robot.cable.stiffness() is None
    if rigid:
        k_full = k_fixed
    else:
        # implicit-function theorem on rho_len(s, t) = const: dt/ds = -(d rho/d t)^-1 d rho/d s
        dt_ds = -j_ls / j_lt[..., None]
        dt_ds = torch.where(taut[..., None], dt_ds, torch.zeros_like(dt_ds))
        k_full = k_fixed + matmul(wmat, dt_ds)
    e_t = _angular_velocity_map(s[..., 3:]).transpose(-1, -2)
    d = homogenizing_scale(robot)  # (1, 1, 1, 1/r, 1/r, 1/r)

    def congruence(k):
        # D G^T diag(1, r) K_h D = blockdiag(I, E^T) K_h D (the homogenized rows carry the 1/r)
        return torch.cat([k[..., :3, :], matmul(e_t, k[..., 3:, :])], dim=-2) * d

    k_fixed_s = congruence(k_fixed)
    k_full_s = k_fixed_s if rigid else congruence(k_full)
    a = None
    if rigid:
        grad_l = -r * j_ls  # d xi / d l = 1 for a rigid cable
        a = torch.where(taut[..., None], grad_l, torch.zeros_like(grad_l)) * d
    return k_fixed_s, k_full_s, a
