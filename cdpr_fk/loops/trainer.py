"""A small Lightning-style trainer for UFKNN: warm-up fit, then online adaptation (Algorithm 1).

Per path of ``N`` waypoints::

    on_fit_start
      waypoint 0 (warm-up): on_waypoint_start(0)
          closed-form fit of NN(x_0) to the known first pose / tensions   -> on_step_end(-1, 0, L)
          minimise L_hat(NN(x_0)) until L_hat <= threshold or the cap      -> on_step_end(-1, j, L)*
        on_waypoint_end(record 0)
      waypoint k >= 1: on_waypoint_start(k)
          continue from the current weights, minimise L_hat(NN(x_k))     -> on_step_end(k, j, L)*
        on_waypoint_end(record k)
    on_fit_end(PathResult)

A waypoint that reaches the step cap above the threshold (or whose loss is not finite) is kept
and flagged (``converged=False``, ``Status.MAX_ITERATIONS`` / ``Status.NOT_FINITE``), and the
weights are restored to those saved after the last converged waypoint, so the next waypoint
restarts from the last good state (optimizer state, e.g. Adam's moments, is reset then; before
any waypoint has converged there is no good state and the weights are kept).
"""

from __future__ import annotations

import logging
import math
import sys
import time

import torch
from tqdm.auto import tqdm

from ..solvers.result import FKResult, PathResult, Status
from .callbacks import Callback, CallbackList, WaypointRecord

__all__ = ["Trainer"]

log = logging.getLogger(__name__)


class Trainer:
    """Runs a UFKNN-style module over a path: warm-up fit, then one adaptation per waypoint.

    Args:
        threshold: stop a waypoint once ``L_hat <= threshold`` (Table 1: 0.0015).
        max_steps: step cap per waypoint ``k >= 1``.
        warmup_max_steps: step cap of the ``L_hat`` minimisation at waypoint 0.
        callbacks: callbacks (and loggers) attached to the trainer, called in list order,
            before those passed to :meth:`fit`.
        progress: tqdm progress bar over waypoints; ``None`` shows it only on a TTY.
        solver: name passed to the callbacks and stored in the result.

    The module must provide ``configure_optimizers()``, ``make_batch(x, lengths, wrench)``,
    ``fit_output(x, pose, tensions)``, ``training_step(batch) -> loss``,
    ``optimizer_step(optimizer, batch, loss) -> loss``, ``last_output`` and ``net`` (see
    :class:`cdpr_fk.ufknn.module.UFKNNModule`).
    """

    def __init__(
        self,
        threshold: float = 0.0015,
        max_steps: int = 5000,
        warmup_max_steps: int = 20000,
        callbacks: list[Callback] | tuple = (),
        progress: bool | None = None,
        solver: str = "ufknn",
    ) -> None:
        if not (math.isfinite(threshold) and threshold >= 0):
            raise ValueError(f"threshold must be finite and >= 0, got {threshold!r}")
        for name, v in (("max_steps", max_steps), ("warmup_max_steps", warmup_max_steps)):
            if int(v) != v or v < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
        self.threshold = float(threshold)
        self.max_steps = int(max_steps)
        self.warmup_max_steps = int(warmup_max_steps)
        self.callbacks = list(callbacks)
        self.progress = progress
        self.solver = solver

    # ------------------------------------------------------------------ one waypoint
    def _minimise(self, module, optimizer, batch, cap: int, index: int, cbs) -> tuple:
        """Algorithm 1's loop: evaluate, stop at the threshold, else update; ``(loss, steps)``."""
        loss = module.training_step(batch)
        value = loss.item()
        steps = 0
        thr = self.threshold
        while value > thr and steps < cap and math.isfinite(value):
            loss = module.optimizer_step(optimizer, batch, loss)
            steps += 1
            value = loss.item()
            cbs.on_step_end(self, self.solver, index, steps, value)
        return value, steps

    def _status(self, value: float) -> Status:
        if not math.isfinite(value):
            return Status.NOT_FINITE
        return Status.THRESHOLD if value <= self.threshold else Status.MAX_ITERATIONS

    # ------------------------------------------------------------------ the path
    def fit(
        self,
        module,
        inputs,
        lengths,
        wrenches,
        init_pose,
        init_tensions,
        callbacks=(),
        postprocess=None,
    ) -> PathResult:
        """Track a path with ``module``.

        Args:
            module: e.g. :class:`~cdpr_fk.ufknn.module.UFKNNModule`.
            inputs: ``(N, m+6)`` network inputs ``(l_hat_a, w_e)``.
            lengths: ``(N, m)`` unstrained lengths [m].
            wrenches: ``(N, 6)`` physical wrenches [N, N·m] or ``None`` (gravity alone).
            init_pose: ``(6,)`` first pose [m, rad]; init_tensions: ``(m,)`` [N] (the warm-up
                target, the paper's protocol).
            callbacks: more callbacks for this run (after the trainer's own).
            postprocess: optional ``FKResult -> FKResult`` applied before ``on_fit_end``
                (the tracker fills the physical flags with it).

        Returns:
            :class:`~cdpr_fk.PathResult` (``solver`` = :attr:`solver`): ``time_s[0]`` and
            ``warmup_time_s`` the warm-up, ``warmup_steps`` its ``L_hat`` steps (the
            closed-form output fit not counted), ``extra["steps"]`` per-waypoint steps.
        """
        cbs = CallbackList([*self.callbacks, *callbacks])
        n_way = int(lengths.shape[0])
        optimizer = module.configure_optimizers()
        params = [p for p in module.net.parameters()]
        cbs.on_fit_start(self, self.solver, n_way)
        poses, tens, losses, iters, stats, times = [], [], [], [], [], []
        good = None
        show = sys.stderr.isatty() if self.progress is None else bool(self.progress)
        bar = tqdm(total=n_way, desc=self.solver, disable=not show, leave=False)
        try:
            for k in range(n_way):
                cbs.on_waypoint_start(self, self.solver, k)
                start = time.perf_counter()
                wk = None if wrenches is None else wrenches[k]
                batch = module.make_batch(inputs[k], lengths[k], wk)
                if k == 0:
                    module.fit_output(inputs[0], init_pose, init_tensions)
                    fit_loss = module.training_step(batch).item()
                    cbs.on_step_end(self, self.solver, -1, 0, fit_loss)
                    value, steps = self._minimise(
                        module, optimizer, batch, self.warmup_max_steps, -1, cbs
                    )
                else:
                    value, steps = self._minimise(module, optimizer, batch, self.max_steps, k, cbs)
                y = module.last_output
                elapsed = time.perf_counter() - start
                status = self._status(value)
                if status is Status.THRESHOLD:
                    good = [p.detach().clone() for p in params]
                else:
                    log.warning(
                        "%s: waypoint %d not converged (%s, loss %.3g after %d steps); the next "
                        "waypoint restarts from the last converged weights",
                        self.solver,
                        k,
                        status.name,
                        value,
                        steps,
                    )
                    if good is not None:
                        with torch.no_grad():
                            for p, g in zip(params, good, strict=True):
                                p.copy_(g)
                    optimizer.state.clear()
                poses.append(y[:6])
                tens.append(y[6:])
                losses.append(value)
                iters.append(steps)
                stats.append(int(status))
                times.append(elapsed)
                cbs.on_waypoint_end(
                    self,
                    WaypointRecord(
                        solver=self.solver,
                        index=k,
                        pose=y[:6],
                        tensions=y[6:],
                        loss=value,
                        iterations=steps,
                        converged=status is Status.THRESHOLD,
                        status=int(status),
                        time_s=elapsed,
                    ),
                )
                bar.update(1)
        finally:
            bar.close()
        dt, dev = lengths.dtype, lengths.device
        status_t = torch.tensor(stats, dtype=torch.int64, device=dev)
        result = FKResult(
            pose=torch.stack(poses),
            tensions=torch.stack(tens),
            loss=torch.tensor(losses, dtype=dt, device=dev),
            iterations=torch.tensor(iters, dtype=torch.int64, device=dev),
            converged=status_t == int(Status.THRESHOLD),
            status=status_t,
        )
        path = PathResult(
            solver=self.solver,
            result=result,
            time_s=torch.tensor(times, dtype=torch.float64),
            warmup_time_s=times[0],
            warmup_steps=iters[0],
            extra={"threshold": self.threshold},
        )
        if postprocess is not None:
            path.result = postprocess(path.result)
        cbs.on_fit_end(self, path)
        return path
