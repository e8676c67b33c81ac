"""Platform orientation: ``R = Rz(psi) @ Ry(theta) @ Rx(phi)`` (paper §4.2) and its derivatives.

The three elementary rotations are assembled from constant 3x3 patterns so that the rotation
and its three partial derivatives come out of a handful of batched kernels. The angle conventions
live here too: wrapping, matrix to angles, the canonical range and the orientation error.
"""

from __future__ import annotations

import math

import torch

from .linalg import matmul

__all__ = [
    "POSE_CONVENTIONS",
    "canonical_angles",
    "convert_angles",
    "euler_from_rotation",
    "orientation_error",
    "rotation_and_derivatives",
    "rotation_matrix",
    "wrap_angle",
]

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
    return matmul(matmul(left, mid), right)


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to ``[-pi, pi)`` [rad], any shape."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def euler_from_rotation(rot: torch.Tensor) -> torch.Tensor:
    """Angles ``(phi, theta, psi)`` of ``R = Rz(psi) Ry(theta) Rx(phi)`` (§4.2), ``|theta| <= pi/2``.

    Args:
        rot: ``(..., 3, 3)`` rotation matrices.

    Returns:
        ``(..., 3)`` [rad].
    """
    phi = torch.atan2(rot[..., 2, 1], rot[..., 2, 2])
    theta = torch.asin((-rot[..., 2, 0]).clamp(-1.0, 1.0))
    psi = torch.atan2(rot[..., 1, 0], rot[..., 0, 0])
    return torch.stack([phi, theta, psi], dim=-1)


def canonical_angles(angles: torch.Tensor) -> torch.Tensor:
    """The same rotations with ``theta`` in ``[-pi/2, pi/2]`` and ``phi, psi`` in ``[-pi, pi)``.

    ``Rz(psi) Ry(theta) Rx(phi) = Rz(psi + pi) Ry(pi - theta) Rx(phi + pi)`` (§4.2), so every
    rotation has a representative with ``|theta| <= pi/2``.

    Args:
        angles: ``(..., 3)`` ``(phi, theta, psi)`` [rad].

    Returns:
        ``(..., 3)`` [rad].
    """
    phi, theta, psi = wrap_angle(angles).unbind(-1)
    flip = theta.abs() > math.pi / 2
    theta = torch.where(flip, wrap_angle(math.pi - theta), theta)
    phi = torch.where(flip, wrap_angle(phi + math.pi), phi)
    psi = torch.where(flip, wrap_angle(psi + math.pi), psi)
    return torch.stack([phi, theta, psi], -1)


def orientation_error(angles: torch.Tensor, true_angles: torch.Tensor) -> torch.Tensor:
    """Angle of the relative rotation ``R_true^T R`` [rad], shape ``(...)``.

    .. math:: \\alpha = \\operatorname{atan2}(|\\operatorname{axial}(R_t^T R)|,
              (\\operatorname{tr}(R_t^T R) - 1) / 2)

    exact down to roundoff (``arccos`` of the trace alone loses half the digits near zero).

    Args:
        angles, true_angles: ``(..., 3)`` ``(phi, theta, psi)`` [rad] (broadcast).

    Returns:
        ``(...)`` [rad] in ``[0, pi]``.
    """
    rel = rotation_matrix(true_angles).transpose(-1, -2) @ rotation_matrix(angles)
    skew = rel - rel.transpose(-1, -2)
    sin = 0.5 * torch.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]], -1).norm(dim=-1)
    cos = 0.5 * (rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0)
    return torch.atan2(sin, cos)


POSE_CONVENTIONS = ("zyx", "xyz")
"""Orientation conventions of pose angles: ``"zyx"``, cdpr_fk's ``(phi, theta, psi)`` with
``R = Rz(psi) Ry(theta) Rx(phi)``; ``"xyz"``, ``(a, b, c)`` with ``R = Rx(a) Ry(b) Rz(c)`` (used
e.g. by the University of Bologna's IRMA4U software)."""


def _xyz_matrix(angles: torch.Tensor) -> torch.Tensor:
    """``R = Rx(a) Ry(b) Rz(c)`` (..., 3, 3) of ``(a, b, c)`` (..., 3) [rad]."""
    e, _ = _elementary(angles)
    return e[..., 0, :, :] @ e[..., 1, :, :] @ e[..., 2, :, :]


def _xyz_from_rotation(rot: torch.Tensor) -> torch.Tensor:
    """``(a, b, c)`` of ``R = Rx(a) Ry(b) Rz(c)``, ``|b| <= pi/2``: ``R_02 = sin b``,
    ``R_12 / R_22 = -tan a``, ``R_01 / R_00 = -tan c``."""
    a = torch.atan2(-rot[..., 1, 2], rot[..., 2, 2])
    b = torch.asin(rot[..., 0, 2].clamp(-1.0, 1.0))
    c = torch.atan2(-rot[..., 0, 1], rot[..., 0, 0])
    return torch.stack([a, b, c], dim=-1)


def convert_angles(angles, source: str, target: str) -> torch.Tensor:
    """The same orientations in another angle convention (:data:`POSE_CONVENTIONS`).

    ``convert_angles(abc, "xyz", "zyx")`` gives the ``(phi, theta, psi)`` with
    ``Rz(psi) Ry(theta) Rx(phi) = Rx(a) Ry(b) Rz(c)``; the result has the middle angle in
    ``[-pi/2, pi/2]``.

    Args:
        angles: ``(..., 3)`` [rad] in the ``source`` convention.
        source, target: ``"zyx"`` or ``"xyz"``.

    Returns:
        ``(..., 3)`` [rad].

    Raises:
        ValueError: an unknown convention.
    """
    for name, value in (("source", source), ("target", target)):
        if value not in POSE_CONVENTIONS:
            raise ValueError(
                f"{name}: unknown angle convention {value!r} (known: {list(POSE_CONVENTIONS)})"
            )
    angles = torch.as_tensor(angles)
    if source == target:
        return angles
    if source == "xyz":
        return euler_from_rotation(_xyz_matrix(angles))
    return _xyz_from_rotation(rotation_matrix(angles))
