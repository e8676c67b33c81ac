"""Identifiability: what the calibration data can and cannot decide of the parameters ``theta``.

At the solution of the joint problem (:mod:`cdpr_fk.calibration.solve`), without damping and
without the prior, the Schur complement ``S`` is the information on ``theta`` with the poses
projected out. In the parameters' scales (:data:`~cdpr_fk.calibration.parameters.WEAK_STD`) its
eigenvectors are the combinations the data determines (:class:`Mode`), each with the deviation
``s / sqrt(lambda)`` (``s^2`` the residual variance): zero eigenvalues are unobservable
combinations (refused unless a prior decides them), deviations above the scale are weak ones (a
warning: their formal deviation understates how little the data says).

**Correlated samples.** ``s / sqrt(lambda)`` holds for independent samples. Consecutive samples
of a recording are not: along a slow path the residuals are a smooth function of the pose
(systematic model error), and 1 280 samples of one path carry about the information of its
dozen distinct poses. Linearised at the solution, the estimate along a mode ``v`` is
``lambda^-1 sum_k c_k`` with ``c_k = v^T D z_k`` the sample's reduced score (``z_k = A_k^T rho_k
- W_k^T U_k^-1 J_k^T rho_k``, ``D`` the scales), and ``Var(sum_k c_k) = tau K Var(c)`` with
``tau = 1 + 2 sum_l rho_l`` the integrated autocorrelation time of the series ``c_k`` (samples in
the data's row order, a recording's time order). Each mode's deviation is therefore
``sqrt(tau s^2 / lambda)``, i.e. inflated by ``sqrt(K / K_eff)`` with the effective sample size
``K_eff = K / tau``, and its verdict (observable / weak) is taken on that deviation.
``tau`` sums the initial run of autocorrelations above Bartlett's band
(:func:`autocorrelation_time`): unlike a fixed-bandwidth (Newey–West) window it follows a
correlation of any length, it needs no time column, and samples whose correlation is
indistinguishable from chance (such as a few distinct static poses) keep ``tau = 1``;
``tau >= 1`` always: a correlation can only inflate a deviation, never shrink it. On IRMA4U's
1 280-sample recording ``tau`` is 110–270 (5–12 effective samples: about its 8 rests), and its
deviations match those of its 8 static poses. A sandwich (HAC) covariance would be the
full-matrix version, but it is singular with fewer samples than parameters (8 static poses, 8
offsets), so the correction stays per mode. What no correlation estimate sees: a model error
common to every sample (it shifts the estimate without any trace in the residuals' order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..model.rotation import rotation_and_derivatives
from .normal import _normal

__all__ = ["Mode", "autocorrelation_time", "identifiability"]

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
        correlation_time: ``tau >= 1``, the integrated autocorrelation time of the samples'
            contributions to it (module docstring): ``std`` includes the factor ``sqrt(tau)``;
            the effective number of samples is ``K / tau``.
        position_motion, orientation_motion: how far the poses move per unit of the
            combination (the poses re-solved with it: ``-U_k^-1 W_k``), RMS over the samples of
            the position shift's norm [m] and of the rotation angle [rad]; ``std`` times these
            is the pose's deviation along the mode.
    """

    vector: torch.Tensor
    eigenvalue: float
    std: float
    kind: str
    words: str
    correlation_time: float = 1.0
    position_motion: float = 0.0
    orientation_motion: float = 0.0


def autocorrelation_time(x: torch.Tensor) -> torch.Tensor:
    """The integrated autocorrelation time ``tau = 1 + 2 sum_{l=1}^{L} rho_l`` of each column of
    ``x``, summed over the initial run of lags whose sample autocorrelation ``rho_l`` (FFT, the
    mean removed) exceeds ``2 / sqrt(K)``: Bartlett's band, two standard errors of ``rho_l``
    for independent samples (M. S. Bartlett, J. R. Stat. Soc. Suppl. 8 (1946)). Independence
    is the null: a correlation indistinguishable from chance does not inflate a deviation, so
    a few distinct static poses keep ``tau = 1`` (unless neighbouring rows are clearly alike),
    while the consecutive samples of a slow recording (autocorrelations near 1 for tens of
    lags) get ``tau`` in the hundreds. Like Geyer's initial positive sequence it stops where the correlation is spent,
    and it needs no bandwidth. ``K / tau`` is the effective number of independent samples.

    Args:
        x: ``(K, c)`` ``c`` series of ``K`` samples each, in order (any unit).

    Returns:
        ``(c,)`` ``tau`` in ``[1, K]`` (1 for a constant series or ``K < 3``).
    """
    k, c = x.shape
    if k < 3:
        return torch.ones(c, dtype=x.dtype, device=x.device)
    x = x - x.mean(0)
    n = 1 << (2 * k - 1).bit_length()  # zero padding: the linear, not circular, correlation
    spectrum = torch.fft.rfft(x, n=n, dim=0)
    acov = torch.fft.irfft(spectrum * spectrum.conj(), n=n, dim=0)[:k]
    var = acov[0]
    rho = acov[1:] / torch.where(var > 0, var, torch.ones_like(var))
    significant = torch.cumprod((rho > 2.0 / math.sqrt(k)).to(x.dtype), 0)
    tau = 1.0 + 2.0 * (rho * significant).sum(0)
    return torch.where(var > 0, tau.clamp(1.0, float(k)), torch.ones_like(tau))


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


def _rotation_angles(angles: torch.Tensor, d_angles: torch.Tensor) -> torch.Tensor:
    """``(K,)`` first-order rotation angle [rad] of the change ``d_angles`` (K, 3) of the
    poses' angles ``angles`` (K, 3): ``|vee(R^T dR)|``."""
    rd = rotation_and_derivatives(angles)  # (K, 4, 3, 3)
    d_rot = (rd[:, 1:] * d_angles[:, :, None, None]).sum(1)
    w = rd[:, 0].transpose(-1, -2) @ d_rot
    return torch.stack([w[:, 2, 1], w[:, 0, 2], w[:, 1, 0]], -1).norm(dim=-1)


def identifiability(objective, layout, y, lengths, raw, loss: float, dof: int, theta=None):
    """The modes of the parameters with the poses projected out (module docstring).

    Args:
        objective, layout: the stacked problem's objective and :class:`ParameterLayout`.
        y: ``(K, 6 + m)`` poses and tensions, the samples in the data's row order (the order
            their correlation is measured in).
        lengths, raw: ``(K, m)`` raw lengths [m] and the raw sensor readings.
        loss, dof: the data's loss and the degrees of freedom (residual variance ``loss / dof``).
        theta: ``(p,)`` the parameters (default 0).

    Returns:
        ``(modes, singular_values, cov)``: :class:`Mode` list (in the order of the
        eigenvalues, smallest first), the singular values of the scaled reduced Jacobian
        (largest first) and the covariance of ``theta`` ``(p, p)`` [SI] (pseudo-inverse over the
        observable modes, each with its correlation time; ``nan`` rows for parameters touching
        an unobservable one).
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
    # each sample's reduced score, projected on the modes: its series' correlation time
    score = blocks["gt_k"] - (uw.transpose(-1, -2) @ blocks["g"][..., None])[..., 0]
    taus = autocorrelation_time((score * scale) @ evecs).tolist()
    modes, cov_n = [], torch.zeros_like(sn)
    for j in range(len(evals)):
        e, vec, tau = float(evals[j]), evecs[:, j], taus[j]
        vec = vec * (1.0 if float(vec[vec.abs().argmax()]) > 0 else -1.0)
        if e <= UNOBSERVABLE * top:
            kind, std = "unobservable", math.inf
        else:
            std = math.sqrt(tau * sigma2 / e)
            kind = "weak" if std > 1.0 else "observable"
            cov_n = cov_n + torch.outer(vec, vec) * (tau * sigma2 / e)
        # pose shift per unit of the mode: RMS over the samples, with the sign of the mean
        shift = -(uw @ (vec * scale))[:, :6]
        motion = torch.sqrt((shift * shift).mean(0)) * torch.where(shift.mean(0) < 0, -1.0, 1.0)
        position = float(torch.sqrt((shift[:, :3] ** 2).sum(-1).mean()))
        turn = _rotation_angles(y[:, 3:6], shift[:, 3:6])
        orientation = float(torch.sqrt((turn * turn).mean()))
        words = _words(layout, vec, motion)
        modes.append(Mode(vec, e, std, kind, words, tau, position, orientation))
    cov = scale[:, None] * cov_n * scale[None, :]
    for mode in modes:
        if mode.kind == "unobservable":
            touched = mode.vector.abs() >= 1e-6
            cov[touched, :] = math.nan
            cov[:, touched] = math.nan
    sv = torch.sqrt(evals.clamp_min(0)).flip(0)
    return modes, sv, cov
