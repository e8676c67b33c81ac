"""Small LM latency / throughput benchmark (the full comparison is scripts/benchmark.py).

Writes ``outputs/bench_lm/latency.csv`` (B = 1 along the craft4 50-waypoint spiral: the
project's LM, eager and optionally compiled, and scipy ``least_squares(method="lm")`` with an
analytic numpy Jacobian, in the same process) and ``outputs/bench_lm/throughput.csv`` (batched
solves per second). Timings on a shared machine are noisy: each figure is a median (latency) or
best (throughput) over repeats, and the load average is written beside it.

    .venv/bin/python scripts/bench_lm.py                  # eager only, ~1 min
    .venv/bin/python scripts/bench_lm.py --compile        # adds torch.compile (+ compile time)
    .venv/bin/python scripts/bench_lm.py --compile --threads 1 2
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import time
from pathlib import Path

import torch
from cdpr_bench.scipy_baseline import NumpyResidual, scipy_solve
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from cdpr_fk import LevenbergMarquardt
from cdpr_fk.data import fixed_tension_ground_truth, spiral

ROOT = Path(__file__).resolve().parents[1]


def load_robot(name: str):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="track", overrides=[f"robot={name}"])
    return instantiate(cfg.robot)


def lm_latency(lm, gt, repeats):
    """Per-waypoint median over ``repeats`` passes of track(); stats over waypoints k >= 1."""
    times, iters = [], None
    for _ in range(repeats):
        path = lm.track(gt.lengths, gt.wrenches, gt.poses[0], gt.tensions[0])
        times.append(path.time_s)
        iters = path.result.iterations
        err = float((path.result.pose - gt.poses).abs().max())
    per_wp = torch.stack(times).median(0).values[1:]
    return per_wp, float(iters[1:].double().mean()), err


def scipy_latency(model, gt, repeats, tol):
    per_wp, iters, err = [], [], 0.0
    for k in range(1, len(gt)):
        ts = []
        for _ in range(repeats):
            sol = scipy_solve(
                model, gt.lengths[k], gt.wrenches[k], gt.poses[k - 1], gt.tensions[k - 1], "lm", tol
            )
            ts.append(sol.time_s)
        per_wp.append(statistics.median(ts))
        iters.append(sol.iterations)
        err = max(err, float(abs(sol.y[:6] - gt.poses[k].numpy()).max()))
    return torch.tensor(per_wp), statistics.mean(iters), err


def row(name, per_wp, iters, err):
    us = per_wp * 1e6
    return {
        "solver": name,
        "median_us": round(float(us.median()), 1),
        "p90_us": round(float(torch.quantile(us, 0.9)), 1),
        "mean_iterations": round(iters, 2),
        "max_pose_error": f"{err:.2e}",
        "torch_threads": torch.get_num_threads(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--compile", action="store_true", help="also time compile=True")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 100, 1000, 10000])
    parser.add_argument(
        "--threads",
        type=int,
        nargs="+",
        default=None,
        help="torch threads for the batched part (default: torch's default)",
    )
    parser.add_argument("--out", default=str(ROOT / "outputs" / "bench_lm"))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    robot = load_robot("craft4")
    gt = fixed_tension_ground_truth(robot, spiral())
    default_threads = torch.get_num_threads()

    # ---- B = 1 latency, one thread (intra-op threads only add barrier cost at B = 1)
    torch.set_num_threads(1)
    rows = []
    lm = LevenbergMarquardt(robot, flags=False)
    lm.track(gt.lengths[:3], gt.wrenches[:3], gt.poses[0], gt.tensions[0])  # warm-up
    rows.append(row("lm_eager", *lm_latency(lm, gt, args.repeats)))
    model = NumpyResidual(robot)
    rows.append(row("scipy_lm", *scipy_latency(model, gt, args.repeats, 1e-10)))
    compiled = None
    if args.compile:
        compiled = LevenbergMarquardt(robot, flags=False, compile=True)
        start = time.perf_counter()
        compiled.track(gt.lengths[:3], gt.wrenches[:3], gt.poses[0], gt.tensions[0])
        compile_s = time.perf_counter() - start
        r = row("lm_compiled", *lm_latency(compiled, gt, args.repeats))
        r["compile_s"] = round(compile_s, 1)
        rows.append(r)
    with open(out / "latency.csv", "w", newline="") as f:
        fields = list(dict.fromkeys(k for r in rows for k in r))
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)

    # ---- batched throughput: spiral waypoint k from waypoint k - 1
    trows = []
    gen = torch.Generator().manual_seed(0)
    solvers = [("lm_eager", lm)] + ([("lm_compiled", compiled)] if compiled else [])
    problems = []
    for batch in args.batch_sizes:
        k = torch.randint(1, len(gt), (batch,), generator=gen)
        problems.append(
            (batch, k, (gt.lengths[k], gt.wrenches[k], gt.poses[k - 1], gt.tensions[k - 1]))
        )
    for threads in args.threads or [default_threads]:
        torch.set_num_threads(threads)
        for batch, k, inputs in problems:
            for name, solver in solvers:
                solver.solve(*inputs)  # warm-up (and, compiled, a possible recompile)
                best, res = float("inf"), None
                for _ in range(3):
                    start = time.perf_counter()
                    res = solver.solve(*inputs)
                    best = min(best, time.perf_counter() - start)
                trows.append(
                    {
                        "solver": name,
                        "batch": batch,
                        "best_s": f"{best:.4g}",
                        "solves_per_s": round(batch / best),
                        "us_per_solve": round(best / batch * 1e6, 1),
                        "max_iterations": int(res.iterations.max()),
                        "all_converged": bool(res.converged.all()),
                        "max_pose_error": f"{float((res.pose - gt.poses[k]).abs().max()):.2e}",
                        "torch_threads": torch.get_num_threads(),
                        "load_avg_1min": round(os.getloadavg()[0], 2),
                    }
                )
    with open(out / "throughput.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(trows[0]))
        w.writeheader()
        w.writerows(trows)
    for name in ("latency.csv", "throughput.csv"):
        print((out / name).read_text())


if __name__ == "__main__":
    main()
