"""All the equilibria a suspended robot can reach at given cable lengths, by multi-start.

An under-constrained suspended robot generally has several solutions of the geometrico-static
problem (eq. 4 + eq. 7) for the same unstrained lengths (Carricato & Merlet, IEEE T-RO 2013;
Abbasnejad & Carricato, IEEE T-RO 2015): some need negative tensions, some are unstable. A
local solver finds the one its start leads to. :func:`enumerate_equilibria` runs the LM from many
starts spread over orientations and the workspace, keeps the converged answers, merges those
that are the same pose and flags each (:func:`cdpr_fk.analysis.validity.physical_flags`; with
sagging cables the LM solves the sag model, each answer carries its forces ``(H, V)`` and the
flags are the catenaries', :func:`cdpr_fk.analysis.sag_validity.sag_physical_flags`).

Multi-start is not a proof of completeness (interval analysis or homotopy continuation would
be): more starts find more of the rare branches; ``hits`` says how often each one was reached.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import torch

from ..core.results import FKResult
from ..model import CableRobot, canonical_angles, hanging_height, orientation_error
from ..solvers import LevenbergMarquardt, NielsenDamping
from .validity import _flags_of

__all__ = ["Equilibria", "enumerate_equilibria"]

log = logging.getLogger(__name__)

DEFAULT_MAX_ITERS = 500  # per start: a cold start that has not converged by then is abandoned
DEFAULT_COLD_DAMPING = 1e-3  # lambda_0 for the far starts (cold starts)


@dataclass
class Equilibria:
    """Distinct equilibria found for one set of lengths, best first.

    Order: valid (tensions within bounds and stable) first, then stable with tensions out of
    bounds, then unstable; within each group by the height of the centre of mass, lowest first.

    Attributes:
        result: :class:`~cdpr_fk.FKResult` with ``K`` rows, flags filled.
        hits: ``(K,)`` how many starts converged to each equilibrium.
        min_eigenvalue: ``(K,)`` smallest eigenvalue of the scaled stiffness [N/m]
            (:class:`~cdpr_fk.analysis.validity.PhysicalFlags`).
        height: ``(K,)`` height ``z_G`` of the centre of mass [m].
        num_starts: starts tried; num_converged: starts that converged.
    """

    result: FKResult
    hits: torch.Tensor
    min_eigenvalue: torch.Tensor
    height: torch.Tensor
    num_starts: int
    num_converged: int

    def __len__(self) -> int:
        return int(self.hits.shape[0])

    @property
    def valid(self) -> torch.Tensor:
        """``(K,)`` bool: ``~slack & ~over_tension & stable``."""
        r = self.result
        return ~r.slack & ~r.over_tension & r.stable


def _starts(robot: CableRobot, lengths: torch.Tensor, n: int, gen: torch.Generator):
    """``(n, 6)`` initial poses: a level cold start, level ones of random yaw, random rotations.

    Positions: ``(x, y)`` uniform in the bounding box of the exit points; ``z`` the height the
    lengths allow at that orientation (:func:`cdpr_fk.model.hanging_height`, the LM's cold-start
    rule).
    """
    dtype, device = robot.dtype, robot.device
    a = robot.exit_points
    lo, hi = a[:, :2].amin(0), a[:, :2].amax(0)

    def u(*shape):
        return torch.rand(*shape, generator=gen, dtype=dtype).to(device)

    xy = lo + (hi - lo) * u(n, 2)
    xy[0] = a[:, :2].mean(0)
    angles = torch.zeros(n, 3, dtype=dtype, device=device)
    n_level = max(1, n // 4)
    angles[1:n_level, 2] = math.pi * (2 * u(n_level - 1) - 1)
    k = n - n_level
    if k > 0:
        # Haar measure in ZYX Euler angles: phi, psi uniform, sin(theta) uniform.
        angles[n_level:, 0] = math.pi * (2 * u(k) - 1)
        angles[n_level:, 1] = torch.asin(2 * u(k) - 1)
        angles[n_level:, 2] = math.pi * (2 * u(k) - 1)
    pose = torch.cat([xy, torch.zeros(n, 1, dtype=dtype, device=device), angles], -1)
    pose[:, 2] = hanging_height(robot, lengths, pose)
    return pose


def _default_solver(robot: CableRobot) -> LevenbergMarquardt:
    return LevenbergMarquardt(
        robot,
        max_iters=DEFAULT_MAX_ITERS,
        damping=NielsenDamping(initial=DEFAULT_COLD_DAMPING, cold_initial=DEFAULT_COLD_DAMPING),
        compile=False,  # many starts at once: the eager loop, no kernel to build for this solver
    )


def _problem(robot: CableRobot, lengths, wrench, num_starts):
    """The checked ``(lengths (m,), wrench (6,) or None)`` of one enumeration."""
    m = robot.num_cables
    lhat = robot.as_tensor(lengths, "lengths")
    if lhat.shape != (m,):
        raise ValueError(
            f"lengths must have shape ({m},) for this {m}-cable robot (one problem), "
            f"got {tuple(lhat.shape)}"
        )
    if not torch.isfinite(lhat).all() or (lhat <= 0).any():
        raise ValueError(f"lengths must be finite and > 0 [m], got {lhat.tolist()}")
    if int(num_starts) != num_starts or num_starts < 1:
        raise ValueError(f"num_starts must be an integer >= 1, got {num_starts!r}")
    w = None
    if wrench is not None:
        w = robot.as_tensor(wrench, "wrench")
        if w.shape != (6,) or not torch.isfinite(w).all():
            raise ValueError(f"wrench must be 6 finite numbers [N, N·m], got {w.tolist()}")
    return lhat, w


def enumerate_equilibria(
    robot: CableRobot,
    lengths,
    wrench=None,
    num_starts: int = 64,
    seed: int = 0,
    solver=None,
    position_tol: float = 1e-6,
    angle_tol: float = 1e-6,
) -> Equilibria:
    """Equilibria of the robot at unstrained lengths ``l_a`` by multi-start LM, flagged, best first.

    Solves eq. 10 (``W(s) t = w_e`` with ``xi(s, t) = l_a``, eq. 4 + 7 + 3) from ``num_starts``
    starts: one level cold start at the centre of the frame, a quarter level with random yaw,
    the rest with uniformly random orientations (including upside down), all at random ``(x, y)``
    in the frame's footprint and the height the lengths allow. Converged answers closer than
    ``position_tol`` [m] and ``angle_tol`` [rad] (angle of the relative rotation) are one
    equilibrium. Euler angles are reported in the canonical range of :func:`canonical_angles`.

    Args:
        robot: the model.
        lengths: ``(m,)`` unstrained lengths [m] (one problem).
        wrench: physical external wrench ``(6,)`` [N, N·m] or ``None`` (gravity alone).
        num_starts: number of starts (>= 1).
        seed: seed of the starts' generator.
        solver: anything with ``solve(lengths, wrench, init_pose) -> FKResult`` (batched); the
            default is :class:`~cdpr_fk.LevenbergMarquardt` with ``lambda_0 = 1e-3`` and at most
            500 iterations per start.
        position_tol, angle_tol: de-duplication tolerances.

    Returns:
        :class:`Equilibria` (possibly empty when no start converged).

    Raises:
        ValueError: lengths not ``(m,)``, not finite or not positive; bad ``num_starts``.

    Example:
        >>> eq = enumerate_equilibria(robot, lengths, num_starts=128)   # doctest: +SKIP
        >>> eq.result.pose[eq.valid]                                   # the physical ones
    """
    lhat, w = _problem(robot, lengths, wrench, num_starts)
    m = robot.num_cables
    n = int(num_starts)
    solver = _default_solver(robot) if solver is None else solver
    gen = torch.Generator().manual_seed(int(seed))
    starts = _starts(robot, lhat, n, gen)
    res = solver.solve(lhat.expand(n, m), None if w is None else w.expand(n, 6), init_pose=starts)
    ok = res.converged & torch.isfinite(res.pose).all(-1) & torch.isfinite(res.tensions).all(-1)
    idx = ok.nonzero().flatten()
    idx = idx[torch.argsort(res.loss[idx], stable=True)]
    pose = res.pose.clone()
    pose[:, 3:] = canonical_angles(pose[:, 3:])
    keep, hits = _distinct(pose, idx.tolist(), position_tol, angle_tol)
    found = res[torch.tensor(keep, dtype=torch.long, device=pose.device)]
    found.pose = pose[keep]
    flags = _flags_of(robot, found, lhat, w)  # a sagging robot's: the catenaries' own flags
    height = found.pose[:, 2] + (robot.rotation(found.pose) @ robot.com)[:, 2]
    valid = ~flags.slack & ~flags.over_tension & flags.stable
    group = torch.where(valid, 0, torch.where(flags.stable, 1, 2))
    order = torch.argsort(height, stable=True)
    order = order[torch.argsort(group[order], stable=True)]
    found.slack, found.over_tension, found.stable = flags.slack, flags.over_tension, flags.stable
    out = Equilibria(
        result=found[order],
        hits=torch.tensor(hits, dtype=torch.long, device=order.device)[order],
        min_eigenvalue=flags.min_eigenvalue[order],
        height=height[order],
        num_starts=n,
        num_converged=int(ok.sum()),
    )
    log.info(
        "enumerate_equilibria: %d starts, %d converged, %d distinct equilibria (%d valid)",
        n,
        out.num_converged,
        len(out),
        int(out.valid.sum()),
    )
    return out


def _distinct(pose: torch.Tensor, order: list[int], position_tol: float, angle_tol: float):
    """Rows of ``pose`` (visited in ``order``) that are distinct poses, and how often each was hit."""
    keep: list[int] = []
    hits: list[int] = []
    for i in order:
        if keep:
            kp = pose[keep]
            dp = torch.linalg.vector_norm(kp[:, :3] - pose[i, :3], dim=-1)
            da = orientation_error(kp[:, 3:], pose[i, 3:].expand_as(kp[:, 3:]))
            same = ((dp <= position_tol) & (da <= angle_tol)).nonzero().flatten()
            if len(same):
                hits[int(same[0])] += 1
                continue
        keep.append(i)
        hits.append(1)
    return keep, hits
