"""Identifiability: what the calibration data can and cannot decide of the parameters ``theta``.

At the solution of the joint problem (:mod:`cdpr_fk.calibration.solve`), without damping and
without the prior, the Schur complement ``S`` is the information on ``theta`` with the poses
projected out. In the parameters' scales (:data:`~cdpr_fk.calibration.parameters.WEAK_STD`) its
eigenvectors are the combinations the data determines (:class:`Mode`), each with the deviation
``s / sqrt(lambda)`` (``s^2`` the residual variance): zero eigenvalues are unobservable
combinations (refused unless a prior decides them), deviations above the scale are weak ones (a
warning: their formal deviation understates how little the data says).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .normal import _normal

__all__ = ["Mode", "identifiability"]

UNOBSERVABLE = 1e-8  # eigenvalue of S relative to the information with known poses: none


@dataclass
class Mode:
    """One parameter combination and what the data says of it.

    Attributes:
        vector: ``(p,)`` unit vector in scaled parameters (``theta_j / scale_j``).
        eigenvalue: information on it (scaled units).
        std: its deviation in scaled units (``inf`` when unobservable).
        kind: ``"observable"``, ``"weak"`` or ``"unobservable"``.
        words: the combination and the pose motion it trades with, in words.
    """

    vector: torch.Tensor
    eigenvalue: float
    std: float
    kind: str
    words: str


def _words(layout, vector: torch.Tensor, motion: torch.Tensor) -> str:
    """A parameter combination and the pose motion it trades with (RMS over the samples), in
    words."""
    parts = [
        f"{c:+.2f} {g}[{i}]"
        for (g, i), c in zip(layout.labels, vector.tolist(), strict=True)
        if abs(c) >= 0.2
    ]
    groups = {g for (g, _), c in zip(layout.labels, vector.tolist(), strict=True) if abs(c) >= 0.2}
    name = ""
    lens = [
        c for (g, _), c in zip(layout.labels, vector.tolist(), strict=True) if g == "length_offsets"
    ]
    if groups == {"length_offsets"} and len(lens) > 1:
        signs = [math.copysign(1, c) for c in lens if abs(c) >= 0.2]
        if len(signs) == len(lens) and len(set(signs)) == 1:
            name = "common length offset"
        elif len(signs) == len(lens) and all(
            signs[j] != signs[j + 1] for j in range(len(signs) - 1)
        ):
            name = "alternating length offsets"
    axes = ("x", "y", "z", "roll", "pitch", "yaw")
    units = (1e3, 1e3, 1e3, 180 / math.pi, 180 / math.pi, 180 / math.pi)
    shift = [float(motion[j]) * units[j] for j in range(6)]
    big = max(range(6), key=lambda j: abs(shift[j]) / (1.0 if j < 3 else 0.1))
    coupling = (
        f"poses move by {shift[big]:+.3g} {'mm' if big < 3 else 'deg'} (RMS) in {axes[big]}"
        " per unit of the combination"
    )
    head = f"{name}: " if name else ""
    return f"{head}{' '.join(parts) or '(spread over all)'} ↔ {coupling}"


def identifiability(objective, layout, y, lengths, raw, loss: float, dof: int, theta=None):
    """The modes of the parameters with the poses projected out (module docstring).

    Returns:
        ``(modes, singular_values, cov)``: :class:`Mode` list (weakest first), the singular
        values of the scaled reduced Jacobian (largest first) and the covariance of ``theta``
        ``(p, p)`` [SI] (pseudo-inverse over the observable modes; ``nan`` rows for parameters
        touching an unobservable one).
    """
    if theta is None:
        theta = torch.zeros(layout.size, dtype=y.dtype, device=y.device)
    _, blocks = _normal(objective, layout, theta, y, lengths, raw, None)
    u, w = blocks["U"], blocks["W"]
    uw = torch.linalg.solve(u, w)
    s = blocks["V"] - (w.transpose(-1, -2) @ uw).sum(0)
    scale = torch.tensor(layout.scales, dtype=y.dtype, device=y.device)
    sn = scale[:, None] * s * scale[None, :]
    sn = 0.5 * (sn + sn.T)
    evals, evecs = torch.linalg.eigh(sn)
    sigma2 = loss / max(dof, 1)
    # the reference: the information the readings would carry with the poses known
    top = float(torch.diagonal(scale[:, None] * blocks["V"] * scale[None, :]).max())
    modes, cov_n = [], torch.zeros_like(sn)
    for j in range(len(evals)):
        e, vec = float(evals[j]), evecs[:, j]
        vec = vec * (1.0 if float(vec[vec.abs().argmax()]) > 0 else -1.0)
        if e <= UNOBSERVABLE * top:
            kind, std = "unobservable", math.inf
        else:
            std = math.sqrt(sigma2 / e)
            kind = "weak" if std > 1.0 else "observable"
            cov_n = cov_n + torch.outer(vec, vec) * (sigma2 / e)
        # pose shift per unit of the mode: RMS over the samples, with the sign of the mean
        shift = -(uw @ (vec * scale))[:, :6]
        motion = torch.sqrt((shift * shift).mean(0)) * torch.where(shift.mean(0) < 0, -1.0, 1.0)
        modes.append(Mode(vec, e, std, kind, _words(layout, vec, motion)))
    cov = scale[:, None] * cov_n * scale[None, :]
    for mode in modes:
        if mode.kind == "unobservable":
            touched = mode.vector.abs() >= 1e-6
            cov[touched, :] = math.nan
            cov[:, touched] = math.nan
    sv = torch.sqrt(evals.clamp_min(0)).flip(0)
    return modes, sv, cov
