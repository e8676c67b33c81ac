"""The IGSP's Newton iterations as one compiled call per few line-search trials of a working set.

The eager Newton of :func:`cdpr_fk.model.inverse_geometrico_static`
(:func:`~cdpr_fk.model.igsp.newton_iterations`) runs each step and each group of line-search
trials as some hundred torch operations on the rows still active: on a workspace map's batch
their fixed cost is most of the time. Here every slot of a working set of up to :data:`SLOTS`
rows takes :data:`TRIALS` line-search trials per call (:func:`igsp_step`: the residual at each
trial step length, and at the first that decreases it the model's equilibrium block and its
Jacobian (eq. 4-5, :func:`~cdpr_fk.model.evaluation.evaluate_rows`), the next Newton direction
and the stopping tests), one graph of ``(B,)`` rows compiled ahead of time into one kernel file
like the fused LM's (:mod:`~cdpr_fk.solvers.lm_fused`: the same cache, policy, background build
and OpenMP loop over the slots). The kernel takes any working-set size (one symbolic batch size,
from :data:`~cdpr_fk.solvers.kernels.MIN_DYNAMIC_BATCH` on): a slot whose row ended takes the
next row, and once every row has started the working set shrinks to the rows still running.

The iterations are the eager ones: the minimum-norm Newton step in the scaled unknowns
``z = (angles, t / (m_E g))`` (by Gaussian elimination with partial pivoting for a square
system, ``m = 4`` and ``m = 3`` with the yaw, as the eager LU; for ``m > 4`` through the
Cholesky factor of ``J J^T``, where the eager Newton calls LAPACK's ``gelsd``: the same step
where ``J`` is well conditioned, a less accurate one near a rank-deficient ``J``), the step lengths
``1, 1/2, ..., 2^-12`` in that order, the first that decreases ``|W t - w_e|`` taken; a row
ends converged, stalled (no decrease), not finite or at ``max_iters`` steps, as eagerly; a row
whose Newton matrix is singular finishes on the eager Newton (its least-squares step). Answers
equal the eager ones to roundoff, and so does nearly every row's outcome (tested; a row on a
marginal Newton path may take another step count, or end the other way). A robot a kernel does
not know (swivel pulleys, sagging cables), a batch of fewer than :data:`MIN_BATCH` rows, a GPU,
or a missing kernel (its build then starts in the background, by the kernel policy) take the
eager Newton.
"""

from __future__ import annotations

import logging
import weakref

import torch

from ..model import FKObjective
from ..model.evaluation import evaluate_rows
from ..model.igsp import MAX_HALVINGS, IGSPBatch, newton_iterations
from ..model.linalg import gram_rows, lu_solve_rows, reduce_rows, spd_solve_rows, sum_rows
from ..model.structure import objective_from_numbers, robot_numbers, robot_spec
from . import kernels, lm_fused
from .working_set import WorkingSet

__all__ = ["MIN_BATCH", "SLOTS", "FusedNewton", "igsp_kernel_for", "igsp_step"]

log = logging.getLogger(__name__)

SLOTS = 4096
"""The largest working set (its size shrinks with the running rows once all have started)."""
MIN_BATCH = 256
"""A batch of fewer rows takes the eager Newton."""
TRIALS = 4
"""The step lengths a kernel call tries (residuals alone; the Jacobian at the one taken)."""

RUNNING, CONVERGED, STALLED, NOT_FINITE, CAPPED, SINGULAR = range(6)
"""A slot's status after a call: still running, or why its row ended (``SINGULAR``: its Newton
matrix, the row goes on eagerly)."""


def igsp_step(
    robot,
    tab,
    solve_yaw: bool,
    z,
    d,
    res,
    alpha,
    halvings,
    its,
    fresh,
    p,
    psi,
    wrench,
    threshold,
    max_iters,
):
    """:data:`TRIALS` line-search trials of every slot of a working set, or, where ``fresh``,
    the start's evaluation (no step): one graph of element-wise operations on ``(B,)`` rows.

    The step lengths ``alpha, alpha / 2, ...`` are tried along ``d`` (those shorter than
    ``2^-12`` not at all); at the first that decreases the residual (or at a fresh start) the
    model's equilibrium block and its Jacobian give the next Newton step and the stopping
    tests.

    Shapes (batch-last, ``n = k + m`` unknowns, ``k`` angles): ``z (n, B)`` the point
    ``(angles [rad], t [N])``, ``d (n, B)`` its Newton step, ``res (B,)`` its residual
    ``|W t - w_e|`` [N], ``alpha (B,)`` the next step length to try, ``halvings (B,)`` int64
    the trials failed along ``d``, ``its (B,)`` int64 the steps taken, ``fresh (B,)`` bool,
    ``p (3, B)`` [m], ``psi (B,)`` [rad], ``wrench (6, B)`` [N, N·m] or ``None`` (gravity);
    ``threshold`` () [N], ``max_iters`` () (a float). Returns ``(z, d, res, alpha, halvings,
    its, status)`` (status: :data:`RUNNING` ... :data:`SINGULAR`)."""
    k = 3 if solve_yaw else 2
    weight = robot.weight
    zr, dr = z.unbind(0), d.unbind(0)
    found, step = fresh, torch.zeros_like(alpha)
    for g in range(TRIALS):  # the first decrease among this call's step lengths
        a = alpha * 0.5**g
        f, _ = _equilibrium(
            robot, tab, k, [v + a * h for v, h in zip(zr, dr, strict=True)], p, psi, wrench
        )
        r = sum_rows([v * v for v in f]).sqrt()
        take = ~found & (halvings + g <= MAX_HALVINGS) & torch.isfinite(r) & (r < res)
        step, found = torch.where(take, a, step), found | take
    trial = [torch.where(fresh, v, v + step * h) for v, h in zip(zr, dr, strict=True)]
    f, jac = _equilibrium(robot, tab, k, trial, p, psi, wrench)
    r = sum_rows([v * v for v in f]).sqrt()
    scale = [1.0] * k + [weight] * (len(zr) - k)  # z = (angles, t / (m_E g))
    columns = [*range(3, 3 + k), *range(6, 6 + len(zr) - k)]
    js = [[row[c] * (weight * s) for c, s in zip(columns, scale, strict=True)] for row in jac]
    x, ok = _min_norm(js, f)
    d_new = [-v * s for v, s in zip(x, scale, strict=True)]
    accepted = found
    halv = torch.where(accepted, 0, halvings + TRIALS)
    stalled = ~accepted & (halv > MAX_HALVINGS)
    its_new = its + ((accepted | stalled) & ~fresh).to(its.dtype)
    z_out = torch.stack([torch.where(accepted, a, b) for a, b in zip(trial, zr, strict=True)])
    d_out = torch.stack([torch.where(accepted, a, b) for a, b in zip(d_new, dr, strict=True)])
    res_out = torch.where(accepted, r, res)
    alpha_out = torch.where(accepted, 1.0, alpha * 0.5**TRIALS)
    status = torch.where(accepted & ~ok, SINGULAR, RUNNING)
    status = torch.where(its_new >= max_iters, CAPPED, status)
    status = torch.where(stalled, STALLED, status)
    status = torch.where(accepted & (r <= threshold), CONVERGED, status)
    status = torch.where(fresh & ~torch.isfinite(r), NOT_FINITE, status)
    return z_out, d_out, res_out, alpha_out, halv, its_new, status


def _equilibrium(robot, tab, k: int, z, p, psi, wrench):
    """``W t - w_e`` [N] (6 rows ``(B,)``) and the model's Jacobian rows of its equilibrium
    block (6 rows of ``6 + m`` entries ``(B,)``, per unit of ``m_E g``) at the unknowns ``z``
    (``k + m`` rows ``(B,)``: ``k`` angles [rad], then the tensions [N]), positions ``p`` ``(3,
    B)`` [m], yaws ``psi`` ``(B,)`` [rad] (unused when ``k = 3``) and ``wrench`` ``(6, B)`` or
    ``None``."""
    yaw = z[2] if k == 3 else psi
    rho, jac = evaluate_rows(robot, [*p.unbind(0), z[0], z[1], yaw, *z[k:]], None, wrench, 1.0, tab)
    return [v * robot.weight for v in rho], jac


def _min_norm(a, f):
    """The minimum-norm solution of ``a x = f`` (``a`` 6 rows of ``n >= 6`` entries, ``f`` 6
    entries): Gaussian elimination with partial pivoting when square, ``a^T (a a^T)^{-1} f``
    (Cholesky) else; ``(x (n entries), ok (B,))``."""
    n = len(a[0])
    if n == len(a):
        return lu_solve_rows(a, f)
    gram, _ = gram_rows([list(col) for col in zip(*a, strict=True)])  # a a^T, packed
    zero = torch.zeros_like(f[0])
    v, ok = spd_solve_rows(gram, f, [zero] * 6)
    x = [sum_rows([a[i][c] * v[i] for i in range(6)]) for c in range(n)]
    return x, ok & reduce_rows(torch.logical_and, [torch.isfinite(e) for e in x])


# ---------------------------------------------------------------------------- the kernel
def igsp_kernel_for(robot, wrench: bool) -> kernels.KernelRef | None:
    """The kernel handle of :func:`igsp_step` for ``robot``'s structure, with (``wrench=True``)
    or without (gravity) an external wrench, for working sets of any size from
    :data:`~cdpr_fk.solvers.kernels.MIN_DYNAMIC_BATCH` slots on; ``None`` for a robot a kernel
    does not know (swivel pulleys, sagging cables, fewer than 3 cables: logged). State inputs
    ``(z (n, S), d (n, S), res, alpha (S,), halvings, its (S,) int64, fresh (S,) bool, p (3,
    S), psi (S,)[, wrench (6, S)], threshold (), max_iters ())``, then the robot's numbers."""
    m = robot.num_cables
    try:
        spec = robot_spec(robot)
        if robot.pulleys is not None or spec[2] == "sagging" or m < 3:
            raise TypeError("a kernel knows fixed exit points and straight cables, m >= 3")
    except TypeError as exc:
        log.info("no fused IGSP kernel for robot %s: %s; the eager Newton", robot.name, exc)
        return None
    solve_yaw = m == 3
    n = (3 if solve_yaw else 2) + m
    inductor = tuple(sorted(lm_fused.INDUCTOR.items()))
    spec = ("igsp_fused", spec, bool(wrench), TRIALS, MAX_HALVINGS, inductor)
    template = FKObjective(robot.replace(), 1.0)  # (a copy: the plan keeps no reference to robot)
    kw = {"dtype": robot.dtype, "device": robot.device}

    def bind(nums):
        objective = objective_from_numbers(template, {**nums, "mu": template.mu}, not wrench)
        clone, tab = objective.robot, objective.tables
        return lambda *state: igsp_step(clone, tab, solve_yaw, *state[:-1])

    def pack(z, d, res, alpha, halv, its, fresh, p, psi, *rest):
        w, (thr, cap) = (rest[0], rest[1:]) if wrench else (None, rest)
        return z, d, res, alpha, halv, its, fresh, p, psi, w, thr, cap

    s, ints = SLOTS, {"dtype": torch.int64, "device": robot.device}
    example = [torch.zeros(n, s, **kw), torch.zeros(n, s, **kw), torch.ones(s, **kw)]
    example += [torch.ones(s, **kw), torch.zeros(s, **ints), torch.zeros(s, **ints)]
    example += [torch.ones(s, dtype=torch.bool, device=robot.device)]
    example += [torch.ones(3, s, **kw), torch.zeros(s, **kw)]
    example += [torch.zeros(6, s, **kw)] if wrench else []
    example += [torch.tensor(1e-12, **kw), torch.tensor(50.0, **kw)]
    axes = (1, 1, 0, 0, 0, 0, 0, 1, 0) + ((1,) if wrench else ()) + (None, None)
    what = f"fused IGSP kernel (robot {robot.name}{kernels._WRENCH[bool(wrench)]})"
    job = {"kind": "igsp_fused", "robot": template.robot, "mu": 1.0, "wrench": bool(wrench)}
    plan = kernels.KernelPlan(
        "igspfused",
        spec,
        robot_numbers(robot, not wrench),
        example,
        bind,
        pack,
        1,
        what,
        lambda: job,
        inductor=lm_fused.INDUCTOR,
        batch_axes=axes,
    )
    return kernels.KernelRef(plan)


_REFS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _kernel(robot, wrench: bool, threads: int, build: bool | None):
    """The loaded kernel as a :class:`~.lm_fused.KernelRunner`, or ``None`` (a build started
    by the kernel policy, or ``build=True``: built here)."""
    refs = _REFS.setdefault(robot, {})
    if wrench not in refs:
        refs[wrench] = igsp_kernel_for(robot, wrench)
    ref = refs[wrench]
    bound = None if ref is None else ref.get(build=build)
    if bound is None:
        return None
    return lm_fused.KernelRunner(bound.kernel._loader, bound.numbers, SLOTS, threads)


# ---------------------------------------------------------------------------- the driver
class FusedNewton:
    """The Newton iterations of :func:`cdpr_fk.model.inverse_geometrico_static` (its argument
    ``newton``) in the fused kernel: ``FusedNewton()(batch, angles, t, threshold, max_iters)
    -> (angles, t, res, iterations)``, the eager :func:`~cdpr_fk.model.igsp.newton_iterations`
    where no kernel applies (module docstring).

    Args:
        threads: the OpenMP threads of each call's loop over the slots (default: torch's
            thread count when called).
        build: ``True``: build a missing kernel here, now (a benchmark's, untimed), unless the
            kernel policy is ``"off"`` or an earlier build of it failed (its ``.failed`` file
            in the cache says why); ``None`` (default): the kernel policy (``"auto"``: the
            eager Newton now, the build in the background).
    """

    def __init__(self, threads: int | None = None, build: bool | None = None) -> None:
        self.threads, self.build = threads, build

    def kernel(self, robot, wrench: bool, batch: int):
        """The loaded kernel for ``batch`` rows, or ``None`` (the eager Newton)."""
        if batch < MIN_BATCH or not lm_fused.fused_enabled():
            return None
        if kernels.get_kernel_policy() == "off" or robot.device.type != "cpu":
            return None
        threads = max(1, torch.get_num_threads() if self.threads is None else int(self.threads))
        return _kernel(robot, wrench, threads, self.build)

    def __call__(self, ctx: IGSPBatch, angles, t, threshold: float, max_iters: int):
        run = self.kernel(ctx.robot, ctx.w is not None, angles.shape[0])
        if run is None:
            return newton_iterations(ctx, angles, t, threshold, max_iters)
        work = _Work(ctx, angles, t, threshold, max_iters)
        work.run(run)
        return work.answers(ctx, threshold, max_iters)


def _size(rows: int) -> int:
    """A working set's size for ``rows`` rows: a multiple of 8, at least the kernel's least."""
    return max(kernels.MIN_DYNAMIC_BATCH, -(-rows // 8) * 8)


class _Work(WorkingSet):
    """One fused Newton of a batch: the working set's state by slot (batch-last), the row of
    each slot and which were just filled (:class:`~.working_set.WorkingSet`), the answers by
    row."""

    SLOT_STATE = ("z", "d", "res", "alpha", "halv", "its", "p", "psi", "w")

    def __init__(self, ctx: IGSPBatch, angles, t, threshold: float, max_iters: int) -> None:
        kw = {"dtype": angles.dtype, "device": angles.device}
        ints = {"dtype": torch.int64, "device": angles.device}
        self.z_all = torch.cat([angles, t], -1)  # (N, n): the answers, by row
        n_rows, n = self.z_all.shape
        self.res_all = torch.full((n_rows,), float("nan"), **kw)
        self.its_all, self.status_all = torch.zeros(n_rows, **ints), torch.zeros(n_rows, **ints)
        self.p_all, self.psi_all, self.w_all = ctx.p, ctx.psi, ctx.w
        self.limits = [torch.tensor(float(threshold), **kw), torch.tensor(float(max_iters), **kw)]
        s = _size(min(n_rows, SLOTS))
        self._start_slots(s, 0, n_rows, angles.device)
        self.z, self.d = torch.zeros(n, s, **kw), torch.zeros(n, s, **kw)
        self.res, self.alpha = torch.ones(s, **kw), torch.ones(s, **kw)
        self.halv, self.its = torch.zeros(s, **ints), torch.zeros(s, **ints)
        # empty slots hold a copy of row 0 (a real problem: no spurious non-finite numbers)
        self.p = self.p_all[:1].T.expand(3, s).contiguous()
        self.psi = self.psi_all[:1].expand(s).contiguous()
        self.w = None if self.w_all is None else self.w_all[:1].T.expand(6, s).contiguous()
        self.z[:] = self.z_all[:1].T
        self.refill(torch.arange(s, device=angles.device))

    def state(self) -> list:
        """The kernel's state inputs, in :func:`igsp_kernel_for`'s order: ``z, d (n, S), res,
        alpha, halvings, its, fresh (S,), p (3, S), psi (S,)[, wrench (6, S)], threshold,
        max_iters ()``."""
        out = [self.z, self.d, self.res, self.alpha, self.halv, self.its, self.fresh, self.p]
        return out + [self.psi] + ([] if self.w is None else [self.w]) + self.limits

    def refill(self, slots: torch.Tensor) -> None:
        """The next rows into ``slots`` (as many as are left); no other slot is fresh."""
        admitted = self.admit(slots)
        if admitted is None:
            return
        block, slots = admitted
        self.z[:, slots] = self.z_all[block].T
        self.p[:, slots], self.psi[slots] = self.p_all[block].T, self.psi_all[block]
        if self.w is not None:
            self.w[:, slots] = self.w_all[block].T
        self.halv[slots], self.its[slots] = 0, 0

    def run(self, run) -> None:
        """Call the kernel until every row has ended: a finished row's slot takes the next
        row; once every row has started, the working set shrinks to the running rows whenever
        they fill at most half of it."""
        while True:
            out = run(self.state())
            self.z, self.d, self.res, self.alpha, self.halv, self.its, status = out
            done, rows = self.finish(status != RUNNING)
            if done.numel():
                self.z_all[rows], self.res_all[rows] = self.z[:, done].T, self.res[done]
                self.its_all[rows], self.status_all[rows] = self.its[done], status[done]
            if self.admitted < self.hi:
                self.refill(done)
                continue
            self.fresh.zero_()
            live = self.live()
            if not live:
                return
            if _size(live) <= self.rows.numel() // 2:
                self.compact(_size(live))

    def answers(self, ctx: IGSPBatch, threshold: float, max_iters: int):
        """The answers ``(angles, t, res, iterations)``; the rows that met a singular Newton
        matrix go on eagerly (the least-squares step) for the steps they have left."""
        singular = (self.status_all == SINGULAR).nonzero()[:, 0]
        if singular.numel():
            log.info("fused IGSP: %d rows met a singular Newton matrix: eager", singular.numel())
        k, left = ctx.k, max_iters - self.its_all[singular]
        for steps in left.unique().tolist():
            if steps <= 0:
                continue
            idx = singular[left == steps]
            z = self.z_all[idx]
            a, t, r, it = newton_iterations(ctx.rows(idx), z[:, :k], z[:, k:], threshold, steps)
            self.z_all[idx] = torch.cat([a, t], -1)
            self.res_all[idx], self.its_all[idx] = r, self.its_all[idx] + it
        z = self.z_all
        return z[:, :k].contiguous(), z[:, k:].contiguous(), self.res_all, self.its_all
