"""Loggers: callbacks that record a tracked path (any solver of the path loop)."""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import threading
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import torch

from ..core.callbacks import Callback, WaypointRecord

__all__ = ["TensorBoardLogger", "WaypointMetrics"]

log = logging.getLogger(__name__)

WaypointMetrics = Callable[[WaypointRecord], dict]
"""``metrics(record) -> {tag: value}``: accuracy measures of one waypoint, in logged units."""


_DEFERRED = (signal.SIGINT, signal.SIGTERM)
_WARMUP_BATCH = 1000  # warm-up losses written to TensorBoard together (one uninterrupted write)


@contextlib.contextmanager
def _uninterrupted():
    """Hold Ctrl-C (and a SIGTERM the run turned into one) until the block is done, then raise.

    TensorBoard's writer hands each event to a worker thread through a queue; an interrupt
    that lands inside that hand-over loses the worker's wake-up, and closing the writer then
    waits up to its flush period (two minutes) before the interrupted run can end. Only the
    main thread receives signals; only Python-level handlers are deferred (an ignored or
    default signal keeps its meaning)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = {s: signal.getsignal(s) for s in _DEFERRED}
    held = [s for s, h in previous.items() if callable(h)]
    for s in held:
        signal.signal(s, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        for s in held:
            signal.signal(s, previous[s])
        if pending:  # the first signal's own handler now (it raises KeyboardInterrupt)
            previous[pending[0]](pending[0], None)


class TensorBoardLogger(Callback):
    """Write a tracked path to TensorBoard (``torch.utils.tensorboard.SummaryWriter``).

    Tags (``global_step`` = waypoint index ``k``, or the step for the warm-up):

    - ``<solver>/warmup_loss``: ``L_hat`` after each warm-up step (UFKNN; ``on_step_end`` with
      ``index = -1``; written in batches of 1000 and at the end of the waypoint);
    - per waypoint, per solver: ``<solver>/time_ms``, ``<solver>/iterations``,
      ``<solver>/loss`` and, with a ``metrics`` callable, one ``<solver>/<tag>`` per value it
      returns (e.g. :class:`cdpr_fk.analysis.LoggedMetrics`: ``length_error_max_mm``,
      ``wrench_residual`` and, with ground truth, ``position_error_mm``,
      ``orientation_error_deg``, ``tension_error_max_n``);
    - on :meth:`close`: hparams (``add_hparams(..., run_name=".")``, in the same run folder)
      with the final metrics of every solver seen: ``hparam/<solver>/mean_<metric>``,
      ``hparam/<solver>/max_<metric>`` over waypoints ``k >= 1``, ``.../median_time_ms``,
      ``.../mean_iterations``, ``.../converged_fraction``, ``.../warmup_time_s``.

    Every write holds Ctrl-C / SIGTERM until it is done (then raises them): an interrupted run
    closes its writer at once.

    Args:
        log_dir: run folder.
        metrics: ``record -> {tag: value}`` for the accuracy measures of each waypoint
            (:data:`WaypointMetrics`); ``None`` logs time, iterations and loss only.
        hparams: run settings for the hparams table (numbers, strings, bools; others are
            stringified).

    Example:
        >>> metrics = LoggedMetrics(robot, gt.lengths, gt.wrenches, gt.poses, gt.tensions)
        >>> with TensorBoardLogger(tmp, metrics) as logger:          # doctest: +SKIP
        ...     tracker.track(gt.lengths, gt.wrenches, callbacks=[logger])
    """

    def __init__(
        self,
        log_dir: str | Path,
        metrics: WaypointMetrics | None = None,
        hparams: dict | None = None,
    ) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.log_dir = Path(log_dir)
        self.writer = SummaryWriter(log_dir=str(self.log_dir))
        self.hparams = dict(hparams or {})
        self.metrics = metrics
        self._rows: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
        self._warmup: dict[str, float] = {}
        self._warmup_losses: list[tuple[str, float, int]] = []
        self._closed = False

    # ------------------------------------------------------------------ hooks
    def on_step_end(self, loop, solver: str, index: int, step: int, loss: float) -> None:
        if index == -1:
            self._warmup_losses.append((f"{solver}/warmup_loss", loss, step))
            if len(self._warmup_losses) >= _WARMUP_BATCH:
                self._write_warmup()

    def _write_warmup(self) -> None:
        with _uninterrupted():
            for tag, loss, step in self._warmup_losses:
                self.writer.add_scalar(tag, loss, step)
        self._warmup_losses.clear()

    def on_waypoint_end(self, loop, record: WaypointRecord) -> None:
        self._write_warmup()
        with _uninterrupted():
            self._waypoint(record)

    def _waypoint(self, record: WaypointRecord) -> None:
        k, name = record.index, record.solver
        rows = self._rows[name]
        values = {
            "time_ms": record.time_s * 1e3,
            "iterations": float(record.iterations),
            "loss": float(record.loss),
            "converged": float(record.converged),
        }
        if self.metrics is not None:
            with torch.no_grad():
                values.update(self.metrics(record))
        for tag, value in values.items():
            if tag != "converged":
                self.writer.add_scalar(f"{name}/{tag}", value, k)
            rows[tag].append(value)
        rows["index"].append(float(k))

    def on_fit_end(self, loop, result) -> None:
        self._warmup[result.solver] = float(result.warmup_time_s)
        self._write_warmup()
        with _uninterrupted():
            self.writer.flush()

    # ------------------------------------------------------------------ extras
    def add_figure(self, tag: str, figure, step: int | None = None, close: bool = True) -> None:
        """Add a matplotlib figure under ``tag`` (e.g. the tracking plots)."""
        with _uninterrupted():
            self.writer.add_figure(tag, figure, global_step=step, close=close)

    def final_metrics(self) -> dict[str, float]:
        """Summary per solver over waypoints ``k >= 1`` (the warm-up excluded)."""
        out: dict[str, float] = {}
        for name, rows in self._rows.items():
            keep = [i for i, k in enumerate(rows["index"]) if k >= 1] or list(
                range(len(rows["index"]))
            )
            for tag, values in rows.items():
                if tag == "index":
                    continue
                vals = torch.tensor([values[i] for i in keep], dtype=torch.float64)
                if tag == "time_ms":
                    out[f"hparam/{name}/median_time_ms"] = float(vals.median())
                    out[f"hparam/{name}/mean_time_ms"] = float(vals.mean())
                elif tag == "converged":
                    out[f"hparam/{name}/converged_fraction"] = float(vals.mean())
                else:
                    out[f"hparam/{name}/mean_{tag}"] = float(vals.mean())
                    out[f"hparam/{name}/max_{tag}"] = float(vals.max())
            if name in self._warmup:
                out[f"hparam/{name}/warmup_time_s"] = self._warmup[name]
        return out

    def close(self) -> None:
        """Write the hparams (with :meth:`final_metrics`) and close the writer (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._write_warmup()
        metrics = {k: v for k, v in self.final_metrics().items() if math.isfinite(v)}
        with _uninterrupted():
            if metrics:
                hp = {
                    k: v if isinstance(v, (int, float, str, bool)) else str(v)
                    for k, v in self.hparams.items()
                }
                self.writer.add_hparams(hp, metrics, run_name=".")
            self.writer.close()

    def __enter__(self) -> TensorBoardLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
