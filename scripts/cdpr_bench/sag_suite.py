"""The benchmark's sag part: the sag model's LM beside scipy ``least_squares`` on the same
equations (:mod:`~cdpr_bench.sag_baseline`, checked against the torch model first), one process.

Per robot (``conf/robot/<name>.yaml``, its spiral ``conf/robot_run/spiral_<name>.yaml`` as
``track.py`` runs it): B = 1 warm-started along the spiral (the LM in :class:`PathTracker`, in
its compiled kernel and its eager loop, scipy from its own last answer; passes alternate, a
waypoint's time is its median over passes),
then batched: independent random static poses about the spiral (the sag IK's lengths), solved
at once from perturbed starts, beside scipy's loop over the first of them.
"""

from __future__ import annotations

import functools
import logging
import math
import statistics
from pathlib import Path

import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from cdpr_fk import PathTracker
from cdpr_fk.data import PathData
from cdpr_fk.model import least_squares_tensions, orientation_error
from cdpr_fk.model.sag_igsp import sag_inverse_kinematics
from cdpr_fk.solvers import get_kernel_policy

from .sag_baseline import NumpySagResidual, check_sag_against_model
from .suites import BASELINE_AGREEMENT, pulley_robot
from .table import BenchRow
from .timing import best_of, latency_summary, timed

log = logging.getLogger(__name__)

CONF = Path(__file__).resolve().parents[2] / "conf"


def sag_path(name: str, num_waypoints: int):
    """``(robot, PathData, forces (N, 2m))``: ``conf/robot/<name>.yaml`` and the spiral that
    ``track.py robot=<name>`` tracks, with the sag IK's forces ``(H, V)`` [N]."""
    robot = pulley_robot(name)
    spec = OmegaConf.merge(
        OmegaConf.load(CONF / "path" / "spiral.yaml"),
        OmegaConf.load(CONF / "robot_run" / f"spiral_{name}.yaml").path,
    )
    data = instantiate(spec, robot=robot, num_waypoints=num_waypoints)
    return robot, data, sag_inverse_kinematics(robot, data.poses).forces


def _checked(robot, data: PathData, forces, mu: float) -> float:
    gap = check_sag_against_model(robot, data.poses, forces, data.lengths, data.wrenches, mu)
    if not gap <= BASELINE_AGREEMENT:
        raise RuntimeError(
            f"the numpy sag baseline differs from FKObjective by {gap:.3g} > {BASELINE_AGREEMENT:g}"
        )
    return gap


def _scipy(model, lengths, wrench, y0, tol):
    """One ``least_squares(method="lm")`` solve: ``(y, converged, njev)``."""
    from scipy.optimize import least_squares

    tols = dict(ftol=tol, xtol=tol, gtol=tol)
    sol = least_squares(
        model.residuals, y0, model.jacobian, method="lm", args=(lengths, wrench), **tols
    )
    return sol.x, bool(sol.status > 0), int(sol.njev if sol.njev is not None else sol.nfev)


def _scipy_pass(model, data: PathData, y0, tol):
    """Times (N - 1,) [s] of scipy along the path from waypoint 1, each from its last answer."""
    lengths, wrenches = data.lengths.numpy(), data.wrenches.numpy()
    times, ys, ok, iters, y = [], [], [], [], y0
    for k in range(1, len(data)):
        sec, (y_new, conv, nj) = timed(
            functools.partial(_scipy, model, lengths[k], wrenches[k], y, tol)
        )
        times.append(sec)
        ys.append(y_new)
        ok.append(conv)
        iters.append(nj)
        y = y_new if conv else y
    return times, np.stack(ys), ok, iters


def _errors(poses, truth) -> tuple[float, float]:
    """Largest position [m] and orientation [deg] error of ``poses`` against ``truth`` (N, 6)."""
    pos = torch.linalg.vector_norm(poses[:, :3] - truth[:, :3], dim=-1)
    ang = orientation_error(poses[:, 3:], truth[:, 3:])
    return float(pos.max()), math.degrees(float(ang.max()))


def _lm_row(name, run, times, repeats, truth, same, note):
    """The row of one LM variant along the path (``times``: (passes, N - 1) [s])."""
    med = np.median(np.array(times), 0)
    res = run.result[1:]
    err = _errors(res.pose, truth)
    row = BenchRow(
        solver=name,
        **same,
        **latency_summary(med.tolist()),
        iters_median=float(res.iterations.median()),
        iters_max=float(res.iterations.max()),
        converged_frac=float(res.converged.double().mean()),
        max_pos_err_m=err[0],
        max_orient_err_deg=err[1],
        note=f"median of {repeats} passes per waypoint; {note}",
    )
    return row, med


def _kernel_note(lm) -> str:
    """Whether the LM ran in its compiled kernel (or why it ran eagerly)."""
    states = list(lm.kernel_states().values())
    if states == ["used"]:
        return "compiled kernel"
    return f"eager loop (kernel: {', '.join(states) or f'policy {get_kernel_policy()!r}'})"


def sag_latency(name: str, make_lm, num_waypoints: int, repeats: int, tol: float, mu: float):
    """B = 1 along ``name``'s spiral: the project's LM in the path loop (its compiled kernel
    where there is one, the policy builds it before anything is timed), its eager loop and
    scipy, alternating passes; rows ``lm (track loop)``, ``lm eager (track loop)`` and
    ``scipy-lm`` (ratio: median over waypoints of LM ÷ scipy)."""
    robot, data, forces = sag_path(name, num_waypoints)
    gap = _checked(robot, data, forces, mu)
    model, lm, eager = NumpySagResidual(robot, mu), make_lm(robot), make_lm(robot, compile=False)
    y0 = torch.cat([data.poses[0], forces[0]]).numpy()
    tracks = {
        key: functools.partial(
            PathTracker(s, progress=False).track, data.lengths, data.wrenches, data.poses[0]
        )
        for key, s in (("lm", lm), ("eager", eager))
    }
    for track in tracks.values():  # first calls (and the kernel's lookup) out of the statistics
        track()
    _scipy_pass(model, data[:2], y0, tol)
    times, last = {"lm": [], "eager": [], "scipy": []}, {}
    for _ in range(repeats):
        for key, track in tracks.items():
            last[key] = track()
            times[key].append(last[key].time_s[1:].tolist())
        sec, ys, ok, iters = _scipy_pass(model, data, y0, tol)
        times["scipy"].append(sec)
    sp_med = np.median(np.array(times["scipy"]), 0)
    case = f"{name}: spiral, {len(data) - 1} waypoints, B=1"
    same = dict(part="sag", case=case, batch=1, n=len(data) - 1, device="cpu", dtype="float64")
    truth = data.poses[1:]
    rows = []
    for key, solver, note in (
        ("lm", "lm (track loop)", _kernel_note(lm)),
        ("eager", "lm eager (track loop)", "the eager loop (compile=False)"),
    ):
        row, med = _lm_row(solver, last[key], times[key], repeats, truth, same, note)
        row.ratio_vs_scipy_lm = float(np.median(med / sp_med))
        rows.append(row)
    sp_err = _errors(torch.as_tensor(ys[:, :6]), truth)
    rows.append(
        BenchRow(
            solver="scipy-lm",
            **same,
            **latency_summary(sp_med.tolist()),
            iters_median=float(statistics.median(iters)),
            iters_max=float(max(iters)),
            ratio_vs_scipy_lm=1.0,
            converged_frac=float(np.mean(ok)),
            max_pos_err_m=sp_err[0],
            max_orient_err_deg=sp_err[1],
            note=f"numpy sag baseline, checked vs torch model: {gap:.1e}",
        )
    )
    return rows


def sag_problems(robot, data: PathData, num: int, gen: torch.Generator):
    """``num`` random static poses about ``data``'s spiral (its box, yaw within 0.1 rad): the sag
    IK's ``(PathData, init_pose)``, the starts perturbed by 1 % of the box and 0.02 rad."""
    f64 = torch.float64
    lo, hi = data.poses[:, :3].amin(0), data.poses[:, :3].amax(0)
    u = torch.rand(num, 6, generator=gen, dtype=f64)
    s = torch.zeros(num, 6, dtype=f64)
    s[:, :3] = lo + (hi - lo) * u[:, :3]
    s[:, 5] = 0.2 * u[:, 5] - 0.1
    ik = sag_inverse_kinematics(robot, s)
    ok = ik.converged
    truth = PathData(
        poses=ik.poses[ok],
        tensions=ik.tensions[ok],
        lengths=ik.lengths[ok],
        wrenches=robot.gravity_wrench(ik.poses[ok]),
        source="gravity_sag",
    )
    scale = torch.cat([0.01 * (hi - lo).clamp_min(0.1), torch.full((3,), 0.02, dtype=f64)])
    noise = (2.0 * torch.rand(len(truth), 6, generator=gen, dtype=f64) - 1.0) * scale
    return truth, truth.poses + noise


def sag_batched(name, make_lm, batch_sizes, repeats, scipy_batch, tol, mu, seed, num_waypoints=50):
    """Batched: B random problems at once (the LM, best of ``repeats``) and scipy's loop over
    the first ``scipy_batch`` from the same starts; time per problem and ratio to scipy."""
    robot, data, _ = sag_path(name, num_waypoints)  # its box holds the random poses
    gen = torch.Generator().manual_seed(int(seed))
    truth, start = sag_problems(robot, data, max([*batch_sizes, scipy_batch]), gen)
    model, lm, rows = NumpySagResidual(robot, mu), make_lm(robot), []
    tensions = least_squares_tensions(robot, start, truth.wrenches)
    y0 = lm.objective.start(start, tensions).numpy()  # the LM's own start, for both
    args = [(truth.lengths[k].numpy(), truth.wrenches[k].numpy()) for k in range(scipy_batch)]
    starts = list(y0[:scipy_batch])

    def scipy_loop():
        return [_scipy(model, *a, y0, tol) for a, y0 in zip(args, starts, strict=True)]

    sec, out = timed(scipy_loop)
    per_scipy = sec / scipy_batch
    ys = torch.as_tensor(np.stack([o[0][:6] for o in out]))
    err = _errors(ys, truth.poses[:scipy_batch])
    fields = dict(part="sag", device="cpu", dtype="float64")
    rows.append(
        BenchRow(
            solver="scipy-lm",
            case=f"{name}: B={scipy_batch} random poses",
            batch=scipy_batch,
            median_us=per_scipy * 1e6,
            solves_per_s=1.0 / per_scipy,
            converged_frac=float(np.mean([o[1] for o in out])),
            max_pos_err_m=err[0],
            max_orient_err_deg=err[1],
            note="a Python loop of least_squares calls from the LM's starts; time per problem",
            **fields,
        )
    )
    for b in batch_sizes:
        data_b = (truth.lengths[:b], truth.wrenches[:b])
        call = functools.partial(lm.solve, *data_b, init_pose=start[:b], init_tensions=tensions[:b])
        call()
        sec, res = best_of(call, repeats)
        err = _errors(res.pose, truth.poses[:b])
        rows.append(
            BenchRow(
                solver="lm",
                case=f"{name}: B={b} random poses",
                batch=b,
                median_us=sec / b * 1e6,
                solves_per_s=b / sec,
                iters_max=float(res.iterations.max()),
                ratio_vs_scipy_lm=sec / b / per_scipy,
                converged_frac=float(res.converged.double().mean()),
                max_pos_err_m=err[0],
                max_orient_err_deg=err[1],
                note=f"one batched solve, best of {repeats}; time per problem; forces started"
                " along the chords (least-squares tensions)",
                **fields,
            )
        )
    return rows


def sag_rows(
    make_lm,
    tol,
    mu,
    seed,
    robots=("skycam4", "expo2015"),
    num_waypoints=50,
    repeats=5,
    batch_sizes=(1, 100, 10000),
    batch_repeats=3,
    scipy_batch=100,
):
    """The sag part: :func:`sag_latency` and :func:`sag_batched` per robot."""
    rows = []
    for name in robots:
        rows += sag_latency(name, make_lm, int(num_waypoints), int(repeats), tol, mu)
        rows += sag_batched(
            name,
            make_lm,
            list(batch_sizes),
            int(batch_repeats),
            int(scipy_batch),
            tol,
            mu,
            seed,
            int(num_waypoints),
        )
    return rows
