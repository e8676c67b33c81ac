"""The fused batch-last LM: one compiled call per iteration of a fixed-size working set.

The batch-last path (:mod:`~cdpr_fk.solvers.lm_batched`) runs each LM iteration as about a
thousand element-wise torch operations, each a pass over the working set: at ``B = 10 000``
their fixed cost and their memory traffic are most of the time. Here one iteration of every
problem of a working set of :data:`SLOTS` — the trial step from the damped normal equations
(Cholesky), the model's residuals and Jacobian at the trial point (eq. 10,
:func:`~cdpr_fk.model.evaluation.evaluate_rows`), ``J^T J``, the gain ratio, the damping
update, the stopping tests (MNT 2004, Algorithm 3.16, eq. 3.14, 2.18), or, in the slots just
refilled, the start's evaluation and tests — is one graph of ``(B,)`` rows (:func:`fused_step`:
no tensor of more than one row inside, so inductor keeps every intermediate in registers),
compiled ahead of time into one kernel file by AOTInductor (its loop over the slots an OpenMP
loop on the solver's threads: a call holds the interpreter lock, so Python threads would take
turns) and kept on disk like the
one-problem kernels (:mod:`cdpr_fk.solvers.kernels`: the same cache, SHA-256 record, policy
``$CDPR_FK_KERNELS`` and background build; a missing kernel means the batch-last eager path now
and its build in the background). The driver (:func:`solve_fused`) keeps the working set full:
after every call, the problems that finished are written out and their slots take the next
problems; once every problem has started, the running ones move to the small kernel of
:data:`TAIL_SLOTS` (without it, the last :data:`~cdpr_fk.solvers.lm_batched.TAIL` finish on the
eager loop's step).
Answers equal the batch-last path's to roundoff (tested), statuses alike.
"""

from __future__ import annotations

import contextlib
import logging
import time

import torch

from ..core.results import Status
from ..model.evaluation import evaluate_rows
from ..model.linalg import gram_rows, packed_index, reduce_rows, spd_solve_rows, sum_rows
from ..model.structure import robot_spec
from . import kernels
from .damping import LAMBDA_MAX, FactorDamping, NielsenDamping
from .stopping import StoppingRule
from .working_set import WorkingSet

__all__ = [
    "KernelRunner",
    "SLOTS",
    "TAIL_SLOTS",
    "fused_enabled",
    "fused_kernel",
    "fused_kernel_for",
    "fused_kernels",
    "fused_step",
    "solve_fused",
]

log = logging.getLogger(__name__)

SLOTS = 4096
"""The working-set size of the fused kernel (its inputs' fixed batch size)."""
TAIL_SLOTS = 256
"""The working-set size of the second, small fused kernel, which finishes the last problems of
a batch (the slowest, up to twenty-odd steps) once at most this many are running: a call costs
a sixteenth of the large kernel's."""
INDUCTOR = {
    "cpp.simdlen": None,  # vector loops over the batch (the one-problem kernels' are scalar)
    "aot_inductor.allow_stack_allocation": False,  # buffers of SLOTS rows: on the heap
    "max_fusion_size": 100000,  # the whole step in one loop over the batch
    "cpp.threads": 2,  # that loop as an OpenMP parallel loop ...
    "cpp.dynamic_threads": True,  # ... on the caller's thread count (torch.set_num_threads)
}
"""Inductor settings of the fused kernel, over :mod:`~cdpr_fk.solvers.kernels`' own."""


def fused_step(lm, y, jtj, grad, loss, lam, nu, its, fresh, lhat, wrench=None):
    """One LM trial step of every slot of a working set (the batch-last ``_iterate``), or, in
    the slots where ``fresh`` is set, the start's evaluation and tests (``_admit``): the whole
    iteration as one graph of element-wise operations on ``(B,)`` rows (no reduction over a
    stacked axis, no gather: one loop over the batch when compiled), no host synchronisation.

    Shapes (batch-last): ``y (n, B)``, ``jtj (n (n + 1) / 2, B)``, ``grad (n, B)``, ``loss,
    lam, nu (B,)``, ``its (B,)`` int64, ``fresh (B,)`` bool, ``lhat (m, B)``, ``wrench (6, B)``
    or ``None``. Returns ``(y, jtj, grad, loss, lam, nu, its, status)``."""
    objective, stopping = lm._active
    n = y.shape[0]
    a, g, yr = jtj.unbind(0), grad.unbind(0), y.unbind(0)
    diag = [a[packed_index(i, i)] for i in range(n)]
    lam_d = [lam * d for d in lm.damping.diagonal_scaling_rows(diag)]  # MNT 2004 eq. 3.14
    step, factored = spd_solve_rows(a, g, lam_d)
    step = [torch.where(fresh, 0.0, h) for h in step]  # the start: no step
    y_new = [v - h for v, h in zip(yr, step, strict=True)]
    rho_new, jac_new = evaluate_rows(
        lm.robot, y_new, lhat.unbind(0), wrench, objective.mu, objective.tables
    )
    loss_new = sum_rows([r * r for r in rho_new])
    decrease = loss - loss_new
    predicted = sum_rows([h * (ld * h + gi) for h, ld, gi in zip(step, lam_d, g, strict=True)])
    gain = decrease / predicted  # MNT 2004 eq. 2.18
    accepted = factored & (predicted > 0) & (gain > 0)
    lam_u, nu_u = lm.damping.update(lam, nu, accepted, gain)
    plateau = accepted & (decrease <= stopping.loss_rtol * loss)
    jtj_new, grad_new = gram_rows(jac_new, rho_new)
    take = accepted | fresh
    y_out = [torch.where(take, b, c) for b, c in zip(y_new, yr, strict=True)]
    loss_out = torch.where(take, loss_new, loss)
    jtj_out = [torch.where(take, b, c) for b, c in zip(jtj_new, a, strict=True)]
    grad_out = [torch.where(take, b, c) for b, c in zip(grad_new, g, strict=True)]
    its_out = torch.where(fresh, its, its + 1)
    tol = stopping.step_tol  # MNT 2004 eq. 3.2b
    small = sum_rows([h * h for h in step]).sqrt() <= tol * (
        sum_rows([v * v for v in y_out]).sqrt() + tol
    )
    grad_inf = reduce_rows(torch.maximum, [v.abs() for v in grad_out])
    stall = lam_u >= LAMBDA_MAX
    status = stopping.decide(loss_out, grad_inf, None, accepted & small, plateau, stall)
    status = stopping.cap(status, its_out)
    finite = reduce_rows(torch.logical_and, [torch.isfinite(v) for v in [loss_new, *jtj_new]])
    start = stopping.decide(loss_new, grad_inf, finite, None, None, None)
    status = torch.where(fresh, start, status)
    lam_out, nu_out = torch.where(fresh, lam, lam_u), torch.where(fresh, nu, nu_u)
    stack = torch.stack
    return stack(y_out), stack(jtj_out), stack(grad_out), loss_out, lam_out, nu_out, its_out, status


# ---------------------------------------------------------------------------- the kernel


def fused_kernel_for(lm, wrench: bool, slots: int | None = None) -> kernels.KernelRef | None:
    """The kernel handle of :func:`fused_step` for ``lm`` (a :class:`LevenbergMarquardt`),
    with (``wrench=True``) or without an external wrench; ``None`` for a part a kernel does not
    know (logged). State inputs ``(y (n, S), jtj (n (n + 1) / 2, S), grad (n, S), loss, lam,
    nu (S,), its (S,) int64, fresh (S,) bool, lhat (m, S)[, wrench (6, S)])``, ``S`` =
    ``slots`` (default :data:`SLOTS`); then the solver's numbers (robot, ``mu``, damping,
    stopping)."""
    objective, stopping = lm.objective_for(())
    slots = SLOTS if slots is None else int(slots)
    try:
        spec = (
            "lm_fused",
            robot_spec(lm.robot),
            kernels._part_spec(lm.damping, (NielsenDamping, FactorDamping)),
            kernels._part_spec(stopping, (StoppingRule,)),
            bool(wrench),
            slots,
            tuple(sorted(INDUCTOR.items())),  # (a kernel of other settings is another file)
        )
    except TypeError as exc:
        log.info("no fused kernel for %s: %s; the batch-last eager path", lm.name, exc)
        return None
    robot, m = lm.robot, lm.robot.num_cables
    n, kw = 6 + m, {"dtype": robot.dtype, "device": robot.device}
    like = torch.ones((), **kw)
    numbers = kernels._robot_inputs(objective, wrench)
    numbers.update(kernels._floats("damping.", lm.damping.kernel_numbers(), like))
    numbers.update(kernels._floats("stopping.", stopping.kernel_numbers(), like))
    example = _example(n, m, wrench, kw, slots)

    def bind(nums):
        bound = kernels._objective_from(objective, nums, wrench)
        damping = kernels.with_fields(lm.damping, kernels._prefixed(nums, "damping."))
        rule = kernels.with_fields(stopping, kernels._prefixed(nums, "stopping."))
        clone = lm.with_parts(bound, damping, rule)
        return lambda *state_and_steps: fused_step(clone, *state_and_steps[:-1])

    def pack(*state):
        return state if wrench else (*state, None)

    where = f"robot {robot.name}, {slots} slots{kernels._WRENCH[wrench]}"
    what = f"fused batch LM kernel for {lm.name} ({where})"
    job = {"kind": "lm_fused", "mu": lm.mu, "wrench": bool(wrench), "slots": slots}
    return kernels.KernelRef(
        kernels.KernelPlan(
            "lmfused",
            spec,
            numbers,
            example,
            bind,
            pack,
            1,
            what,
            lambda: {**job, "robot": robot.replace(), "damping": lm.damping, "stopping": stopping},
            inductor=INDUCTOR,
        )
    )


def _example(n: int, m: int, wrench: bool, kw: dict, s: int) -> list:
    """Example state inputs of a kernel of ``s`` slots (a working set at its start)."""
    out = [torch.ones(n, s, **kw), torch.ones(n * (n + 1) // 2, s, **kw), torch.ones(n, s, **kw)]
    out += [torch.ones(s, **kw), torch.full((s,), 1e-3, **kw), torch.full((s,), 2.0, **kw)]
    out += [torch.zeros(s, dtype=torch.int64, device=kw["device"])]
    out += [torch.ones(s, dtype=torch.bool, device=kw["device"]), torch.ones(m, s, **kw)]
    return out + ([torch.zeros(6, s, **kw)] if wrench else [])


_enabled = True


@contextlib.contextmanager
def fused_kernels(enabled: bool):
    """A block in which batched solves use (``True``) or do not use (``False``: the batch-last
    eager path, as without a kernel on disk) the fused kernels — the LM's and the IGSP's
    (:class:`~.igsp_fused.FusedNewton`) — (process-wide; a benchmark's comparison of the two
    in one process)."""
    global _enabled
    previous, _enabled = _enabled, bool(enabled)
    try:
        yield
    finally:
        _enabled = previous


def fused_enabled() -> bool:
    """Whether batched solves may use fused kernels now (:func:`fused_kernels`)."""
    return _enabled


def fused_kernel(lm, wrench: bool, threads: int = 1, slots: int | None = None):
    """The fused kernel of ``lm`` of ``slots`` slots (default :data:`SLOTS`) as a function
    ``run(state) -> outputs`` (``run.slots``; each call's loop over the slots shared among
    ``threads`` OpenMP threads, the caller's torch thread count restored after), or ``None``
    (the batch-last eager path): looked for on disk and, by the kernel policy, its build
    started (:meth:`~cdpr_fk.solvers.kernels.KernelRef.get`)."""
    if not _enabled or lm.compile != "auto" or kernels.get_kernel_policy() == "off":
        return None
    slots = SLOTS if slots is None else int(slots)
    refs = lm._fused  # (on the solver: a handle's plan holds the solver)
    if (wrench, slots) not in refs:
        refs[wrench, slots] = fused_kernel_for(lm, wrench, slots)
    ref = refs[wrench, slots]
    bound = None if ref is None else ref.get()
    if bound is None:
        return None
    # the loaded file's own loader (one call at a time: a call holds the interpreter lock)
    return KernelRunner(bound.kernel._loader, bound.numbers, slots, max(1, int(threads)))


class KernelRunner:
    """A loaded fused kernel with a solver's numbers: ``run(state)`` on ``threads`` threads;
    ``slots`` its size (the fused LM's and the fused IGSP's, :mod:`~.igsp_fused`)."""

    def __init__(self, loader, numbers, slots: int, threads: int = 1) -> None:
        self.loader, self.numbers, self.slots, self.threads = loader, numbers, slots, threads

    def __call__(self, state):
        before = torch.get_num_threads()
        if before != self.threads:  # the kernel's OpenMP region takes torch's thread count
            torch.set_num_threads(self.threads)
        try:
            return self.loader.boxed_run([*state, *self.numbers])
        finally:
            if before != self.threads:
                torch.set_num_threads(before)


# ---------------------------------------------------------------------------- the driver
def solve_fused(lm, runs, inputs, lo: int, hi: int, warm: bool, out, limit, tail) -> None:
    """Problems ``lo:hi`` of ``inputs`` (``lhat (B, m)``, ``wrench (B, 6)`` or ``None``, first
    guesses or ``None``) by the fused kernels ``runs`` (:func:`fused_kernel`: the large one and
    the :data:`TAIL_SLOTS` one, or ``None``), their answers written to ``out``
    (:class:`~cdpr_fk.solvers.lm_batched._Answers`): a full working set, each finished
    problem's slot refilled with the next problem at once; once every problem has started, the
    running ones move to the small kernel when they fit (and finish there; ``runs`` may be the
    small kernel twice: then it does all the work); without it, at
    most ``tail[0]`` running finish by ``tail[1](lm, work, out, limit)`` (the eager loop's
    step, on a working set of :mod:`~cdpr_fk.solvers.lm_batched`). ``limit``: the time limit
    (``perf_counter``), or ``None``."""
    run, small = runs
    work = _Slots(lm, inputs, lo, hi, warm, run.slots)
    while True:
        state = run(work.state())
        status = state[7]
        if lm._rigid:  # the up-front reachability test of rigid cables, at a problem's start
            status = torch.where(work.fresh & (status == 0), work.pre, status)
        work.take(state)
        if limit is not None and time.perf_counter() > limit:
            status = torch.where(status != 0, status, int(Status.TIME_LIMIT))
            work.retire(status != 0, status, out)
            out.expire(lm, inputs, work.admitted, hi, run.slots)
            return
        idx, live = work.retire(status != 0, status, out)
        if work.admitted == hi:
            if not live:
                return
            if small is not None and run is not small and live <= small.slots:
                work.compact(small.slots)
                run = small
                continue
            if small is None and live <= tail[0]:
                tail[1](lm, work.subset(work.rows >= 0), out, limit)
                return
        work.refill(idx)


class _Slots(WorkingSet):
    """The working set of :func:`solve_fused`: the kernel's state by slot (batch-last), the
    problem of each slot and which were just filled (:class:`~.working_set.WorkingSet`)."""

    SLOT_STATE = ("y", "jtj", "grad", "loss", "lam", "nu", "its", "lhat", "wrench", "pre")

    def __init__(self, lm, inputs, lo: int, hi: int, warm: bool, s: int) -> None:
        self.lm, self.inputs = lm, inputs
        lhat = inputs[0]
        m, n, kw = lhat.shape[1], 6 + lhat.shape[1], {"dtype": lhat.dtype, "device": lhat.device}
        self._start_slots(s, lo, hi, lhat.device)
        self.y, self.grad = torch.zeros(n, s, **kw), torch.zeros(n, s, **kw)
        self.jtj, self.loss = torch.zeros(n * (n + 1) // 2, s, **kw), torch.zeros(s, **kw)
        self.lam0, self.nu0 = lm.damping.start(s, warm, lhat.dtype, lhat.device)
        self.lam, self.nu = self.lam0.clone(), self.nu0.clone()
        self.its = torch.zeros(s, dtype=torch.int64, device=lhat.device)
        self.lhat = lhat[lo : lo + 1].T.expand(m, s).contiguous()  # empty slots: a real problem
        wrench = inputs[1]
        self.wrench = None if wrench is None else wrench[lo : lo + 1].T.expand(6, s).contiguous()
        self.pre = torch.zeros(s, dtype=torch.int64, device=lhat.device)
        self.y[:] = lm._start(*(None if x is None else x[lo : lo + 1] for x in inputs)).T
        self.refill(torch.arange(s, device=lhat.device))

    def state(self) -> list:
        """The kernel's state inputs."""
        out = [self.y, self.jtj, self.grad, self.loss, self.lam, self.nu, self.its, self.fresh]
        return out + [self.lhat] + ([] if self.wrench is None else [self.wrench])

    def take(self, outputs) -> None:
        """The kernel's outputs as the new state."""
        self.y, self.jtj, self.grad, self.loss, self.lam, self.nu, self.its = outputs[:7]

    def retire(self, done, status, out) -> tuple[torch.Tensor, int]:
        """Write the problems of the ``done`` slots to ``out``; ``(those slots, problems still
        running)``."""
        idx, rows = self.finish(done)
        if idx.numel():
            out.y[rows] = self.y[:, idx].T
            out.loss[rows], out.iters[rows] = self.loss[idx], self.its[idx]
            out.status[rows] = status[idx]
        return idx, self.live()

    def refill(self, idx: torch.Tensor) -> None:
        """The next problems into the slots ``idx`` (as many as are left); none is fresh else."""
        admitted = self.admit(idx)
        if admitted is None:
            return
        (block, slots), lm = admitted, self.lm
        part = [None if x is None else x[block] for x in self.inputs]
        k = slots.numel()
        self.y[:, slots] = lm._start(*part).T
        self.lhat[:, slots] = part[0].T
        if self.wrench is not None:
            self.wrench[:, slots] = part[1].T
        self.lam[slots], self.nu[slots], self.its[slots] = self.lam0[:k], self.nu0[:k], 0
        if lm._rigid:
            zero = torch.zeros(k, dtype=torch.int64, device=idx.device)
            self.pre[slots] = lm._unreachable(part[0], zero)

    def subset(self, keep: torch.Tensor) -> dict:
        """The slots ``keep`` as a working set of :mod:`~cdpr_fk.solvers.lm_batched`."""
        names = ("y", "jtj", "grad", "loss", "lam", "nu", "its", "lhat", "wrench", "rows")
        return {k: None if getattr(self, k) is None else getattr(self, k)[..., keep] for k in names}
