"""Benchmark UFKNN on the paper's tracking experiment: steps, time and accuracy per optimizer.

    python scripts/bench_ufknn.py                       # all optimizers, thresholds 0.0015 and 1e-12
    python scripts/bench_ufknn.py --optimizers sgd gauss_newton --thresholds 0.0015 3e-4
    python scripts/bench_ufknn.py --literal            # also the literal eq. 18 network (normalize=False)

craft4 with r = 0.396 m (Table 1), the fixed-tension spiral of §6 (50 waypoints), warm-up on the
true first pose. Optimizers come from conf/ufknn/optimizer/*.yaml (the same configs as
``ufknn/optimizer=NAME``). Writes outputs/bench_ufknn/ufknn.csv (one row per run) and
outputs/bench_ufknn/ufknn_waypoints.csv (one row per waypoint; ``--name`` renames both) and logs
a table. Per-waypoint
statistics are over waypoints k >= 1 (waypoint 0 is the warm-up).
"""

from __future__ import annotations

import argparse
import csv
import logging
import platform
import statistics
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from cdpr_fk.analysis.metrics import waypoint_metrics
from cdpr_fk.data import fixed_tension_ground_truth, spiral

ROOT = Path(__file__).resolve().parents[1]
log = logging.getLogger("bench_ufknn")


def _config(optimizer: str, overrides: list[str]):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(
            config_name="track",
            overrides=[
                "robot=craft4",
                "robot.characteristic_length=0.396",
                f"ufknn/optimizer={optimizer}",
                "ufknn.progress=false",
                *overrides,
            ],
        )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--optimizers", nargs="+", default=["sgd", "adam", "lbfgs", "gauss_newton"])
    p.add_argument("--thresholds", nargs="+", type=float, default=[0.0015, 1e-12])
    p.add_argument(
        "--max-steps",
        nargs="+",
        type=int,
        default=[5000, 200],
        help="step cap per waypoint, one per threshold (SGD stalls far above 1e-12)",
    )
    p.add_argument("--waypoints", type=int, default=50)
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (default 1)")
    p.add_argument("--literal", action="store_true", help="also run normalize=False")
    p.add_argument("--out", type=Path, default=ROOT / "outputs" / "bench_ufknn")
    p.add_argument("--name", default="ufknn", help="writes OUT/NAME.csv and OUT/NAME_waypoints.csv")
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("cdpr_fk").setLevel(logging.ERROR)  # capped waypoints warn; the CSV says
    if len(args.max_steps) != len(args.thresholds):
        p.error("--max-steps needs one value per --thresholds value")
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)

    rows, wrows = [], []
    for opt in args.optimizers:
        for thr, cap in zip(args.thresholds, args.max_steps, strict=True):
            for normalize in [True, False] if args.literal else [True]:
                cfg = _config(
                    opt,
                    [
                        f"ufknn.threshold={thr}",
                        f"ufknn.max_steps={cap}",
                        f"ufknn.normalize={normalize}",
                    ],
                )
                robot = instantiate(cfg.robot)
                gt = fixed_tension_ground_truth(robot, spiral(args.waypoints))
                tracker = instantiate(cfg.ufknn, robot=robot)
                res = tracker.track(gt.lengths, gt.wrenches, gt.poses[0], gt.tensions[0])
                r = res.result
                met = waypoint_metrics(
                    robot, r.pose, r.tensions, gt.lengths, gt.wrenches, gt.poses, gt.tensions
                )
                steps = r.iterations[1:].tolist()
                times = (res.time_s[1:] * 1e3).tolist()
                row = dict(
                    optimizer=opt,
                    normalize=normalize,
                    threshold=thr,
                    max_steps=cap,
                    lr=cfg.ufknn.optimizer.get("lr", ""),
                    hidden=cfg.ufknn.hidden,
                    waypoints=len(gt),
                    converged=int(r.converged.sum()),
                    warmup_s=res.warmup_time_s,
                    warmup_steps=res.warmup_steps,
                    median_steps=statistics.median(steps),
                    mean_steps=statistics.mean(steps),
                    max_steps_used=max(steps),
                    median_ms=statistics.median(times),
                    mean_ms=statistics.mean(times),
                    max_ms=max(times),
                    ms_per_step=sum(times) / max(sum(steps), 1),
                    mean_position_error_mm=float(met["position_error_m"].mean()) * 1e3,
                    max_position_error_mm=float(met["position_error_m"].max()) * 1e3,
                    max_length_error_mm=float(met["length_error_max_m"].max()) * 1e3,
                    max_tension_error_n=float(met["tension_error_max_n"].max()),
                    mean_orientation_error_deg=float(met["orientation_error_deg"].mean()),
                    max_loss=float(r.loss.max()),
                    threads=args.threads,
                    torch=torch.__version__,
                    cpu=platform.processor() or platform.machine(),
                )
                rows.append(row)
                for k in range(len(gt)):
                    wrows.append(
                        dict(
                            optimizer=opt,
                            normalize=normalize,
                            threshold=thr,
                            k=k,
                            steps=int(r.iterations[k]),
                            time_ms=float(res.time_s[k]) * 1e3,
                            loss=float(r.loss[k]),
                            converged=bool(r.converged[k]),
                            position_error_mm=float(met["position_error_m"][k]) * 1e3,
                            length_error_max_mm=float(met["length_error_max_m"][k]) * 1e3,
                        )
                    )
                log.info(
                    "%-12s norm=%-5s thr=%-8.2g conv %2d/%d  warm-up %.3f s  steps med %6.1f  "
                    "med %8.2f ms/wp  %.3f ms/step  pos mean %.3g mm max %.3g mm  len max %.3g mm",
                    opt,
                    normalize,
                    thr,
                    row["converged"],
                    len(gt),
                    row["warmup_s"],
                    row["median_steps"],
                    row["median_ms"],
                    row["ms_per_step"],
                    row["mean_position_error_mm"],
                    row["max_position_error_mm"],
                    row["max_length_error_mm"],
                )
                _write(args.out / f"{args.name}.csv", rows)
                _write(args.out / f"{args.name}_waypoints.csv", wrows)
    log.info("wrote %s/%s.csv and %s_waypoints.csv", args.out, args.name, args.name)


def _write(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
