"""Typed results shared by every FK solver (LM, UFKNN): per-instance status, never a bare tuple."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from enum import IntEnum

import torch

__all__ = ["Status", "FKResult", "PathResult"]


class Status(IntEnum):
    """Why a solver stopped on one instance (stored per instance as an int tensor)."""

    RUNNING = 0
    RESIDUAL_TOLERANCE = 1  # |rho|^2 below tol
    STEP_TOLERANCE = 2  # accepted step below tol (relative)
    GRADIENT_TOLERANCE = 3  # |J^T rho|_inf below tol
    THRESHOLD = 4  # UFKNN: L_hat <= threshold (Algorithm 1)
    MAX_ITERATIONS = 5  # iteration / step cap reached above tolerance
    STALLED = 6  # no decrease possible (damping at its bound) above tolerance
    NOT_FINITE = 7  # residual or Jacobian became NaN / inf
    UNREACHABLE = 8  # the loss levels off far from zero: lengths no pose can reach
    LOCAL_MINIMUM = 9  # a stationary point whose loss does not fit (another start may)
    TIME_LIMIT = 10  # the wall-time limit of the solve ran out above tolerance

    @property
    def converged(self) -> bool:
        return self in _CONVERGED


_CONVERGED = {
    Status.RESIDUAL_TOLERANCE,
    Status.STEP_TOLERANCE,
    Status.GRADIENT_TOLERANCE,
    Status.THRESHOLD,
}


@dataclass
class FKResult:
    """Forward-kinematics answer for ``B`` instances (or one, unbatched).

    Attributes:
        pose: ``(B, 6)`` ``(x, y, z, phi, theta, psi)`` [m, rad].
        tensions: ``(B, m)`` [N].
        loss: ``(B,)`` homogenized objective ``L_hat`` (eq. 10) at the answer.
        iterations: ``(B,)`` iterations (LM) or optimizer steps (UFKNN) used.
        converged: ``(B,)`` bool.
        status: ``(B,)`` int codes of :class:`Status`.
        slack: ``(B,)`` bool, any tension below the lower bound (``None`` if not evaluated).
        over_tension: ``(B,)`` bool, any tension above the upper bound.
        stable: ``(B,)`` bool, strict local minimum of the potential energy.
        cable_forces: sagging cables only (:class:`~cdpr_fk.model.SaggingCable`): ``(B, m, 2)``
            the force ``(H, V)`` [N] each cable exerts on the platform (``H`` horizontal toward
            its exit, ``V`` up); ``tensions`` is then the tension at the platform end
            ``|(H, V)|``. ``None`` for straight cables.
        exit_tensions: sagging cables only: ``(B, m)`` tension at the exit [N] (what a load
            cell at the exit reads), ``None`` otherwise.
    """

    pose: torch.Tensor
    tensions: torch.Tensor
    loss: torch.Tensor
    iterations: torch.Tensor
    converged: torch.Tensor
    status: torch.Tensor
    slack: torch.Tensor | None = None
    over_tension: torch.Tensor | None = None
    stable: torch.Tensor | None = None
    cable_forces: torch.Tensor | None = None
    exit_tensions: torch.Tensor | None = None

    @property
    def status_names(self) -> list[str]:
        """The status of each instance as :class:`Status` names (flattened)."""
        return [Status(int(v)).name for v in self.status.reshape(-1)]

    def __getitem__(self, index) -> FKResult:
        """The result of a subset of instances (index along the batch dimension)."""
        values = {}
        for f in fields(self):
            v = getattr(self, f.name)
            values[f.name] = None if v is None else v[index]
        return FKResult(**values)


@dataclass
class PathResult:
    """A path tracked waypoint by waypoint (the paper's protocol, §6).

    Attributes:
        solver: solver name (``"lm"``, ``"ufknn"``).
        result: :class:`FKResult` with batch dimension ``N`` (one row per waypoint).
        time_s: ``(N,)`` wall time of each waypoint's solve [s].
        warmup_time_s: time spent fitting the first waypoint before tracking [s].
        warmup_steps: steps / iterations of that fit.
        extra: free-form per-solver information (e.g. loss histories).
        check_time_s: ``(N,)`` wall time of the path loop's trust test of each answer [s]
            (not in ``time_s``), or ``None`` where the loop ran none.
    """

    solver: str
    result: FKResult
    time_s: torch.Tensor
    warmup_time_s: float = 0.0
    warmup_steps: int = 0
    extra: dict = field(default_factory=dict)
    check_time_s: torch.Tensor | None = None

    def __len__(self) -> int:
        return int(self.time_s.shape[0])
