"""The benchmark's workspace rows (part 2): the IGSP and the physical flags of a batch of
workspace points, as ``scripts/workspace.py`` computes them, in points per second.

The points are the workspace map's (:func:`cdpr_fk.analysis.workspace.sample_points` in the
robot's :func:`~cdpr_fk.analysis.workspace.default_bounds`, seed 0): the IGSP (roll, pitch and
tensions of the gravity equilibrium at each ``(x, y, z, yaw)``, Newton from the level pose,
no restart: :func:`cdpr_fk.analysis.workspace.workspace_igsp`, the map's own call) with its
Newton in the fused kernel (row ``igsp``, :class:`cdpr_fk.solvers.FusedNewton`; under the
benchmark's kernel policy ``build`` the kernel is built before, untimed) and eager (row
``igsp_eager``), then :func:`cdpr_fk.analysis.physical_flags` (slack,
over-tension, stability) of the equilibria it found, at their unstrained lengths. Best of
``repeats`` calls each, after an untimed one.
"""

from __future__ import annotations

import functools

import torch

from cdpr_fk.analysis import physical_flags
from cdpr_fk.analysis.workspace import default_bounds, sample_points, workspace_igsp
from cdpr_fk.model.igsp import newton_iterations
from cdpr_fk.solvers import FusedNewton, igsp_fused

from .suites import rate_fields
from .table import BenchRow
from .timing import best_of

__all__ = ["workspace_rows"]


def _igsp_rows(robot, p, psi, repeats: int, same: dict, threads: str) -> tuple[list, tuple]:
    """Rows ``igsp`` (the fused Newton; eager, and noted so, where its kernel is not there)
    and ``igsp_eager`` of one batch, and the fused one's answer ``(poses, tensions,
    converged)``."""
    rows, b = [], p.shape[0]
    fused = FusedNewton()
    compiled = fused.kernel(robot, False, b) is not None  # under the policy "build": built here
    if compiled:
        how = "the fused kernel"
    elif b < igsp_fused.MIN_BATCH:
        how = f"eager: fewer than {igsp_fused.MIN_BATCH} points"
    else:  # a robot no kernel knows, the policy, or a build that failed (its .failed file)
        how = "eager: no fused kernel (the robot, the kernel policy or a failed build)"
    result = None
    for solver, newton, what in (
        ("igsp", fused, how),
        ("igsp_eager", newton_iterations, "eager"),
    ):
        call = functools.partial(workspace_igsp, robot, p, psi, False, newton)
        call()
        sec, res = best_of(call, repeats)
        result = res if result is None else result
        note = f"best of {repeats}; {threads}; workspace points, Newton from the level pose; {what}"
        frac = float(res[2].double().mean())
        rows.append(_rate_row(solver, b, sec, frac, note, **same))
    return rows, result


def workspace_rows(robot, batch_sizes, repeats: int = 3) -> list[BenchRow]:
    """Rows ``igsp``, ``igsp_eager`` and ``physical_flags`` of part 2 for each ``B`` of
    ``batch_sizes``
    (``solves_per_s``: points per second; ``converged_frac``: the IGSP's converged fraction;
    the flags' note: the stable fraction of the equilibria)."""
    rows = []
    bounds = default_bounds(robot)
    same = dict(part="batched", device=str(robot.device), dtype=str(robot.dtype)[6:])
    threads = f"torch threads {torch.get_num_threads()}"
    for b in batch_sizes:
        pts = sample_points(bounds, 0, int(b)).to(robot.device, robot.dtype)
        igsp, (poses, tensions, conv) = _igsp_rows(
            robot, pts[:, :3], pts[:, 3], repeats, same, threads
        )
        rows += igsp
        pose, t = poses[conv], tensions[conv]
        lengths = robot.unstrained_lengths(pose, t)
        flag = functools.partial(physical_flags, robot, pose, t, lengths)
        flag()
        sec, flags = best_of(flag, repeats)
        stable = float(flags.stable.double().mean()) if pose.shape[0] else float("nan")
        note = f"best of {repeats}; {threads}; the IGSP's equilibria, {stable:.1%} stable"
        rows.append(_rate_row("physical_flags", pose.shape[0], sec, None, note, **same))
    return rows


def _rate_row(solver: str, b: int, sec: float, frac, note: str, **fields) -> BenchRow:
    return BenchRow(
        solver=solver,
        **rate_fields(int(b), sec),
        n=int(b),
        converged_frac=frac,
        note=note,
        **fields,
    )
