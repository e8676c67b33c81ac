"""The benchmark's parts: latency at B = 1, batched throughput, UFKNN tracking, GPU, system.

Every part returns :class:`~cdpr_bench.table.BenchRow` rows. Solvers come in as objects
(the LM: ``solve(lengths, wrench, init_pose, init_tensions) -> FKResult`` and the tracker protocol
``track(...) -> PathResult``) or as factories, never as configs.
"""

from __future__ import annotations

import functools
import logging
import math
import statistics
from collections.abc import Callable, Sequence

import torch

from cdpr_fk.data.paths import GroundTruthPath, frame_centre, least_squares_tensions
from cdpr_fk.model import CableRobot
from cdpr_fk.solvers.result import FKResult

from .scipy_baseline import NumpyResidual, check_against_model, scipy_solve
from .system import machine_info, peak_rss_mib
from .table import BenchRow
from .timing import best_of, latency_summary, timed

__all__ = [
    "BASELINE_AGREEMENT",
    "latency_b1",
    "random_feasible_problems",
    "batched_throughput",
    "scipy_throughput",
    "ufknn_tracking",
    "cuda_throughput",
    "system_rows",
]

log = logging.getLogger(__name__)

# The numpy baseline must match the torch model this closely before anything is timed.
BASELINE_AGREEMENT = 1e-12
# A converged instance this far from its ground truth found another equilibrium [m].
OTHER_SOLUTION_M = 1e-3


def _position_error(pose: torch.Tensor, true_pose: torch.Tensor) -> torch.Tensor:
    return torch.linalg.vector_norm(pose[..., :3] - true_pose[..., :3], dim=-1)


def _angle_error_deg(robot: CableRobot, pose: torch.Tensor, true_pose: torch.Tensor):
    """Angle of ``R_true^T R`` [deg] via ``atan2(|vee(skew)|, (tr - 1) / 2)``.

    Precise down to roundoff; the ``arccos`` form bottoms out near 1e-6 deg in float64.
    """
    rel = robot.rotation(true_pose).transpose(-1, -2) @ robot.rotation(pose)
    skew = rel - rel.transpose(-1, -2)
    sin = 0.5 * torch.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]], -1).norm(dim=-1)
    cos = 0.5 * (rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0)
    return torch.rad2deg(torch.atan2(sin, cos))


def latency_b1(
    robot: CableRobot,
    lms: dict[str, object],
    path: GroundTruthPath,
    tol: float,
    mu: float = 50.0,
    repeats: int = 5,
    scipy_methods: Sequence[str] = ("lm", "trf"),
    max_nfev: int | None = None,
) -> list[BenchRow]:
    """Part 1: per-waypoint latency at ``B = 1`` along a path, warm-started (paper §6 protocol).

    Waypoint 0 is given (its ground truth is every solver's start); waypoint ``k >= 1`` starts
    from the same solver's previous converged answer. On each waypoint the solvers run back to
    back (order rotated between passes, so that none always runs on a cold cache), ``repeats``
    passes; the time of a waypoint is its median over the passes. The ratio to scipy ``lm`` is
    taken waypoint by waypoint (same pass), then its median over waypoints and passes.

    Args:
        robot: the robot, float64 on the CPU.
        lms: the project's LM variants by name (each with ``solve(lengths, wrench, init_pose,
            init_tensions)``); the first one's ``track`` is timed too (the tracker loop's own
            per-waypoint time).
        path: ground truth with ``N >= 2`` waypoints.
        tol: scipy's ``ftol = xtol = gtol`` (the LM's step tolerance, same meaning as ``xtol``).
        mu: eq. 10 weight, the LM's.
        repeats: passes over the path.
        scipy_methods: ``least_squares`` methods to compare.

    Returns:
        One row per solver (the LM variants, ``scipy-<method>``, ``<first> (track loop)``).

    Raises:
        RuntimeError: when the numpy baseline disagrees with the torch model by more than
            :data:`BASELINE_AGREEMENT` (nothing is timed then).
    """
    if not lms:
        raise ValueError("lms: give at least one LM")
    n = len(path)
    if n < 2:
        raise ValueError(f"path must have >= 2 waypoints, got {n}")
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    gap = check_against_model(robot, path.poses, path.tensions, path.lengths, path.wrenches, mu)
    if not gap <= BASELINE_AGREEMENT:
        raise RuntimeError(
            f"the numpy baseline differs from robot.residuals_and_jacobian by {gap:.3g}"
            f" > {BASELINE_AGREEMENT:g}: it does not solve the same problem"
        )
    log.info("numpy baseline agrees with the torch model to %.2g", gap)
    m = robot.num_cables
    lengths = path.lengths.reshape(n, 1, m)
    wrenches = path.wrenches.reshape(n, 1, 6)

    def lm_solver(lm):
        def run(k, pose, tens):
            res = lm.solve(lengths[k], wrenches[k], init_pose=pose[None], init_tensions=tens[None])
            return res.pose[0], res.tensions[0], res.loss[0], res.iterations[0], res.converged[0]

        return run

    model = NumpyResidual(robot, mu)
    lengths_np, wrenches_np = path.lengths.numpy(), path.wrenches.numpy()

    def solve_scipy(method):
        def run(k, pose, tens):
            sol = scipy_solve(
                model, lengths_np[k], wrenches_np[k], pose, tens, method, tol, max_nfev
            )
            return sol.y[:6], sol.y[6:], sol.loss, sol.iterations, sol.converged

        return run

    solvers: dict[str, Callable] = {name: lm_solver(lm) for name, lm in lms.items()}
    for method in scipy_methods:
        solvers[f"scipy-{method}"] = solve_scipy(method)
    if set(lms) & {f"scipy-{m}" for m in scipy_methods}:
        raise ValueError(f"lms: names {sorted(lms)} clash with the scipy solvers")
    names = list(solvers)
    first_call = {}
    for name in lms:  # first-call costs (allocator, dispatch, compilation) kept out of the stats
        first_call[name], _ = timed(
            functools.partial(solvers[name], 1, path.poses[0], path.tensions[0])
        )

    times = {s: [[math.nan] * n for _ in range(repeats)] for s in names}
    iters = {s: [0] * n for s in names}
    conv = {s: [True] * n for s in names}
    err = {s: [0.0] * n for s in names}
    loss = {s: [0.0] * n for s in names}
    for rep in range(repeats):
        order = names[rep % len(names) :] + names[: rep % len(names)]
        prev = {
            s: (path.poses[0], path.tensions[0])
            if s in lms
            else (path.poses[0].numpy(), path.tensions[0].numpy())
            for s in names
        }
        for k in range(1, n):
            for s in order:
                elapsed, (pose, tens, lk, it, ok) = timed(
                    functools.partial(solvers[s], k, *prev[s])
                )
                times[s][rep][k] = elapsed
                if rep == 0:
                    iters[s][k], conv[s][k], loss[s][k] = int(it), bool(ok), float(lk)
                    err[s][k] = float(_position_error(torch.as_tensor(pose), path.poses[k]))
                if bool(ok):
                    prev[s] = (pose, tens)

    per_wp = {
        s: [statistics.median(times[s][r][k] for r in range(repeats)) for k in range(1, n)]
        for s in names
    }
    ref = "scipy-lm" if "scipy-lm" in names else None
    rows = []
    for s in names:
        ratio = None
        if ref is not None:
            ratio = statistics.median(
                times[s][r][k] / times[ref][r][k] for r in range(repeats) for k in range(1, n)
            )
        rows.append(
            BenchRow(
                part="latency",
                case=f"spiral, {n - 1} waypoints, B=1",
                solver=s,
                device="cpu",
                dtype="float64",
                batch=1,
                n=n - 1,
                **latency_summary(per_wp[s]),
                iters_median=statistics.median(iters[s][1:]),
                iters_max=max(iters[s][1:]),
                ratio_vs_scipy_lm=ratio,
                converged_frac=sum(conv[s][1:]) / (n - 1),
                max_pos_err_m=max(err[s][1:]),
                max_loss=max(loss[s][1:]),
                note=f"median of {repeats} passes per waypoint"
                + (f"; first call {first_call[s]:.3g} s (untimed)" if s in first_call else "")
                + (
                    f"; baseline checked vs torch model: {gap:.1e}" if s.startswith("scipy") else ""
                ),
            )
        )

    first, lm = next(iter(lms.items()))
    track_times = []
    for _ in range(repeats):
        pr = lm.track(
            path.lengths, path.wrenches, init_pose=path.poses[0], init_tensions=path.tensions[0]
        )
        track_times.append(pr.time_s[1:].tolist())
    per_wp_track = [statistics.median(t[k] for t in track_times) for k in range(n - 1)]
    res = pr.result
    rows.append(
        BenchRow(
            part="latency",
            case=f"spiral, {n - 1} waypoints, B=1",
            solver=f"{first} (track loop)",
            device="cpu",
            dtype="float64",
            batch=1,
            n=n - 1,
            **latency_summary(per_wp_track),
            iters_median=float(res.iterations[1:].double().median()),
            iters_max=float(res.iterations[1:].max()),
            converged_frac=float(res.converged[1:].double().mean()),
            max_pos_err_m=float(_position_error(res.pose[1:], path.poses[1:]).max()),
            max_loss=float(res.loss[1:].max()),
            note="LevenbergMarquardt.track, its own PathResult.time_s",
        )
    )
    return rows


def random_feasible_problems(
    robot: CableRobot,
    num: int,
    generator: torch.Generator,
    half_extent_xy: Sequence[float] = (1.0, 0.8),
    z_range: Sequence[float] = (0.6, 1.8),
    max_angle_deg: float = 10.0,
    perturb_m: float = 0.03,
    perturb_deg: float = 3.0,
) -> tuple[GroundTruthPath, torch.Tensor, torch.Tensor]:
    """``num`` independent FK problems at random feasible poses, with perturbed initial guesses.

    Poses are uniform in a box about the frame centre (``±half_extent_xy`` [m], ``z_range``
    [m], angles ``±max_angle_deg``); the tensions are the least-squares tensions balancing
    gravity (eq. 4); a pose is kept when they lie within the robot's bounds. As in the paper's
    fixed-tension ground truth, the external wrench is what those tensions balance,
    ``w_e = W(s) t``, and the lengths are ``xi(s, t)``, so every problem has the exact solution
    ``(s, t)``. The initial pose is the true one plus uniform noise ``±perturb_m`` per coordinate
    and ``±perturb_deg`` per angle; the initial tensions are the least-squares tensions of the
    given wrench at that perturbed pose (what a user without better knowledge would pass).

    Returns:
        ``(problems, init_pose (num, 6), init_tensions (num, m))``, float64 on the CPU.
    """
    if num < 1:
        raise ValueError(f"num must be >= 1, got {num}")
    cpu = robot.to(device="cpu", dtype=torch.float64)
    cx, cy = frame_centre(cpu)
    lo = torch.tensor([cx - half_extent_xy[0], cy - half_extent_xy[1], z_range[0]])
    hi = torch.tensor([cx + half_extent_xy[0], cy + half_extent_xy[1], z_range[1]])
    amax = math.radians(max_angle_deg)
    t_min, t_max = cpu.tension_bounds
    kept_s, kept_t = [], []
    count, draws = 0, 0
    while count < num:
        draws += 1
        if draws > 50:
            raise ValueError(
                f"random_feasible_problems: fewer than {num} feasible poses in 50 draws;"
                " shrink the box or the angles"
            )
        batch = max(2 * (num - count), 64)
        u = torch.rand(batch, 6, generator=generator, dtype=torch.float64)
        pos = lo + (hi - lo) * u[:, :3]
        ang = (2.0 * u[:, 3:] - 1.0) * amax
        s = torch.cat([pos, ang], -1)
        t = least_squares_tensions(cpu, s)
        ok = ((t >= t_min) & (t <= t_max)).all(-1)
        kept_s.append(s[ok])
        kept_t.append(t[ok])
        count += int(ok.sum())
    s = torch.cat(kept_s)[:num]
    t = torch.cat(kept_t)[:num]
    w = cpu.dehomogenize((cpu.wrench_matrix(s) @ t[..., None])[..., 0])
    problems = GroundTruthPath(
        poses=s,
        tensions=t,
        lengths=cpu.unstrained_lengths(s, t),
        wrenches=w,
        in_bounds=torch.ones(num, dtype=torch.bool),
        mode="random_feasible",
    )
    noise = 2.0 * torch.rand(num, 6, generator=generator, dtype=torch.float64) - 1.0
    scale = torch.tensor([perturb_m] * 3 + [math.radians(perturb_deg)] * 3, dtype=torch.float64)
    init_pose = s + noise * scale
    init_tensions = least_squares_tensions(cpu, init_pose, w)
    return problems, init_pose, init_tensions


def _accuracy(robot, result, problems) -> dict:
    pose = result.pose.detach().to("cpu", torch.float64)
    conv = result.converged.detach().cpu()
    true = problems.poses
    pos = _position_error(pose, true)
    ang = _angle_error_deg(robot.to(device="cpu", dtype=torch.float64), pose, true)
    good = conv & torch.isfinite(pos)
    other = int((good & (pos > OTHER_SOLUTION_M)).sum())
    return {
        "converged_frac": float(conv.double().mean()),
        "max_pos_err_m": float(pos[good].max()) if bool(good.any()) else None,
        "max_orient_err_deg": float(ang[good].max()) if bool(good.any()) else None,
        "max_loss": float(result.loss.detach().cpu()[good].max()) if bool(good.any()) else None,
        "other_solutions": other,
    }


def batched_throughput(
    robot: CableRobot,
    lm,
    problems: GroundTruthPath,
    init_pose: torch.Tensor,
    init_tensions: torch.Tensor,
    batch_sizes: Sequence[int],
    repeats: int = 3,
    part: str = "batched",
    name: str = "lm",
) -> list[BenchRow]:
    """Part 2 (and 5): one batched ``lm.solve`` per batch size ``B``, best of ``repeats``.

    The first ``B`` problems are solved at once on ``robot``'s device and dtype (the LM must be
    built on that robot). Errors are measured in float64 against the ground truth over the
    instances flagged converged; those that converged more than 1 mm away (another equilibrium
    of the under-constrained robot) are counted in the note.

    Returns:
        One row per batch size.
    """
    rows = []
    dev, dt = robot.device, robot.dtype
    for b in batch_sizes:
        if b > len(problems):
            raise ValueError(f"batch size {b} exceeds the {len(problems)} problems generated")
        sub = problems[:b]
        args = (
            sub.lengths.to(dev, dt),
            sub.wrenches.to(dev, dt),
            init_pose[:b].to(dev, dt),
            init_tensions[:b].to(dev, dt),
        )

        def call(args=args):
            return lm.solve(args[0], args[1], init_pose=args[2], init_tensions=args[3])

        call()  # untimed first call (allocations, CUDA kernels)
        best, result = best_of(call, repeats, dev)
        note = f"best of {repeats}; torch threads {torch.get_num_threads()}"
        rows.append(_batched_row(robot, result, sub, part, name, best, note, str(dev), str(dt)))
    return rows


def _batched_row(robot, result, problems, part, solver, seconds, note, device, dtype) -> BenchRow:
    """One throughput row: ``B`` problems solved in ``seconds``, their accuracy beside it."""
    b = int(result.pose.shape[0])
    acc = _accuracy(robot, result, problems)
    if acc["other_solutions"]:
        note += f"; {acc['other_solutions']} converged to another equilibrium (> 1 mm)"
    return BenchRow(
        part=part,
        case=f"B={b}",
        solver=solver,
        device=device,
        dtype=dtype.replace("torch.", ""),
        batch=b,
        n=b,
        median_us=seconds * 1e6,
        iters_max=float(result.iterations.max()),
        solves_per_s=b / seconds,
        converged_frac=acc["converged_frac"],
        max_pos_err_m=acc["max_pos_err_m"],
        max_orient_err_deg=acc["max_orient_err_deg"],
        max_loss=acc["max_loss"],
        note=note,
    )


def scipy_throughput(
    robot: CableRobot,
    problems: GroundTruthPath,
    init_pose: torch.Tensor,
    init_tensions: torch.Tensor,
    batch_sizes: Sequence[int],
    tol: float,
    mu: float = 50.0,
    method: str = "lm",
) -> list[BenchRow]:
    """Part 2's baseline: ``B`` problems solved one after the other with scipy (one pass)."""
    baseline = NumpyResidual(robot, mu)
    rows = []
    for b in batch_sizes:
        if b > len(problems):
            raise ValueError(f"batch size {b} exceeds the {len(problems)} problems generated")
        poses, tens, losses, its, convs = [], [], [], [], []

        args = [
            (
                problems.lengths[i].numpy(),
                problems.wrenches[i].numpy(),
                init_pose[i].numpy(),
                init_tensions[i].numpy(),
            )
            for i in range(b)
        ]

        def loop(args=args):
            return [scipy_solve(baseline, *a, method, tol) for a in args]

        elapsed, sols = timed(loop)
        for sol in sols:
            y = torch.from_numpy(sol.y)
            poses.append(y[:6])
            tens.append(y[6:])
            losses.append(sol.loss)
            its.append(sol.iterations)
            convs.append(sol.converged)
        result = FKResult(
            pose=torch.stack(poses),
            tensions=torch.stack(tens),
            loss=torch.tensor(losses, dtype=torch.float64),
            iterations=torch.tensor(its),
            converged=torch.tensor(convs),
            status=torch.zeros(b, dtype=torch.int64),
        )
        note = "a Python loop of least_squares calls"
        rows.append(
            _batched_row(
                robot,
                result,
                problems[:b],
                "batched",
                f"scipy-{method}",
                elapsed,
                note,
                "cpu",
                "float64",
            )
        )
    return rows


def ufknn_tracking(
    make_tracker: Callable[[str, float, int | None], object],
    optimizers: Sequence[str],
    thresholds: Sequence[float],
    robot: CableRobot,
    path: GroundTruthPath,
    max_steps: Sequence[int | None] | None = None,
) -> list[BenchRow]:
    """Part 3: UFKNN along a path, for each optimizer and threshold.

    ``make_tracker(optimizer_name, threshold, max_steps)`` builds a fresh tracker (new network,
    same seed; ``max_steps=None`` keeps the tracker's own cap); its ``track`` follows the team's
    tracker protocol: waypoint 0 is the warm-up from the ground truth of waypoint 0, then one
    adaptation per waypoint. Statistics over ``k >= 1``.

    Args:
        max_steps: per threshold, the step cap per waypoint (``None``: the tracker's), so that
            a threshold first-order optimizers cannot reach does not run for minutes; the rows
            say how many waypoints reached the threshold.

    Returns:
        One row per (optimizer, threshold).
    """
    caps = [None] * len(thresholds) if max_steps is None else list(max_steps)
    if len(caps) != len(thresholds):
        raise ValueError(
            f"max_steps has {len(caps)} entries but there are {len(thresholds)} thresholds"
        )
    rows = []
    for opt in optimizers:
        for thr, cap in zip(thresholds, caps, strict=True):
            tracker = make_tracker(opt, float(thr), None if cap is None else int(cap))
            pr = tracker.track(
                path.lengths,
                path.wrenches,
                init_pose=path.poses[0],
                init_tensions=path.tensions[0],
            )
            res = pr.result
            steps = res.iterations[1:].double()
            pose = res.pose[1:].detach().to("cpu", torch.float64)
            pos = _position_error(pose, path.poses[1:])
            ang = _angle_error_deg(robot, pose, path.poses[1:])
            rows.append(
                BenchRow(
                    part="ufknn",
                    case=f"threshold={thr:g}",
                    solver=f"ufknn-{opt}",
                    device=str(robot.device),
                    dtype=str(robot.dtype).replace("torch.", ""),
                    batch=1,
                    n=len(path) - 1,
                    **latency_summary(pr.time_s[1:].tolist()),
                    iters_median=float(steps.median()),
                    iters_max=float(steps.max()),
                    converged_frac=float(res.converged[1:].double().mean()),
                    max_pos_err_m=float(pos.max()),
                    max_orient_err_deg=float(ang.max()),
                    max_loss=float(res.loss[1:].max()),
                    warmup_s=float(pr.warmup_time_s),
                    warmup_steps=int(pr.warmup_steps),
                    note="; ".join(
                        x
                        for x in (
                            "" if cap is None else f"step cap {cap} per waypoint",
                            "" if bool(res.converged[1:].all()) else "not all converged",
                        )
                        if x
                    ),
                )
            )
    return rows


def cuda_throughput(
    make_lm: Callable[[CableRobot], object],
    robot: CableRobot,
    problems: GroundTruthPath,
    init_pose: torch.Tensor,
    init_tensions: torch.Tensor,
    batch_sizes: Sequence[int],
    dtypes: Sequence[str] = ("float64", "float32"),
    repeats: int = 3,
) -> list[BenchRow]:
    """Part 5: part 2 on the GPU, per dtype; a single note row when CUDA is not available."""
    if not torch.cuda.is_available():
        return [
            BenchRow(
                part="cuda",
                case="skipped",
                device="cuda",
                note="CUDA not available on this machine (torch.cuda.is_available() is False)",
            )
        ]
    rows = []
    for dtype_name in dtypes:
        dt = getattr(torch, dtype_name)
        gpu_robot = robot.to(device="cuda", dtype=dt)
        rows += batched_throughput(
            gpu_robot,
            make_lm(gpu_robot),
            problems,
            init_pose,
            init_tensions,
            batch_sizes,
            repeats,
            part="cuda",
        )
    return rows


def system_rows(extra: dict[str, str] | None = None) -> list[BenchRow]:
    """Part 4: peak RSS of the process so far, machine and libraries, as ``system`` rows."""
    info = {"peak_rss_mib": f"{peak_rss_mib():.0f}", **machine_info(), **(extra or {})}
    return [BenchRow(part="system", case=k, note=v) for k, v in info.items()]
