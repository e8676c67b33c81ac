"""A callback that never loses a solved waypoint: rows written as they are solved, flushed.

:class:`WaypointWriter` appends one CSV row per finished waypoint (solver, waypoint, solve
time, trust-test time, iterations, loss, converged, status, pose, tensions) to a file and keeps the records, so that a
run interrupted in the middle of a path (Ctrl-C, SIGTERM, a crash in a later solver) can still
report every waypoint that finished (:meth:`WaypointWriter.path_result`).
"""

from __future__ import annotations

import csv
from pathlib import Path

import torch

from ..core.callbacks import Callback, WaypointRecord
from ..core.results import FKResult, PathResult

__all__ = ["WaypointWriter"]

_POSE = ("x", "y", "z", "phi", "theta", "psi")


class WaypointWriter(Callback):
    """Write each finished waypoint to ``path`` at once (one flushed CSV row) and keep it.

    Args:
        path: the CSV file (created or truncated at the first waypoint; then one row each).

    Attributes:
        records: solver name → its :class:`~cdpr_fk.core.WaypointRecord` objects, in order.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.records: dict[str, list[WaypointRecord]] = {}
        self._file = None
        self._writer = None

    def on_waypoint_end(self, loop, record: WaypointRecord) -> None:
        self.records.setdefault(record.solver, []).append(record)
        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = self.path.open("w", newline="")
            self._writer = csv.writer(self._file)
            m = int(record.tensions.shape[-1])
            head = ["solver", "waypoint", "time_s", "check_time_s", "iterations", "loss"]
            head += ["converged", "status"]
            self._writer.writerow([*head, *_POSE, *(f"t_{i + 1}" for i in range(m))])
        values = [*record.pose.tolist(), *record.tensions.tolist()]
        self._writer.writerow(
            [record.solver, record.index, record.time_s, record.check_time_s]
            + [record.iterations, record.loss]
            + [record.converged, record.status, *values]
        )
        self._file.flush()

    def path_result(self, solver: str) -> PathResult | None:
        """The finished waypoints of ``solver`` as a (raw) :class:`~cdpr_fk.PathResult`."""
        rows = self.records.get(solver)
        if not rows:
            return None
        dev = rows[0].pose.device
        result = FKResult(
            pose=torch.stack([r.pose for r in rows]),
            tensions=torch.stack([r.tensions for r in rows]),
            loss=torch.tensor([r.loss for r in rows], dtype=rows[0].pose.dtype, device=dev),
            iterations=torch.tensor([r.iterations for r in rows], device=dev),
            converged=torch.tensor([r.converged for r in rows], device=dev),
            status=torch.tensor([r.status for r in rows], device=dev),
        )
        times = torch.tensor([r.time_s for r in rows], dtype=torch.float64)
        return PathResult(
            solver=solver,
            result=result,
            time_s=times,
            warmup_time_s=float(times[0]),
            warmup_steps=rows[0].iterations,
            check_time_s=None  # no trust test ran (as PathTracker says it)
            if all(r.check_time_s is None for r in rows)
            else torch.tensor([r.check_time_s or 0.0 for r in rows], dtype=torch.float64),
        )

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = self._writer = None
