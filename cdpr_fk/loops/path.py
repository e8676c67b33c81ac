"""The one path loop: any waypoint solver along a path, waypoint by waypoint (paper §6).

Per path of ``N`` waypoints::

    on_fit_start
      solver.start_path(...)
      waypoint k = 0..N-1:
        on_waypoint_start(k)
          solver.solve_waypoint(k)                     -> on_step_end(k or -1, step, loss)*
          converged ? solver.commit() : solver.rollback()
        on_waypoint_end(record k)
    on_fit_end(PathResult)

Warm start from the last good waypoint and restore on failure are the solver's ``commit`` /
``rollback`` (the LM restarts from the last converged answer, UFKNN from the last converged
weights). A failed waypoint is kept, flagged (``converged=False`` and its status) and logged.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Sequence

import torch
from tqdm.auto import tqdm

from ..core.callbacks import Callback, CallbackList, WaypointRecord
from ..core.protocols import WaypointSolver
from ..core.results import FKResult, PathResult, Status
from ..model import CableRobot
from ..model.checks import check_finite
from ..solvers.ufknn import UFKNNSolver

__all__ = ["PathTracker", "UFKNNTracker", "path_inputs"]

log = logging.getLogger(__name__)

_FIELDS = ("pose", "tensions", "loss", "iterations", "converged", "status")
_SAG_FIELDS = ("cable_forces", "exit_tensions")  # a sagging robot's answers


def _checked(robot: CableRobot, value, name: str, shape: tuple[int, ...], what: str):
    x = robot.as_tensor(value, name)
    if tuple(x.shape) != shape:
        raise ValueError(f"{name} must have shape {what}, got {tuple(x.shape)}")
    return check_finite(x, name)


def path_inputs(robot: CableRobot, lengths, wrenches=None, init_pose=None, init_tensions=None):
    """The inputs of a path, validated: tensors of the robot's dtype and device.

    Args:
        robot: the model.
        lengths: ``(N, m)`` unstrained lengths [m], finite and > 0, ``N >= 1``.
        wrenches: ``(N, 6)`` physical wrenches [N, N·m] or ``None`` (gravity alone).
        init_pose: ``(6,)`` [m, rad] or ``None``; init_tensions: ``(m,)`` [N] or ``None``.

    Returns:
        ``(lengths, wrenches, init_pose, init_tensions)``.

    Raises:
        ValueError: naming the argument, and the first bad entry.
    """
    m = robot.num_cables
    lhat = robot.as_tensor(lengths, "lengths")
    if lhat.ndim != 2 or lhat.shape[-1] != m or lhat.shape[0] < 1:
        raise ValueError(f"lengths must have shape (N, {m}), got {tuple(lhat.shape)}")
    bad = ~torch.isfinite(lhat) | (lhat <= 0)
    if bad.any():
        where = bad.nonzero()[0].tolist()
        raise ValueError(
            f"lengths must be finite and > 0 [m], found {lhat[tuple(where)].item()} at {where}"
        )
    n = lhat.shape[0]
    w = None if wrenches is None else _checked(robot, wrenches, "wrenches", (n, 6), f"({n}, 6)")
    pose0 = None if init_pose is None else _vector(robot, init_pose, "init_pose", 6)
    t0 = None if init_tensions is None else _vector(robot, init_tensions, "init_tensions", m)
    return lhat, w, pose0, t0


def _vector(robot: CableRobot, value, name: str, size: int) -> torch.Tensor:
    x = robot.as_tensor(value, name)
    if x.ndim != 1:
        raise ValueError(f"{name} must be one vector of {size} values, got shape {tuple(x.shape)}")
    return _checked(robot, x, name, (size,), f"({size},)")


class PathTracker:
    """Drive a waypoint solver along a path: the one path loop of cdpr_fk.

    Args:
        solver: a :class:`~cdpr_fk.core.WaypointSolver` (e.g. :class:`~cdpr_fk.LevenbergMarquardt`,
            :class:`~cdpr_fk.solvers.UFKNNSolver`).
        callbacks: callbacks (and loggers) called on every path, in list order, before those
            passed to :meth:`track`.
        progress: tqdm bar over waypoints; ``None`` shows it only on a TTY (elsewhere a log
            line every ``log_every_s`` seconds).
        trust: ``trust(result, k) -> bool`` for a converged answer of waypoint ``k`` (e.g. not
            slack, not over-tension, stable: :func:`cdpr_fk.analysis.trustworthy`); ``None``
            trusts every converged answer. Only a trustworthy answer is warm-started from; an
            untrusted one is retried from the cold start (when the solver has
            ``retry_waypoint``), kept and flagged.
        log_every_s: seconds between progress log lines without a progress bar.

    Example:
        >>> path = PathTracker(LevenbergMarquardt(robot)).track(lengths, wrenches)  # doctest: +SKIP
        >>> path.result.pose, path.time_s
    """

    def __init__(
        self,
        solver: WaypointSolver,
        callbacks: Sequence[Callback] = (),
        progress=None,
        trust=None,
        log_every_s: float = 10.0,
    ) -> None:
        if not isinstance(solver, WaypointSolver):
            raise ValueError(
                f"solver must be a waypoint solver (start_path, solve_waypoint, commit, rollback),"
                f" got {type(solver).__name__}"
            )
        self.solver = solver
        self.callbacks = list(callbacks)
        self.progress = progress
        self.trust = trust
        self.log_every_s = float(log_every_s)
        self._retried: list[int] = []

    @property
    def name(self) -> str:
        """The solver's name."""
        return self.solver.name

    def track(
        self,
        lengths,
        wrenches=None,
        init_pose=None,
        init_tensions=None,
        callbacks=(),
        sensors=None,
    ) -> PathResult:
        """Track a path waypoint by waypoint, each warm-started from the last good one.

        Args:
            lengths: ``(N, m)`` unstrained lengths [m].
            wrenches: ``(N, 6)`` physical wrenches [N, N·m], base frame, about P, or ``None``
                (gravity alone).
            init_pose: ``(6,)`` first guess [m, rad] (the paper feeds the first true pose);
                ``None``: the solver's cold start.
            init_tensions: ``(m,)`` [N]; ``None``: the solver's default.
            callbacks: more callbacks for this path.
            sensors: the other sensors' readings by name, each ``(N, k)`` (``"swivels"``,
                ``"inclinometer"``, ``"yaw"``, ``"load_cells"``; :mod:`cdpr_fk.model.sensors`):
                they join the objective of every waypoint; ``None``: the lengths alone.

        Returns:
            :class:`~cdpr_fk.PathResult`: ``N`` raw (unflagged) rows, per-waypoint wall times
            of the solve ``time_s`` (``time_s[0]`` is also ``warmup_time_s``, ``warmup_steps``
            the steps of waypoint 0) and of the trust test ``check_time_s`` (with ``trust``),
            ``extra["loss_history"]``: per waypoint, the loss after each step, and
            ``extra["retried"]``: the waypoints retried from the cold start.
        """
        solver, name = self.solver, self.solver.name
        lhat, w_all, pose0, t0 = path_inputs(
            solver.robot, lengths, wrenches, init_pose, init_tensions
        )
        n_way = lhat.shape[0]
        cbs = CallbackList([*self.callbacks, *callbacks])
        cbs.on_fit_start(self, name, n_way)
        readings = {
            name: _checked(solver.robot, value, name, (n_way, value.shape[-1]), f"({n_way}, k)")
            for name, value in (sensors or {}).items()
        }
        if readings:
            solver.start_path(lhat, w_all, pose0, t0, sensors=readings)
        else:
            solver.start_path(lhat, w_all, pose0, t0)
        rows, times, checks, histories = [], [], [], []
        self._retried = []
        show = sys.stderr.isatty() if self.progress is None else bool(self.progress)
        last_log = time.perf_counter()
        with tqdm(total=n_way, desc=name, disable=not show, leave=False) as bar:
            for k in range(n_way):
                res, elapsed, checked, history = self._waypoint(k, cbs)
                rows.append(res)
                times.append(elapsed)
                checks.append(checked)
                histories.append(history)
                bar.update(1)
                if not show and time.perf_counter() - last_log >= self.log_every_s:
                    log.info("%s: %d/%d waypoints", name, k + 1, n_way)
                    last_log = time.perf_counter()
        sag = tuple(f for f in _SAG_FIELDS if rows and getattr(rows[0], f) is not None)
        result = FKResult(**{f: torch.stack([getattr(r, f) for r in rows]) for f in _FIELDS + sag})
        path = PathResult(
            solver=name,
            result=result,
            time_s=torch.tensor(times, dtype=torch.float64),
            warmup_time_s=times[0],
            warmup_steps=int(result.iterations[0]),
            extra={"loss_history": histories, "retried": list(self._retried)},
            check_time_s=None if self.trust is None else torch.tensor(checks, dtype=torch.float64),
        )
        cbs.on_fit_end(self, path)
        return path

    def _trusted(self, res: FKResult, k: int) -> tuple[bool, float]:
        """Whether ``res`` may be warm-started from, and the seconds the trust test took."""
        if not bool(res.converged) or self.trust is None:
            return bool(res.converged), 0.0
        start = time.perf_counter()
        good = bool(self.trust(res, k))
        return good, time.perf_counter() - start

    def _waypoint(self, k: int, cbs: CallbackList):
        """One waypoint: solve (and retry from the cold start when the answer is not
        trustworthy), commit or roll back, report; ``(result, solve seconds, trust-test
        seconds, history)``."""
        solver, name = self.solver, self.solver.name
        cbs.on_waypoint_start(self, name, k)
        history: list[float] = []

        def on_step(step, loss, index=None):
            history.append(loss)
            cbs.on_step_end(self, name, k if index is None else index, step, loss)

        start = time.perf_counter()
        res = solver.solve_waypoint(k, on_step)
        elapsed = time.perf_counter() - start
        good, checked = self._trusted(res, k)
        if not good and hasattr(solver, "retry_waypoint"):
            start = time.perf_counter()
            retry = solver.retry_waypoint(k, on_step)
            elapsed += time.perf_counter() - start
            self._retried.append(k)
            retry_good, seconds = self._trusted(retry, k)
            checked += seconds
            if retry_good or not bool(res.converged):
                res, good = retry, retry_good
        if good:
            solver.commit()
        else:
            solver.rollback()
            why = (
                "untrusted (slack, over-tension or unstable)" if res.converged else "not converged"
            )
            log.warning(
                "%s: waypoint %d %s (%s, loss %.3g after %d steps); the next waypoint "
                "restarts from the last trustworthy state",
                name,
                k,
                why,
                Status(int(res.status)).name,
                float(res.loss),
                int(res.iterations),
            )
        converged = bool(res.converged)
        record = WaypointRecord(
            solver=name,
            index=k,
            pose=res.pose,
            tensions=res.tensions,
            loss=float(res.loss),
            iterations=int(res.iterations),
            converged=converged,
            status=int(res.status),
            time_s=elapsed,
            check_time_s=None if self.trust is None else checked,
        )
        cbs.on_waypoint_end(self, record)
        return res, elapsed, checked, history


class UFKNNTracker(PathTracker):
    """The UFKNN solver in the path loop: ``PathTracker(UFKNNSolver(objective, ...))``.

    Args:
        objective: the :class:`~cdpr_fk.model.FKObjective`, or a :class:`~cdpr_fk.CableRobot`
            for its default objective.
        optimizer: the weight update (see :class:`~cdpr_fk.solvers.UFKNNSolver`).
        progress: tqdm bar over waypoints (``None``: only on a TTY), keyword only.
        **options: the other :class:`~cdpr_fk.solvers.UFKNNSolver` arguments (``hidden``,
            ``threshold``, ``max_steps``, ``warmup_max_steps``, ``seed``,
            ``normalize``, ``name``), keyword only.

    Attributes:
        module: the :class:`~cdpr_fk.solvers.ufknn.UFKNNModule` of the last :meth:`track`.
    """

    def __init__(self, objective, optimizer=None, *, progress=None, **options) -> None:
        super().__init__(UFKNNSolver(objective, optimizer, **options), progress=progress)

    @property
    def module(self):
        """The module (network and objective) of the last path."""
        return self.solver.module
