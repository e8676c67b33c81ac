"""Callback protocol of the path loop (:class:`cdpr_fk.loops.PathTracker`), for every solver.

Hooks fire in a fixed order (Lightning-style)::

    on_fit_start
      on_waypoint_start(k) -> on_step_end(k, step, loss)* -> on_waypoint_end(k, record)   (k = 0..N-1)
    on_fit_end

A solver may report warm-up steps (UFKNN at waypoint 0) with ``index = -1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["Callback", "WaypointRecord", "CallbackList"]


@dataclass
class WaypointRecord:
    """What a loop produced for one waypoint.

    Attributes:
        solver: solver name.
        index: waypoint index ``k``.
        pose: ``(6,)`` [m, rad]; tensions: ``(m,)`` [N].
        loss: ``L_hat`` (eq. 10); iterations: steps used; converged: bool; status: Status code.
        time_s: wall time of the solve (and of a retry from the cold start) [s].
        check_time_s: wall time of the loop's trust test of the answer (slack, over-tension,
            stability) [s], not in ``time_s``; ``None`` when the loop runs none.
    """

    solver: str
    index: int
    pose: torch.Tensor
    tensions: torch.Tensor
    loss: float
    iterations: int
    converged: bool
    status: int
    time_s: float
    check_time_s: float | None = None


class Callback:
    """Base class: override the hooks you need. ``loop`` is the object running the path."""

    def on_fit_start(self, loop, solver: str, num_waypoints: int) -> None:
        pass

    def on_waypoint_start(self, loop, solver: str, index: int) -> None:
        pass

    def on_step_end(self, loop, solver: str, index: int, step: int, loss: float) -> None:
        pass

    def on_waypoint_end(self, loop, record: WaypointRecord) -> None:
        pass

    def on_fit_end(self, loop, result) -> None:
        pass


class CallbackList(Callback):
    """Calls a sequence of callbacks in order."""

    def __init__(self, callbacks=()):
        self.callbacks = list(callbacks)

    def on_fit_start(self, loop, solver, num_waypoints):
        for cb in self.callbacks:
            cb.on_fit_start(loop, solver, num_waypoints)

    def on_waypoint_start(self, loop, solver, index):
        for cb in self.callbacks:
            cb.on_waypoint_start(loop, solver, index)

    def on_step_end(self, loop, solver, index, step, loss):
        for cb in self.callbacks:
            cb.on_step_end(loop, solver, index, step, loss)

    def on_waypoint_end(self, loop, record):
        for cb in self.callbacks:
            cb.on_waypoint_end(loop, record)

    def on_fit_end(self, loop, result):
        for cb in self.callbacks:
            cb.on_fit_end(loop, result)
