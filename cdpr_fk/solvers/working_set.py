"""The working set of a fused batch kernel: slots refilled as problems finish.

A fused kernel (:mod:`~cdpr_fk.solvers.lm_fused`, :mod:`~cdpr_fk.solvers.igsp_fused`) steps
every slot of a fixed-size working set per call. Its driver keeps the set full: after each call
the problems that finished are written out and their slots take the next problems, and once
every problem has started the running ones move to a smaller working set. This class holds
what is the same for every such driver: the problem of each slot (``rows``, ``-1``: empty),
which slots were just filled (``fresh``), how many problems have started (``admitted``, of
``lo .. hi``), and the per-slot state tensors named by :attr:`WorkingSet.SLOT_STATE`
(batch-last: the last axis is the slot; ``None`` for a state a driver does not have).
"""

from __future__ import annotations

import torch

__all__ = ["WorkingSet"]


class WorkingSet:
    """The slots of a fused kernel's working set (module docstring); a driver's subclass names
    its per-slot state tensors in :attr:`SLOT_STATE` and fills them in its own ``refill``."""

    SLOT_STATE: tuple[str, ...] = ()
    """The attribute names of the per-slot state (tensors whose last axis is the slot)."""

    def _start_slots(self, s: int, lo: int, hi: int, device) -> None:
        """``s`` empty slots, none fresh, problems ``lo .. hi - 1`` still to start."""
        self.rows = torch.full((s,), -1, dtype=torch.int64, device=device)
        self.fresh = torch.zeros(s, dtype=torch.bool, device=device)
        self.admitted, self.hi = lo, hi

    def admit(self, slots: torch.Tensor) -> tuple[slice, torch.Tensor] | None:
        """The next problems into ``slots`` (as many as are left): ``(their block of problem
        indices, the slots that took them)``, those slots fresh and no other; ``None`` when no
        problem is left (then no slot is fresh)."""
        self.fresh.zero_()
        k = min(slots.numel(), self.hi - self.admitted)
        if not k:
            return None
        block = slice(self.admitted, self.admitted + k)
        slots, self.admitted = slots[:k], block.stop
        self.fresh[slots] = True
        self.rows[slots] = torch.arange(block.start, block.stop, device=slots.device)
        return block, slots

    def finish(self, done: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The occupied slots among ``done`` (bool by slot) and their problems, ``(slots,
        rows)``; those slots are empty after."""
        idx = (done & (self.rows >= 0)).nonzero()[:, 0]
        rows = self.rows[idx]
        self.rows[idx] = -1
        return idx, rows

    def live(self) -> int:
        """The number of problems running."""
        return int((self.rows >= 0).sum())

    def compact(self, s: int) -> None:
        """The running problems into ``s`` slots (at least as many), in place, none fresh; the
        empty slots hold a copy of the first running one (a real problem: no spurious
        non-finite numbers in them)."""
        keep = (self.rows >= 0).nonzero()[:, 0]
        pad = torch.cat([keep, keep[:1].expand(s - keep.numel())])
        for name in self.SLOT_STATE:
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, value[..., pad].contiguous())
        self.fresh = torch.zeros(s, dtype=torch.bool, device=keep.device)
        self.rows = torch.cat([self.rows[keep], self.rows.new_full((s - keep.numel(),), -1)])
