"""Laser-tracker markers: the platform pose from measured marker positions (rigid registration)."""

from __future__ import annotations

import torch

from ..model import euler_from_rotation

__all__ = ["register_markers"]


def register_markers(body_points, measured) -> tuple[torch.Tensor, torch.Tensor]:
    """Least-squares rigid registration of markers (Kabsch / SVD): the platform pose.

    Finds ``R, p`` minimising ``sum_k |p + R m_k - q_k|^2`` over the marker positions ``m_k``
    (platform frame) and their measurements ``q_k`` (base frame), with ``det R = +1``:
    ``H = sum_k (m_k - m_bar)(q_k - q_bar)^T = U S V^T``, ``R = V diag(1, 1, det(V U^T)) U^T``,
    ``p = q_bar - R m_bar``.

    Args:
        body_points: ``(K, 3)`` marker positions in the platform frame [m], K >= 3, not collinear.
        measured: ``(..., K, 3)`` measured marker positions in the base frame [m].

    Returns:
        ``(pose (..., 6) [m, rad], residual (...,) [m])``: the pose ``(x, y, z, phi, theta, psi)``
        of the platform frame and the RMS fit residual ``sqrt(mean_k |p + R m_k - q_k|^2)``.
    """
    q = torch.as_tensor(measured)
    m = torch.as_tensor(body_points, dtype=q.dtype, device=q.device)
    if m.ndim != 2 or m.shape[-1] != 3 or m.shape[0] < 3:
        raise ValueError(f"body_points must have shape (K, 3) with K >= 3, got {tuple(m.shape)}")
    if q.shape[-2:] != m.shape:
        raise ValueError(
            f"measured must have shape (..., {m.shape[0]}, 3) to match the {m.shape[0]} markers,"
            f" got {tuple(q.shape)}"
        )
    mc = m - m.mean(0)
    if torch.linalg.matrix_rank(mc) < 2:
        raise ValueError("body_points: the markers are collinear, the orientation is undefined")
    q_bar = q.mean(-2, keepdim=True)
    h = mc.transpose(-1, -2) @ (q - q_bar)  # (..., 3, 3)
    u, _, vh = torch.linalg.svd(h)
    v = vh.transpose(-1, -2)
    d = torch.linalg.det(v @ u.transpose(-1, -2))
    ones = torch.ones_like(d)
    rot = v @ torch.diag_embed(torch.stack([ones, ones, d], -1)) @ u.transpose(-1, -2)
    p = q_bar[..., 0, :] - (rot @ m.mean(0)[:, None])[..., 0]
    fitted = p[..., None, :] + m @ rot.transpose(-1, -2)
    residual = torch.sqrt(((fitted - q) ** 2).sum(-1).mean(-1))
    return torch.cat([p, euler_from_rotation(rot)], dim=-1), residual
