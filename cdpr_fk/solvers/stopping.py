"""Per-instance stopping rule of the Levenberg–Marquardt solver (MNT 2004, eq. 3.2 and §3.2)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..core.results import Status
from ..model.checks import is_positive_number

__all__ = ["StoppingRule"]


@dataclass(frozen=True)
class StoppingRule:
    """When one instance of the batch is done, and why (its :class:`Status`).

    Tests (Madsen, Nielsen & Tingleff 2004, eq. 3.2), in this order of precedence:

    1. ``L_hat <= residual_tol`` → ``RESIDUAL_TOLERANCE`` (``L_hat = |rho|^2``, eq. 10).
    2. An *accepted* step with ``|h| <= step_tol (|y| + step_tol)`` (eq. 3.2b; MATLAB's
       ``StepTolerance``, Table 1's ``tol``) → ``STEP_TOLERANCE``; tested only on accepted
       steps (a rejected trial says nothing about convergence).
    3. ``|J^T rho|_inf <= gradient_tol`` (eq. 3.2a) → ``GRADIENT_TOLERANCE``.
    4. An accepted step that lowers ``L_hat`` by less than ``loss_rtol`` of itself while
       ``L_hat > unreachable_loss`` (MINPACK's ``ftol`` test) → ``UNREACHABLE``: the loss has
       levelled off at a value that does not fit (e.g. lengths no pose of a rigid-cable robot
       can reach, where the minimiser runs off to infinite tensions and never becomes
       stationary).
    5. Damping at its upper bound (no decrease possible) → ``STALLED``.
    6. ``max_iters`` trial steps → ``MAX_ITERATIONS``; ``time_limit_s`` seconds of wall time
       for the solve (optional) → ``TIME_LIMIT``, for the rows still running.

    A stop by 2, 3 or 5 at a point whose loss is still above ``unreachable_loss`` is a stationary
    point that does not fit the measurements: ``LOCAL_MINIMUM`` (not converged; the lengths may
    well be reachable from another start, the path loop retries from the cold start) for 2 and
    3, ``STALLED`` for 5; below it, 5 counts as ``STEP_TOLERANCE`` (no step can reduce a loss
    that is at roundoff). A non-finite residual or Jacobian at the start is ``NOT_FINITE``.

    Default semantics: both defaults stop at roundoff. Newton convergence is quadratic, so after
    an accepted step ``|h| <= tol (|y| + tol)`` the point is ``O(|h|^2)`` from the solution, and
    ``L_hat <= 1e-24`` (``|rho| <= 1e-12``) is about one iteration short of the float64 floor.

    Args:
        step_tol: relative accepted-step tolerance (Table 1: 1e-10).
        residual_tol: absolute tolerance on ``L_hat`` (dimensionless).
        gradient_tol: absolute tolerance on ``|J^T rho|_inf``.
        time_limit_s: optional wall-time limit of one solve [s] (``None``: none).
        max_iters: cap on trial steps per solve. The default, 2000, is far above what a
            well-posed problem needs (a few warm-started, tens cold) and bounds the work of an
            ill-posed one; Table 1's 2e5 is what ``experiment=paper`` sets.
        loss_rtol: relative decrease of ``L_hat`` below which a loss that does not fit is
            declared ``UNREACHABLE``.
        unreachable_loss: ``L_hat`` above which a stationary point is a ``LOCAL_MINIMUM`` and a
            plateau ``UNREACHABLE``
            (1e-8 ↔ length residuals of ~1e-4 r); ``inf`` for an over-determined objective
            (more sensors than unknowns: the minimum is not zero, every stationary point is
            an answer).
    """

    step_tol: float = 1e-10
    residual_tol: float = 1e-24
    gradient_tol: float = 1e-14
    max_iters: int = 2000
    time_limit_s: float | None = None
    unreachable_loss: float = 1e-8
    loss_rtol: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("step_tol", "residual_tol", "gradient_tol", "unreachable_loss", "loss_rtol"):
            v = getattr(self, name)
            inf_ok = name == "unreachable_loss" and v == math.inf
            if not isinstance(v, (int, float)) or not (math.isfinite(v) or inf_ok) or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        t = self.time_limit_s
        if t is not None and not is_positive_number(t):
            raise ValueError(f"time_limit_s must be null or a finite number > 0 [s], got {t!r}")
        if int(self.max_iters) != self.max_iters or self.max_iters < 1:
            raise ValueError(f"max_iters must be an integer >= 1, got {self.max_iters!r}")

    def kernel_numbers(self) -> dict[str, float]:
        """The tolerances and cap the tests read (not ``time_limit_s``, checked between kernel
        calls), by field name: a compiled kernel's inputs (:mod:`cdpr_fk.solvers.kernels`)."""
        names = ("step_tol", "residual_tol", "gradient_tol", "max_iters")
        return {k: float(getattr(self, k)) for k in (*names, "unreachable_loss", "loss_rtol")}

    def initial(self, loss: torch.Tensor, grad_inf: torch.Tensor, finite: torch.Tensor):
        """Status codes ``(B,)`` at the starting point (0 = keep going)."""
        return self._classify(loss, grad_inf, finite, None, None, None)

    def check(self, loss, grad_inf, step_stop, plateau, stall):
        """Status codes ``(B,)`` after one trial step (0 = keep going).

        Args:
            loss: ``(B,)`` ``L_hat`` of the current iterate; grad_inf: ``(B,)`` ``|J^T rho|_inf``.
            step_stop: ``(B,)`` bool, the step was accepted and passed the step test.
            plateau: ``(B,)`` bool, the step was accepted and lowered the loss by at most
                ``loss_rtol`` of it.
            stall: ``(B,)`` bool, the damping reached its upper bound.
        """
        return self._classify(loss, grad_inf, None, step_stop, plateau, stall)

    def cap(self, status: torch.Tensor, iteration) -> torch.Tensor:
        """``MAX_ITERATIONS`` for the rows still running after ``iteration`` trial steps (an
        ``int``, or a tensor that broadcasts with ``status``, as inside a compiled kernel)."""
        if isinstance(iteration, int):
            if iteration < self.max_iters:
                return status
            return torch.where(status == 0, int(Status.MAX_ITERATIONS), status)
        over = (status == 0) & (iteration >= self.max_iters)
        return torch.where(over, int(Status.MAX_ITERATIONS), status)

    def decide(self, loss, grad_inf, finite, step_stop, plateau, stall):
        """The status codes of :meth:`initial` (``step_stop = plateau = stall = None``) or
        :meth:`check` (``finite = None``) computed element-wise, without the decision table's
        lookup (the same codes: the table is made of this rule): the fused batch kernel's
        form (:mod:`~cdpr_fk.solvers.lm_fused`, one loop over its batch, no gather)."""
        unfit, grad_small = loss > self.unreachable_loss, grad_inf <= self.gradient_tol
        resid = loss <= self.residual_tol
        return self._decide(unfit, grad_small, resid, finite, step_stop, plateau, stall)

    def _classify(self, loss, grad_inf, finite, step_stop, plateau, stall):
        # The decision depends on booleans only: it is looked up in the table of all their
        # combinations, built once from _decide (the precedence above), in a few kernels.
        given = {"finite": finite, "step_stop": step_stop, "plateau": plateau, "stall": stall}
        names = tuple(name for name, value in given.items() if value is not None)
        bits = [loss > self.unreachable_loss, grad_inf <= self.gradient_tol]
        bits += [loss <= self.residual_tol] + [given[name] for name in names]
        weights, table = decision_table(names, loss.device)
        return table[(torch.stack(bits, -1) * weights).sum(-1)]

    @staticmethod
    def _decide(unfit, grad_small, resid, finite, step_stop, plateau, stall):
        # A stationary point (small step or gradient) that does not fit is a LOCAL_MINIMUM.
        stationary = torch.where(unfit, int(Status.LOCAL_MINIMUM), int(Status.GRADIENT_TOLERANCE))
        status = torch.where(grad_small, stationary, 0)
        if stall is not None:
            stalled = torch.where(unfit, int(Status.STALLED), int(Status.STEP_TOLERANCE))
            status = torch.where(stall & (status == 0), stalled, status)
        if plateau is not None:
            status = torch.where(plateau & unfit & (status == 0), int(Status.UNREACHABLE), status)
        if step_stop is not None:
            stationary = torch.where(unfit, int(Status.LOCAL_MINIMUM), int(Status.STEP_TOLERANCE))
            status = torch.where(step_stop, stationary, status)
        status = torch.where(resid, int(Status.RESIDUAL_TOLERANCE), status)
        if finite is not None:
            status = torch.where(finite, status, int(Status.NOT_FINITE))
        return status


_TABLES: dict = {}


def decision_table(names: tuple[str, ...], device) -> tuple[torch.Tensor, torch.Tensor]:
    """``(weights, table)``: the status of every combination of ``(unfit, grad_small, resid,
    *names)`` (bit weights ``2**j``), from :meth:`StoppingRule._decide`."""
    key = (names, device)
    if key not in _TABLES:
        n_bits = 3 + len(names)
        combos = torch.cartesian_prod(*[torch.tensor([False, True])] * n_bits).reshape(-1, n_bits)
        bit = {name: combos[:, 3 + j] for j, name in enumerate(names)}
        table = StoppingRule._decide(
            combos[:, 0],
            combos[:, 1],
            combos[:, 2],
            bit.get("finite"),
            bit.get("step_stop"),
            bit.get("plateau"),
            bit.get("stall"),
        )
        weights = 2 ** torch.arange(n_bits - 1, -1, -1)  # cartesian_prod: first bit is slowest
        _TABLES[key] = (weights.to(device), table.to(device))
    return _TABLES[key]
