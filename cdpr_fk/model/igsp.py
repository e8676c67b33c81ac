"""Inverse geometrico-static problem (IGSP) of a suspended CDPR, and gravity ground truth.

Given the platform position ``p`` and yaw ``psi``, find the roll ``phi``, the pitch ``theta``
and the cable tensions ``t`` that put the platform in static equilibrium (paper eq. 4):

.. math::
    W(s)\\, t = w_e(s), \\qquad s = (p, \\phi, \\theta, \\psi),

with ``W`` the homogenized wrench matrix (eq. 5) and ``w_e`` the homogenized external wrench
(gravity by default, which depends on ``s`` when the centre of mass is off ``P``). The physics is
the model's: the residual and its Jacobian are the equilibrium block of the objective
(:meth:`cdpr_fk.model.objective.FKObjective.equilibrium`), nothing is copied.

Unknowns and equations (6 equations, ``m`` tensions):

* ``m = 4``: ``(phi, theta, t_1..t_4)``, 6 unknowns, a square system; Newton's method (each
  step by LU; by least squares where the LU finds the Jacobian singular).
* ``m > 4``: ``2 + m`` unknowns, under-determined (a family of tension distributions). Each step
  is the minimum-norm Newton step (least squares, SVD) in scaled variables
  ``z = (phi, theta, t / (m_E g))``, started from the level pose and mid-range tensions
  ``(t_min + t_max) / 2``. Minimum-norm steps converge to a solution close (in ``z``) to the
  start, i.e. a tension distribution near the middle of the admissible range and a small tilt;
  it is *a* solution, not a distinguished one (pass ``init_tensions`` to pick another).
* ``m = 3``: with the yaw fixed the system (5 unknowns, 6 equations) has no solution in general,
  so the yaw is solved too: ``(phi, theta, psi, t_1..t_3)``, square again. The ``yaw`` argument is
  then only the starting value, and the returned poses carry the equilibrium yaw.

All steps use a backtracking line search on ``|W t - w_e|``. Rows where Newton from the level
pose stalls or ends with ``|roll|`` or ``|pitch| >= 90 deg`` (far from the frame centre the
equilibrium tilt is large) are restarted from the 6 lowest local minima of the angle-only
residual ``|(I - W W^+) w_e|`` on a 25 x 25 grid of roll and pitch in [-1.2, 1.2] rad (and a yaw
grid for ``m = 3``); the least tilted hanging solution wins. A row converges when
``|W t - w_e| <= tol * m_E g`` (homogenized newtons) with ``|roll|, |pitch| < 90 deg``. Rows that
do not converge are returned flagged (``converged = False``), never dropped. Tensions are not
constrained: equilibria that need a negative tension are returned (and flagged by
:func:`gravity_ground_truth`).
"""

from __future__ import annotations

import copy
import logging
import math
from dataclasses import dataclass

import torch

from .objective import FKObjective
from .robot import CableRobot
from .statics import least_squares_tensions

__all__ = [
    "IGSPBatch",
    "IGSPResult",
    "inverse_geometrico_static",
    "newton_iterations",
    "positions_and_yaw",
]

log = logging.getLogger(__name__)

MAX_HALVINGS = 12  # backtracking line search (the fused Newton's too): 1, 1/2, ..., 2^-12 ...
_STEP_GROUPS = ((0,), (1, 2, 3), tuple(range(4, MAX_HALVINGS + 1)))  # ... 2^-j tried in groups
_GRID_TILT = 1.2  # restart grid: roll and pitch in [-1.2, 1.2] rad ...
_GRID_NODES = 25  # ... with 25 nodes per angle (and 49 yaw nodes when m = 3);
_GRID_STARTS = 6  # Newton restarts from the 6 lowest local minima of the grid residual
_MAX_TILT = 0.5 * math.pi  # |roll|, |pitch| beyond this are not a hanging platform


@dataclass
class IGSPResult:
    """Answer of :func:`inverse_geometrico_static` for ``N`` positions.

    Attributes:
        poses: ``(N, 6)`` equilibrium poses ``(x, y, z, phi, theta, psi)`` [m, rad].
        tensions: ``(N, m)`` cable tensions [N] (not clipped to the bounds).
        residual: ``(N,)`` equilibrium residual ``|W(s) t - w_e|`` [N, homogenized].
        converged: ``(N,)`` bool.
        iterations: ``(N,)`` Newton iterations used.
        message: one line on how the system was solved and how many rows converged.
    """

    poses: torch.Tensor
    tensions: torch.Tensor
    residual: torch.Tensor
    converged: torch.Tensor
    iterations: torch.Tensor
    message: str

    def __len__(self) -> int:
        return int(self.poses.shape[0])


def _positions(robot: CableRobot, positions) -> torch.Tensor:
    p = robot.as_tensor(positions, "positions")
    if p.ndim == 1 and p.shape[0] == 3:
        p = p[None]
    if p.ndim != 2 or p.shape[-1] != 3:
        raise ValueError(
            f"positions must have shape (N, 3) [m], got {tuple(p.shape)}"
            " (for (N, 6) poses pass poses[:, :3] and yaw=poses[:, 5])"
        )
    if p.shape[0] == 0:
        raise ValueError("positions is empty: need at least one position")
    if not torch.isfinite(p).all():
        row = int((~torch.isfinite(p)).any(-1).nonzero()[0])
        raise ValueError(f"positions must be finite, row {row} is {p[row].tolist()}")
    return p


def positions_and_yaw(robot: CableRobot, positions, yaw) -> tuple[torch.Tensor, torch.Tensor]:
    """The checked inputs of an IGSP: ``positions`` ``(N, 3)`` (or ``(3,)``) [m] and ``yaw`` a
    float or ``(N,)`` [rad] -> ``(p (N, 3), psi (N,))`` in the robot's dtype and device.

    Raises:
        ValueError: naming the input: not ``(N, 3)`` (e.g. ``(N, 6)`` poses), empty, not
            finite (with its first bad row), or a yaw of another shape.
    """
    p = _positions(robot, positions)
    return p, _per_row(robot, yaw, p.shape[0], "yaw")


def _per_row(robot: CableRobot, value, n: int, name: str) -> torch.Tensor:
    v = robot.as_tensor(value, name)
    if v.ndim == 0:
        v = v.expand(n)
    if v.shape != (n,):
        raise ValueError(f"{name} must be a float or have shape ({n},), got {tuple(v.shape)}")
    if not torch.isfinite(v).all():
        raise ValueError(f"{name} must be finite, got {v.tolist()}")
    return v.clone()


class IGSPBatch:
    """The fixed data of one IGSP batch and its equilibrium residual ``W t - w_e`` [N]: the
    robot, the positions ``p`` (N, 3) [m], the yaws ``psi`` (N,) [rad], the physical wrench
    ``w`` (N, 6) [N, N·m] or ``None`` (gravity), whether the yaw is solved (``solve_yaw``,
    ``m = 3``) and the number of angles solved ``k`` (2 or 3). What a Newton of
    :func:`inverse_geometrico_static` (its argument ``newton``) is given."""

    def __init__(self, robot: CableRobot, p, psi, w, solve_yaw: bool) -> None:
        m = robot.num_cables
        self.robot, self.p, self.psi, self.w, self.solve_yaw = robot, p, psi, w, solve_yaw
        self.k = 3 if solve_yaw else 2
        self.cols = (slice(3, 3 + self.k), slice(6, 6 + m))  # (angles, t) of the (s, t) columns
        # Scaled unknowns z = (angles [rad], t / (m_E g)): x = z * scale.
        self.scale = torch.cat(
            [
                torch.ones(self.k, dtype=robot.dtype, device=robot.device),
                torch.full((m,), robot.weight, dtype=robot.dtype, device=robot.device),
            ]
        )
        self.objective = FKObjective(robot)
        self.driver = "gelsd" if robot.device.type == "cpu" else None

    def rows(self, idx: torch.Tensor) -> IGSPBatch:
        """This batch's rows ``idx`` (the same robot, objective and unknowns)."""
        sub = copy.copy(self)
        sub.p, sub.psi = self.p[idx], self.psi[idx]
        sub.w = None if self.w is None else self.w[idx]
        return sub

    def pose(self, ang: torch.Tensor) -> torch.Tensor:
        """The poses ``(..., 6)`` [m, rad] of the angles ``ang`` ``(..., k)`` [rad] at this
        batch's positions (and yaws, unless the yaw is solved)."""
        lead = ang.shape[:-1]
        yaw = ang[..., 2:3] if self.solve_yaw else self.psi.expand(lead)[..., None]
        return torch.cat([self.p.expand(lead + (3,)), ang[..., :2], yaw], dim=-1)

    def equilibrium(self, ang: torch.Tensor, ten: torch.Tensor, jac: bool):
        """``(W t - w_e, d/d(angles, t))`` [N]: the objective's equilibrium block times m_E g."""
        weight = self.robot.weight
        f, jmat = self.objective.equilibrium(self.pose(ang), ten, self.w, jacobian=jac)
        if not jac:
            return f * weight, None
        return f * weight, torch.cat([jmat[..., c] for c in self.cols], -1) * weight


def newton_iterations(ctx: IGSPBatch, angles, t, threshold: float, max_iters: int):
    """Damped (backtracking) minimum-norm Newton iterations on ``W t - w_e = 0`` (eq. 4),
    batched, eager: the default Newton of :func:`inverse_geometrico_static`.

    Args:
        ctx: the batch (:class:`IGSPBatch`, ``N`` rows); angles: ``(N, k)`` starting roll,
            pitch (and yaw) [rad]; t: ``(N, m)`` starting tensions [N]; threshold: a row has
            converged at ``|W t - w_e| <= threshold`` [N]; max_iters: steps at most per row.

    Returns:
        ``(angles (N, k), t (N, m), res (N,) [N], iterations (N,) int64)``: the last point of
        each row, its residual and the steps it took (a step whose line search finds no
        decrease counts, and ends the row).

    Each iteration works on the rows still active only (a row leaves once converged, stalled or
    not finite), so a few slow rows do not make the whole batch pay for their iterations; the
    residual of a step comes from its line search and the Jacobian is evaluated for the rows
    that go on only."""
    n = angles.shape[0]
    iterations = torch.zeros(n, dtype=torch.long, device=angles.device)
    angles, t = angles.clone(), t.clone()
    f, jac = ctx.equilibrium(angles, t, jac=True)
    res = torch.linalg.vector_norm(f, dim=-1)
    idx = (torch.isfinite(res) & (res > threshold)).nonzero().flatten()  # the active rows
    f, jac = f[idx], jac[idx]  # theirs, in the order of idx
    for _ in range(max_iters):
        if idx.numel() == 0:
            break
        sub = ctx.rows(idx)
        a_new, t_new, f_new, stalled = _newton_step(sub, angles[idx], t[idx], f, jac, res[idx])
        angles[idx], t[idx] = a_new, t_new
        iterations[idx] += 1
        res[idx] = r_new = torch.linalg.vector_norm(f_new, dim=-1)
        go_on = (~stalled & torch.isfinite(r_new) & (r_new > threshold)).nonzero().flatten()
        idx, f = idx[go_on], f_new[go_on]
        if idx.numel():
            _, jac = sub.rows(go_on).equilibrium(a_new[go_on], t_new[go_on], jac=True)
    return angles, t, res, iterations


def _newton_direction(a: torch.Tensor, f: torch.Tensor, driver) -> torch.Tensor:
    """The minimum-norm least-squares solution ``x`` (..., k) of ``a x = f`` (``a`` (..., 6, k),
    ``f`` (..., 6)). A square system (``m = 4``; ``m = 3`` with the yaw) is solved by LU, the
    same solution where ``a`` is regular; a row the LU finds singular (or not finite) and every
    row of a non-square system by LAPACK's least squares (``driver``: ``gelsd`` on the CPU)."""
    if a.shape[-1] != a.shape[-2]:
        return torch.linalg.lstsq(a, f[..., None], driver=driver).solution[..., 0]
    lu, pivots, info = torch.linalg.lu_factor_ex(a)
    x = torch.linalg.lu_solve(lu, pivots, f[..., None])[..., 0]
    bad = ((info != 0) | ~torch.isfinite(x).all(-1)).nonzero().flatten()
    if bad.numel():
        x[bad] = torch.linalg.lstsq(a[bad], f[bad, :, None], driver=driver).solution[..., 0]
    return x


def _newton_step(ctx: IGSPBatch, angles, t, f, jac, res):
    """One minimum-norm Newton step with a backtracking line search on ``|W t - w_e|``: the new
    angles, tensions and residual vectors of every row, and which rows found no decrease
    (stalled; they keep their point).

    The step lengths are tried in the order ``1, 1/2, ..., 2^-12`` and a row takes the first
    that decreases its residual; the rows still pending try the lengths of each group of
    :data:`_STEP_GROUPS` in one batched evaluation (the same answer as one by one)."""
    k, n = ctx.k, angles.shape[0]
    # Minimum-norm least-squares step in scaled variables; for a square, regular system
    # this is exactly the Newton step.
    dx = -_newton_direction(jac * ctx.scale, f, ctx.driver) * ctx.scale
    new_a, new_t, new_f = angles.clone(), t.clone(), f.clone()
    pending = torch.arange(n, device=angles.device)  # rows without a decrease yet
    for group in _STEP_GROUPS:
        g = len(group)
        alpha = torch.tensor([0.5**j for j in group], dtype=dx.dtype, device=dx.device)
        trial_a = angles[pending, None] + alpha[:, None] * dx[pending, None, :k]  # (p, g, k)
        trial_t = t[pending, None] + alpha[:, None] * dx[pending, None, k:]
        rows = ctx.rows(pending.repeat_interleave(g)) if g > 1 else ctx.rows(pending)
        f_trial, _ = rows.equilibrium(trial_a.flatten(0, 1), trial_t.flatten(0, 1), jac=False)
        f_trial = f_trial.unflatten(0, (-1, g))
        r_trial = torch.linalg.vector_norm(f_trial, dim=-1)
        ok = torch.isfinite(r_trial) & (r_trial < res[pending, None])  # (p, g)
        found = ok.any(-1)
        first = ok.to(torch.int8).argmax(-1)[found]  # the longest step that decreases
        done, at = pending[found], found.nonzero().flatten()
        new_a[done], new_t[done] = trial_a[at, first], trial_t[at, first]
        new_f[done] = f_trial[at, first]
        pending = pending[~found]
        if pending.numel() == 0:
            break
    # pending: no decrease along the step, a stationary point of |W t - w_e|
    stalled = torch.zeros(n, dtype=torch.bool, device=angles.device)
    stalled[pending] = True
    return new_a, new_t, new_f, stalled


def _grid_starts(ctx: IGSPBatch, angles):
    """Starts from an angle grid (variable projection): ``t`` by least squares at each node.

    For ``m = 4`` (and ``m = 3``) the tensions enter eq. 4 linearly, so at fixed angles the best
    tensions are ``t = W^+ w_e`` and the residual ``|(I - W W^+) w_e|`` measures the angles
    alone. The ``_GRID_STARTS`` lowest local minima of that residual on the grid seed Newton.

    Returns:
        ``(n, K, k)`` angles and ``(n, K, m)`` tensions.
    """
    robot = ctx.robot
    axes = [torch.linspace(-_GRID_TILT, _GRID_TILT, _GRID_NODES, dtype=robot.dtype)] * 2
    if ctx.solve_yaw:
        axes.append(torch.linspace(-math.pi, math.pi, 2 * _GRID_NODES, dtype=robot.dtype)[:-1])
    grid = torch.cartesian_prod(*axes).to(robot.device)  # (G, k)
    n = angles.shape[0]
    if ctx.solve_yaw:
        cand = grid[None] + torch.cat([torch.zeros_like(angles[:, :2]), angles[:, 2:]], -1)[:, None]
    else:
        cand = grid[None].expand(n, -1, -1)
    ctx_g = IGSPBatch(
        robot,
        ctx.p[:, None],
        ctx.psi[:, None],
        None if ctx.w is None else ctx.w[:, None],
        ctx.solve_yaw,
    )
    pose = ctx_g.pose(cand)  # (n, G, 6)
    t = least_squares_tensions(robot, pose, None if ctx.w is None else ctx.w[:, None])
    f, _ = ctx_g.equilibrium(cand, t, jac=False)
    # The tilt term only breaks (near-)ties, e.g. for m > 4 where W^+ w_e balances almost any
    # orientation: then the least tilted node wins.
    score = torch.linalg.vector_norm(f, dim=-1) / robot.weight + 1e-3 * (cand[..., :2] ** 2).sum(-1)
    score = score.nan_to_num(math.inf)
    shape = (n, 1) + tuple(len(ax) for ax in axes)
    pool = torch.nn.functional.max_pool3d if ctx.solve_yaw else torch.nn.functional.max_pool2d
    local_min = -pool(-score.reshape(shape), 3, stride=1, padding=1)
    is_min = (score.reshape(shape) <= local_min).reshape(n, -1)
    ranked = torch.where(is_min, score, score + 1e6)  # local minima first, then any node
    best = ranked.topk(min(_GRID_STARTS, ranked.shape[-1]), dim=-1, largest=False).indices
    rows = torch.arange(n, device=robot.device)[:, None]
    return cand[rows, best], t[rows, best]


def _restart(
    ctx: IGSPBatch, failed, angles, t, res, iterations, threshold: float, max_iters, newton
):
    """Restart the ``failed`` rows from an angle grid; better answers are written in place.

    Newton from the level pose stalls or flips the platform far from the frame centre, where
    the equilibrium tilt is large: those rows restart from the lowest local minima of the angle
    grid (tensions by least squares) and keep the least tilted converged hanging answer.
    """
    robot, p, psi, w, solve_yaw = ctx.robot, ctx.p, ctx.psi, ctx.w, ctx.solve_yaw
    idx = failed.nonzero().flatten()
    sub = IGSPBatch(robot, p[idx], psi[idx], None if w is None else w[idx], solve_yaw)
    a0, t0 = _grid_starts(sub, angles[idx])  # (f, K, k), (f, K, m)
    nf, kk = a0.shape[:2]
    rep = IGSPBatch(
        robot,
        sub.p.repeat_interleave(kk, 0),
        sub.psi.repeat_interleave(kk, 0),
        None if sub.w is None else sub.w.repeat_interleave(kk, 0),
        solve_yaw,
    )
    a1, t1, r1, it1 = newton(rep, a0.flatten(0, 1), t0.flatten(0, 1), threshold, max_iters)
    a1, t1, r1 = a1.unflatten(0, (nf, kk)), t1.unflatten(0, (nf, kk)), r1.unflatten(0, (nf, kk))
    # Among the restarts: a converged, hanging (tilt < 90 deg) one with the least tilt, else
    # the smallest residual.
    tilt = (a1[..., :2] ** 2).sum(-1)
    good = (r1 <= threshold) & (a1[..., :2].abs() < _MAX_TILT).all(-1)
    pick = torch.where(good, tilt, math.inf).argmin(-1)
    pick = torch.where(good.any(-1), pick, r1.nan_to_num(math.inf).argmin(-1))
    rows = torch.arange(nf, device=robot.device)
    a1, t1, r1 = a1[rows, pick], t1[rows, pick], r1[rows, pick]
    better = good.any(-1) | (r1 < res[idx])
    keep = idx[better]
    angles[keep], t[keep], res[keep] = a1[better], t1[better], r1[better]
    iterations[idx] = iterations[idx] + it1.unflatten(0, (nf, kk)).amax(-1)


def _wrench_and_tensions(robot: CableRobot, n: int, wrench, init_tensions):
    """The checked ``(N, 6)`` wrench (or ``None``) and ``(N, m)`` starting tensions."""
    m = robot.num_cables
    if wrench is not None:
        w = robot.as_tensor(wrench, "wrench")
        if w.shape not in ((6,), (n, 6)):
            raise ValueError(
                f"wrench must have shape (6,) or ({n}, 6) [N, N·m], got {tuple(w.shape)}"
            )
        if not torch.isfinite(w).all():
            raise ValueError("wrench must be finite")
        w = w.expand(n, 6)
    else:
        w = None
    t_min, t_max = robot.tension_bounds
    if init_tensions is None:
        t = torch.full((n, m), 0.5 * (t_min + t_max), dtype=robot.dtype, device=robot.device)
    else:
        t0 = robot.as_tensor(init_tensions, "init_tensions")
        if t0.shape not in ((m,), (n, m)) or not torch.isfinite(t0).all():
            raise ValueError(
                f"init_tensions must be finite with shape ({m},) or ({n}, {m}), got {tuple(t0.shape)}"
            )
        t = t0.expand(n, m).clone()
    return w, t


def _check_limits(tol, max_iters) -> None:
    """``ValueError`` for a ``tol`` that is not a finite number > 0 or a ``max_iters`` that is
    not an integer >= 1."""
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a finite number > 0, got {tol!r}")
    if int(max_iters) != max_iters or max_iters < 1:
        raise ValueError(f"max_iters must be an integer >= 1, got {max_iters!r}")


def _warn_unconverged(converged: torch.Tensor, message: str, shown: int = 10) -> None:
    """The warning of rows that did not converge: how many, the first ``shown`` of them."""
    if bool(converged.all()) or not log.isEnabledFor(logging.WARNING):
        return
    bad = (~converged).nonzero().flatten()
    rows = bad[:shown].tolist()
    more = f" and {bad.numel() - shown} more" if bad.numel() > shown else ""
    log.warning("IGSP did not converge at rows %s%s: %s", rows, more, message)


def _message(m: int, n: int, converged, res, threshold: float) -> str:
    """One line on how the IGSP was solved and how many rows converged."""
    solve_yaw = m == 3
    if solve_yaw:
        how = "m = 3: roll, pitch and yaw solved (the yaw argument is the start)"
    elif m == 4:
        how = "m = 4: square Newton"
    else:
        how = f"m = {m}: minimum-norm Newton (under-determined)"
    message = f"{how}; {int(converged.sum())}/{n} converged to |W t - w_e| <= {threshold:.3g} N"
    flipped = int(((res <= threshold) & ~converged).sum())
    if flipped:
        message += f"; {flipped} balanced only with |roll| or |pitch| >= 90 deg (rejected)"
    return message


def inverse_geometrico_static(
    robot: CableRobot,
    positions,
    yaw=0.0,
    wrench=None,
    tol: float = 1e-12,
    max_iters: int = 50,
    init_tensions=None,
    restart: bool = True,
    newton=None,
    warn: bool = True,
) -> IGSPResult:
    """Roll, pitch and tensions in static equilibrium at given positions and yaw (eq. 4).

    .. math::
        \\text{find } \\phi, \\theta, t \\text{ such that } W(p, \\phi, \\theta, \\psi)\\, t
        = w_e \\quad (\\text{homogenized, eq. 4-5})

    See the module docstring for the treatment of ``m = 3``, ``m = 4`` and ``m > 4``.

    Args:
        robot: the :class:`~cdpr_fk.model.CableRobot`.
        positions: ``(N, 3)`` platform positions ``p`` [m] (``(3,)`` is one position).
        yaw: ``psi`` [rad], a float or ``(N,)``; for ``m = 3`` only the starting value.
        wrench: physical external wrench ``(6,)`` or ``(N, 6)`` [N, N·m], base frame, about
            ``P``, constant in the pose; ``None`` (default) is gravity, pose-dependent through
            the centre of mass.
        tol: convergence when ``|W t - w_e| <= tol * m_E g`` (dimensionless, default 1e-12).
        max_iters: Newton iteration cap (default 50; typical use needs 4-8).
        init_tensions: starting tensions ``(m,)`` or ``(N, m)`` [N]; default the mid-range
            ``(t_min + t_max) / 2`` for every cable.
        restart: restart the rows Newton from the level pose cannot solve from the angle grid
            (default); ``False`` returns them flagged (``converged = False``): far cheaper on a
            large batch, where such rows mostly need a negative tension.
        newton: the Newton iterations, ``newton(batch, angles, t, threshold, max_iters) ->
            (angles, t, res, iterations)`` (:func:`newton_iterations`, the default); e.g.
            :class:`cdpr_fk.solvers.FusedNewton`, the same iterations in one compiled kernel
            per few line-search trials of a large batch.
        warn: log a warning naming the first unconverged rows (default); ``False`` for a
            caller that counts them itself (a workspace map, where most may not converge).

    Returns:
        :class:`IGSPResult` with ``(N, ...)`` tensors.

    Example:
        >>> res = inverse_geometrico_static(robot, [[0.0, 0.0, 1.0]])   # doctest: +SKIP
        >>> res.tensions                                                 # 4 equal tensions
    """
    _check_limits(tol, max_iters)
    p, psi = positions_and_yaw(robot, positions, yaw)
    n, m = p.shape[0], robot.num_cables
    w, t = _wrench_and_tensions(robot, n, wrench, init_tensions)
    ctx = IGSPBatch(robot, p, psi, w, m == 3)
    angles = torch.zeros(n, ctx.k, dtype=robot.dtype, device=robot.device)
    if ctx.solve_yaw:
        angles[:, 2] = psi  # the start
    threshold = tol * robot.weight
    newton = newton_iterations if newton is None else newton
    angles, t, res, iterations = newton(ctx, angles, t, threshold, int(max_iters))
    failed = ~((res <= threshold) & (angles[:, :2].abs() < _MAX_TILT).all(-1))
    if restart and bool(failed.any()):
        _restart(ctx, failed, angles, t, res, iterations, threshold, int(max_iters), newton)

    poses = ctx.pose(angles)
    converged = (
        torch.isfinite(res)
        & (res <= threshold)
        & (poses[:, 3:5].abs() < _MAX_TILT).all(-1)
        & torch.isfinite(t).all(-1)
    )
    message = _message(m, n, converged, res, threshold)
    if warn:
        _warn_unconverged(converged, message)
    return IGSPResult(poses, t, res, converged, iterations, message)
