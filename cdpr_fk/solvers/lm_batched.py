"""The batch-last path of :class:`~cdpr_fk.solvers.lm.LevenbergMarquardt` for large batches.

The same algorithm as the solver's eager loop (MNT 2004, Algorithm 3.16 with Marquardt's
scaling; the same damping strategy, stopping rule and statuses), on the same model, stored
*batch-last*: each unknown, residual and matrix entry is a row of ``B`` contiguous numbers, so
that every operation of an iteration is one element-wise pass over the batch
(:func:`~cdpr_fk.model.evaluation.evaluate_batch_last` for the residuals and Jacobian,
:func:`~cdpr_fk.model.linalg.gram_batch_last` for ``J^T J`` and ``J^T rho``,
:func:`~cdpr_fk.model.linalg.spd_solve_batch_last` for the damped normal equations) instead of
many tiny batched matrix calls. At most :data:`CHUNK` problems are worked on at once (bounded
memory for any ``B``: one working set, the answers of all): finished problems leave the working
set after every iteration, as in the eager loop, and once it has shrunk to half, the next
problems join it, so that the few slow problems of each chunk do not each cost a tail of
near-empty iterations; the last :data:`TAIL` finish on the eager loop's own step. With ``k``
solver threads, ``k`` Python threads solve ``k`` parts of the batch. Where its fused kernels
are on disk (:mod:`~cdpr_fk.solvers.lm_fused`), one driver runs each iteration of a working set
as one compiled call instead, its loop over the slots on the ``k`` threads. Each problem's answer is
the eager loop's to roundoff (its own operations, in another order; no problem's numbers
depend on which others share its set).
"""

from __future__ import annotations

import concurrent.futures
import functools
import itertools
import time

import torch

from ..core.results import FKResult, Status
from ..model import ElasticCable, RigidCable
from ..model.evaluation import evaluate_batch_last
from ..model.linalg import gram_batch_last, packed_lower, spd_solve_batch_last
from . import lm_fused
from .damping import LAMBDA_MAX, DampingStrategy

__all__ = ["CHUNK", "GPU_CHUNK", "MIN_BATCH", "TAIL", "applies", "solve_batch_last"]

MIN_BATCH = 256
"""Batches of at least this many problems take the batch-last path (smaller ones the eager
loop, one problem the compiled kernel): at 256 both take the same time, at 1000 the batch-last
path 1.5x less."""
CHUNK = 4096
"""The most problems worked on at once on the CPU: large enough that each operation's fixed cost
is small against its pass over the batch, small enough that the working set stays in the
caches (on a 2-core EPYC, B = 10 000: 2048 to 8192 within 15 % of each other, 1024 1.4x
slower; from 8192 on, temporaries of several MiB come back from the allocator as fresh pages)."""
GPU_CHUNK = 1 << 18
"""The same on a GPU, where an operation's fixed cost is a kernel launch."""
TAIL = 128
"""Once no problem is waiting and at most this many are still running, they finish on the
eager loop's own step (batch-first), whose fixed cost per step is a fraction of this path's."""


def applies(lm, batch: int, meas, on_iteration) -> bool:
    """Whether ``lm`` solves ``batch`` problems on the batch-last path: ``compile="auto"``, at
    least :data:`MIN_BATCH` problems, fixed exit points, a rigid or elastic cable, no sensor
    blocks, Marquardt's scaling of :class:`DampingStrategy` and no per-iteration callback
    (every other case runs the eager loop)."""
    robot = lm.robot
    return (
        lm.compile == "auto"
        and batch >= MIN_BATCH
        and robot.pulleys is None
        and type(robot.cable) in (RigidCable, ElasticCable)
        and not meas
        and not lm.objective.extra_blocks
        and type(lm.damping).scaling is DampingStrategy.scaling
        and on_iteration is None
    )


def solve_batch_last(lm, lhat, wrench, init_pose, init_tensions, warm: bool) -> FKResult:
    """Solve ``B`` problems (flattened inputs ``lhat`` (B, m), ``wrench`` (B, 6) or ``None``,
    first guesses (B, 6) / (B, m) or ``None``); the :class:`FKResult` of the eager loop.

    With the fused kernels (:mod:`~cdpr_fk.solvers.lm_fused`, when on disk), one driver whose
    kernel calls share their loop over the slots among the ``k`` intra-op threads
    (:func:`~cdpr_fk.solvers.threads.solver_threads`' choice for this batch; a call holds the
    interpreter lock, so Python threads would take turns). Without them, with ``k > 1`` and at
    least ``k`` working sets of problems, ``k`` Python threads solve ``k`` contiguous parts of the batch,
    each on one intra-op thread (the operations are too small to share; torch releases the
    interpreter lock inside each). ``lm``'s stopping rule's
    ``time_limit_s`` counts for the whole call: the problems still running, or not started,
    when it is over get ``TIME_LIMIT``."""
    lm._active = lm.objective_for(())
    batch, n = lhat.shape[0], 6 + lhat.shape[1]
    inputs = (lhat, wrench, init_pose, init_tensions)
    out = _Answers(lhat, batch, n)
    threads = torch.get_num_threads()
    parts = max(1, min(threads, batch // CHUNK)) if lhat.is_cpu else 1
    chunk = CHUNK if lhat.is_cpu else GPU_CHUNK
    solve = _solve_range
    runs = _fused_kernels(lm, wrench is not None, threads, batch) if lhat.is_cpu else None
    t_max = lm.stopping.time_limit_s  # (from here: a kernel's first load is not the solve's)
    limit = None if t_max is None else time.perf_counter() + t_max
    if runs is not None:  # one driver; the kernel's loop over the slots on the threads
        solve, parts = functools.partial(_fused_range, runs), 1
    bounds = [batch * k // parts for k in range(parts + 1)]
    if parts == 1:
        solve(lm, inputs, 0, batch, warm, out, limit, chunk)
    else:
        with concurrent.futures.ThreadPoolExecutor(parts) as pool:
            jobs = [
                pool.submit(_one_thread, solve, lm, inputs, lo, hi, warm, out, limit, chunk)
                for lo, hi in itertools.pairwise(bounds)
            ]
            for job in jobs:
                job.result()
    return lm._result(out.y, out.loss, out.iters, out.status)


def _one_thread(solve, *args) -> None:
    """``solve`` (:func:`_solve_range`) on one intra-op thread (torch's
    count is process-wide: every part sets one; :func:`~cdpr_fk.solvers.threads.solver_threads`
    restores the caller's after the solve)."""
    torch.set_num_threads(1)
    solve(*args)


def _fused_kernels(lm, wrench: bool, threads: int, batch: int):
    """The fused kernels for ``batch`` problems (their working sets full), each call's loop over
    the slots on ``threads`` threads: the large one (from half its slots on) and the small one,
    or the small one alone (from its slots on; then it also finishes the last problems), or
    ``None`` (the batch-last eager path)."""
    if batch < lm_fused.TAIL_SLOTS:
        return None
    small = lm_fused.fused_kernel(lm, wrench, threads, lm_fused.TAIL_SLOTS)
    large = None
    if batch >= lm_fused.SLOTS // 2:
        large = lm_fused.fused_kernel(lm, wrench, threads)
    if large is not None:
        return large, small
    return None if small is None else (small, small)


def _fused_range(runs, lm, inputs, lo: int, hi: int, warm: bool, out, limit, chunk: int) -> None:
    """Problems ``lo:hi`` by the fused kernels ``runs`` (``(large, small)``, ``(large, None)`` or
    ``(small, small)``: :func:`~cdpr_fk.solvers.lm_fused.solve_fused`; the working set is the
    kernels', not ``chunk``); without the small one, the last :data:`TAIL` on the eager step,
    on one intra-op thread (its small operations gain nothing from more)."""
    lm_fused.solve_fused(lm, runs, inputs, lo, hi, warm, out, limit, (TAIL, _finish_one_thread))


def _finish_one_thread(lm, work, out, limit) -> None:
    """:func:`_finish_eager` on one intra-op thread, the caller's count restored after."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _finish_eager(lm, work, out, limit)
    finally:
        torch.set_num_threads(before)


def _solve_range(lm, inputs, lo: int, hi: int, warm: bool, out, limit, chunk: int) -> None:
    """Problems ``lo:hi`` of ``inputs``, their answers written to ``out``: a working set of at
    most ``chunk``, refilled when it has shrunk to half, the last :data:`TAIL` on the eager
    loop's step."""
    work, admitted = None, lo
    while True:
        if admitted < hi and (work is None or work["rows"].shape[0] <= chunk // 2):
            size = chunk - (0 if work is None else work["rows"].shape[0])
            block = slice(admitted, min(hi, admitted + size))
            new = _admit(lm, inputs, block, warm, out)
            admitted = block.stop
            work = new if work is None else {k: _cat(work[k], v) for k, v in new.items()}
        active = 0 if work is None else work["rows"].shape[0]
        if admitted == hi and active <= TAIL:  # the last few: the eager loop's own steps
            if active:
                _finish_eager(lm, work, out, limit)
            return
        if not active:
            continue
        status = _iterate(lm, work)
        if limit is not None and time.perf_counter() > limit:
            status = torch.where(status != 0, status, int(Status.TIME_LIMIT))
            out.retire(work, status)
            out.expire(lm, inputs, admitted, hi, chunk)
            return
        work = out.retire(work, status)


def _finish_eager(lm, work: dict, out: _Answers, limit) -> None:
    """Finish the problems of ``work`` with the eager loop's step
    (:meth:`~cdpr_fk.solvers.lm.LevenbergMarquardt._block`, batch-first, from their state:
    ``y``, damping, ``J^T J``, ``J^T rho``, loss, steps taken), whose fixed cost per step is a
    fraction of the batch-last one's: the few slow problems of a batch cost little."""
    rows, n = work["rows"], work["y"].shape[0]
    low_r, low_c, _ = packed_lower(n, rows.device)
    packed = work["jtj"].T
    jtj = packed.new_empty(rows.shape[0], n, n)
    jtj[:, low_r, low_c], jtj[:, low_c, low_r] = packed, packed
    y, grad, lhat = (work[k].T.contiguous() for k in ("y", "grad", "lhat"))
    wrench = None if work["wrench"] is None else work["wrench"].T.contiguous()
    lam, nu, its, carry = work["lam"], work["nu"], work["its"], (jtj, grad, work["loss"])
    while True:
        y, loss, lam, nu, status, its, _, jtj, grad = lm._block(
            y, lhat, wrench, lam, nu, its, 1, None, carry
        )
        if limit is not None and time.perf_counter() > limit:
            status = torch.where(status != 0, status, int(Status.TIME_LIMIT))
        done = status != 0
        if bool(done.any()):
            idx = rows[done]
            out.y[idx], out.loss[idx], out.iters[idx] = y[done], loss[done], its[done]
            out.status[idx] = status[done]
            if bool(done.all()):
                return
            keep = ~done
            rows, y, lhat, lam, nu, its, jtj, grad, loss = (
                v[keep] for v in (rows, y, lhat, lam, nu, its, jtj, grad, loss)
            )
            wrench = None if wrench is None else wrench[keep]
        carry = (jtj, grad, loss)


def _cat(a, b):
    return None if a is None else torch.cat([a, b], -1)


class _Answers:
    """The answers by problem ``(y (B, n), loss, iterations, status)``, written as problems
    finish."""

    def __init__(self, lhat, batch: int, n: int) -> None:
        self.y = lhat.new_empty(batch, n)
        self.loss = lhat.new_zeros(batch)
        self.iters = torch.zeros(batch, dtype=torch.int64, device=lhat.device)
        self.status = torch.zeros(batch, dtype=torch.int64, device=lhat.device)

    def retire(self, work: dict, status: torch.Tensor) -> dict:
        """Write the problems of ``work`` whose ``status`` is set; the rest of ``work``."""
        done = status != 0
        n_done = int(done.sum())
        if not n_done:
            return work
        idx = work["rows"][done]
        self.y[idx] = work["y"][:, done].T
        self.loss[idx], self.iters[idx] = work["loss"][done], work["its"][done]
        self.status[idx] = status[done]
        keep = (~done).nonzero()[:, 0]
        return {k: None if v is None else v.index_select(-1, keep) for k, v in work.items()}

    def expire(self, lm, inputs, admitted: int, hi: int, chunk: int) -> None:
        """Problems ``admitted:hi``, not started before the time limit: ``TIME_LIMIT`` at their
        start (computed ``chunk`` at a time)."""
        for lo in range(admitted, hi, chunk):
            part = slice(lo, min(lo + chunk, hi))
            self.y[part] = lm._start(*(None if x is None else x[part] for x in inputs))
            self.status[part] = int(Status.TIME_LIMIT)


def _admit(lm, inputs, block: slice, warm: bool, out: _Answers) -> dict:
    """The working state of problems ``block`` at their start (the eager loop's ``_begin``:
    ``J^T J``, ``J^T rho``, loss and the start's tests); those stopped by the tests are
    written to ``out`` at once."""
    objective, stopping = lm._active
    lhat, wrench, pose, tens = (None if x is None else x[block] for x in inputs)
    y = lm._start(lhat, wrench, pose, tens).T.contiguous()
    lhat, wrench = lhat.T.contiguous(), None if wrench is None else wrench.T.contiguous()
    rho, jac = evaluate_batch_last(lm.robot, y, lhat, wrench, objective.mu, objective.tables)
    jtj, grad = gram_batch_last(jac, rho)
    loss = (rho * rho).sum(0)
    finite = torch.isfinite(loss) & torch.isfinite(jtj).all(0)
    status = stopping.initial(loss, grad.abs().amax(0), finite)
    if lm._rigid:
        status = lm._unreachable(lhat.T, status)
    lam, nu = lm.damping.start(y.shape[1], warm, y.dtype, y.device)
    rows = torch.arange(block.start, block.stop, device=y.device)
    its = torch.zeros_like(rows)
    work = dict(rows=rows, its=its, y=y, jtj=jtj, grad=grad, loss=loss, lam=lam, nu=nu)
    work.update(lhat=lhat, wrench=wrench)
    return out.retire(work, status)


_DIAGONAL: dict = {}


def _diagonal(n: int, device) -> torch.Tensor:
    """The packed indices of the diagonal of an ``n x n`` matrix (:func:`packed_lower`)."""
    key = (n, device)
    if key not in _DIAGONAL:
        _DIAGONAL[key] = torch.stack([c[0] for c in packed_lower(n, device)[2]])
    return _DIAGONAL[key]


def _iterate(lm, work: dict) -> torch.Tensor:
    """One LM trial step of every problem of ``work`` (updated in place), the eager loop's
    ``_iterate`` (MNT 2004, Algorithm 3.16, eq. 3.14 and 2.18) on batch-last stacks; returns
    the status codes."""
    objective, stopping = lm._active
    y, jtj, grad, loss, lam = (work[k] for k in ("y", "jtj", "grad", "loss", "lam"))
    diag = _diagonal(y.shape[0], y.device)
    lam_d = lam * DampingStrategy.diagonal_scaling(jtj.index_select(0, diag), 0)  # (n, B)
    step, factored = spd_solve_batch_last(jtj, grad, shift=lam_d)  # h = -step
    y_new = y - step
    rho_new, jac_new = evaluate_batch_last(
        lm.robot, y_new, work["lhat"], work["wrench"], objective.mu, objective.tables
    )
    loss_new = (rho_new * rho_new).sum(0)
    decrease = loss - loss_new
    predicted = (step * (lam_d * step + grad)).sum(0)
    gain = decrease / predicted
    accepted = factored & (predicted > 0) & (gain > 0)
    work["lam"], work["nu"] = lm.damping.update(lam, work["nu"], accepted, gain)
    plateau = accepted & (decrease <= stopping.loss_rtol * loss)
    jtj_new, grad_new = gram_batch_last(jac_new, rho_new)
    if bool(accepted.all()):  # (most steps near the answer): the new state as it is
        y, loss, jtj, grad = y_new, loss_new, jtj_new, grad_new
    else:
        y, loss = torch.where(accepted, y_new, y), torch.where(accepted, loss_new, loss)
        jtj, grad = torch.where(accepted, jtj_new, jtj), torch.where(accepted, grad_new, grad)
    work.update(y=y, loss=loss, jtj=jtj, grad=grad)
    work["its"] = its = work["its"] + 1
    tol = stopping.step_tol
    small = (step * step).sum(0).sqrt() <= tol * ((y * y).sum(0).sqrt() + tol)
    status = stopping.check(
        loss, grad.abs().amax(0), accepted & small, plateau, work["lam"] >= LAMBDA_MAX
    )
    return stopping.cap(status, its)
