"""The benchmark's parts (B = 1 latency, batched throughput, UFKNN tracking) as table rows.

Solvers come in as objects or factories, never as configs; the statics, ground truth and
accuracy measures are the package's own.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import json
import logging
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from cdpr_fk import FKResult, LevenbergMarquardt, PathTracker, flag_result
from cdpr_fk.analysis import waypoint_metrics
from cdpr_fk.calibration import calibrate
from cdpr_fk.data import PathData, frame_centre, load_recording, simulate_recording
from cdpr_fk.model import (
    CableRobot,
    least_squares_tensions,
    moving_objective,
    tension_bound_violations,
)
from cdpr_fk.solvers import get_kernel_policy
from cdpr_fk.solvers.lm_fused import fused_kernels
from cdpr_fk.solvers.threads import last_choice

from .scipy_baseline import NumpyResidual, check_against_model, scipy_solve
from .table import BenchRow
from .timing import best_of, latency_summary, rss_sampler, timed

log = logging.getLogger(__name__)

BASELINE_AGREEMENT = 1e-12  # the numpy baseline must match the torch objective this closely
OTHER_SOLUTION_M = 1e-3  # a converged answer this far from its ground truth [m] is another one


@dataclass
class LMVariant:
    """A project LM, whether :func:`cdpr_fk.flag_result` runs on its answers (timed too), and
    whether its batches may use the fused kernel (``False``: the batch-last eager path)."""

    lm: object
    flags: bool = False
    fused: bool = True

    def solve(self, lengths, wrench, init_pose, init_tensions) -> FKResult:
        """``lm.solve`` of ``(B, m)`` lengths [m] and tensions [N], ``(B, 6)`` wrenches, poses."""
        with fused_kernels(self.fused):
            res = self.lm.solve(lengths, wrench, init_pose=init_pose, init_tensions=init_tensions)
        return flag_result(self.lm.robot, res, lengths, wrench) if self.flags else res


class Problems(NamedTuple):
    """Independent FK problems: their ground truth and first guesses ``(B, 6)``, ``(B, m)``."""

    truth: PathData
    init_pose: torch.Tensor
    init_tensions: torch.Tensor

    def head(self, b: int) -> Problems:
        """The first ``b`` problems."""
        if b > len(self.truth):
            raise ValueError(f"batch size {b} exceeds the {len(self.truth)} problems generated")
        return Problems(self.truth[:b], self.init_pose[:b], self.init_tensions[:b])


def _stack(answers) -> FKResult:
    """A float64 CPU :class:`FKResult` of ``(pose, tensions, loss, iterations, converged)`` rows."""
    cols = zip(*answers, strict=True)
    f64 = [torch.stack([torch.as_tensor(x, dtype=torch.float64).cpu() for x in c]) for c in cols]
    pose, tens, loss, iters, conv = f64
    status = torch.zeros(len(loss), dtype=torch.int64)
    return FKResult(pose, tens, loss, iters.long(), conv.bool(), status)


def _row(robot, result: FKResult, truth: PathData, converged_only=False, **fields) -> BenchRow:
    """A row of ``result`` against ``truth`` (same rows) in float64, worst over the converged
    answers with ``converged_only`` (then noting those off by > :data:`OTHER_SOLUTION_M` [m])."""
    cpu = robot.to(device="cpu", dtype=torch.float64)
    pose, tens = result.pose.detach(), result.tensions.detach()
    with torch.no_grad():
        met = waypoint_metrics(cpu, pose, tens, truth.lengths, truth.wrenches, truth.poses)
    pos, conv = met["position_error_m"], result.converged.cpu()
    keep = conv & torch.isfinite(pos) if converged_only else torch.ones_like(conv)
    other = int((keep & (pos > OTHER_SOLUTION_M)).sum()) if converged_only else 0
    if other:
        fields["note"] += f"; {other} converged to another equilibrium (> 1 mm)"

    def worst(x):
        return float(x[keep].max()) if bool(keep.any()) else None

    iters = result.iterations.tolist()
    return BenchRow(
        device=str(robot.device),
        dtype=str(robot.dtype).replace("torch.", ""),
        n=len(truth),
        iters_median=float(statistics.median(iters)),
        iters_max=float(max(iters)),
        converged_frac=float(conv.double().mean()),
        max_pos_err_m=worst(pos),
        max_orient_err_deg=worst(met["orientation_error_deg"]),
        max_loss=worst(result.loss.detach().cpu().double()),
        **fields,
    )


def _lm_runner(variant: LMVariant, path: PathData) -> Callable:
    lengths, wrenches = path.lengths[:, None], path.wrenches[:, None]

    def run(k, pose, tens):
        res = variant.solve(lengths[k], wrenches[k], pose[None], tens[None])
        return res.pose[0], res.tensions[0], res.loss[0], res.iterations[0], res.converged[0]

    return run


def _scipy_runner(model: NumpyResidual, path: PathData, method: str, tol: float) -> Callable:
    lengths, wrenches = path.lengths.numpy(), path.wrenches.numpy()

    def run(k, pose, tens):
        sol = scipy_solve(model, lengths[k], wrenches[k], pose, tens, method, tol)
        return sol.y[:6], sol.y[6:], sol.loss, sol.iterations, sol.converged

    return run


def _passes(solvers: dict[str, Callable], path: PathData, repeats: int):
    """Times ``(repeats, N - 1)`` [s] per solver, turns rotated per pass, and pass 0's answers.

    Each solver starts waypoint ``k >= 1`` from its own last converged answer.
    """
    names, n = list(solvers), len(path)
    times = {s: torch.zeros(repeats, n - 1, dtype=torch.float64) for s in names}
    answers = {s: [] for s in names}
    start_t = (path.poses[0], path.tensions[0])
    start_np = (path.poses[0].numpy(), path.tensions[0].numpy())
    for rep in range(repeats):
        order = names[rep % len(names) :] + names[: rep % len(names)]
        prev = {s: start_np if s.startswith("scipy-") else start_t for s in names}
        for k in range(1, n):
            for s in order:
                times[s][rep, k - 1], out = timed(functools.partial(solvers[s], k, *prev[s]))
                answers[s] += [out] if rep == 0 else []
                prev[s] = out[:2] if bool(out[4]) else prev[s]
    return times, {s: _stack(a) for s, a in answers.items()}


def _checked_baseline(robot: CableRobot, path: PathData, mu: float) -> float:
    """The gap between the numpy baseline and the torch objective on ``path``; raises if too big."""
    gap = check_against_model(robot, path.poses, path.tensions, path.lengths, path.wrenches, mu)
    if not gap <= BASELINE_AGREEMENT:
        raise RuntimeError(
            f"the numpy baseline differs from FKObjective.residuals_and_jacobian by {gap:.3g}"
            f" > {BASELINE_AGREEMENT:g}: it does not solve the same problem"
        )
    log.info("numpy baseline agrees with the torch model to %.2g", gap)
    return gap


def latency_b1(robot, lms, path, tol, mu=50.0, repeats=5, scipy_methods=("lm", "trf")):
    """Part 1: median time per waypoint over ``repeats`` passes at ``B = 1`` [µs], LMs and scipy.

    ``lms``: name -> :class:`LMVariant` (the first also in :class:`PathTracker`); ``path``:
    ``N >= 2`` waypoints; ``robot``: float64 on the CPU.
    """
    n = len(path)
    if not lms or n < 2 or repeats < 1:
        raise ValueError(f"need LMs, >= 2 waypoints, repeats >= 1; got {len(lms)}, {n}, {repeats}")
    if set(lms) & {f"scipy-{m}" for m in scipy_methods}:
        raise ValueError(f"lms: names {sorted(lms)} clash with the scipy solvers")
    gap = _checked_baseline(robot, path, mu)
    model = NumpyResidual(robot, mu)
    solvers = {name: _lm_runner(v, path) for name, v in lms.items()}
    solvers.update({f"scipy-{m}": _scipy_runner(model, path, m, tol) for m in scipy_methods})
    # first-call costs (imports, allocator, dispatch, compilation) stay out of the statistics
    start = (1, path.poses[0], path.tensions[0])
    first = {s: timed(functools.partial(solvers[s], *start))[0] for s in solvers}
    times, answers = _passes(solvers, path, repeats)
    ref, rows = times.get("scipy-lm"), []
    same = dict(part="latency", case=f"spiral, {n - 1} waypoints, B=1", batch=1)
    for s, t in times.items():
        note = f"median of {repeats} passes per waypoint"
        note += f"; first call {first[s]:.3g} s (untimed)"
        note += f"; baseline checked vs torch model: {gap:.1e}" if s.startswith("scipy") else ""
        ratio = None if ref is None else float((t / ref).quantile(0.5))
        summary = latency_summary(t.quantile(0.5, dim=0).tolist())
        fields = dict(solver=s, ratio_vs_scipy_lm=ratio, note=note, **same, **summary)
        rows.append(_row(robot, answers[s], path[1:], **fields))
    name, variant = next(iter(lms.items()))
    tracker = PathTracker(variant.lm, progress=False)
    track = functools.partial(tracker.track, path.lengths, path.wrenches, *start[1:])
    runs = [track() for _ in range(repeats)]
    summary = latency_summary(torch.stack([r.time_s[1:] for r in runs]).quantile(0.5, 0).tolist())
    note = "PathTracker around the LM, its PathResult.time_s"
    fields = dict(solver=f"{name} (track loop)", note=note, **same, **summary)
    return [*rows, _row(robot, runs[-1].result[1:], path[1:], **fields)]


_FIRST_CALL = """
import json, sys, time
t0 = time.perf_counter()
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
t_import = time.perf_counter() - t0
conf, overrides = sys.argv[1], json.loads(sys.argv[2])
with initialize_config_dir(config_dir=conf, version_base="1.3"):
    cfg = compose(config_name="benchmark", overrides=overrides)
torch.set_num_threads(1)
robot = instantiate(cfg.robot)
path = instantiate(cfg.path, robot=robot)
t1 = time.perf_counter()
lm = instantiate(cfg.lm, objective=instantiate(cfg.objective, robot=robot))
w = None if path.wrenches is None else path.wrenches[1]
res = lm.solve(path.lengths[1], w, init_pose=path.poses[0], init_tensions=path.tensions[0])
t_first = time.perf_counter() - t1
t2 = time.perf_counter()
lm.solve(path.lengths[2], None if w is None else path.wrenches[2], init_pose=res.pose, init_tensions=res.tensions)
t_second = time.perf_counter() - t2
from cdpr_fk.solvers import kernels
kernel = lm.kernel(w is not None, look=False)
print(json.dumps({"import_s": t_import, "first_s": t_first, "second_s": t_second,
                  "kernel": None if kernel is None else kernel.path.name,
                  "builds": [c.pid for c in kernels._children],
                  "converged": bool(res.converged), "total_s": time.perf_counter() - t0}))
"""
_CASES = {
    "kernel on disk": None,
    "no kernel on disk (eager at once, its build started in the background)": "empty",
}


def first_call(conf_dir, overrides: Sequence[str], timeout_s: float = 600.0) -> list[BenchRow]:
    """Part 7: the default solver (``cfg.lm``) in a fresh process, imports then its first and
    second B = 1 solve, in two cases: its kernel on disk (the run's cache, policy ``"cached"``:
    the note names the kernel, or says there was none), and none on disk (an empty cache and the
    default policy: the solve runs eagerly at once and starts the kernel's background build,
    which is then stopped)."""
    rows = []
    for case, cache in _CASES.items():
        with tempfile.TemporaryDirectory() as empty:
            env = {**os.environ, "CDPR_FK_KERNELS": "cached"}  # what is on disk, no build
            if cache == "empty":  # (a run with the kernels off, as the tests': no build)
                policy = "off" if get_kernel_policy() == "off" else "auto"
                env.update(CDPR_FK_KERNEL_CACHE=empty, CDPR_FK_KERNELS=policy)
            rows.append(_fresh_process(conf_dir, overrides, timeout_s, env, case))
    return rows


def _fresh_process(conf_dir, overrides, timeout_s, env, case) -> BenchRow:
    """One fresh process of :func:`first_call`."""
    case = f"fresh process, default solver, B=1: {case}"
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _FIRST_CALL, str(conf_dir), json.dumps(list(overrides))],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env=env,
        )
    except subprocess.TimeoutExpired:
        return BenchRow(part="first_call", case=case, note=f"failed: no answer in {timeout_s:g} s")
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-1:] or ["no output"]
        return BenchRow(part="first_call", case=case, note=f"failed: {tail[0]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    for pid in out["builds"]:  # the background build this benchmark started: not left running
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(pid, signal.SIGKILL)
    kernel = out["kernel"] or "none (eager loop)"
    note = (
        f"imports {out['import_s']:.2f} s; first solve {out['first_s'] * 1e3:.1f} ms, second "
        f"{out['second_s'] * 1e3:.2f} ms; kernel {kernel}"
        + (f"; background builds started {len(out['builds'])}" if out["builds"] else "")
        + f"; process total {out['total_s']:.2f} s"
    )
    return BenchRow(
        part="first_call",
        case=case,
        solver="lm",
        batch=1,
        median_us=out["first_s"] * 1e6,
        converged_frac=float(out["converged"]),
        note=note,
    )


def random_feasible_problems(
    robot: CableRobot,
    num: int,
    generator: torch.Generator,
    half_extent_xy: Sequence[float] = (1.0, 0.8),
    z_range: Sequence[float] = (0.6, 1.8),
    max_angle_deg: float = 10.0,
    perturb_m: float = 0.03,
    perturb_deg: float = 3.0,
) -> Problems:
    """``num`` exactly solvable FK problems at random feasible poses, with perturbed guesses.

    Poses: uniform about the frame centre (``±half_extent_xy``, ``z_range`` [m], angles
    ``±max_angle_deg``), in bounds with least-squares gravity tensions ``t``; wrench ``W(s) t``,
    lengths ``xi(s, t)``; guesses ``±perturb_m`` [m], ``±perturb_deg`` [deg]. Float64, CPU.
    """
    if num < 1:
        raise ValueError(f"num must be >= 1, got {num}")
    cpu, f64 = robot.to(device="cpu", dtype=torch.float64), torch.float64
    (cx, cy), (hx, hy) = frame_centre(cpu), half_extent_xy
    lo = torch.tensor([cx - hx, cy - hy, z_range[0]], dtype=f64)
    hi = torch.tensor([cx + hx, cy + hy, z_range[1]], dtype=f64)
    kept, count = [], 0
    for _ in range(50):
        u = torch.rand(max(2 * (num - count), 64), 6, generator=generator, dtype=f64)
        angles = (2 * u[:, 3:] - 1) * math.radians(max_angle_deg)
        s = torch.cat([lo + (hi - lo) * u[:, :3], angles], -1)
        t = least_squares_tensions(cpu, s)
        slack, over = tension_bound_violations(cpu, t)
        kept.append((s[~slack & ~over], t[~slack & ~over]))
        count += int((~slack & ~over).sum())
        if count >= num:
            break
    else:
        raise ValueError(f"fewer than {num} feasible poses in 50 draws; shrink the box or angles")
    s, t = (torch.cat(x)[:num] for x in zip(*kept, strict=True))
    w = cpu.dehomogenize((cpu.wrench_matrix(s) @ t[..., None])[..., 0])
    ok = torch.ones(num, dtype=torch.bool)
    truth = PathData(cpu.unstrained_lengths(s, t), w, s, t, ok, source="random_feasible")
    scale = torch.tensor([perturb_m] * 3 + [math.radians(perturb_deg)] * 3, dtype=f64)
    init_pose = s + (2.0 * torch.rand(num, 6, generator=generator, dtype=f64) - 1.0) * scale
    return Problems(truth, init_pose, least_squares_tensions(cpu, init_pose, w))


def rate_fields(b: int, seconds: float) -> dict:
    """A rate row's fields: ``case``, ``batch``, ``median_us`` (per call) and ``solves_per_s``."""
    return dict(case=f"B={b}", batch=b, median_us=seconds * 1e6, solves_per_s=b / seconds)


def batched_throughput(robots, make_variant, problems: Problems, batch_sizes, repeats, **fields):
    """Parts 2 and 5: best of ``repeats`` batched solves of ``B`` problems on each robot's device
    and dtype, with the :class:`LMVariant` ``make_variant(robot)``."""
    rows = []
    for robot in robots:
        dev, dt, variant = robot.device, robot.dtype, make_variant(robot)
        for b in batch_sizes:
            sub = problems.head(b)
            data = (sub.truth.lengths, sub.truth.wrenches, sub.init_pose, sub.init_tensions)
            call = functools.partial(variant.solve, *(x.to(dev, dt) for x in data))
            call()  # untimed first call (allocations, CUDA kernels)
            sec, result = best_of(call, repeats, dev)
            note = f"best of {repeats}; torch threads {torch.get_num_threads()}"
            choice = last_choice()
            if dev.type == "cpu" and choice is not None and choice.batch == b:
                free = "" if choice.free_cores is None else f", free cores {choice.free_cores}"
                note += f"; solver threads {choice.threads} (policy {choice.policy}{free})"
            rows.append(
                _row(robot, result, sub.truth, True, note=note, **rate_fields(b, sec), **fields)
            )
    return rows


def alternating_throughput(robot, variants: dict, problems: Problems, batch_sizes, repeats, part):
    """Part 2's comparison: for each ``B``, the :class:`LMVariant` s ``variants`` (name ->
    variant) solve the same problems in turn, ``repeats`` rounds (each name first in one of
    them), best of the rounds each; the note gives the ratio to the first variant's rate."""
    rows = []
    for b in batch_sizes:
        sub = problems.head(b)
        data = (sub.truth.lengths, sub.truth.wrenches, sub.init_pose, sub.init_tensions)
        calls = {k: functools.partial(v.solve, *data) for k, v in variants.items()}
        best = {k: (math.inf, call()) for k, call in calls.items()}  # untimed first calls
        names = list(calls)
        threads = {k: set() for k in names}
        for rep in range(repeats):
            for k in names[rep % len(names) :] + names[: rep % len(names)]:
                sec, res = timed(calls[k])
                best[k] = min(best[k], (sec, res), key=lambda x: x[0])
                choice = last_choice()
                threads[k] |= {choice.threads} if choice is not None else set()
        first = best[names[0]][0]
        for k, (sec, res) in best.items():
            note = f"best of {repeats}, alternating with {', '.join(n for n in names if n != k)}"
            note += f"; {_not_converged(res)}"
            note += f"; {first / sec:.2f}x the rate of {names[0]}" if k != names[0] else ""
            note += f"; solver threads {'/'.join(map(str, sorted(threads[k])))} over the rounds"
            rows.append(
                _row(
                    robot,
                    res,
                    sub.truth,
                    True,
                    note=note,
                    part=part,
                    solver=k,
                    **rate_fields(b, sec),
                )
            )
    return rows


def _not_converged(result: FKResult) -> str:
    """How many answers are not converged, by status (``"all converged"`` if none)."""
    bad = result[~result.converged] if not bool(result.converged.all()) else None
    if bad is None:
        return "all converged"
    names = collections.Counter(bad.status_names)
    return f"{len(bad.status)} not converged: " + ", ".join(f"{k} {v}" for k, v in names.items())


def _concat(parts: list[Problems]) -> Problems:
    """One :class:`Problems` of ``parts`` in order."""
    t = [p.truth for p in parts]
    truth = PathData(
        *(torch.cat([getattr(x, k) for x in t]) for k in ("lengths", "wrenches", "poses")),
        torch.cat([x.tensions for x in t]),
        torch.cat([x.in_bounds for x in t]),
        source=t[0].source,
    )
    return Problems(
        truth, *(torch.cat([getattr(p, k) for p in parts]) for k in Problems._fields[1:])
    )


def chunked_throughput(robot, variant, sizes, gen, problem_options, **fields) -> list[BenchRow]:
    """Part 2's largest batches: one timed solve of ``B`` fresh random feasible problems (made
    100 000 at a time; after an untimed solve of the first 10 000, which finds or builds the
    solver's kernels) by the :class:`LMVariant` ``variant``, which works on a bounded set at
    once (the note gives the process's peak memory during the solve and the inputs' size)."""
    rows = []
    for b in sizes:
        step = 100_000
        parts = [
            random_feasible_problems(robot, min(step, b - k), gen, **problem_options)
            for k in range(0, b, step)
        ]
        probs = _concat(parts)
        data = (probs.truth.lengths, probs.truth.wrenches, probs.init_pose, probs.init_tensions)
        head = probs.head(min(b, 10_000))  # untimed first: its kernels found (or built) now
        variant.solve(head.truth.lengths, head.truth.wrenches, head.init_pose, head.init_tensions)
        with rss_sampler() as rss:
            sec, result = timed(functools.partial(variant.solve, *data))
        size = sum(x.numel() * x.element_size() for x in data) / 2**20
        note = f"one pass; inputs {size:.0f} MiB; {_not_converged(result)}"
        if rss.peak_mib is not None:
            note += f"; resident memory {rss.start_mib:.0f} MiB before, at most"
            note += f" {rss.peak_mib:.0f} MiB during the solve"
        rows.append(
            _row(robot, result, probs.truth, True, note=note, **rate_fields(b, sec), **fields)
        )
    return rows


def _scipy_loop(model: NumpyResidual, args, method: str, tol: float) -> list[tuple]:
    sols = [scipy_solve(model, *a, method, tol) for a in args]
    return [(s.y[:6], s.y[6:], s.loss, s.iterations, s.converged) for s in sols]


def scipy_throughput(robot, problems: Problems, batch_sizes, tol, mu=50.0, method="lm"):
    """Part 2's baseline: the first ``B`` problems one after the other with scipy (one pass)."""
    model, rows = NumpyResidual(robot, mu), []
    for b in batch_sizes:
        sub = problems.head(b)
        data = (sub.truth.lengths, sub.truth.wrenches, sub.init_pose, sub.init_tensions)
        args = [tuple(x[i].numpy() for x in data) for i in range(b)]
        _scipy_loop(model, args[:1], method, tol)  # untimed first call (imports)
        sec, answers = timed(functools.partial(_scipy_loop, model, args, method, tol))
        note = "a Python loop of least_squares calls"
        fields = dict(part="batched", solver=f"scipy-{method}", note=note, **rate_fields(b, sec))
        rows.append(_row(robot, _stack(answers), sub.truth, True, **fields))
    return rows


def ufknn_tracking(make_solver, optimizers, thresholds, robot, path, max_steps=None):
    """Part 3: UFKNN in :class:`PathTracker` per optimizer and threshold (``max_steps``: a cap
    per threshold), with fresh solvers ``make_solver(optimizer, threshold, cap or None)``."""
    caps = [None] * len(thresholds) if max_steps is None else list(max_steps)
    if len(caps) != len(thresholds):
        raise ValueError(f"max_steps has {len(caps)} entries for {len(thresholds)} thresholds")
    rows = []
    for opt in optimizers:
        for thr, cap in zip(thresholds, caps, strict=True):
            solver = make_solver(opt, float(thr), None if cap is None else int(cap))
            tracker = PathTracker(solver, progress=False)
            pr = tracker.track(path.lengths, path.wrenches, path.poses[0], path.tensions[0])
            res = pr.result[1:]
            notes = ["" if cap is None else f"step cap {cap} per waypoint, {10 * cap} warm-up"]
            notes += ["" if bool(res.converged.all()) else "not all converged"]
            fields = dict(part="ufknn", case=f"threshold={thr:g}", solver=f"ufknn-{opt}", batch=1)
            fields.update(warmup_s=float(pr.warmup_time_s), warmup_steps=int(pr.warmup_steps))
            fields.update(note="; ".join(x for x in notes if x))
            summary = latency_summary(pr.time_s[1:].tolist())
            rows.append(_row(robot, res, path[1:], **fields, **summary))
    return rows


def pulley_robot(name: str) -> CableRobot:
    """The robot config ``conf/robot/<name>.yaml`` of this repository, instantiated."""
    path = Path(__file__).resolve().parents[2] / "conf" / "robot" / f"{name}.yaml"
    return instantiate(OmegaConf.load(path))


def real_robot(robot: CableRobot, samples: int, calibration_samples: int, seed: int, out_dir):
    """Part 6: a swivel-pulley robot with sensors. Multi-sensor FK along a simulated path (the LM
    in the path loop: every sensor, the lengths alone, and every sensor with the moving
    platform's objective :func:`cdpr_fk.model.moving_objective`, timed on the same path at rest)
    and the joint self-calibration of ``calibration_samples`` simulated static samples with
    known offsets (one timed run)."""
    centre = frame_centre(robot)
    k = torch.arange(samples, dtype=torch.float64) / max(samples - 1, 1)
    line = torch.stack(
        [centre[0] - 0.3 + 0.6 * k, centre[1] + 0.2 * torch.sin(6.28 * k), 0.9 + 0.2 * k], -1
    )
    out = Path(out_dir)
    simulate_recording(robot, out / "path.csv", positions=line, ground_truth="pose", seed=seed)
    path = load_recording(out / "path.csv", robot)
    rows = []
    cases = (
        ("every sensor", path.sensors, robot),
        ("lengths alone", None, robot),
        ("every sensor, motion=moving", path.sensors, moving_objective(robot)),
    )
    for case, sensors, objective in cases:
        tracker = PathTracker(LevenbergMarquardt(objective), progress=False)
        pr = tracker.track(path.lengths, init_pose=path.poses[0], sensors=sensors)
        fields = dict(part="real_robot", case=f"{robot.name}: path, {case}", solver="lm", batch=1)
        summary = latency_summary(pr.time_s[1:].tolist())
        rows.append(_row(robot, pr.result[1:], path[1:], **fields, **summary))
    simulate_recording(
        robot,
        out / "static.csv",
        num_poses=calibration_samples,
        ground_truth="pose",
        region=0.5,
        z_range=(0.6, 1.2),
        seed=seed,
    )
    static = load_recording(out / "static.csv", robot)
    offset = torch.tensor([4e-3, -3e-3, 2e-3, -1e-3], dtype=torch.float64)[: robot.num_cables]
    raw = static.replace(lengths=static.lengths - offset)
    seconds, res = timed(lambda: calibrate(robot, raw, ["length_offsets", "swivel_offsets"]))
    error = float((res.theta[: len(offset)] - offset).abs().max())
    rows.append(
        BenchRow(
            part="real_robot",
            case=f"{robot.name}: calibrate length + swivel offsets, {len(static)} samples",
            solver="calibrate",
            batch=len(static),
            median_us=seconds * 1e6,
            iters_median=float(res.iterations),
            converged_frac=float(res.converged),
            note=f"{seconds:.2f} s; length offsets recovered to {error * 1e3:.3f} mm",
        )
    )
    return rows
