"""Batched Levenberg–Marquardt solver of the forward geometrico-static problem (paper eq. 10).

It minimises the same homogenized objective as UFKNN,

.. math::
    \\hat{\\mathcal L}(y) = |\\rho(y)|^2, \\qquad y = (s, t) \\in \\mathbb R^{6 + m},

with the model's residual vector and analytic Jacobian
(:meth:`cdpr_fk.CableRobot.residuals_and_jacobian`), for ``B`` independent problems at once:
per-instance damping, per-instance acceptance, per-instance stopping and status. Finished rows
are dropped from the working set, so the slowest instance alone sets the cost of late
iterations.

The algorithm follows K. Madsen, H. B. Nielsen, O. Tingleff, *Methods for Non-Linear Least
Squares Problems*, 2nd ed., IMM DTU, 2004 ("MNT 2004"), Algorithm 3.16 with Marquardt's
scaling (§3.2): solve ``(J^T J + lambda diag(J^T J)) h = -J^T rho``, accept when the gain ratio
(eq. 2.18) is positive, update ``lambda`` with a :class:`~cdpr_fk.solvers.damping.DampingStrategy`
and stop per instance with a :class:`~cdpr_fk.solvers.stopping.StoppingRule`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence

import torch

from ..analysis.validity import flag_result
from ..data.paths import least_squares_tensions
from ..loops.callbacks import CallbackList, WaypointRecord
from ..model import CableRobot
from ..model.shapes import broadcast_shapes
from .damping import LAMBDA_MAX, DampingStrategy, NielsenDamping
from .result import FKResult, PathResult, Status
from .stopping import StoppingRule, _decision_table

__all__ = ["LevenbergMarquardt", "cold_start_pose"]

log = logging.getLogger(__name__)


def cold_start_pose(robot: CableRobot, lengths: torch.Tensor) -> torch.Tensor:
    """The documented cold start: level platform below the centroid of the exit points.

    The position is ``(c_x, c_y, z)`` with ``(c_x, c_y)`` the centroid of the exit points and
    ``z`` the mean over cables of the height at which cable ``i`` of measured length
    ``l_hat_i`` reaches anchor ``b_i`` of a level platform centred there:
    ``z_i = a_iz - b_iz - sqrt(max(l_hat_i^2 - |a_i,xy - c - b_i,xy|^2, (0.1 l_hat_i)^2))``.
    Orientation ``(0, 0, 0)``.

    Args:
        lengths: ``(B, m)`` unstrained lengths [m].

    Returns:
        ``(B, 6)`` poses [m, rad].
    """
    a, b = robot.exit_points, robot.anchor_points
    c = a[:, :2].mean(0)
    horizontal = ((a[:, :2] - c - b[:, :2]) ** 2).sum(-1)  # (m,)
    l2 = lengths**2
    drop = torch.sqrt(torch.maximum(l2 - horizontal, 0.01 * l2))
    z = (a[:, 2] - b[:, 2] - drop).mean(-1)
    pose = torch.zeros(lengths.shape[:-1] + (6,), dtype=lengths.dtype, device=lengths.device)
    pose[..., :2] = c
    pose[..., 2] = z
    return pose


class LevenbergMarquardt:
    """Batched, exact Levenberg–Marquardt FK solver and path tracker (the paper's ``lsqnonlin``).

    Minimises ``L_hat = |rho|^2`` (eq. 10) over ``y = (s, t)`` with the analytic Jacobian of the
    model. ``tol`` is the relative accepted-step tolerance (MATLAB ``StepTolerance``; Table 1:
    1e-10) and ``max_iters`` the cap on trial steps (Table 1: 2e5); the other tests live in
    ``stopping`` (see :class:`~cdpr_fk.solvers.stopping.StoppingRule` for what each means and why
    the defaults reach roundoff: pose errors ~1e-15 m on the paper's robot).

    Args:
        robot: the :class:`~cdpr_fk.CableRobot`.
        mu: penalty weight of the equilibrium term of eq. 10 (Table 1: 50).
        max_iters: overrides ``stopping.max_iters`` when given.
        tol: overrides ``stopping.step_tol`` when given.
        damping: a :class:`~cdpr_fk.solvers.damping.DampingStrategy`
            (default :class:`~cdpr_fk.solvers.damping.NielsenDamping`).
        stopping: a :class:`~cdpr_fk.solvers.stopping.StoppingRule`.
        flags: fill the physical flags of the result (slack, over-tension, stability) when
            :mod:`cdpr_fk.analysis.validity` provides them; ``False`` for raw throughput.
        compile: run each LM iteration through ``torch.compile`` (inductor). Eager torch at
            B = 1 is bound by kernel launches (~100 aten calls per model evaluation, ~70 more
            per iteration); the compiled iteration is 3–5x faster, but the first call (and the
            first call at a second batch size) compiles for ~40–60 s. Same results to roundoff.

    Example:
        >>> lm = LevenbergMarquardt(robot)                      # doctest: +SKIP
        >>> res = lm.solve(lengths, wrench, init_pose=previous)  # doctest: +SKIP
        >>> res.pose, res.tensions, res.converged, res.status_names
    """

    name = "lm"

    def __init__(
        self,
        robot: CableRobot,
        mu: float = 50.0,
        max_iters: int | None = None,
        tol: float | None = None,
        damping: DampingStrategy | None = None,
        stopping: StoppingRule | None = None,
        flags: bool = True,
        compile: bool = False,
    ) -> None:
        if not isinstance(robot, CableRobot):
            raise ValueError(f"robot must be a CableRobot, got {type(robot).__name__}")
        if not isinstance(mu, (int, float)) or not math.isfinite(mu) or mu <= 0:
            raise ValueError(f"mu must be a finite number > 0, got {mu!r}")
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
            stopping = StoppingRule(**{**stopping.__dict__, **overrides})
        self.robot = robot
        self.mu = float(mu)
        self.damping = damping
        self.stopping = stopping
        self.flags = bool(flags)
        self.compile = bool(compile)
        if self.compile:
            # Build the model's and the stopping rule's constant tables now, eagerly, so that
            # no compiled graph is traced while they are still being filled in.
            for gravity in (False, True):
                robot._constants(gravity)
            for names in (("finite",), ("step_stop", "plateau", "stall")):
                _decision_table(names, robot.device)
            # torch's default shape policy: the first batch size gets a specialised graph
            # (fastest for B = 1 tracking), a second one a dynamic graph for every size.
            self._begin = torch.compile(self._begin)
            self._iterate = torch.compile(self._iterate)

    def __repr__(self) -> str:
        return (
            f"LevenbergMarquardt(mu={self.mu:g}, damping={self.damping!r}, "
            f"stopping={self.stopping!r}, flags={self.flags}, compile={self.compile})"
        )

    # ------------------------------------------------------------------ input checks
    def _tensor(self, value, name: str, last: int) -> torch.Tensor:
        x = self.robot.as_tensor(value, name)
        if x.ndim == 0 or x.shape[-1] != last:
            what = f"{last} cables" if name == "lengths" else f"{last} values"
            raise ValueError(
                f"{name} must have shape (..., {last}) ({what} for this robot), "
                f"got {tuple(x.shape)}"
            )
        if not torch.isfinite(x).all():
            bad = (~torch.isfinite(x)).nonzero()[0].tolist()
            raise ValueError(f"{name} must be finite, found {x[tuple(bad)].item()} at {bad}")
        return x

    def _prepare(self, lengths, wrench, init_pose, init_tensions):
        """Validate and flatten the inputs to ``(B, .)``; return them and the batch shape."""
        m = self.robot.num_cables
        lhat = self._tensor(lengths, "lengths", m)
        if (lhat <= 0).any():
            bad = (lhat <= 0).nonzero()[0].tolist()
            raise ValueError(f"lengths must be > 0 [m], found {lhat[tuple(bad)].item()} at {bad}")
        batch = lhat.shape[:-1]
        parts = {"lengths": lhat}
        for name, value, last in (
            ("wrench", wrench, 6),
            ("init_pose", init_pose, 6),
            ("init_tensions", init_tensions, m),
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
        return torch.cat([pose, tensions], -1)

    # ------------------------------------------------------------------ public API
    def solve(self, lengths, wrench=None, init_pose=None, init_tensions=None) -> FKResult:
        """Forward kinematics of ``B`` independent problems (or one).

        Args:
            lengths: measured unstrained lengths ``(..., m)`` [m]; list, numpy or tensor.
            wrench: physical external wrench ``(..., 6)`` [N, N·m], base frame, about P;
                ``None`` means gravity alone, recomputed from the pose.
            init_pose: ``(..., 6)`` [m, rad] initial guess; ``None`` → :func:`cold_start_pose`
                (and the cold ``lambda_0`` of the damping strategy).
            init_tensions: ``(..., m)`` [N]; ``None`` → least-squares tensions of
                ``W(s0) t = w_e`` at the initial pose.

        Returns:
            :class:`~cdpr_fk.FKResult` with the batch shape of the inputs (unbatched inputs
            give unbatched fields).

        Raises:
            ValueError: non-finite inputs, non-positive lengths, wrong number of cables or
                mismatched batch shapes.
        """
        flat, batch = self._prepare(lengths, wrench, init_pose, init_tensions)
        y0 = self._start(flat["lengths"], flat["wrench"], flat["init_pose"], flat["init_tensions"])
        res = self._solve_flat(flat["lengths"], flat["wrench"], y0, warm=init_pose is not None)
        res = self._flag(res, flat["lengths"], flat["wrench"])
        if batch != (res.pose.shape[0],):
            res = FKResult(
                **{
                    k: None if v is None else v.reshape(batch + v.shape[1:])
                    for k, v in res.__dict__.items()
                }
            )
        return res

    def track(
        self, lengths, wrenches=None, init_pose=None, init_tensions=None, callbacks=()
    ) -> PathResult:
        """Track a path waypoint by waypoint, each warm-started from the last good solution.

        Waypoint 0 starts from ``init_pose`` / ``init_tensions`` (cold start when ``None``, see
        :meth:`solve`); waypoint ``k >= 1`` from the last converged waypoint (a failed one is
        kept, flagged, and skipped as a starting point). Callbacks receive ``on_step_end`` once
        per LM iteration with the loss after it (see :mod:`cdpr_fk.loops.callbacks`).

        Args:
            lengths: ``(N, m)`` unstrained lengths [m].
            wrenches: ``(N, 6)`` physical wrenches [N, N·m] or ``None`` (gravity alone).
            init_pose: ``(6,)``; init_tensions: ``(m,)``.
            callbacks: sequence of :class:`~cdpr_fk.loops.callbacks.Callback`.

        Returns:
            :class:`~cdpr_fk.PathResult` with ``solver="lm"``, an ``N``-row result, per-waypoint
            wall times ``time_s`` (``time_s[0]`` is also ``warmup_time_s``), and
            ``extra["loss_history"]``: per waypoint, the loss after each iteration.
        """
        m = self.robot.num_cables
        lhat = self._tensor(lengths, "lengths", m)
        if lhat.ndim != 2:
            raise ValueError(f"lengths must have shape (N, {m}), got {tuple(lhat.shape)}")
        if (lhat <= 0).any():
            bad = (lhat <= 0).nonzero()[0].tolist()
            raise ValueError(f"lengths must be > 0 [m], found {lhat[tuple(bad)].item()} at {bad}")
        n_way = lhat.shape[0]
        w_all = None
        if wrenches is not None:
            w_all = self._tensor(wrenches, "wrenches", 6)
            if w_all.shape != (n_way, 6):
                raise ValueError(f"wrenches must have shape ({n_way}, 6), got {tuple(w_all.shape)}")
        pose0 = None if init_pose is None else self._tensor(init_pose, "init_pose", 6)
        t0 = None if init_tensions is None else self._tensor(init_tensions, "init_tensions", m)
        for name, x in (("init_pose", pose0), ("init_tensions", t0)):
            if x is not None and x.ndim != 1:
                raise ValueError(f"{name} must be one vector, got shape {tuple(x.shape)}")
        cbs = CallbackList(callbacks)
        cbs.on_fit_start(self, self.name, n_way)
        rows, times, histories = [], [], []
        y_good = None
        for k in range(n_way):
            cbs.on_waypoint_start(self, self.name, k)
            history: list[float] = []

            def on_iteration(step, loss, _k=k, _h=history):
                _h.append(loss)
                cbs.on_step_end(self, self.name, _k, step, loss)

            start = time.perf_counter()
            lk = lhat[k : k + 1]
            wk = None if w_all is None else w_all[k : k + 1]
            if y_good is None:
                y0 = self._start(
                    lk,
                    wk,
                    None if pose0 is None else pose0[None],
                    None if t0 is None else t0[None],
                )
                warm = pose0 is not None
            else:
                y0, warm = y_good, True
            res = self._solve_flat(lk, wk, y0, warm=warm, on_iteration=on_iteration)
            elapsed = time.perf_counter() - start
            converged = bool(res.converged[0])
            if converged:
                y_good = torch.cat([res.pose, res.tensions], -1)
            else:
                log.warning(
                    "lm: waypoint %d not converged (%s, loss %.3g); next waypoint restarts from "
                    "the last converged one",
                    k,
                    Status(int(res.status[0])).name,
                    float(res.loss[0]),
                )
            rows.append(res)
            times.append(elapsed)
            histories.append(history)
            cbs.on_waypoint_end(
                self,
                WaypointRecord(
                    solver=self.name,
                    index=k,
                    pose=res.pose[0],
                    tensions=res.tensions[0],
                    loss=float(res.loss[0]),
                    iterations=int(res.iterations[0]),
                    converged=converged,
                    status=int(res.status[0]),
                    time_s=elapsed,
                ),
            )
        result = FKResult(
            **{k: torch.cat([getattr(r, k) for r in rows]) for k in _CORE_FIELDS},
        )
        result = self._flag(result, lhat, w_all)
        path = PathResult(
            solver=self.name,
            result=result,
            time_s=torch.tensor(times, dtype=torch.float64),
            warmup_time_s=times[0],
            warmup_steps=int(result.iterations[0]),
            extra={"loss_history": histories},
        )
        cbs.on_fit_end(self, path)
        return path

    # ------------------------------------------------------------------ internals
    def _flag(self, res: FKResult, lhat, wrench) -> FKResult:
        if not self.flags:
            return res
        return flag_result(self.robot, res, lhat, wrench)

    def _evaluate(self, y, lhat, wrench):
        return self.robot.residuals_and_jacobian(y[:, :6], y[:, 6:], lhat, wrench, self.mu)

    @staticmethod
    def _summary(status, loss):
        """``(rows done, loss of row 0)``: what the loop reads back from the device."""
        return torch.stack([(status != 0).sum().to(loss.dtype), loss[:1].sum()])

    def _begin(self, y, lhat, wrench):
        """Normal matrix, gradient, loss, status and summary at the starting point."""
        rho, jac = self._evaluate(y, lhat, wrench)
        jt = jac.transpose(-1, -2)
        jtj, grad, loss = jt @ jac, (jt @ rho[..., None])[..., 0], (rho * rho).sum(-1)
        finite = torch.isfinite(loss) & torch.isfinite(jtj).flatten(1).all(-1)
        status = self.stopping.initial(loss, grad.abs().amax(-1), finite)
        return jtj, grad, loss, status, self._summary(status, loss)

    def _iterate(self, y, lhat, wrench, jtj, grad, loss, lam, nu):
        """One LM trial step for every working row (MNT 2004, Algorithm 3.16).

        Returns the new ``(y, jtj, grad, loss, lam, nu)``, the status codes and the summary.
        """
        # Damped normal equations with Marquardt's scaling (MNT 2004 eq. 3.14). A failed
        # Cholesky factorisation (info != 0) makes the trial a rejected one, so the damping
        # strategy raises lambda for that row and the next iteration retries with more damping.
        lam_d = lam[:, None] * self.damping.scaling(jtj)
        chol, info = torch.linalg.cholesky_ex(jtj + torch.diag_embed(lam_d))
        step = torch.cholesky_solve(grad[..., None], chol)[..., 0]  # the step is h = -step
        y_new = y - step
        rho_new, jac_new = self._evaluate(y_new, lhat, wrench)
        loss_new = (rho_new * rho_new).sum(-1)
        decrease = loss - loss_new
        # Gain ratio (MNT 2004 eq. 2.18) for L_hat = |rho|^2: the predicted decrease is
        # L(0) - L(h) = h^T (lambda D h - g). NaN / inf trials give gain <= 0 or NaN: rejected.
        predicted = (step * (lam_d * step + grad)).sum(-1)
        gain = decrease / predicted
        accepted = (info == 0) & (predicted > 0) & (gain > 0)
        lam, nu = self.damping.update(lam, nu, accepted, gain)
        plateau = accepted & (decrease <= self.stopping.loss_rtol * loss)
        jt_new = jac_new.transpose(-1, -2)
        acc = accepted[:, None]
        y = torch.where(acc, y_new, y)
        loss = torch.where(accepted, loss_new, loss)
        jtj = torch.where(acc[..., None], jt_new @ jac_new, jtj)
        grad = torch.where(acc, (jt_new @ rho_new[..., None])[..., 0], grad)
        # Step test on accepted steps only: |h| <= tol (|y| + tol) (MNT 2004 eq. 3.2b).
        tol = self.stopping.step_tol
        small = torch.linalg.vector_norm(step, dim=-1) <= tol * (
            torch.linalg.vector_norm(y, dim=-1) + tol
        )
        status = self.stopping.check(
            loss, grad.abs().amax(-1), accepted & small, plateau, lam >= LAMBDA_MAX
        )
        return y, jtj, grad, loss, lam, nu, status, self._summary(status, loss)

    def _solve_flat(self, lhat, wrench, y, warm: bool, on_iteration=None) -> FKResult:
        """LM on flattened inputs ``lhat`` (B, m), ``wrench`` (B, 6) or None, ``y`` (B, n)."""
        batch = y.shape[0]
        device = y.device
        jtj, grad, loss, status, summary = self._begin(y, lhat, wrench)
        lam, nu = self.damping.start(batch, warm, y.dtype, device)

        # Finished rows are written to out_* and dropped; `rows` maps working to batch rows.
        out_y, out_loss = y.clone(), loss.clone()
        out_status = torch.zeros(batch, dtype=torch.int64, device=device)
        out_iters = torch.zeros(batch, dtype=torch.int64, device=device)
        rows = torch.arange(batch, device=device)
        iteration = 0
        while True:
            # The one host synchronisation of the iteration: how many rows are done (and,
            # for a single problem, its loss for the callbacks).
            n_done, loss_first = summary.tolist()
            if on_iteration is not None and iteration > 0:
                on_iteration(iteration, loss_first)
            if n_done > 0:
                done = status != 0
                idx = rows[done]
                out_y[idx], out_loss[idx], out_status[idx] = y[done], loss[done], status[done]
                out_iters[idx] = iteration
            if n_done == rows.shape[0]:
                break
            if n_done > 0:
                keep = ~done
                rows, y, lhat, jtj, grad, loss, lam, nu = (
                    v[keep] for v in (rows, y, lhat, jtj, grad, loss, lam, nu)
                )
                if wrench is not None:
                    wrench = wrench[keep]
            iteration += 1
            y, jtj, grad, loss, lam, nu, status, summary = self._iterate(
                y, lhat, wrench, jtj, grad, loss, lam, nu
            )
            if iteration >= self.stopping.max_iters:
                status = self.stopping.cap(status, iteration)
                summary = self._summary(status, loss)

        converged = torch.zeros(batch, dtype=torch.bool, device=device)
        for code in (Status.RESIDUAL_TOLERANCE, Status.STEP_TOLERANCE, Status.GRADIENT_TOLERANCE):
            converged |= out_status == int(code)
        return FKResult(
            pose=out_y[:, :6],
            tensions=out_y[:, 6:],
            loss=out_loss,
            iterations=out_iters,
            converged=converged,
            status=out_status,
        )


_CORE_FIELDS: Sequence[str] = ("pose", "tensions", "loss", "iterations", "converged", "status")
