"""The protocols that connect the layers: a waypoint solver and a path tracker.

A *waypoint solver* (the LM, UFKNN) solves one waypoint of a path at a time; the one path loop
(:class:`cdpr_fk.loops.PathTracker`) drives it: warm start from the last good waypoint, restore
on failure, callbacks, timing and the :class:`~cdpr_fk.core.results.PathResult`. Per path::

    solver.start_path(lengths, wrenches, init_pose, init_tensions[, sensors=readings])
    for k in range(N):
        result = solver.solve_waypoint(k, on_step)      # unbatched FKResult
        solver.commit() if result converged else solver.rollback()
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import torch

from .results import FKResult, PathResult

__all__ = ["StepCallback", "Tracker", "WaypointSolver"]

StepCallback = Callable[..., None]
"""``on_step(step, loss, index=None)``: one optimisation step done (``index=-1``: warm-up)."""


@runtime_checkable
class WaypointSolver(Protocol):
    """What the path loop needs of a solver."""

    name: str

    def start_path(
        self,
        lengths: torch.Tensor,
        wrenches: torch.Tensor | None,
        init_pose: torch.Tensor | None,
        init_tensions: torch.Tensor | None,
    ) -> None:
        """Prepare a path: ``lengths`` ``(N, m)`` [m], ``wrenches`` ``(N, 6)`` [N, N·m] or
        ``None`` (gravity), the first guess ``init_pose`` ``(6,)`` / ``init_tensions`` ``(m,)``
        or ``None`` (the solver's cold start). A solver of a multi-sensor objective also takes
        ``sensors=``: the other sensors' readings by name, each ``(N, k)`` (it is passed only
        when there are some)."""
        ...

    def solve_waypoint(self, index: int, on_step: StepCallback) -> FKResult:
        """Solve waypoint ``index`` from the current state; an unbatched, unflagged result."""
        ...

    def commit(self) -> None:
        """The last waypoint is trustworthy: the next one starts from it."""
        ...

    def rollback(self) -> None:
        """The last waypoint failed: the next one starts from the last committed state."""
        ...


class Tracker(Protocol):
    """Anything that tracks a whole path (e.g. :class:`cdpr_fk.loops.PathTracker`)."""

    def track(
        self,
        lengths,
        wrenches=None,
        init_pose=None,
        init_tensions=None,
        callbacks: Sequence = (),
    ) -> PathResult: ...
