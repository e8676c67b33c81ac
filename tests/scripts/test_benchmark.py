"""The benchmark harness: the scipy baseline solves the model's problem, the tables, a tiny run."""

from __future__ import annotations

import csv
import math
import os
import subprocess
import sys

import pytest
import torch
from conftest import ROOT, compose_config, load_robot
from hydra.utils import instantiate
from omegaconf import OmegaConf

from cdpr_fk import CableRobot, ElasticCable, FKObjective, LevenbergMarquardt, RigidCable

# The benchmark harness (and its numpy/scipy baseline) lives beside scripts/benchmark.py, outside
# the package: no solver can import it.
sys.path.insert(0, str(ROOT / "scripts"))
from cdpr_bench import COLUMNS, BenchRow, run_benchmark, to_markdown, write_report
from cdpr_bench.scipy_baseline import (
    NumpyResidual,
    _rotation_and_derivatives,
    check_against_model,
    scipy_solve,
)
from cdpr_bench.suites import BASELINE_AGREEMENT, LMVariant, random_feasible_problems
from cdpr_bench.timing import latency_summary, torch_threads

from cdpr_fk.data import fixed_tension_ground_truth, frame_centre, spiral
from cdpr_fk.model.rotation import rotation_matrix

TINY = [
    "path.num_waypoints=4",
    "latency.repeats=1",
    "batched.batch_sizes=[1,8]",
    "batched.repeats=1",
    "batched.scipy_batch_sizes=[2]",
    "batched.large_batch_sizes=[100]",
    "batched.workspace_sizes=[64]",
    "bench_ufknn.optimizers=[adam]",
    "bench_ufknn.thresholds=[0.0015]",
    "bench_ufknn.max_steps=[null]",
    "cuda.batch_sizes=[8]",
    "cuda.repeats=1",
    "real_robot.samples=5",
    "real_robot.calibration_samples=20",
    "~lm_variants.lm_compiled",  # skips the one-time compilation
    "sag.robots=[skycam4]",
    "sag.num_waypoints=3",
    "sag.repeats=1",
    "sag.batch_sizes=[2]",
    "sag.batch_repeats=1",
    "sag.scipy_batch=2",
]


def _perturbed_path(robot, gen, n=6):
    gt = fixed_tension_ground_truth(robot, spiral(n, centre=frame_centre(robot)))
    s = gt.poses + 0.02 * torch.randn(gt.poses.shape, generator=gen, dtype=torch.float64)
    t = gt.tensions + torch.randn(gt.tensions.shape, generator=gen, dtype=torch.float64)
    return gt, s, t


@pytest.mark.parametrize("name", ["craft4", "craft8_measured"])
def test_baseline_matches_torch_model(name, gen):
    robot = load_robot(name)
    gt, s, t = _perturbed_path(robot, gen)
    assert check_against_model(robot, s, t, gt.lengths, gt.wrenches) <= BASELINE_AGREEMENT


@pytest.mark.parametrize(
    "cable",
    [RigidCable(), ElasticCable(45e9, [0.7e-3, 0.8e-3, 0.6e-3, 0.7e-3], [1.0, 2.0, 0.5, 0.0])],
)
def test_baseline_matches_torch_model_other_cables(craft4, cable, gen):
    robot = CableRobot(
        craft4.exit_points, craft4.anchor_points, craft4.mass, cable, com=[0.01, -0.02, 0.03]
    )
    gt, s, t = _perturbed_path(robot, gen)
    assert check_against_model(robot, s, t, gt.lengths, gt.wrenches, mu=7.0) <= BASELINE_AGREEMENT


def test_baseline_rotation_convention(craft4):
    # R = Rz(psi) Ry(theta) Rx(phi); the swapped product Rx Ry Rz must not be what we produce.
    ang = torch.tensor([0.3, -0.2, 0.4], dtype=torch.float64)
    r_np = torch.from_numpy(_rotation_and_derivatives(ang.numpy())[0])
    torch.testing.assert_close(r_np, rotation_matrix(ang), atol=1e-15, rtol=0)
    elem = [rotation_matrix(ang * torch.eye(3, dtype=torch.float64)[i]) for i in range(3)]
    swapped = elem[0] @ elem[1] @ elem[2]
    assert float((r_np - swapped).abs().max()) > 1e-2


def test_baseline_rejects_bad_shapes(craft4):
    f = NumpyResidual(craft4)
    with pytest.raises(ValueError, match="lengths must have 4 values"):
        f.problem([1.0, 2.0], [0.0] * 6)
    with pytest.raises(ValueError, match="wrench must have 6 values"):
        f.problem([1.0] * 4, [0.0] * 3)


@pytest.mark.parametrize("method", ["lm", "trf"])
def test_scipy_solve_recovers_the_ground_truth(craft4, method):
    gt = fixed_tension_ground_truth(craft4, spiral(20))
    model = NumpyResidual(craft4)
    sol = scipy_solve(
        model, gt.lengths[5], gt.wrenches[5], gt.poses[4], gt.tensions[4], method, 1e-10
    )
    assert sol.converged
    assert abs(sol.y[:6] - gt.poses[5].numpy()).max() < 1e-9
    assert abs(sol.y[6:] - gt.tensions[5].numpy()).max() < 1e-6
    assert sol.iterations >= 1 and sol.time_s > 0


def test_random_feasible_problems_are_exact_and_in_bounds(craft4, gen):
    probs, s0, t0 = random_feasible_problems(craft4, 50, gen, perturb_m=0.03, perturb_deg=3.0)
    assert probs.poses.shape == (50, 6) and s0.shape == (50, 6) and t0.shape == (50, 4)
    lo, hi = craft4.tension_bounds
    assert bool(((probs.tensions >= lo) & (probs.tensions <= hi)).all())
    loss = FKObjective(craft4).loss(probs.poses, probs.tensions, probs.lengths, probs.wrenches)
    assert float(loss.max()) < 1e-24
    d = (s0 - probs.poses).abs()
    assert float(d[:, :3].max()) <= 0.03 and float(d[:, 3:].max()) <= math.radians(3.0) + 1e-15
    assert float(d[:, :3].max()) > 0.0


def test_real_robot_part_times_multisensor_fk_and_calibration(tmp_path):
    from cdpr_bench.suites import pulley_robot, real_robot

    robot = pulley_robot("irma4u")
    rows = real_robot(robot, samples=6, calibration_samples=30, seed=1, out_dir=tmp_path)
    assert [r.solver for r in rows] == ["lm", "lm", "lm", "calibrate"]
    assert [r.case.split(", ", 1)[1] for r in rows[:3]] == [
        "every sensor",
        "lengths alone",
        "every sensor, motion=moving",
    ]
    assert all(r.converged_frac == 1.0 for r in rows)
    assert rows[1].max_pos_err_m <= 1e-9  # exact lengths alone: the truth
    assert rows[0].max_pos_err_m <= 2e-3  # noisy sensors: within millimetres
    assert rows[2].max_pos_err_m <= 2e-3  # the moving mode on a path at rest: the sensors
    assert rows[3].batch == 30 and rows[3].median_us > 0
    assert "length offsets recovered to" in rows[3].note


def test_table_files_and_markdown(tmp_path):
    lat = dict(part="latency", case="c", solver="lm", batch=1, n=3)
    rows = [
        BenchRow(**lat, median_us=12.0, condition="quiet"),
        BenchRow(**lat, median_us=18.0, condition="load", vs_quiet=1.5),
        BenchRow(part="batched", case="B=8", solver="lm", batch=8, solves_per_s=1e5),
        BenchRow(part="cuda", case="skipped", note="CUDA not available"),
        BenchRow(part="system", case="cpu", note="a | b"),
    ]
    csv_path, md_path = write_report(rows, tmp_path)
    with csv_path.open() as fh:
        got = list(csv.DictReader(fh))
    assert list(got[0]) == COLUMNS and len(got) == 5
    assert COLUMNS[-2:] == ["condition", "vs_quiet"]  # the columns before them as they were
    assert got[0]["median_us"] == "12.0" and got[0]["p90_us"] == ""
    assert got[1]["condition"] == "load" and got[1]["vs_quiet"] == "1.5"
    md = md_path.read_text()
    assert md == to_markdown(rows)
    assert "| lm | quiet | 3 | 12 | – |" in md and "| lm | load | 3 | 18 | 1.50 |" in md
    assert "1e+05" in md and "- **cpu**: a | b" in md


@pytest.mark.parametrize("overrides", [[], ["experiment=paper"]])
def test_default_config_composes_and_instantiates(overrides):
    cfg = compose_config(*overrides, config_name="benchmark")
    for key in ("latency", "problems", "batched", "bench_ufknn", "cuda", "lm_variants"):
        OmegaConf.to_container(cfg[key], resolve=True)
    assert list(cfg.cuda.batch_sizes) == [1, 10, 100, 1000, 10000]
    assert cfg.load is False and list(cfg.load_parts) == ["latency", "batched"]
    assert cfg.thread_policy == "auto" and cfg.b1_threads is None  # the solvers choose
    assert cfg.scipy_tol == cfg.lm.tol
    robot = instantiate(cfg.robot)
    for variant in cfg.lm_variants.values():
        assert set(variant) <= {"flags", "overrides", "fused"}
        instantiate(
            cfg.lm,
            objective=instantiate(cfg.objective, robot=robot),
            **variant.get("overrides", {}),
        )
    for opt in cfg.bench_ufknn.optimizers:
        sub = compose_config(*overrides, f"ufknn/optimizer={opt}", config_name="benchmark")
        instantiate(sub.ufknn, objective=instantiate(sub.objective, robot=robot))
    assert len(cfg.bench_ufknn.max_steps) == len(cfg.bench_ufknn.thresholds)


def test_run_benchmark_rejects_bad_arguments(craft4):
    path = fixed_tension_ground_truth(craft4, spiral(3))
    with pytest.raises(ValueError, match="unknown"):
        run_benchmark(craft4, path, lambda r: None, tol=1e-10, parts=["latency", "speed"])
    with pytest.raises(ValueError, match="lm_variant 'nope'"):
        run_benchmark(
            craft4,
            path,
            lambda r: None,
            tol=1e-10,
            parts=["batched"],
            batched={"lm_variant": "nope"},
        )


def test_run_benchmark_rejects_old_style_lm_variants(craft4):
    path = fixed_tension_ground_truth(craft4, spiral(3))
    with pytest.raises(ValueError, match=r"lm_variants.lm_compiled: unknown keys \['compile'\]"):
        old = {"lm_compiled": {"compile": True}}
        run_benchmark(craft4, path, lambda r: None, tol=1e-10, parts=["latency"], lm_variants=old)


def test_lm_variant_flags_the_answers_only_when_asked(craft4):
    gt = fixed_tension_ground_truth(craft4, spiral(4))
    args = (gt.lengths[1:], gt.wrenches[1:], gt.poses[:-1], gt.tensions[:-1])
    plain = LMVariant(LevenbergMarquardt(craft4)).solve(*args)
    flagged = LMVariant(LevenbergMarquardt(craft4), flags=True).solve(*args)
    assert plain.stable is None and plain.slack is None
    assert flagged.stable.shape == (3,) and bool(flagged.converged.all())
    torch.testing.assert_close(flagged.pose, plain.pose, atol=0, rtol=0)


def test_timing_helpers():
    before = torch.get_num_threads()
    with torch_threads(1) as n:
        assert n == 1 == torch.get_num_threads()
    assert torch.get_num_threads() == before
    summary = latency_summary([1e-3, 2e-3, 3e-3, 4e-3, 5e-3])
    assert summary["median_us"] == pytest.approx(3000.0)
    assert summary["p90_us"] == pytest.approx(4600.0)
    assert summary["max_us"] == pytest.approx(5000.0)


@pytest.mark.slow
def test_benchmark_script_tiny_run(tmp_path):
    out = tmp_path / "run"
    # one script run covers the tiny benchmark and its load option (latency and batched parts
    # repeated beside one busy process)
    args = [f"hydra.run.dir={out}", *TINY, "load=true"]
    cmd = [sys.executable, str(ROOT / "scripts" / "benchmark.py"), *args]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "benchmark.csv").is_file() and (out / "benchmark.md").is_file()
    with (out / "benchmark.csv").open() as fh:
        all_rows = list(csv.DictReader(fh))
    assert list(all_rows[0]) == COLUMNS
    _check_load_rows(all_rows, out)
    rows = [r for r in all_rows if r["condition"] != "load"]
    by_part = {}
    for r in rows:
        by_part.setdefault(r["part"], []).append(r)
    lat = {r["solver"]: r for r in by_part["latency"]}
    assert {"lm", "lm+flags", "scipy-lm", "scipy-trf", "lm (track loop)"} <= set(lat)
    assert float(lat["scipy-lm"]["ratio_vs_scipy_lm"]) == 1.0
    for s in ("lm", "lm+flags", "scipy-lm", "scipy-trf"):
        assert int(lat[s]["n"]) == 3
        assert float(lat[s]["converged_frac"]) == 1.0
        assert float(lat[s]["max_pos_err_m"]) < 1e-8
        assert float(lat[s]["median_us"]) > 0
    flags = [r for r in by_part["batched"] if r["solver"] == "physical_flags"]
    batched = {(r["solver"], int(r["batch"])) for r in by_part["batched"] if r not in flags}
    assert batched == {
        ("lm", 1),
        ("lm", 8),
        ("lm", 100),
        ("scipy-lm", 2),
        ("igsp", 64),
        ("igsp_eager", 64),
    }
    for r in by_part["batched"]:
        assert float(r["solves_per_s"]) > 0
        assert r in flags or 0.0 <= float(r["converged_frac"]) <= 1.0
    (igsp,) = [r for r in by_part["batched"] if r["solver"] == "igsp"]
    assert "eager: fewer than 256 points" in igsp["note"]  # below the fused Newton's batch
    (flag,) = flags  # the flags of the IGSP's converged points
    assert int(flag["batch"]) == round(64 * float(igsp["converged_frac"])) > 0
    assert "stable" in flag["note"]
    (uf,) = by_part["ufknn"]
    assert uf["solver"] == "ufknn-adam" and uf["case"] == "threshold=0.0015"
    assert float(uf["warmup_s"]) > 0 and int(uf["warmup_steps"]) >= 0
    if torch.cuda.is_available():
        assert {r["dtype"] for r in by_part["cuda"]} == {"float64", "float32"}
    else:
        assert [r["case"] for r in by_part["cuda"]] == ["skipped"]
    on_disk, none = by_part["first_call"]  # a fresh process with and without its kernel
    assert "kernel on disk" in on_disk["case"] and "no kernel on disk" in none["case"]
    assert float(on_disk["converged_frac"]) == float(none["converged_frac"]) == 1.0
    assert "kernel none (eager loop)" in none["note"] and "background builds" not in none["note"]
    system = {r["case"]: r["note"] for r in by_part["system"]}
    for key in ("peak_rss_mib", "cpu", "logical_cores", "torch_threads", "torch", "scipy"):
        assert system[key]
    assert float(system["peak_rss_mib"]) > 0
    md = (out / "benchmark.md").read_text()
    assert "## 1. Per-waypoint latency" in md and "scipy-trf" in md
    assert "## 1. Per-waypoint latency" in proc.stdout


def _check_load_rows(rows, out):
    """The load option: every timed row has its quiet and load twins; the busy processes are gone."""
    timed = [r for r in rows if r["part"] in ("latency", "batched")]
    assert [r["condition"] for r in timed] == ["quiet", "load"] * (len(timed) // 2)
    assert all(float(r["vs_quiet"]) > 0 for r in timed if r["condition"] == "load")
    system = {r["case"]: r["note"] for r in rows if r["part"] == "system"}
    for part in ("latency", "batched"):
        assert "stopped" in system[f"load_process_{part}"]
        pid = int(system[f"load_process_{part}"].split("pid ")[1].split(",")[0])
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # gone (and reaped by the benchmark)
    assert "| lm | load | 1 |" in (out / "benchmark.md").read_text()
