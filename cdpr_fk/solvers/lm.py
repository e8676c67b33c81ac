"""Batched Levenberg–Marquardt solver of the forward geometrico-static problem (paper eq. 10).

It minimises the same homogenized objective as UFKNN,

.. math::
    \\hat{\\mathcal L}(y) = |\\rho(y)|^2, \\qquad y = (s, t) \\in \\mathbb R^{6 + m},

with the residual vector and analytic Jacobian of the objective
(:class:`cdpr_fk.model.FKObjective`), for ``B`` independent problems at once:
per-instance damping, per-instance acceptance, per-instance stopping and status. Finished rows
are dropped from the working set, so the slowest instance alone sets the cost of late
iterations.

The algorithm follows K. Madsen, H. B. Nielsen, O. Tingleff, *Methods for Non-Linear Least
Squares Problems*, 2nd ed., IMM DTU, 2004 ("MNT 2004"), Algorithm 3.16 with Marquardt's
scaling (§3.2): solve ``(J^T J + lambda diag(J^T J)) h = -J^T rho``, accept when the gain ratio
(eq. 2.18) is positive, update ``lambda`` with a :class:`~cdpr_fk.solvers.damping.DampingStrategy`
and stop per instance with a :class:`~cdpr_fk.solvers.stopping.StoppingRule`.

The solver answers batches (:meth:`LevenbergMarquardt.solve`) and is a waypoint solver of the
path loop (:class:`cdpr_fk.loops.PathTracker`): each waypoint warm-started from the last good
one. Results are raw: the physical flags are applied by whoever reports them
(:func:`cdpr_fk.analysis.flag_result`).
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
import time

import torch

from ..core.results import FKResult, Status
from ..model import (
    CableRobot,
    FKObjective,
    as_objective,
    cold_start_pose,
    geometrically_unreachable,
    least_squares_tensions,
    sensor_blocks,
)
from ..model.checks import checked_tensor
from ..model.linalg import matmul, spd_solve
from ..model.shapes import broadcast_shapes
from . import lm_batched
from .damping import LAMBDA_MAX, DampingStrategy, NielsenDamping
from .kernels import get_kernel_policy, kernel_for, ref_states
from .stopping import StoppingRule, decision_table
from .threads import solver_threads

__all__ = ["LevenbergMarquardt"]

log = logging.getLogger(__name__)

_CONVERGED: dict = {}  # device -> (codes,) bool: the statuses the LM counts as converged


def _converged_table(device) -> torch.Tensor:
    if device not in _CONVERGED:
        codes = (Status.RESIDUAL_TOLERANCE, Status.STEP_TOLERANCE, Status.GRADIENT_TOLERANCE)
        table = torch.zeros(max(Status) + 1, dtype=torch.bool)
        table[[int(c) for c in codes]] = True
        _CONVERGED[device] = table.to(device)
    return _CONVERGED[device]


class LevenbergMarquardt:
    """Batched, exact Levenberg–Marquardt FK solver (the paper's ``lsqnonlin``).

    Minimises ``L_hat = |rho|^2`` (eq. 10) over ``y = (s, t)`` with the analytic Jacobian of the
    model. ``tol`` is the relative accepted-step tolerance (MATLAB ``StepTolerance``; Table 1:
    1e-10) and ``max_iters`` the cap on trial steps (Table 1: 2e5); the other tests live in
    ``stopping`` (:class:`~cdpr_fk.solvers.stopping.StoppingRule`: what each means and why the
    defaults stop at roundoff).

    Args:
        objective: the :class:`~cdpr_fk.model.FKObjective` to minimise (its robot and its
            equilibrium weight ``mu``; a multi-sensor solve adds the sensors' blocks to it), or
            a :class:`~cdpr_fk.CableRobot` for its default objective (``mu`` = 50, Table 1):
            ``LevenbergMarquardt(robot)``.
        max_iters: overrides ``stopping.max_iters`` when given.
        tol: overrides ``stopping.step_tol`` when given.
        damping: a :class:`~cdpr_fk.solvers.damping.DampingStrategy`
            (default :class:`~cdpr_fk.solvers.damping.NielsenDamping`).
        stopping: a :class:`~cdpr_fk.solvers.stopping.StoppingRule`.
        compile: ``"auto"`` (default): on the CPU, the solve runs in the solver's compiled
            kernels (:mod:`cdpr_fk.solvers.kernels`: ahead-of-time compiled LM steps, kept on
            disk, one per robot structure — the robot's numbers, ``mu`` and the settings are
            its inputs; a missing one means the eager loop now and its build in the
            background, by :func:`~cdpr_fk.solvers.set_kernel_policy`; one kernel per set of
            sensor blocks, their deviations inputs too); batches of at least 256 problems
            without sensors on a robot with fixed exit points run the same algorithm
            batch-last (:mod:`~cdpr_fk.solvers.lm_batched`, each operation one pass over the
            batch, at most 4096 problems at once), other batches and devices the eager loop.
            ``False``: always the eager loop (the reference). ``True``: each
            iteration through ``torch.compile`` (inductor) in this process, compiled on the
            first call (and on the first call at a second batch size). Same results to roundoff.
        name: solver name in results and logs (e.g. ``"lm_paper_regime"`` for a variant).

    Example:
        >>> lm = LevenbergMarquardt(robot)                      # doctest: +SKIP
        >>> lm = LevenbergMarquardt(FKObjective(robot, mu=10.0))  # doctest: +SKIP
        >>> res = lm.solve(lengths, wrench, init_pose=previous)  # doctest: +SKIP
        >>> res.pose, res.tensions, res.converged, res.status_names
    """

    def __init__(
        self,
        objective: FKObjective | CableRobot,
        *,
        max_iters: int | None = None,
        tol: float | None = None,
        damping: DampingStrategy | None = None,
        stopping: StoppingRule | None = None,
        compile: bool | str = "auto",
        name: str = "lm",
    ) -> None:
        self.objective = as_objective(objective)
        robot = self.objective.robot
        self.name = str(name)
        damping = NielsenDamping() if damping is None else damping
        if not isinstance(damping, DampingStrategy):
            raise ValueError(f"damping must be a DampingStrategy, got {damping!r}")
        stopping = StoppingRule() if stopping is None else stopping
        if not isinstance(stopping, StoppingRule):
            raise ValueError(f"stopping must be a StoppingRule, got {stopping!r}")
        overrides = {}
        if tol is not None:
            overrides["step_tol"] = tol
        if max_iters is not None:
            overrides["max_iters"] = max_iters
        if overrides:
            stopping = dataclasses.replace(stopping, **overrides)
        self.robot = robot
        self._rigid = robot.cable.stiffness() is None
        self.mu = self.objective.mu
        self.damping = damping
        self.stopping = stopping
        if compile not in (True, False, "auto"):
            raise ValueError(f"compile must be 'auto', True or False, got {compile!r}")
        self.compile = compile
        self._use_kernels = compile == "auto"
        self._kernels: dict = {}
        self._fused: dict = {}  # the fused batch kernels' handles (lm_fused), by (wrench, slots)
        self._path = None
        self._objectives = {(): (self.objective, self.stopping)}
        self._active = self._objectives[()]
        # The model's and the stopping rule's constant tables now, eagerly, so that no compiled
        # graph (torch.compile, a kernel's trace) is traced while they are filled in.
        self.objective.tables.prepare()
        for names in (("finite",), ("step_stop", "plateau", "stall")):
            decision_table(names, robot.device)
        if compile is True:
            # torch's default shape policy: the first batch size gets a specialised graph
            # (fastest for B = 1 tracking), a second one a dynamic graph for every size.
            self._begin = torch.compile(self._begin)
            self._iterate = torch.compile(self._iterate)

    def __repr__(self) -> str:
        return (
            f"LevenbergMarquardt(mu={self.mu:g}, damping={self.damping!r}, "
            f"stopping={self.stopping!r}, compile={self.compile!r})"
        )

    # ------------------------------------------------------------------ input checks
    def _tensor(self, value, name: str, last: int) -> torch.Tensor:
        what = f"{last} cables" if name == "lengths" else f"{last} values"
        robot = self.robot
        return checked_tensor(
            value, name, robot.dtype, robot.device, last, f"{what} for this robot"
        )

    def objective_for(self, sensors=()) -> tuple[FKObjective, StoppingRule]:
        """The objective with the blocks of ``sensors`` (names of
        :data:`cdpr_fk.model.SENSORS`) and its stopping rule.

        With sensors there are more residuals than unknowns and the minimum is not zero: a
        stationary point (step or gradient test) is the answer, converged, whatever its loss —
        the rule's ``unreachable_loss`` is infinite (no ``LOCAL_MINIMUM`` / ``UNREACHABLE``).
        """
        requested = tuple(sensors)
        if requested in self._objectives:  # every waypoint asks again: no new blocks
            return self._objectives[requested]
        key = tuple(b.name for b in sensor_blocks(requested))
        if key not in self._objectives:
            objective = self.objective.with_blocks(sensor_blocks(key))
            stopping = dataclasses.replace(self.stopping, unreachable_loss=math.inf)
            self._objectives[key] = (objective, stopping)
        self._objectives[requested] = self._objectives[key]
        return self._objectives[key]

    def _sensors(self, sensors, batch, m) -> dict:
        """Validated sensor readings by name, each ``(..., k)``."""
        if sensors is None:
            return {}
        objective, _ = self.objective_for(tuple(sensors))
        sizes = {b.name: b.size(self.robot) for b in objective.extra_blocks}
        return {name: self._tensor(sensors[name], name, sizes[name]) for name in sizes}

    def _prepare(self, lengths, wrench, init_pose, init_tensions, sensors=None):
        """Validate and flatten the inputs to ``(B, .)``; return them and the batch shape."""
        m = self.robot.num_cables
        lhat = self._tensor(lengths, "lengths", m)
        if (lhat <= 0).any():
            bad = (lhat <= 0).nonzero()[0].tolist()
            raise ValueError(f"lengths must be > 0 [m], found {lhat[tuple(bad)].item()} at {bad}")
        batch = lhat.shape[:-1]
        parts = {"lengths": lhat}
        readings = self._sensors(sensors, batch, m)
        for name, value, last in (
            ("wrench", wrench, 6),
            ("init_pose", init_pose, 6),
            ("init_tensions", init_tensions, m),
            *((f"sensor:{k}", v, v.shape[-1]) for k, v in readings.items()),
        ):
            if value is None:
                parts[name] = None
                continue
            x = self._tensor(value, name, last)
            try:
                batch = broadcast_shapes(batch, x.shape[:-1])
            except RuntimeError:
                raise ValueError(
                    f"{name} has batch shape {tuple(x.shape[:-1])}, which does not match "
                    f"lengths' {tuple(lhat.shape[:-1])}"
                ) from None
            parts[name] = x
        flat = {}
        for name, x in parts.items():
            if x is None:
                flat[name] = None
            else:
                flat[name] = x.expand(batch + x.shape[-1:]).reshape(-1, x.shape[-1])
        return flat, batch

    def _start(self, lhat, wrench, init_pose, init_tensions):
        """Initial ``y = (s, t)`` (B, 6 + m): given pose or the cold start, given or LS tensions."""
        pose = cold_start_pose(self.robot, lhat) if init_pose is None else init_pose
        if init_tensions is None:
            tensions = least_squares_tensions(self.robot, pose, wrench)
        else:
            tensions = init_tensions
        return self.objective.start(pose, tensions)  # (s, t), or (s, H, V) for sagging cables

    # ------------------------------------------------------------------ public API
    def solve(
        self, lengths, wrench=None, init_pose=None, init_tensions=None, sensors=None
    ) -> FKResult:
        """Forward kinematics of ``B`` independent problems (or one).

        Args:
            lengths: measured unstrained lengths ``(..., m)`` [m]; list, numpy or tensor.
            wrench: physical external wrench ``(..., 6)`` [N, N·m], base frame, about P;
                ``None`` means gravity alone, recomputed from the pose.
            init_pose: ``(..., 6)`` [m, rad] initial guess; ``None`` → :func:`cold_start_pose`
                (and the cold ``lambda_0`` of the damping strategy).
            init_tensions: ``(..., m)`` [N]; ``None`` → least-squares tensions of
                ``W(s0) t = w_e`` at the initial pose.
            sensors: optional readings of more sensors, by name (``"swivels"`` ``(..., P)``
                [rad], ``"inclinometer"`` ``(..., 2)`` [rad], ``"yaw"`` ``(..., 1)`` [rad],
                ``"load_cells"`` ``(..., m)`` [N]; :mod:`cdpr_fk.model.sensors`): a multi-sensor
                FK, each weighted by the robot's ``sensors:`` deviations (:meth:`objective_for`).

        Returns:
            :class:`~cdpr_fk.FKResult` with the batch shape of the inputs (unbatched inputs
            give unbatched fields).

        Raises:
            ValueError: non-finite inputs, non-positive lengths, wrong number of cables or
                mismatched batch shapes.

        On the CPU the solve runs with the intra-op threads of
        :func:`cdpr_fk.solvers.threads.solver_threads` (one for small batches, the free cores
        for large ones; :func:`cdpr_fk.solvers.set_thread_policy`); the caller's
        ``torch.get_num_threads()`` is restored afterwards.
        """
        flat, batch = self._prepare(lengths, wrench, init_pose, init_tensions, sensors)
        lhat = flat["lengths"]
        meas = {k[7:]: v for k, v in flat.items() if k.startswith("sensor:")}
        with solver_threads(lhat.shape[0], lhat.device):
            if lm_batched.applies(self, lhat.shape[0], meas, None):  # a large batch
                res = lm_batched.solve_batch_last(
                    self,
                    lhat,
                    flat["wrench"],
                    flat["init_pose"],
                    flat["init_tensions"],
                    warm=init_pose is not None,
                )
            else:
                y0 = self._start(lhat, flat["wrench"], flat["init_pose"], flat["init_tensions"])
                res = self._solve_flat(
                    lhat, flat["wrench"], y0, warm=init_pose is not None, meas=meas
                )
        if batch != (res.pose.shape[0],):
            res = FKResult(
                **{
                    k: None if v is None else v.reshape(batch + v.shape[1:])
                    for k, v in res.__dict__.items()
                }
            )
        return res

    # ------------------------------------------------------------------ waypoint solver
    def start_path(self, lengths, wrenches, init_pose, init_tensions, sensors=None) -> None:
        """Start a path (see :class:`cdpr_fk.core.WaypointSolver`): ``lengths`` ``(N, m)``,
        ``wrenches`` ``(N, 6)`` or ``None``, first guess ``(6,)`` / ``(m,)`` or ``None``,
        ``sensors`` the other sensors' readings by name, each ``(N, k)``, or ``None``."""
        readings = self._sensors(sensors, lengths.shape[:-1], self.robot.num_cables)
        self._path = (lengths, wrenches, init_pose, init_tensions, readings)
        self._good = self._last = None
        # the kernel is looked for (loaded, or its build started) now, before any waypoint is
        # timed; the waypoints use what was found
        self._kernel(1, lengths.device, wrenches is not None, readings, look=True)

    def solve_waypoint(self, index: int, on_step) -> FKResult:
        """Solve waypoint ``index``, warm-started from the last committed answer (waypoint 0, or
        before any answer was committed: from the first guess, or the cold start)."""
        if self._path is None:
            raise RuntimeError("solve_waypoint() needs start_path() first")
        lengths, wrenches, pose0, t0, readings = self._path
        lk = lengths[index : index + 1]
        wk = None if wrenches is None else wrenches[index : index + 1]
        meas = {k: v[index : index + 1] for k, v in readings.items()}
        if self._good is None:
            y0 = self._start(
                lk, wk, None if pose0 is None else pose0[None], None if t0 is None else t0[None]
            )
            warm = pose0 is not None
        else:
            y0, warm = self._good, True
        res = self._solve_flat(lk, wk, y0, warm, on_step, meas, look=False)
        self._last = self.objective.unknowns(res)
        return res[0]

    def retry_waypoint(self, index: int, on_step) -> FKResult:
        """Solve waypoint ``index`` again from the documented cold start (:func:`cold_start_pose`,
        least-squares tensions, the cold damping), when the warm-started answer failed."""
        lengths, wrenches, _, _, readings = self._path
        lk = lengths[index : index + 1]
        wk = None if wrenches is None else wrenches[index : index + 1]
        meas = {k: v[index : index + 1] for k, v in readings.items()}
        y0 = self._start(lk, wk, None, None)
        res = self._solve_flat(lk, wk, y0, False, on_step, meas, look=False)
        self._last = self.objective.unknowns(res)
        return res[0]

    def commit(self) -> None:
        """The next waypoint starts from the last answer."""
        self._good = self._last

    def rollback(self) -> None:
        """The next waypoint starts from the last committed answer (or the first guess)."""

    # ------------------------------------------------------------------ internals
    def _evaluate(self, y, lhat, wrench, meas):
        objective = self._active[0]
        return objective.residuals_and_jacobian(y[:, :6], y[:, 6:], lhat, wrench, **meas)

    def _begin(self, y, lhat, wrench, meas):
        """Normal matrix, gradient, loss and status at the starting point."""
        rho, jac = self._evaluate(y, lhat, wrench, meas)
        jt = jac.transpose(-1, -2)
        jtj, grad, loss = matmul(jt, jac), matmul(jt, rho[..., None])[..., 0], (rho * rho).sum(-1)
        finite = torch.isfinite(loss) & torch.isfinite(jtj).flatten(1).all(-1)
        status = self._active[1].initial(loss, grad.abs().amax(-1), finite)
        return jtj, grad, loss, status

    def _iterate(self, y, lhat, wrench, meas, jtj, grad, loss, lam, nu):
        """One LM trial step for every working row (MNT 2004, Algorithm 3.16).

        Returns the new ``(y, jtj, grad, loss, lam, nu)`` and the status codes.
        """
        # Damped normal equations with Marquardt's scaling (MNT 2004 eq. 3.14). A failed
        # Cholesky factorisation (info != 0) makes the trial a rejected one, so the damping
        # strategy raises lambda for that row and the next iteration retries with more damping.
        lam_d = lam[:, None] * self.damping.scaling(jtj)
        step, factored = spd_solve(jtj + torch.diag_embed(lam_d), grad)  # the step is h = -step
        y_new = y - step
        rho_new, jac_new = self._evaluate(y_new, lhat, wrench, meas)
        stopping = self._active[1]
        loss_new = (rho_new * rho_new).sum(-1)
        decrease = loss - loss_new
        # Gain ratio (MNT 2004 eq. 2.18) for L_hat = |rho|^2: the predicted decrease is
        # L(0) - L(h) = h^T (lambda D h - g). NaN / inf trials give gain <= 0 or NaN: rejected.
        predicted = (step * (lam_d * step + grad)).sum(-1)
        gain = decrease / predicted
        accepted = factored & (predicted > 0) & (gain > 0)
        lam, nu = self.damping.update(lam, nu, accepted, gain)
        plateau = accepted & (decrease <= stopping.loss_rtol * loss)
        jt_new = jac_new.transpose(-1, -2)
        acc = accepted[:, None]
        y = torch.where(acc, y_new, y)
        loss = torch.where(accepted, loss_new, loss)
        jtj = torch.where(acc[..., None], matmul(jt_new, jac_new), jtj)
        grad = torch.where(acc, matmul(jt_new, rho_new[..., None])[..., 0], grad)
        # Step test on accepted steps only: |h| <= tol (|y| + tol) (MNT 2004 eq. 3.2b).
        tol = stopping.step_tol
        small = torch.linalg.vector_norm(step, dim=-1) <= tol * (
            torch.linalg.vector_norm(y, dim=-1) + tol
        )
        status = stopping.check(
            loss, grad.abs().amax(-1), accepted & small, plateau, lam >= LAMBDA_MAX
        )
        return y, jtj, grad, loss, lam, nu, status

    def _block(self, y, lhat, wrench, lam, nu, it0, steps: int, meas=None, carry=None):
        """``steps`` LM trial steps (:meth:`_iterate`) for every row from ``y``, a row's state
        frozen once it has a status: the one loop body of the solver, run eagerly by
        :meth:`_solve_rows` or as a compiled kernel (:mod:`~cdpr_fk.solvers.kernels`).

        Args:
            y: (B, 6 + m); lhat: (B, m); wrench: (B, 6) or ``None``; lam, nu: (B,) damping;
            it0: (1,) int64, the trial steps done before; steps: trial steps to take;
            meas: sensor readings by name (B, k); carry: ``(jtj, grad, loss)`` at
            ``y`` from the previous call (eager only), else :meth:`_begin` computes them and
            the start's tests apply where ``it0 == 0``.

        Returns:
            ``(y, loss, lam, nu, status, iters, history, jtj, grad)``: ``iters`` (B,) the trial
            step at which each row stopped (or ``it0 + steps``), ``history`` (steps,) row 0's
            loss after each step (for the per-iteration callbacks).
        """
        meas = meas or {}
        if carry is None:
            jtj, grad, loss, status = self._begin(y, lhat, wrench, meas)
            # the start's tests at the first call only; a later call continues a running problem
            status = torch.where(it0 == 0, status, 0)
            if self._rigid and not meas:
                status = self._unreachable(lhat, status, it0 == 0)
        else:
            jtj, grad, loss = carry
            status = torch.zeros_like(lam, dtype=torch.int64)
        iters = it0.expand_as(status)
        history = []
        for k in range(1, steps + 1):
            y_k, jtj_k, grad_k, loss_k, lam_k, nu_k, status_k = self._iterate(
                y, lhat, wrench, meas, jtj, grad, loss, lam, nu
            )
            status_k = self.stopping.cap(status_k, it0 + k)
            if carry is not None and k == 1:  # every row runs (the driver dropped the others)
                y, jtj, grad, loss, lam, nu = y_k, jtj_k, grad_k, loss_k, lam_k, nu_k
                iters, status = (it0 + k).expand_as(status_k), status_k
                history.append(loss[:1])
                continue
            run = status == 0
            y = torch.where(run[:, None], y_k, y)
            jtj = torch.where(run[:, None, None], jtj_k, jtj)
            grad = torch.where(run[:, None], grad_k, grad)
            loss, lam, nu = (
                torch.where(run, a, b) for a, b in ((loss_k, loss), (lam_k, lam), (nu_k, nu))
            )
            iters = torch.where(run, it0 + k, iters)
            status = torch.where(run, status_k, status)
            history.append(loss[:1])
        return y, loss, lam, nu, status, iters, torch.cat(history), jtj, grad

    def _unreachable(self, lhat, status, first=True):
        """``status`` with ``UNREACHABLE`` for the running rows whose lengths no pose can reach
        (rigid cables: decided up front, before any step; ``first`` (B,) or bool: at the start)."""
        far = geometrically_unreachable(self.robot, lhat) & (status == 0) & first
        return torch.where(far, int(Status.UNREACHABLE), status)

    def with_parts(self, objective: FKObjective, damping, stopping) -> LevenbergMarquardt:
        """A shallow copy of this solver minimising ``objective`` with ``damping`` and
        ``stopping`` (a compiled kernel traces one whose numbers are its inputs)."""
        clone = copy.copy(self)
        clone.objective, clone.robot, clone.mu = objective, objective.robot, objective.mu
        clone.damping, clone.stopping = damping, stopping
        clone._objectives = {(): (objective, stopping)}
        clone._active = clone._objectives[()]
        return clone

    def kernel(self, wrench: bool, look: bool = True, build: bool | None = None, sensors=()):
        """The compiled kernel of one-problem solves with (``wrench=True``) or without an
        external wrench and with the readings of ``sensors`` (names; a multi-sensor FK) or
        none (:mod:`~cdpr_fk.solvers.kernels`), or ``None`` (the eager loop): ``look`` on disk
        for it (and by the policy start or run its build), else only one found before."""
        if not self._use_kernels or get_kernel_policy() == "off" and not build:
            return None
        key = (bool(wrench), self.objective_for(tuple(sensors))[0].block_names)
        if key not in self._kernels:  # the plan (structure and numbers) once per variant
            self._kernels[key] = kernel_for(self, wrench, tuple(sensors))
        ref = self._kernels[key]
        return None if ref is None else ref.get(look, build)

    def kernel_states(self) -> dict[str, str]:
        """What became of the kernels this solver looked for, by kernel (``"used"``, or why it
        solved eagerly: :meth:`~cdpr_fk.solvers.kernels.KernelRef.state`)."""
        return ref_states(self._kernels.values())

    def _kernel(self, batch: int, device, wrench: bool, meas, look: bool):
        """The compiled kernel for this solve, or ``None``: one problem on the CPU."""
        if batch != 1 or device.type != "cpu":
            return None
        return self.kernel(wrench, look, sensors=tuple(meas))

    def _solve_flat(
        self, lhat, wrench, y, warm: bool, on_iteration=None, meas=None, look: bool = True
    ) -> FKResult:
        """LM on flattened inputs ``lhat`` (B, m), ``wrench`` (B, 6) or None, ``y`` (B, n),
        sensor readings ``meas`` by name (B, k), with the intra-op threads of
        :func:`~cdpr_fk.solvers.threads.solver_threads` for ``B`` rows; ``look``: for a
        kernel on disk (not inside a path)."""
        meas = meas or {}
        self._active = self.objective_for(tuple(meas))
        with solver_threads(y.shape[0], y.device):
            res = self._solve_rows(lhat, wrench, y, warm, on_iteration, meas, look)
        if self.objective.sagging:  # the exit's tension needs the lengths
            res.exit_tensions = self.objective.exit_tensions(res, lhat)
        return res

    def _solve_rows(self, lhat, wrench, y, warm: bool, on_iteration, meas, look) -> FKResult:
        """The LM loop of :meth:`_solve_flat`, the one driver: blocks of trial steps
        (:meth:`_block`) through the compiled kernel (one problem on the CPU, when there is
        one) or eagerly one step at a time; after each block the finished rows are written out
        and dropped, the per-iteration callbacks replayed and the time limit checked."""
        batch, device = y.shape[0], y.device
        kernel = self._kernel(batch, device, wrench is not None, meas, look)
        lam, nu = self.damping.start(batch, warm, y.dtype, device)
        if batch > 1:  # the finished rows' answers, by batch row
            out_y, out_loss = y.clone(), torch.zeros(batch, dtype=y.dtype, device=device)
            out_status = torch.zeros(batch, dtype=torch.int64, device=device)
            out_iters = torch.zeros(batch, dtype=torch.int64, device=device)
        rows = torch.arange(batch, device=device)
        t_max = self.stopping.time_limit_s
        limit = None if t_max is None else time.perf_counter() + t_max
        it0, carry = 0, None
        it = torch.zeros(1, dtype=torch.int64, device=device)
        if kernel is not None:  # one problem: its fixed inputs, the sensor readings in block order
            readings = tuple(meas[b.name] for b in self._active[0].extra_blocks)
            fixed = (() if wrench is None else (wrench,)) + readings
        while rows.shape[0]:  # (no rows: nothing to solve)
            it.fill_(it0)
            if kernel is not None:  # one problem: copies of what is fed back or kept
                out, steps = kernel.raw(y, lhat, lam, nu, it, *fixed), kernel.steps
                out = [x.clone() if i in (0, 2, 3) else x for i, x in enumerate(out)]
            else:
                out, steps = self._block(y, lhat, wrench, lam, nu, it, 1, meas, carry), 1
            y, loss, lam, nu, status, iters, history = out[:7]
            # the one host synchronisation of the block: rows done, steps taken
            if batch == 1:
                n_done, last = int(status.item() != 0), int(iters.item())
            else:
                done = status != 0
                n_done, last = torch.stack([done.sum(), iters.max()]).tolist()
            values = history[: last - it0].tolist() if on_iteration is not None else ()
            it0 += steps
            if n_done < rows.shape[0] and limit is not None and time.perf_counter() > limit:
                status = torch.where(status != 0, status, int(Status.TIME_LIMIT))
                n_done = rows.shape[0]
            if kernel is not None and n_done:  # out of the kernel's buffers before any callback
                loss, iters, status = (x.clone() for x in (loss, iters, status))
            for k, value in enumerate(values):  # (a callback may call a kernel of its own)
                on_iteration(it0 - steps + k + 1, value)
            if batch == 1 and n_done:  # one problem: its answer as it is
                return self._result(y, loss, iters, status)
            if n_done > 0:
                done = status != 0
                idx = rows[done]
                out_y[idx], out_loss[idx], out_status[idx] = y[done], loss[done], status[done]
                out_iters[idx] = iters[done]
            if n_done == rows.shape[0]:
                return self._result(out_y, out_loss, out_iters, out_status)
            carry = None if kernel is not None else (out[7], out[8], loss)
            if n_done > 0:
                keep = ~done
                rows, y, lhat, lam, nu = (v[keep] for v in (rows, y, lhat, lam, nu))
                carry = None if carry is None else tuple(v[keep] for v in carry)
                wrench = None if wrench is None else wrench[keep]
                meas = {k: v[keep] for k, v in meas.items()}
        return self._result(y, torch.zeros_like(lam), rows, rows)  # no rows

    def _result(self, out_y, out_loss, out_iters, out_status) -> FKResult:
        converged = _converged_table(out_status.device)[out_status]
        return FKResult(
            **self.objective.answer(out_y),  # pose, tensions (and a sagging cable's forces)
            loss=out_loss,
            iterations=out_iters,
            converged=converged,
            status=out_status,
        )
