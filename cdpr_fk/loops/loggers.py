"""Loggers: callbacks that record a tracked path (used by both solvers, LM and UFKNN)."""

from __future__ import annotations

import logging
import math
from collections import defaultdict
from pathlib import Path

import torch

from ..analysis.metrics import waypoint_metrics
from ..model import CableRobot
from .callbacks import Callback, WaypointRecord

__all__ = ["TensorBoardLogger"]

log = logging.getLogger(__name__)

# waypoint_metrics key -> (TensorBoard tag suffix, factor to the logged unit)
_METRICS = {
    "position_error_m": ("position_error_mm", 1e3),
    "orientation_error_deg": ("orientation_error_deg", 1.0),
    "length_error_max_m": ("length_error_max_mm", 1e3),
    "tension_error_max_n": ("tension_error_max_n", 1.0),
    "wrench_residual": ("wrench_residual", 1.0),
}


class TensorBoardLogger(Callback):
    """Write a tracked path to TensorBoard (``torch.utils.tensorboard.SummaryWriter``).

    Tags (``global_step`` = waypoint index ``k``, or the step for the warm-up):

    - ``warmup/loss``: ``L_hat`` after each warm-up step of UFKNN (``on_step_end`` with
      ``index = -1``);
    - per waypoint, per solver: ``<solver>/time_ms``, ``<solver>/iterations``,
      ``<solver>/loss`` and, when the logger knows the robot and the inputs,
      ``<solver>/length_error_max_mm``, ``<solver>/wrench_residual`` (homogenized N), plus with
      ground truth ``<solver>/position_error_mm``, ``<solver>/orientation_error_deg``,
      ``<solver>/tension_error_max_n`` (all from :func:`cdpr_fk.analysis.metrics.waypoint_metrics`);
    - on :meth:`close`: hparams (``add_hparams(..., run_name=".")``, in the same run folder)
      with the final metrics of every solver seen: ``hparam/<solver>/mean_<metric>``,
      ``hparam/<solver>/max_<metric>`` over waypoints ``k >= 1``, ``.../median_time_ms``,
      ``.../mean_iterations``, ``.../converged_fraction``, ``.../warmup_time_s``.

    Args:
        log_dir: run folder.
        robot: the model (needed for the accuracy metrics; without it only time, iterations
            and loss are logged).
        lengths: ``(N, m)`` solver input lengths [m]; wrenches: ``(N, 6)`` physical wrenches or
            ``None`` (gravity).
        true_poses: ``(N, 6)``; true_tensions: ``(N, m)``: ground truth, optional (absent on
            recorded data: those metrics are then skipped).
        hparams: run settings for the hparams table (numbers, strings, bools; others are
            stringified).

    Example:
        >>> logger = TensorBoardLogger(tmp, robot, gt.lengths, gt.wrenches, gt.poses, gt.tensions)
        >>> tracker.track(gt.lengths, gt.wrenches, gt.poses[0], gt.tensions[0], callbacks=[logger])
        >>> logger.close()                               # doctest: +SKIP
    """

    def __init__(
        self,
        log_dir: str | Path,
        robot: CableRobot | None = None,
        lengths=None,
        wrenches=None,
        true_poses=None,
        true_tensions=None,
        hparams: dict | None = None,
    ) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.log_dir = Path(log_dir)
        self.writer = SummaryWriter(log_dir=str(self.log_dir))
        self.hparams = dict(hparams or {})
        self.set_data(robot, lengths, wrenches, true_poses, true_tensions)
        self._rows: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
        self._warmup: dict[str, float] = {}
        self._closed = False

    def set_data(
        self, robot=None, lengths=None, wrenches=None, true_poses=None, true_tensions=None
    ):
        """Set (or replace) the robot, the inputs and the optional ground truth of the path."""
        self.robot = robot
        as_t = (lambda v, n: None if v is None else robot.as_tensor(v, n)) if robot else None
        if robot is None:
            self.lengths = self.wrenches = self.true_poses = self.true_tensions = None
            return
        self.lengths = as_t(lengths, "lengths")
        self.wrenches = as_t(wrenches, "wrenches")
        self.true_poses = as_t(true_poses, "true_poses")
        self.true_tensions = as_t(true_tensions, "true_tensions")

    # ------------------------------------------------------------------ hooks
    def on_step_end(self, loop, solver: str, index: int, step: int, loss: float) -> None:
        if index == -1:
            self.writer.add_scalar("warmup/loss", loss, step)

    def on_waypoint_end(self, loop, record: WaypointRecord) -> None:
        k, name = record.index, record.solver
        rows = self._rows[name]
        values = {
            "time_ms": record.time_s * 1e3,
            "iterations": float(record.iterations),
            "loss": float(record.loss),
            "converged": float(record.converged),
        }
        if self.robot is not None and self.lengths is not None and k < len(self.lengths):
            pick = lambda v: None if v is None else v[k]  # noqa: E731
            with torch.no_grad():
                met = waypoint_metrics(
                    self.robot,
                    record.pose,
                    record.tensions,
                    self.lengths[k],
                    pick(self.wrenches),
                    pick(self.true_poses),
                    pick(self.true_tensions),
                )
            for key, value in met.items():
                tag, factor = _METRICS[key]
                values[tag] = float(value) * factor
        for tag, value in values.items():
            if tag != "converged":
                self.writer.add_scalar(f"{name}/{tag}", value, k)
            rows[tag].append(value)
        rows["index"].append(float(k))

    def on_fit_end(self, loop, result) -> None:
        self._warmup[result.solver] = float(result.warmup_time_s)
        self.writer.flush()

    # ------------------------------------------------------------------ extras
    def add_figure(self, tag: str, figure, step: int | None = None, close: bool = True) -> None:
        """Add a matplotlib figure under ``tag`` (e.g. the tracking plots)."""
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
        metrics = {k: v for k, v in self.final_metrics().items() if math.isfinite(v)}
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
