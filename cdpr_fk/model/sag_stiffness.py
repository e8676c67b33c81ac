"""The stiffness of a platform held by sagging cables (the catenaries' own stiffness).

Beside :mod:`cdpr_fk.model.stiffness` (straight cables), from the Jacobian of
:func:`~cdpr_fk.model.sag_evaluation.evaluate_sag`.
"""

from __future__ import annotations

import torch

from .evaluation import homogenizing_scale
from .linalg import matmul
from .sag_evaluation import evaluate_sag
from .stiffness import _angular_velocity_map

__all__ = ["sag_stiffness_matrix"]


def sag_stiffness_matrix(robot, pose, forces, lengths, wrench=None) -> torch.Tensor:
    """Scaled stiffness of the platform held by sagging cables at fixed unstrained lengths,
    ``D G^T (-d w_net / d s) D`` (..., 6, 6) [N/m] as
    :func:`~cdpr_fk.model.stiffness.stiffness_matrix` (not symmetrized): the catenaries' own
    stiffness enters by the implicit-function theorem on the chord equations,
    ``d(H, V)/ds = -(d chord / d(H, V))^-1 d chord / ds``; positive definite (symmetric part)
    at a stable equilibrium.

    Args:
        robot: a sagging robot; pose ``(..., 6)`` [m, rad]; forces ``(..., 2m)`` ``(H, V)`` [N];
            lengths ``(..., m)`` [m]; wrench: physical ``(..., 6)`` or ``None`` (gravity).
    """
    m = robot.num_cables
    _, jac = evaluate_sag(robot, pose, forces, lengths, wrench, mu=1.0)
    j_ls, j_lf = jac[..., : 2 * m, :6], jac[..., : 2 * m, 6:]
    j_es, j_ef = jac[..., 2 * m :, :6], jac[..., 2 * m :, 6:]
    df_ds = -torch.linalg.solve(j_lf, j_ls)
    k_h = robot.weight * (j_es + matmul(j_ef, df_ds))
    s = robot.check_pose(pose)
    e_t = _angular_velocity_map(s[..., 3:]).transpose(-1, -2)
    d = homogenizing_scale(robot)
    return (
        torch.cat(
            [k_h[..., :3, :], matmul(e_t.expand(k_h.shape[:-2] + (3, 3)), k_h[..., 3:, :])], -2
        )
        * d
    )
