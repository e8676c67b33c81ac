"""Damping strategies of the Levenberg–Marquardt solver (small objects, one per strategy).

A strategy owns what is added to the Gauss–Newton matrix ``J^T J`` (Marquardt's scaling
``lambda diag(J^T J)``) and how the per-instance damping ``lambda`` moves after each trial step.
Reference: K. Madsen, H. B. Nielsen, O. Tingleff, *Methods for Non-Linear Least Squares
Problems*, 2nd ed., IMM DTU, 2004 (below "MNT 2004").
"""

from __future__ import annotations

import math

import torch

from ..model.linalg import reduce_rows

__all__ = ["DampingStrategy", "NielsenDamping", "FactorDamping"]

# Bounds of lambda (dimensionless: it multiplies diag(J^T J)). Above LAMBDA_MAX a step is
# ~1e-16 of the Gauss-Newton step, i.e. no step at all: the solver calls that a stall.
LAMBDA_MIN = 1e-15
LAMBDA_MAX = 1e16
# diag(J^T J) entries below this fraction of the largest one are lifted to it, so that a
# column the residual barely depends on still gets damped (Marquardt scaling, MNT 2004 §3.2).
DIAG_FLOOR = 1e-12


def _check_lambda(name: str, value: float) -> float:
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if not LAMBDA_MIN <= value <= LAMBDA_MAX:
        raise ValueError(f"{name} must lie in [{LAMBDA_MIN:g}, {LAMBDA_MAX:g}], got {value!r}")
    return float(value)


class DampingStrategy:
    """Interface: initial damping, the scaling matrix and the update after a trial step.

    Args:
        initial: ``lambda_0`` for warm starts (the previous waypoint's solution).
        cold_initial: ``lambda_0`` for cold starts (no initial pose given).
    """

    def __init__(self, initial: float = 1e-8, cold_initial: float = 1e-3) -> None:
        self.initial = _check_lambda("initial", initial)
        self.cold_initial = _check_lambda("cold_initial", cold_initial)

    def start(self, batch: int, warm: bool, dtype: torch.dtype, device) -> tuple:
        """Initial ``(lambda, state)`` for ``batch`` instances; each is a ``(batch,)`` tensor."""
        lam0 = self.initial if warm else self.cold_initial
        lam = torch.full((batch,), lam0, dtype=dtype, device=device)
        return lam, torch.full((batch,), 2.0, dtype=dtype, device=device)

    @staticmethod
    def scaling(jtj: torch.Tensor) -> torch.Tensor:
        """Marquardt's scaling ``D = diag(J^T J)`` (..., n), floored (MNT 2004 §3.2, eq. 3.14).

        The damped system is ``(J^T J + lambda diag(D)) h = -J^T rho``, which makes the step
        invariant to the units of the unknowns (m, rad, N).
        """
        return DampingStrategy.diagonal_scaling(jtj.diagonal(dim1=-2, dim2=-1))

    @staticmethod
    def diagonal_scaling(diag: torch.Tensor, dim: int = -1) -> torch.Tensor:
        """:meth:`scaling` from the diagonal of ``J^T J`` (its entries along ``dim``: ``-1``
        for ``(..., n)``, ``0`` for the batch-last ``(n, B)``)."""
        return torch.maximum(diag, DIAG_FLOOR * diag.amax(dim, keepdim=True))

    @staticmethod
    def diagonal_scaling_rows(diag: list) -> list:
        """:meth:`diagonal_scaling` of the diagonal given as ``n`` rows ``(B,)`` (the fused
        batch kernel's layout: no tensor of more than one row)."""
        floor = DIAG_FLOOR * reduce_rows(torch.maximum, diag)
        return [torch.maximum(d, floor) for d in diag]

    def update(self, lam, state, accepted, gain):
        """New ``(lambda, state)`` after a trial step; ``gain`` is the gain ratio (MNT eq. 2.18)."""
        raise NotImplementedError

    def kernel_numbers(self) -> dict[str, float]:
        """The constants :meth:`update` reads, by attribute name: a compiled kernel's inputs
        (:mod:`cdpr_fk.solvers.kernels`), so that another value reuses the kernel."""
        return {}

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(initial={self.initial:g}, cold_initial={self.cold_initial:g})"
        )


class NielsenDamping(DampingStrategy):
    """Nielsen's damping update (MNT 2004, eq. 2.21 and Algorithm 3.16).

    Accepted step (gain ratio ``g > 0``): ``lambda *= max(1/3, 1 - (2 g - 1)^3)``, ``nu = 2``.
    Rejected step: ``lambda *= nu``, ``nu *= 2``. ``lambda`` is kept in
    ``[LAMBDA_MIN, LAMBDA_MAX]``. Warm starts want a small ``lambda_0`` (1e-8: then the
    solver takes Gauss–Newton steps from the first iteration), cold starts ≈1e-3.
    """

    def update(self, lam, nu, accepted, gain):
        # MNT 2004 eq. 2.21 (Nielsen 1999): smooth decrease on success, doubling growth on failure.
        shrink = torch.clamp(1.0 - (2.0 * gain - 1.0) ** 3, min=1.0 / 3.0)
        lam_new = torch.where(accepted, lam * shrink, lam * nu)
        nu_new = torch.where(accepted, 2.0, 2.0 * nu)
        return lam_new.clamp(LAMBDA_MIN, LAMBDA_MAX), nu_new


class FactorDamping(DampingStrategy):
    """Marquardt's original rule: ``lambda /= down`` on an accepted step, ``*= up`` otherwise.

    Kept for comparison (``lsqnonlin``-style ×10/÷10); :class:`NielsenDamping` is the default.
    """

    def __init__(
        self,
        initial: float = 1e-8,
        cold_initial: float = 1e-3,
        up: float = 10.0,
        down: float = 10.0,
    ) -> None:
        super().__init__(initial, cold_initial)
        for name, v in (("up", up), ("down", down)):
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 1:
                raise ValueError(f"{name} must be a finite number > 1, got {v!r}")
        self.up, self.down = float(up), float(down)

    def kernel_numbers(self) -> dict[str, float]:
        return {"up": self.up, "down": self.down}

    def update(self, lam, state, accepted, gain):
        lam_new = torch.where(accepted, lam / self.down, lam * self.up)
        return lam_new.clamp(LAMBDA_MIN, LAMBDA_MAX), state
