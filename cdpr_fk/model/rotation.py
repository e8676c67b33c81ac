"""Platform orientation: ``R = Rz(psi) @ Ry(theta) @ Rx(phi)`` (paper §4.2) and its derivatives.

The three elementary rotations are assembled from constant 3x3 patterns so that the rotation
and its three partial derivatives come out of a handful of batched kernels (this matters for
latency at batch size 1, see ``SOLVER_NOTES.md``).
"""

from __future__ import annotations

import math

import torch

__all__ = ["rotation_matrix", "rotation_and_derivatives", "wrap_angle"]

# Elementary rotation about axis k: R_k(a) = P0[k] + cos(a) P1[k] + sin(a) P2[k].
_P0 = (
    ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),  # Rx: the fixed x axis
    ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 0.0)),  # Ry
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),  # Rz
)
_P1 = (
    ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 0.0)),
)
_P2 = (
    ((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    ((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (-1.0, 0.0, 0.0)),
    ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
)
_PATTERN_CACHE: dict[tuple[torch.dtype, torch.device], tuple[torch.Tensor, ...]] = {}


def _patterns(dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, ...]:
    key = (dtype, device)
    if key not in _PATTERN_CACHE:
        _PATTERN_CACHE[key] = tuple(
            torch.tensor(p, dtype=dtype, device=device) for p in (_P0, _P1, _P2)
        )
    return _PATTERN_CACHE[key]


def _elementary(angles: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Elementary rotations (..., 3, 3, 3) ordered (Rx, Ry, Rz) and their derivatives."""
    return _elementary_homogeneous(None, torch.cos(angles), torch.sin(angles))


def _elementary_homogeneous(one, c, s) -> tuple[torch.Tensor, torch.Tensor]:
    """``R_k = one P0 + c P1 + s P2`` and ``dR_k = c P2 - s P1`` (..., 3, 3, 3), per axis k.

    ``one``, ``c``, ``s``: ``(..., 3)`` per axis (``one=None`` is 1): with ``(1, cos, sin)``
    these are the elementary rotations; with other values, their homogeneous (multilinear)
    form, from which the model builds its constant derivative tables.
    """
    p0, p1, p2 = _patterns(c.dtype, c.device)
    c, s = c[..., None, None], s[..., None, None]
    base = p0 if one is None else one[..., None, None] * p0
    return base + c * p1 + s * p2, c * p2 - s * p1


def rotation_matrix(angles: torch.Tensor) -> torch.Tensor:
    """Rotation matrix of the platform, platform frame to base frame.

    .. math:: R = R_z(\\psi) R_y(\\theta) R_x(\\phi)   (paper §4.2)

    Args:
        angles: ``(..., 3)`` tensor ``(phi, theta, psi)`` [rad].

    Returns:
        ``(..., 3, 3)`` rotation matrices.
    """
    e, _ = _elementary(angles)
    return e[..., 2, :, :] @ e[..., 1, :, :] @ e[..., 0, :, :]


_LEFT = (2, 2, 2, 5)  # Rz, Rz, Rz, dRz
_MID = (1, 1, 4, 1)  # Ry, Ry, dRy, Ry
_RIGHT = (0, 3, 0, 0)  # Rx, dRx, Rx, Rx


def rotation_and_derivatives(angles: torch.Tensor) -> torch.Tensor:
    """The rotation and its partial derivatives with respect to (phi, theta, psi), stacked.

    Args:
        angles: ``(..., 3)`` tensor ``(phi, theta, psi)`` [rad].

    Returns:
        ``(..., 4, 3, 3)``: ``[R, dR/dphi, dR/dtheta, dR/dpsi]``.
    """
    return _compose(*_elementary(angles))


def _compose(e: torch.Tensor, de: torch.Tensor) -> torch.Tensor:
    """``[R, dR/dphi, dR/dtheta, dR/dpsi]`` (..., 4, 3, 3) from the elementary rotations."""
    both = torch.cat([e, de], dim=-3)  # (..., 6, 3, 3): Rx, Ry, Rz, dRx, dRy, dRz
    idx = torch.tensor(_LEFT + _MID + _RIGHT, device=e.device)
    picked = both.index_select(-3, idx)
    left, mid, right = picked.split(4, dim=-3)
    return left @ mid @ right


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to ``[-pi, pi)`` [rad], any shape."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi
