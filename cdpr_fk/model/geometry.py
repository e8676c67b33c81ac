"""The geometry of eqs. 1 and 5–7, once: the robot's methods and its fast evaluation use these.

Frames: exit points ``a_i`` in the base frame, anchors ``b_i`` in the platform frame,
``R = Rz(psi) Ry(theta) Rx(phi)`` maps platform to base, anchor in the base frame
``B_i = p + R b_i``. (The paper prints ``R^T b_i`` in eqs. 5–7; with ``R`` mapping platform to
base, as its §2 defines ``bR_p``, ``R b_i`` is the consistent form and is what is used here.)
"""

from __future__ import annotations

import torch

from .linalg import matmul

__all__ = ["lever_arms", "cable_geometry", "segments", "wrench_rows", "gravity_torque"]


def lever_arms(anchor_points: torch.Tensor, rot: torch.Tensor) -> torch.Tensor:
    """Anchors rotated into the base frame, ``R b_i`` (eq. 1).

    Args:
        anchor_points: ``(m, 3)`` ``b_i`` [m]; rot: ``(..., 3, 3)`` rotation matrices.

    Returns:
        ``(..., m, 3)`` [m].
    """
    return matmul(anchor_points, rot.transpose(-1, -2))


def cable_geometry(position: torch.Tensor, rb: torch.Tensor, exit_points: torch.Tensor):
    """Cable vectors, lengths and unit vectors (eqs. 6–7).

    .. math:: L_i = p + R b_i - a_i, \\quad \\ell_i = |L_i|, \\quad u_i = L_i / \\ell_i

    Args:
        position: ``(..., 3)`` ``p`` [m]; rb: ``(..., m, 3)`` ``R b_i`` [m];
            exit_points: ``(m, 3)`` ``a_i`` [m].

    Returns:
        ``(L (..., m, 3) [m], l (..., m) [m], u (..., m, 3))``.
    """
    return segments(position[..., None, :] + rb, exit_points)


def segments(anchors: torch.Tensor, exit_points: torch.Tensor):
    """Straight cables from fixed exit points to anchors (eqs. 6–7).

    Args:
        anchors: ``(..., m, 3)`` anchors in the base frame ``A_i = p + R b_i`` [m];
            exit_points: ``(m, 3)`` [m].

    Returns:
        ``(L (..., m, 3) [m], l (..., m) [m], u (..., m, 3))`` with ``L_i = A_i - a_i``.
    """
    vec = anchors - exit_points
    length = torch.linalg.vector_norm(vec, dim=-1)
    return vec, length, vec / length[..., None]


def wrench_rows(rb: torch.Tensor, u: torch.Tensor, r: float) -> torch.Tensor:
    """Columns of the homogenized wrench matrix (eq. 5) as rows ``[u_i ; (R b_i x u_i) / r]``.

    Args:
        rb: ``(..., m, 3)`` [m]; u: ``(..., m, 3)``; r: characteristic length [m].

    Returns:
        ``(..., m, 6)`` (dimensionless).
    """
    return torch.cat([u, torch.linalg.cross(rb, u, dim=-1) / r], dim=-1)


def gravity_torque(rot: torch.Tensor, com: torch.Tensor, weight: float) -> torch.Tensor:
    """Torque of gravity about ``P``: ``tau = (R c) x f`` with ``f = (0, 0, -m_E g)``.

    Args:
        rot: ``(..., 3, 3)``; com: ``(3,)`` centre of mass in the platform frame [m];
            weight: ``m_E g`` [N].

    Returns:
        ``(..., 3)`` [N·m].
    """
    rc = matmul(rot, com)
    f = torch.zeros_like(rc)
    f[..., 2] = -weight
    return torch.linalg.cross(rc, f, dim=-1)
