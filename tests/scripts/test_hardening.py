"""Never lose a run, never a silent wrong answer: interruptions, collisions, glitch rows, statuses,
a damaged or misplaced kernel cache."""

from __future__ import annotations

import gzip
import hashlib
import importlib.util
import io
import json
import logging
import math
import os
import signal
import subprocess
import sys
import time
import types
import zipfile
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest
import torch
from conftest import ROOT, compose_config, load_robot

from cdpr_fk import ElasticCable, LevenbergMarquardt, PathTracker, RigidCable, Status
from cdpr_fk.analysis import MISFIT_CHI2, flag_result, trustworthy
from cdpr_fk.cli import check_config_files, check_overrides, checked_robot, configure_torch
from cdpr_fk.core import Callback, WaypointRecord
from cdpr_fk.data import (
    DatasetError,
    PathData,
    fixed_tension_ground_truth,
    load_recording,
    simulate_recording,
    spiral,
)
from cdpr_fk.experiment import run_tracking
from cdpr_fk.loops import TensorBoardLogger
from cdpr_fk.model import geometrically_unreachable
from cdpr_fk.solvers import StoppingRule, UFKNNSolver, kernels

D = torch.float64


@pytest.fixture(scope="module")
def gt(craft4_paper):
    return fixed_tension_ground_truth(craft4_paper, spiral(6))


class Interrupt(Callback):
    """Raises ``exc`` (or sends ``sig`` to this process) when ``solver`` finishes waypoint ``k``."""

    def __init__(self, solver, k, exc=None, sig=None):
        self.solver, self.k, self.sig = solver, k, sig
        self.exc = KeyboardInterrupt() if exc is None else exc

    def on_waypoint_end(self, loop, record):
        if record.solver == self.solver and record.index == self.k:
            if self.sig is not None:
                os.kill(os.getpid(), self.sig)
            raise self.exc


def _solvers(robot):
    return {"lm": LevenbergMarquardt(robot), "ufknn": UFKNNSolver(robot, hidden=16, max_steps=20)}


@pytest.mark.parametrize(
    "stop",
    [dict(exc=KeyboardInterrupt()), dict(sig=signal.SIGTERM)],
    ids=["ctrl-c", "sigterm"],
)
def test_an_interrupted_run_leaves_every_finished_row(craft4_paper, gt, tmp_path, stop):
    with pytest.raises(KeyboardInterrupt):
        run_tracking(
            craft4_paper, gt, _solvers(craft4_paper), tmp_path, [Interrupt("ufknn", 2, **stop)]
        )
    w = pd.read_csv(tmp_path / "waypoints.csv")
    assert w["solver"].tolist() == ["lm"] * 6 + ["ufknn"] * 3  # ufknn's waypoints 0..2 finished
    assert w.loc[w.solver == "lm", "position_error_m"].max() < 1e-9
    summary = pd.read_csv(tmp_path / "summary.csv", index_col="solver")
    assert summary["partial"].all() and summary.loc["ufknn", "num_waypoints"] == 3
    text = (tmp_path / "summary.txt").read_text()
    assert text.startswith("PARTIAL RUN (KeyboardInterrupt") and "ufknn 3/6" in text
    rows = pd.read_csv(tmp_path / "waypoints.partial.csv")  # written as they were solved
    assert len(rows) == 9 and {"slack", "stable"} <= set(w.columns)


def test_a_crash_in_a_later_solver_keeps_the_earlier_ones(craft4_paper, gt, tmp_path):
    crash = Interrupt("ufknn", 0, exc=RuntimeError("boom"))
    with pytest.raises(RuntimeError, match="boom"):
        run_tracking(craft4_paper, gt, _solvers(craft4_paper), tmp_path, [crash])
    w = pd.read_csv(tmp_path / "waypoints.csv")
    assert w["solver"].tolist() == ["lm"] * 6 + ["ufknn"]
    assert "PARTIAL RUN (RuntimeError: boom)" in (tmp_path / "summary.txt").read_text()


def test_a_finished_run_is_never_overwritten(craft4_paper, gt, tmp_path):
    lm = {"lm": LevenbergMarquardt(craft4_paper)}
    run_tracking(craft4_paper, gt, lm, tmp_path, figures=False)
    assert not (tmp_path / "waypoints.partial.csv").exists()  # a complete run leaves no partial
    with pytest.raises(ValueError, match=rf"run directory {tmp_path} already holds a tracking run"):
        run_tracking(craft4_paper, gt, lm, tmp_path, figures=False)
    blocked = tmp_path / "file"
    blocked.write_text("")
    with pytest.raises(ValueError, match=rf"run directory {blocked / 'run'} cannot be created"):
        run_tracking(craft4_paper, gt, lm, blocked / "run", figures=False)


@pytest.mark.slow
def test_two_runs_started_in_the_same_second_get_their_own_directories(tmp_path):
    args = ["solvers=[lm]", "path.num_waypoints=3", "figures=false", "tensorboard=false"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, str(ROOT / "scripts" / "track.py"), *args]
    procs = [subprocess.Popen(cmd, cwd=tmp_path, env=env, stderr=subprocess.PIPE) for _ in "ab"]
    assert [p.wait(timeout=240) for p in procs] == [0, 0], [p.stderr.read()[-800:] for p in procs]
    runs = sorted((tmp_path / "outputs" / "track").iterdir())
    assert len(runs) == 2 and all((r / "waypoints.csv").is_file() for r in runs)
    assert all(len(pd.read_csv(r / "waypoints.csv")) == 3 for r in runs)


@pytest.mark.parametrize("glitch", [1000.0, 1e-30], ids=["in-mm", "1e-30-m"])
def test_one_glitch_row_costs_one_row(tmp_path, glitch):
    """One bad encoder reading in a simulated recording: its answer is not physical (or does not
    converge), the loop does not warm-start from it, and every other row is recovered."""
    robot = load_robot("craft4_measured")
    sim = simulate_recording(robot, tmp_path / "r.csv", num_poses=8, ground_truth="pose", seed=2)
    data = load_recording(sim.path, robot)
    lengths = data.lengths.clone()
    lengths[3, 1] = lengths[3, 1] * glitch if glitch > 1 else glitch
    trust = trustworthy(robot, lengths, None)
    tracker = PathTracker(LevenbergMarquardt(robot), trust=trust)
    path = tracker.track(lengths, None, data.init_pose, data.init_tensions)
    res = flag_result(robot, path.result, lengths)
    err = torch.linalg.vector_norm(res.pose[:, :3] - sim.poses[:, :3], dim=-1)
    others = [k for k in range(8) if k != 3]
    assert float(err[others].max()) <= 1e-3  # ≤ 1 mm everywhere but the glitch
    assert 3 in path.extra["retried"]
    bad = res[3]
    assert not bool(bad.converged) or bool(bad.over_tension | bad.slack | ~bad.stable)


def test_a_stationary_point_that_does_not_fit_is_a_local_minimum(craft4_paper, gt):
    lm = LevenbergMarquardt(craft4_paper, stopping=StoppingRule(gradient_tol=1e6))
    res = lm.solve(gt.lengths[2], gt.wrenches[2], gt.poses[0])  # stops at once, far from the fit
    assert int(res.status) == Status.LOCAL_MINIMUM and not bool(res.converged)
    assert float(res.loss) > lm.stopping.unreachable_loss


# ---------------------------------------------------------------------------- interrupts and reports
class _SignallingWriter:
    """A TensorBoard writer stand-in that receives Ctrl-C in the middle of every write."""

    def __init__(self):
        self.finished = []

    def add_scalar(self, tag, value, step):
        os.kill(os.getpid(), signal.SIGINT)  # delivered at once to the main thread's handler
        self.finished.append((tag, step))

    flush = close = lambda self: None


def test_ctrl_c_inside_a_tensorboard_write_waits_for_the_write_then_interrupts(tmp_path):
    """An interrupt landing inside the writer's queue hand-over stalled the close for up to its
    two-minute flush period; it is held until the write is done, then raised."""
    logger = TensorBoardLogger(tmp_path / "tb")
    logger.writer.close()
    logger.writer = _SignallingWriter()
    # Python's own Ctrl-C handler, whatever this process inherited (a shell's background job,
    # as CI may start it, ignores SIGINT)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _interrupted_writes(logger)
    finally:
        signal.signal(signal.SIGINT, previous)


def _interrupted_writes(logger):
    record = WaypointRecord("lm", 1, torch.zeros(6), torch.ones(4), 0.5, 3, True, 1, 1e-3)
    with pytest.raises(KeyboardInterrupt):
        logger.on_waypoint_end(None, record)
    done = [("lm/time_ms", 1), ("lm/iterations", 1), ("lm/loss", 1)]
    assert logger.writer.finished == done  # the waypoint's writes ran to their end
    for step in range(3):  # warm-up losses wait for the batch; the interrupt after it
        logger.on_step_end(None, "ufknn", -1, step, 1.0)
    with pytest.raises(KeyboardInterrupt):
        logger.on_fit_end(None, SimpleNamespace(solver="ufknn", warmup_time_s=0.1))
    assert logger.writer.finished[3:] == [("ufknn/warmup_loss", k) for k in range(3)]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_a_recording_keeps_the_default_caps_under_the_paper_experiment():
    """Table 1's 2e5 trial steps are for the simulated path: a recording's glitch row (lengths
    in millimetres: the platform hangs kilometres lower) ran ~15 min per solver under them."""
    paper = compose_config()
    assert paper.lm.max_iters == 200000 and paper.ufknn.warmup_max_steps == 200000
    rec = compose_config("dataset=hardware", "dataset.path=rec.csv")
    assert (rec.lm.max_iters, rec.ufknn.max_steps, rec.ufknn.warmup_max_steps) == (
        2000,
        5000,
        20000,
    )
    assert (
        compose_config("dataset=hardware", "dataset.path=r.csv", "lm.max_iters=7").lm.max_iters == 7
    )


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    """A simulated recording with load cells, tracked as a recording and as a simulated path."""
    robot = load_robot("craft4_measured")
    folder = tmp_path_factory.mktemp("recorded")
    sim = simulate_recording(robot, folder / "r.csv", num_poses=3, ground_truth="pose", seed=4)
    data = load_recording(sim.path, robot)
    truth = PathData(data.lengths, poses=sim.poses, tensions=sim.tensions, source="simulated")
    runs = {}
    for name, d in (("recording", data), ("simulation", truth)):
        runs[name] = run_tracking(
            robot, d, {"lm": LevenbergMarquardt(robot)}, folder / name, figures=True
        )
    return runs


def test_a_recordings_report_does_not_compare_with_the_papers_simulation(recorded_run):
    rec, sim = recorded_run["recording"], recorded_run["simulation"]
    assert "paper §6" not in rec.table and "≈" not in rec.table
    assert "paper §6" in sim.table and "≈ 1000" in sim.table
    assert "paper §6" not in (rec.output_dir / "summary.txt").read_text()


def test_a_recordings_load_cells_are_named_as_a_measurement_not_as_truth(recorded_run):
    rec, sim = recorded_run["recording"], recorded_run["simulation"]
    w, c = rec.waypoints, rec.cables
    assert {"t_load_cell_1", "load_cell_residual_max_n"} <= set(w.columns)
    assert not {"t_true_1", "tension_error_max_n"} & set(w.columns)
    assert "load_cell_residual_n" in c and "tension_error_n" not in c
    assert rec.metric("tension_error_mean_n") is None  # no ground truth of the tensions
    residual = (c["tension_n"] - c["load_cell_residual_n"]).to_numpy()  # the readings back
    readings = w[[f"t_load_cell_{i}" for i in range(1, 5)]].to_numpy().reshape(-1)
    assert abs(residual - readings).max() <= 1e-9
    assert rec.metric("load_cell_residual_max_n") == pytest.approx(
        float(c["load_cell_residual_n"].abs().max())
    )
    assert "answer - load cells, max [N]" in rec.table and "tension error" not in rec.table
    assert "figures/load_cell_residuals.png" in rec.files
    assert "figures/tension_errors.png" not in rec.files
    assert {"t_true_1", "tension_error_max_n"} <= set(sim.waypoints.columns)  # a simulation: truth
    assert "tension error, max [N]" in sim.table


def test_the_trust_test_is_timed_apart_from_the_solve(recorded_run, craft4_paper, gt):
    w = recorded_run["simulation"].waypoints
    assert (w["check_time_s"] > 0).all() and (w["time_s"] > 0).all()
    summary = recorded_run["simulation"].summary
    assert summary.loc["lm", "check_time_median_s"] == pytest.approx(
        float(w["check_time_s"].iloc[1:].median())
    )
    text = recorded_run["simulation"].table
    assert "solve time per waypoint, median [ms]" in text
    assert "trust test per waypoint, median [ms]" in text
    untrusted = PathTracker(LevenbergMarquardt(craft4_paper)).track(gt.lengths[:2], gt.wrenches[:2])
    assert untrusted.check_time_s is None  # no trust test ran: none is reported


def test_a_sample_whose_sensor_fit_is_far_beyond_its_deviation_is_flagged(tmp_path, caplog):
    """A reading 20 degrees off (an offset in the wrong unit, a slipped encoder): the answer
    converges, clean of physical flags, but the swivels' chi^2/k flags it, counted and named."""
    robot = load_robot("irma4u")
    kinds = ["swivels", "inclinometer", "yaw", "load_cells"]
    sim = simulate_recording(
        robot, tmp_path / "r.csv", num_poses=4, ground_truth="pose", sensors=kinds, seed=3
    )
    table = pd.read_csv(sim.path)
    table.loc[2, "swivel_1"] += math.radians(20.0)
    table.to_csv(sim.path, index=False)
    data = load_recording(sim.path, robot)
    with caplog.at_level("WARNING", logger="cdpr_fk.experiment"):
        run = run_tracking(robot, data, {"lm": LevenbergMarquardt(robot)}, tmp_path / "run")
    w = run.waypoints
    assert w["sensor_misfit"].tolist() == [False, False, True, False]
    assert w["misfit_sensor"].tolist() == ["", "", "swivels", ""]
    assert w.loc[2, "chi2_swivels"] > MISFIT_CHI2 and w["converged"].all()
    assert run.metric("sensor_misfit") == 1
    assert "answers a sensor misfits (chi^2/k > 16)" in run.table
    text = caplog.text
    assert "lm: 1 of 4 answers misfit a sensor (chi^2/k > 16; worst: swivels" in text
    assert "at waypoint 2" in text and "sensor_offsets are in the documented units" in text
    lengths_only = run_tracking(
        robot,
        data.replace(sensors=None),
        {"lm": LevenbergMarquardt(robot)},
        tmp_path / "run2",
        figures=False,
    )
    assert "sensor_misfit" not in lengths_only.waypoints  # no sensor, nothing to misfit


IRMA4U_STATIC = (
    Path(__file__).resolve().parents[2].parent / "shared/reference/irma4u/static_8_final.csv"
)


@pytest.mark.skipif(
    not IRMA4U_STATIC.is_file(),
    reason=f"the real IRMA4U static poses are not here ({IRMA4U_STATIC} is absent)",
)
def test_swivel_offsets_typed_in_degrees_flag_every_real_static_pose(tmp_path):
    """The real IRMA4U: swivel offsets of 0.63, -0.09, 0.36, -0.52 degrees typed as radians put
    the answers 21-237 mm from the authors' estimate, each converged with clean physical flags;
    every one of them is now flagged sensor_misfit, and none with the right offsets."""
    for offsets, flagged in (([0.63, -0.09, 0.36, -0.52], 8), ([0.0] * 4, 0)):
        robot = load_robot("irma4u", f"+robot.sensor_offsets={{swivels:{offsets}}}")
        data = load_recording(IRMA4U_STATIC, robot)
        run = run_tracking(
            robot, data, {"lm": LevenbergMarquardt(robot)}, tmp_path / str(flagged), figures=False
        )
        assert run.metric("sensor_misfit") == flagged
        assert run.metric("converged") == 8 and run.metric("slack") == 0
        if flagged:
            assert set(run.waypoints["misfit_sensor"]) == {"swivels"}
            assert run.waypoints["chi2_swivels"].min() > 100


# ---------------------------------------------------------------------------- inputs refused by name
@pytest.mark.parametrize(
    "value, match",
    [
        (
            torch.full((4,), 2.5, dtype=torch.float16),
            r"lengths must be real numbers .* torch.float16",
        ),
        (torch.full((4,), 2.5, dtype=torch.bfloat16), r"lengths .* torch.bfloat16 tensor"),
        (torch.full((4,), 2.5, dtype=torch.complex128), r"lengths .* torch.complex128 tensor"),
        (torch.ones(4, dtype=torch.bool), r"lengths .* torch.bool tensor"),
        ("2.5", r"lengths must be numbers, got the string '2.5'"),
    ],
    ids=["float16", "bfloat16", "complex", "bool", "string"],
)
def test_lossy_inputs_are_refused_by_name(craft4, value, match):
    with pytest.raises(ValueError, match=match):
        LevenbergMarquardt(craft4).solve(value)


@pytest.mark.parametrize(
    "change, match",
    [
        (
            dict(tension_bounds="12"),
            r"tension_bounds must be two numbers \(t_min, t_max\) \[N\], got '12'",
        ),
        (dict(tension_bounds=[1, True]), r"tension_bounds must be two numbers"),
        (dict(gravity=True), r"gravity must be a finite number > 0 \[m/s\^2\], got True"),
        (dict(dtype=torch.int64), r"dtype must be torch.float64 \(default\) or torch.float32"),
        (dict(dtype=torch.float16), r"dtype must be torch.float64 \(default\) or torch.float32"),
        (dict(mass="7.5"), r"mass must be a finite number > 0 \[kg\], got '7.5'"),
    ],
    ids=["bounds-string", "bounds-bool", "gravity-bool", "int-robot", "half-robot", "mass-string"],
)
def test_robot_arguments_are_not_coerced(craft4, change, match):
    with pytest.raises(ValueError, match=match):
        craft4.replace(**change)


def test_units_and_devices_are_judged_against_the_robot(craft4):
    with pytest.raises(
        ValueError, match=r"exit_points spread over 4240 m: are they in millimetres"
    ):
        craft4.replace(exit_points=craft4.exit_points * 1000)
    with pytest.raises(ValueError, match=r"youngs_modulus must be a number .*, got '45e9'"):
        ElasticCable("45e9", 0.7e-3)
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match=r"device 'cuda' is not available here"):
            craft4.replace(device="cuda")


@pytest.fixture(scope="module")
def recording_text(tmp_path_factory):
    robot = load_robot("craft4_measured")
    sim = simulate_recording(robot, tmp_path_factory.mktemp("rec") / "r.csv", num_poses=3, seed=1)
    return robot, sim.path.read_text()


@pytest.mark.parametrize(
    "factor, unit", [(10, "decimetres"), (100, "centimetres"), (1000, "millimetres")]
)
def test_lengths_in_another_unit_name_the_likely_unit(recording_text, tmp_path, factor, unit):
    robot, text = recording_text
    table = pd.read_csv(io.StringIO(text))
    for i in range(1, 5):
        table[f"l_{i}"] *= factor
    table.to_csv(tmp_path / "r.csv", index=False)
    with pytest.raises(DatasetError, match=rf"looks like {unit} .*\(divide by {factor}\)"):
        load_recording(tmp_path / "r.csv", robot)


@pytest.mark.parametrize(
    "encode",
    [
        lambda t: ("\ufeff" + t).encode("utf-8"),  # a UTF-8 BOM
        lambda t: t.encode("utf-16"),
        lambda t: gzip.compress(t.encode()),
        lambda t: t.replace(",", ";").encode(),
        lambda t: t.replace(",", "\t").encode(),
    ],
    ids=["bom", "utf-16", "gzip", "semicolons", "tabs"],
)
def test_other_encodings_and_separators_are_read_correctly(recording_text, tmp_path, encode):
    robot, text = recording_text
    (tmp_path / "plain.csv").write_text(text)
    (tmp_path / "other.csv").write_bytes(encode(text))
    plain = load_recording(tmp_path / "plain.csv", robot)
    other = load_recording(tmp_path / "other.csv", robot)
    torch.testing.assert_close(other.lengths, plain.lengths, atol=0, rtol=0)
    torch.testing.assert_close(other.poses, plain.poses, atol=0, rtol=0)


def test_text_that_is_not_utf8_is_refused_saying_what_was_found(recording_text, tmp_path):
    robot, text = recording_text
    (tmp_path / "latin1.csv").write_bytes(("# café\n" + text).encode("latin-1"))
    with pytest.raises(DatasetError, match=r"not UTF-8 text \(byte 0xe9 at offset 5"):
        load_recording(tmp_path / "latin1.csv", robot)


# ---------------------------------------------------------------------------- bounded work, settings
def test_hopeless_lengths_stop_at_the_default_cap(craft4):
    lm = LevenbergMarquardt(craft4)  # the library default: at most 2000 trial steps
    res = lm.solve(torch.full((4,), 1e-30, dtype=D))
    assert lm.stopping.max_iters == 2000 and int(res.iterations) == 2000
    assert int(res.status) == Status.MAX_ITERATIONS and not bool(res.converged)


@pytest.mark.parametrize(
    "threads, seed, match",
    [
        (0, 1, r"torch_threads must be null or an integer >= 1, got 0"),
        (-1, 1, r"torch_threads must be null or an integer >= 1, got -1"),
        (True, 1, r"torch_threads must be null or an integer >= 1, got True"),
        (None, "1", r"seed must be an integer, got '1'"),
    ],
)
def test_run_settings_are_refused_by_name(threads, seed, match):
    before = torch.get_num_threads()
    with pytest.raises(ValueError, match=match):
        configure_torch(threads, seed)
    assert torch.get_num_threads() == before


def test_a_solver_named_twice_and_a_config_without_target_are_refused():
    with pytest.raises(
        ValueError, match=r"solvers names \['lm'\] more than once: solvers=\[lm,lm\]"
    ):
        check_overrides(["path.num_waypoints=3", "solvers=[lm,lm]"])
    check_overrides(["solvers=[lm,ufknn]", "lm.tol=1e-12"])  # distinct names pass
    with pytest.raises(ValueError, match=r"must make a CableRobot .*_target_: cdpr_fk.CableRobot"):
        checked_robot({"exit_points": [[0, 0, 1]]})


def test_unreachable_lengths_are_decided_up_front_and_a_time_limit_bounds_a_solve(craft4):
    rigid = craft4.replace(cable=RigidCable())
    short = torch.full((4,), 0.5, dtype=D)  # 3.67 m between exit points, 0.5 m cables
    assert bool(geometrically_unreachable(rigid, short))
    assert not bool(geometrically_unreachable(rigid, torch.full((4,), 3.0, dtype=D)))
    assert not bool(geometrically_unreachable(craft4, short))  # elastic cables stretch
    res = LevenbergMarquardt(rigid).solve(short)
    assert int(res.status) == Status.UNREACHABLE and int(res.iterations) == 0
    timed = StoppingRule(time_limit_s=0.05, max_iters=10**7)
    res = LevenbergMarquardt(craft4, stopping=timed).solve(torch.full((4,), 1e-30, dtype=D))
    assert int(res.status) == Status.TIME_LIMIT and not bool(res.converged)
    with pytest.raises(ValueError, match=r"time_limit_s must be null or a finite number > 0"):
        StoppingRule(time_limit_s=0.0)


def test_a_duplicated_yaml_key_is_refused_naming_the_file_and_lines(tmp_path):
    check_config_files([], ROOT / "conf")  # the shipped configs are clean
    robot_dir = tmp_path / "lab" / "robot"
    robot_dir.mkdir(parents=True)
    text = (ROOT / "conf" / "robot" / "craft4.yaml").read_text() + "mass: 3.0\n"
    (robot_dir / "dup.yaml").write_text(text)
    with pytest.raises(
        ValueError, match=r"dup.yaml: key 'mass' appears twice \(lines \d+ and \d+\)"
    ):
        check_config_files(["--config-dir", str(tmp_path / "lab"), "robot=dup"], ROOT / "conf")
    with pytest.raises(ValueError, match=r"dup.yaml: key 'mass'"):
        check_config_files([f"--config-dir={tmp_path / 'lab'}"], ROOT / "conf")


def test_an_unknown_solver_is_refused_before_hydra_composes():
    argv = ["solvers=[lm,path]"]
    with pytest.raises(
        ValueError, match=r"solvers: no solver config \['path'\] \(the solvers are lm, "
    ):
        check_config_files(argv, ROOT / "conf")
    check_config_files(["-m", "solvers=[lm],[ufknn]"], ROOT / "conf")  # a sweep over two lists


def test_a_tiny_mass_and_an_empty_path_are_judged_right(craft4):
    light = craft4.replace(mass=1e-9)  # a consistent robot: its own scale, not a wrong label
    data = fixed_tension_ground_truth(light, spiral(4))
    res = LevenbergMarquardt(light).solve(data.lengths, data.wrenches, init_pose=data.poses + 0.01)
    assert set(res.status_names) <= {"RESIDUAL_TOLERANCE", "STEP_TOLERANCE", "GRADIENT_TOLERANCE"}
    assert float((res.pose - data.poses).abs().max()) <= 1e-9
    with pytest.raises(ValueError, match=r"lengths must have shape \(N, 4\), got \(0, 4\)"):
        PathTracker(LevenbergMarquardt(craft4)).track(torch.zeros(0, 4, dtype=D))


# ---------------------------------------------------------------------------- the kernel cache
def _package(library: bytes) -> bytes:
    """The bytes of a kernel-shaped file (a zip in AOTInductor's package layout) whose model
    library is ``library``."""
    root = "kernel/data/aotinductor/model/"
    files = {
        "kernel/archive_format": b"pt2",
        "kernel/archive_version": b"0",
        "kernel/byteorder": b"little",
        root + "model.wrapper.so": library,
        root + "model.wrapper.cpp": b"",
        root + "model.wrapper_metadata.json": b'{"AOTI_DEVICE_KEY": "cpu"}',
    }
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:
        for name, data in files.items():
            z.writestr(zipfile.ZipInfo(name, (2026, 1, 1, 0, 0, 0)), data)
    return buffer.getvalue()


def _libraries() -> tuple[bytes, bytes]:
    """A small shared library, intact, and with its program headers overwritten (a damaged
    library: loading it crashes the process)."""
    intact = Path(torch._C.__file__).read_bytes()
    damaged = bytearray(intact)
    damaged[64:128] = b"\xab" * 64
    return intact, bytes(damaged)


def _record(path, content: bytes) -> None:
    """The SHA-256 a build records for the kernel file ``path`` whose bytes were ``content``."""
    digest = hashlib.sha256(content).hexdigest()
    path.with_suffix(".sha256").write_text(f"{digest}  {path.name}\n")


class _Builder:
    """Stands in for the background build's process (records that one was started)."""

    started: list = []

    def __init__(self, args, **kwargs):
        self.pid = os.getpid()
        _Builder.started.append(args)

    def poll(self):
        return None


@pytest.fixture
def kernel_cache(tmp_path, monkeypatch):
    """An empty kernel cache, the policy "cached", the kernel module's memory cleared; a
    background build is a stand-in (:class:`_Builder`)."""
    folder = tmp_path / "kernels"
    monkeypatch.setenv("CDPR_FK_KERNEL_CACHE", str(folder))
    fake = types.SimpleNamespace(**{**vars(subprocess), "Popen": _Builder})
    monkeypatch.setattr(kernels, "subprocess", fake)  # (this module's subprocess untouched)
    monkeypatch.setattr(kernels, "_children", [])
    _Builder.started = []
    previous = kernels.set_kernel_policy("cached")
    for memory in (kernels._loaded, kernels._spawned, kernels._activity):
        memory.clear()
    yield folder
    kernels.set_kernel_policy(previous)
    for memory in (kernels._loaded, kernels._spawned, kernels._activity):
        memory.clear()


_HOME = torch.tensor([0.02, -0.01, 1.0, 0.01, -0.02, 0.03], dtype=D)

_SOLVE = """
import sys; sys.path.insert(0, {tests!r})
import json, torch
from conftest import load_robot
from cdpr_fk import LevenbergMarquardt
from cdpr_fk.solvers import set_kernel_policy
set_kernel_policy("cached")  # (conftest turns the kernels off)
robot = load_robot("craft4_paper")
home = torch.tensor({home}, dtype=torch.float64)
res = LevenbergMarquardt(robot).solve(robot.cable_lengths(home))
print(json.dumps(res.pose.tolist()))
"""


def _python(code: str, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    """``python -c code args`` with the repository on the path (and ``env`` on top)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=240
    )


def _lm_kernel_file(robot, folder):
    """The name and file of ``robot``'s LM kernel (no wrench) in ``folder``."""
    name = kernels.kernel_for(LevenbergMarquardt(robot), False).plan.name
    return name, folder / f"{name}.pt2"


def test_a_kernel_file_with_a_damaged_library_is_moved_aside_never_loaded(
    craft4_paper, kernel_cache, tmp_path, caplog
):
    """An intact zip whose library is damaged crashed every later run (rc 139): its SHA-256 is
    not the one its build recorded, so it is moved aside, named, and the solve runs eagerly."""
    intact, damaged = _package(_libraries()[0]), _package(_libraries()[1])
    crashing = tmp_path / "crashing.pt2"
    crashing.write_bytes(damaged)
    load = "import sys, torch; torch._C._aoti.AOTIModelPackageLoader(*sys.argv[1:], False, 1, -1)"
    crash = _python(load, str(crashing), "model")
    assert crash.returncode < 0, crash.stderr[-1000:]  # a signal kills it (SIGSEGV: rc 139)
    name, path = _lm_kernel_file(craft4_paper, kernel_cache)
    kernel_cache.mkdir()
    _record(path, intact)  # as built ...
    path.write_bytes(damaged)  # ... then damaged: a valid zip, every CRC right
    run = _python(_SOLVE.format(tests=str(ROOT / "tests"), home=_HOME.tolist()))
    assert run.returncode == 0, run.stderr[-2000:]
    assert f"the compiled LM kernel for lm (robot craft4_paper) at {path} is damaged" in run.stderr
    assert "(its SHA-256 is " in run.stderr and "recorded when it was built)" in run.stderr
    assert f"moved aside to {name}.damaged; solving eagerly" in run.stderr
    assert not path.exists() and path.with_suffix(".damaged").read_bytes() == damaged
    want = LevenbergMarquardt(craft4_paper, compile=False).solve(craft4_paper.cable_lengths(_HOME))
    got = torch.tensor(json.loads(run.stdout.strip().splitlines()[-1]), dtype=D)
    torch.testing.assert_close(got, want.pose, rtol=0, atol=1e-12)
    # in this process, with the default policy: the eager answer, and a new file's build started
    kernels.set_kernel_policy("auto")
    path.write_bytes(damaged)
    lm = LevenbergMarquardt(craft4_paper)
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.solvers.kernels"):
        res = lm.solve(craft4_paper.cable_lengths(_HOME))
    assert f"at {path} is damaged (its SHA-256 is " in caplog.text
    assert "solving eagerly; building in the background (pid" in caplog.text
    assert len(_Builder.started) == 1 and not path.exists()
    torch.testing.assert_close(res.pose, want.pose, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "damage, suffix, why",
    [
        ("truncated", ".damaged", "is damaged (its SHA-256 is "),
        ("no record", ".unverified", "is unverified (no SHA-256 of it recorded in "),
        ("not a zip", ".broken", "does not load (Failed to initialize zip archive: not a ZIP"),
        ("a folder", ".broken", "is not a file"),
    ],
)
def test_a_corrupt_kernel_file_is_named_moved_aside_and_solved_eagerly(
    craft4_paper, kernel_cache, caplog, damage, suffix, why
):
    name, path = _lm_kernel_file(craft4_paper, kernel_cache)
    kernel_cache.mkdir()
    intact = _package(_libraries()[0])
    if damage == "truncated":
        _record(path, intact)
        path.write_bytes(intact[: len(intact) // 2])
    elif damage == "no record":  # a file copied in by hand, or its record deleted
        path.write_bytes(intact)
    elif damage == "not a zip":  # its record right: the file was written so
        path.write_bytes(b"PK\x03\x04 not a kernel")
        _record(path, path.read_bytes())
    else:
        path.mkdir()
    lm = LevenbergMarquardt(craft4_paper)
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.solvers.kernels"):
        res = lm.solve(craft4_paper.cable_lengths(_HOME))
    assert f"at {path} {why}" in caplog.text
    assert f"moved aside to {name}{suffix}; solving eagerly" in caplog.text
    assert not path.exists() and path.with_suffix(suffix).exists()
    want = LevenbergMarquardt(craft4_paper, compile=False).solve(craft4_paper.cable_lengths(_HOME))
    torch.testing.assert_close(res.pose, want.pose, rtol=0, atol=1e-12)


def test_a_cache_that_is_a_file_or_not_writable_is_named(craft4_paper, kernel_cache, caplog):
    kernel_cache.parent.mkdir(exist_ok=True)
    kernel_cache.write_text("")  # a file where the folder should be
    lm = LevenbergMarquardt(craft4_paper)
    kernels.set_kernel_policy("auto")
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.solvers.kernels"):
        assert bool(lm.solve(craft4_paper.cable_lengths(_HOME)).converged)
    problem = f"cache {kernel_cache} is not a folder (CDPR_FK_KERNEL_CACHE names a file?)"
    assert f"no compiled LM kernel for lm (robot craft4_paper): {problem}; solving eagerly" in (
        caplog.text
    )
    assert not _Builder.started
    kernels._loaded.clear()
    assert lm.kernel(False, build=True) is None  # a build here: refused before compiling
    assert lm.kernel_states()[kernels.kernel_for(lm, False).plan.what] == (
        f"build failed (OSError: {problem})"
    )
    if os.geteuid() != 0:  # (root writes anywhere)
        kernel_cache.unlink()
        kernel_cache.mkdir(mode=0o500)
        kernels._loaded.clear()
        assert lm.kernel(False) is None
        assert f"cache {kernel_cache} is not writable; solving eagerly" in caplog.text


def test_a_marker_left_by_a_killed_build_holds_nothing_up(craft4_paper, kernel_cache, caplog):
    name, path = _lm_kernel_file(craft4_paper, kernel_cache)
    kernel_cache.mkdir()
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        text=True,
        capture_output=True,
        check=True,
    )
    leftover = kernel_cache / f"{name}.{dead.stdout.strip()}.partial.pt2"
    leftover.write_bytes(b"half a kernel")
    mine = kernel_cache / f"{name}.{os.getpid()}.partial.pt2"  # a live process's build
    mine.write_bytes(b"a kernel being written")
    marker = kernel_cache / f"{name}.building"
    os.mkfifo(marker)  # nobody holds it (and opening a FIFO to read would wait for a writer)
    kernels.set_kernel_policy("auto")
    lm = LevenbergMarquardt(craft4_paper)
    with caplog.at_level(logging.INFO, logger="cdpr_fk.solvers.kernels"):
        assert bool(lm.solve(craft4_paper.cable_lengths(_HOME)).converged)
    assert "building in the background (started by another process" in caplog.text
    assert not _Builder.started  # a young marker: a build being started, for a minute
    old = time.time() - 120
    os.utime(marker, (old, old))  # a minute later: the build died
    kernels._loaded.clear()
    kernels._spawned.clear()
    assert bool(lm.solve(craft4_paper.cable_lengths(_HOME)).converged)
    assert len(_Builder.started) == 1 and marker.is_file()  # a new build, a new marker
    assert not leftover.exists() and mine.exists()


@pytest.mark.parametrize(
    "value, rc, out",
    [
        ("sometimes", 1, None),
        ("", 0, "auto"),  # empty: unset
        (" Off ", 0, "off"),
    ],
)
def test_a_bad_kernel_policy_variable_never_breaks_the_import(value, rc, out):
    code = (
        "import cdpr_fk\nprint('imported', flush=True)\n"
        "from cdpr_fk.solvers import get_kernel_policy\nprint(get_kernel_policy())\n"
    )
    run = _python(code, env={"CDPR_FK_KERNELS": value})
    assert run.returncode == rc and run.stdout.splitlines()[0] == "imported"
    if out is not None:
        assert run.stdout.splitlines()[1] == out
    else:
        assert run.stderr.strip().splitlines()[-1] == (
            "ValueError: CDPR_FK_KERNELS must be one of auto, build, cached, off (or unset:"
            f" auto), got {value!r}"
        )


def test_a_bad_kernel_policy_variable_refuses_the_first_solve_by_name(
    craft4, kernel_cache, monkeypatch
):
    monkeypatch.setenv("CDPR_FK_KERNELS", "of")
    kernels.set_kernel_policy(None)  # as in a fresh process: the variable's
    lm = LevenbergMarquardt(craft4)
    match = r"CDPR_FK_KERNELS must be one of auto, build, cached, off \(or unset: auto\), got 'of'"
    with pytest.raises(ValueError, match=match):
        lm.solve(craft4.cable_lengths(_HOME))
    assert kernels.set_kernel_policy("off") is None  # no policy was in force
    assert bool(lm.solve(craft4.cable_lengths(_HOME)).converged)  # a policy set wins


@pytest.fixture(scope="module")
def build_script():
    spec = importlib.util.spec_from_file_location(
        "build_kernels", ROOT / "scripts" / "build_kernels.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_build_kernels_takes_a_config_dir(build_script, tmp_path, monkeypatch, capsys):
    """``build_kernels.py --config-dir DIR`` was a traceback (Hydra's parser read the option as
    an override): it builds the kernels of DIR's robot, as track.py with that folder would."""
    robot_dir = tmp_path / "lab" / "robot"
    robot_dir.mkdir(parents=True)
    text = (ROOT / "conf" / "robot" / "craft4.yaml").read_text()
    (robot_dir / "myrobot.yaml").write_text(text.replace("name: craft4", "name: myrobot"))
    seen = []

    def build(robot, solvers, data):  # what the script asks to build (no compiler here)
        seen.append((robot.name, sorted(solvers), len(data)))
        return {name: tmp_path / f"{name}.pt2" for name in solvers}

    monkeypatch.setattr(build_script.cli, "build_kernels", build)
    args = ["--config-dir", str(tmp_path / "lab"), "robot=myrobot", "solvers=[lm]"]
    assert build_script.main(args) == 0
    assert build_script.main([f"--config-dir={tmp_path / 'lab'}", "robot=myrobot"]) == 0
    assert seen[0] == ("myrobot", ["lm"], 50) and seen[1][0] == "myrobot"
    assert capsys.readouterr().out.splitlines()[0] == f"lm: {tmp_path / 'lm.pt2'}"
    for argv, message in [
        (["--config-dir", str(tmp_path / "none")], f"--config-dir {tmp_path / 'none'}: no such"),
        (["--config-dir", str(tmp_path / "lab"), "robot=nosuch"], "Could not find 'robot/nosuch'"),
        (["solvers=[lm,lm]"], "solvers names ['lm'] more than once"),
    ]:
        with pytest.raises(SystemExit) as exc:
            build_script.main(argv)
        assert str(exc.value.code).startswith("build_kernels.py: error: ")
        assert message in str(exc.value.code) and "\n" not in str(exc.value.code)
    assert not seen[2:]
    with pytest.raises(SystemExit) as exc:
        build_script.main(["--help"])
    assert exc.value.code == 0 and "--config-dir DIR" in capsys.readouterr().out


# ---------------------------------------------------------------------------- configs, run directories, sweeps
# (scripts/track.py and cdpr_fk.cli: a user's robot file, YAML's misread numbers, a run directory
# given twice, one bad job of a sweep, a sweep stopped by Ctrl-C)
TRACK_TABLES = ("waypoints.csv", "cables.csv", "summary.csv", "summary.txt")
CHEAP_RUN = ["solvers=[lm]", "path.num_waypoints=3", "figures=false", "tensorboard=false"]


def _track(*args, cwd):
    from conftest import run_script

    return run_script(ROOT / "scripts" / "track.py", *args, cwd=cwd)


def _user_robot(tmp_path, name: str, text: str | None = None):
    """``tmp_path/lab/robot/<name>.yaml`` (IRMA4U's file unless ``text``): the lab config dir."""
    folder = tmp_path / "lab" / "robot"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.yaml").write_text(text or (ROOT / "conf/robot/irma4u.yaml").read_text())
    return tmp_path / "lab", folder / f"{name}.yaml"


@pytest.mark.parametrize("form", ["--config-dir", "--config-dir=", "-cd", "hydra.searchpath"])
def test_a_users_robot_with_a_shipped_name_is_refused_naming_both(tmp_path, form):
    lab, mine = _user_robot(tmp_path, "irma4u")
    argv = {
        "--config-dir": ["--config-dir", str(lab)],
        "--config-dir=": [f"--config-dir={lab}"],
        "-cd": ["-cd", str(lab)],
        "hydra.searchpath": [f"hydra.searchpath=[file://{lab}]"],
    }[form]
    with pytest.raises(ValueError) as err:
        check_config_files([*argv, "robot=irma4u"], ROOT / "conf")
    assert str(err.value) == (
        f"{mine} has the name of the shipped {ROOT / 'conf/robot/irma4u.yaml'}, which Hydra reads"
        " first: yours would be silently ignored. Rename yours (e.g. irma4u_mine.yaml) and select"
        " it by its new name (robot=irma4u_mine)"
    )
    mine.rename(mine.with_stem("irma4u_mine"))  # renamed: accepted
    check_config_files([*argv, "robot=irma4u_mine"], ROOT / "conf")
    check_config_files(["--config-dir", str(ROOT / "conf")], ROOT / "conf")  # the shipped dir


@pytest.mark.slow
def test_track_py_refuses_a_shadowed_robot_before_composing(tmp_path):
    lab, mine = _user_robot(tmp_path, "irma4u")
    proc = _track("--config-dir", str(lab), "robot=irma4u", *CHEAP_RUN, cwd=tmp_path)
    assert proc.returncode == 1
    assert proc.stderr.strip() == (
        f"track.py: error: {mine} has the name of the shipped {ROOT / 'conf/robot/irma4u.yaml'},"
        " which Hydra reads first: yours would be silently ignored. Rename yours (e.g."
        " irma4u_mine.yaml) and select it by its new name (robot=irma4u_mine)"
    )
    assert not (tmp_path / "outputs").exists()  # no run started
    from conftest import run_script

    proc = run_script(  # calibrate.py the same, with its own exit status for bad input
        ROOT / "scripts" / "calibrate.py",
        "--config-dir",
        str(lab),
        "dataset.path=x.csv",
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == "calibrate: error: " + (
        f"{mine} has the name of the shipped {ROOT / 'conf/robot/irma4u.yaml'}, which Hydra reads"
        " first: yours would be silently ignored. Rename yours (e.g. irma4u_mine.yaml) and select"
        " it by its new name (robot=irma4u_mine)"
    )


@pytest.mark.parametrize(
    "old, new, message",
    [
        (
            "mass: 12.992",
            "mass: 010",
            "line 28, mass: 010: a number with a leading zero is read as octal by YAML (8); write 10",
        ),
        (
            "mass: 12.992",
            "mass: -0_12",
            "line 28, mass: -0_12: a number with a leading zero is read as octal by YAML (-10);"
            " write -12",
        ),
        (
            "mass: 12.992",
            "mass: 1:30",
            "line 28, mass: 1:30: a number with colons is read in base 60 by YAML (90); write the"
            " number, or quote it if it is text",
        ),
        (
            "  - [1.065, -1.155, 1.839]",
            "  - [1.065, -1.155, 01234]",
            "line 13, exit_points[0][2]: 01234: a number with a leading zero is read as octal by"
            " YAML (668); write 1234",
        ),
        (
            "radius: 0.03}\n  - {axis: [1.0, 0.0, 0.0], i: [0.0, 0.0, -1.0], j: [0.0, 1.0, 0.0], radius: 0.03}\n  - {axis: [-1.0",
            "radius: 0.03}\n  - {axis: [1.0, 0.0, 0.0], i: [0.0, 0.0, -1.0], j: [0.0, 1.0, 0.0], radius: 1:30.5}\n  - {axis: [-1.0",
            "line 25, radius: 1:30.5: a number with colons is read in base 60 by YAML (90.5); write the"
            " number, or quote it if it is text",
        ),
        (
            "  - [0.075, -0.075, 0.266]",
            "  - [0.075, -0.075, on]",
            "line 18, anchor_points[0][2]: on: YAML reads it as the boolean True in a list of"
            " numbers; write the number",
        ),
    ],
    ids=[
        "octal-mass",
        "octal-underscore",
        "base60-mass",
        "octal-in-list",
        "base60-nested",
        "bool-in-list",
    ],
)
def test_a_number_yaml_misreads_is_refused_naming_file_line_and_key(tmp_path, old, new, message):
    text = (ROOT / "conf/robot/irma4u.yaml").read_text()
    assert old in text
    lab, mine = _user_robot(tmp_path, "mine", text.replace(old, new))
    with pytest.raises(ValueError) as err:
        check_config_files(["--config-dir", str(lab), "robot=mine"], ROOT / "conf")
    assert str(err.value) == f"{mine}: {message}"


@pytest.mark.parametrize(
    "mass, outcome",
    [
        ("'010'", r"mass must be a finite number > 0 \[kg\], got '010'"),  # quoted: text
        ("07", 7.0),  # octal and decimal agree
        ("1e1", 10.0),  # YAML 1.1 reads 1e1 as text; OmegaConf (and Hydra) as the number
        ("1.0e1", 10.0),
        ("1_0", 10.0),
        (".inf", r"mass must be a finite number > 0 \[kg\], got inf"),
        (".nan", r"mass must be a finite number > 0 \[kg\], got nan"),
        ("yes", r"mass must be a finite number > 0 \[kg\], got True"),
        ("off", r"mass must be a finite number > 0 \[kg\], got False"),
    ],
)
def test_other_yaml_spellings_of_a_number_are_read_right_or_refused(tmp_path, mass, outcome):
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    text = (ROOT / "conf/robot/irma4u.yaml").read_text().replace("mass: 12.992", f"mass: {mass}")
    lab, mine = _user_robot(tmp_path, "mine", text)
    check_config_files(["--config-dir", str(lab)], ROOT / "conf")  # no misread number
    cfg = OmegaConf.load(mine)  # the loader Hydra composes with
    if isinstance(outcome, float):
        assert instantiate(cfg).mass == outcome
    else:
        with pytest.raises(Exception, match=outcome):
            instantiate(cfg)


def _hydra_cfg(kind: str, directory) -> dict:
    from omegaconf import OmegaConf

    return OmegaConf.create({"hydra": {kind: {"dir": str(directory)}, "job": {"name": "track"}}})


@pytest.fixture
def started(monkeypatch):
    """cdpr_fk.cli's record of the runs and sweeps of this process, empty for the test, and
    their locks, released after it."""
    from cdpr_fk import cli

    monkeypatch.setattr(cli, "_STARTED", [])
    monkeypatch.setattr(cli, "_LOCKS", [])
    yield cli._STARTED
    for lock in cli._LOCKS:
        lock.close()


def _refused(start, *args) -> str:
    with pytest.raises(SystemExit) as err:
        start(*args)
    return err.value.code


def test_a_run_directory_in_use_or_finished_is_refused_before_anything_is_written(
    tmp_path, started
):
    from cdpr_fk import cli

    claim = cli.ClaimRunDirectory()
    run = tmp_path / "run"
    claim.on_run_start(_hydra_cfg("run", run))  # a run: the directory is its own while it runs
    assert (run / ".hydra" / "run.lock").is_file() and started == [("run", run, "track")]
    for kind, start in (("run", claim.on_run_start), ("sweep", claim.on_multirun_start)):
        assert _refused(start, _hydra_cfg(kind, run)) == (
            f"track.py: error: {kind} directory {run} is in use by a run or a sweep still"
            f" running: give another hydra.{kind}.dir (by default each gets a new one)"
        )
    assert [p.name for p in run.iterdir()] == [".hydra"] and len(started) == 1
    cli._LOCKS.pop().close()  # the run ends, leaving Hydra's record and its tables
    for name in (".hydra/config.yaml", "track.log", "waypoints.csv", "summary.csv"):
        (run / name).write_text("x\n")
    assert _refused(claim.on_run_start, _hydra_cfg("run", run)) == (
        f"track.py: error: run directory {run} already holds a run or a sweep that finished or"
        " stopped (summary.csv, waypoints.csv): give another hydra.run.dir (by default each gets"
        " a new one) or delete that directory"
    )
    (run / "waypoints.csv").unlink()
    (run / "summary.csv").unlink()  # a run refused at its start leaves .hydra/ and its log
    claim.on_run_start(_hydra_cfg("run", run))  # which may be used again
    (tmp_path / "file").write_text("")
    assert _refused(claim.on_run_start, _hydra_cfg("run", tmp_path / "file")) == (
        f"track.py: error: run directory {tmp_path / 'file'} cannot be created: a file is there"
    )


def test_of_runs_started_at_once_in_one_directory_exactly_one_gets_it(tmp_path, started):
    from concurrent.futures import ThreadPoolExecutor

    from cdpr_fk.cli import ClaimRunDirectory

    def start(_):
        try:
            ClaimRunDirectory().on_run_start(_hydra_cfg("run", tmp_path / "run"))
            return "claimed"
        except SystemExit as exc:
            return exc.code

    with ThreadPoolExecutor(8) as pool:
        outcomes = list(pool.map(start, range(8)))
    assert outcomes.count("claimed") == 1
    assert all(
        "is in use by a run or a sweep still running" in o for o in outcomes if o != "claimed"
    )


@pytest.mark.slow
def test_a_second_run_in_the_same_run_dir_leaves_the_first_untouched(tmp_path):
    run = tmp_path / "run"
    first = _track(*CHEAP_RUN, f"hydra.run.dir={run}", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    second = _track(*CHEAP_RUN, "lm.tol=1e-12", f"hydra.run.dir={run}", cwd=tmp_path)
    assert second.returncode == 1
    assert second.stderr.strip() == (
        f"track.py: error: run directory {run} already holds a run or a sweep that finished or"
        " stopped (cables.csv, summary.csv, summary.txt, waypoints.csv): give another"
        " hydra.run.dir (by default each gets a new one) or delete that directory"
    )
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before
    assert "lm.tol=1e-12" not in (run / ".hydra" / "overrides.yaml").read_text()


@pytest.mark.slow
def test_one_bad_value_in_a_sweep_fails_its_job_alone_and_is_named_at_the_end(tmp_path):
    sweep = tmp_path / "sweep"
    proc = _track(
        "-m", "lm.tol=1e-10,abc,1e-12", *CHEAP_RUN, f"hydra.sweep.dir={sweep}", cwd=tmp_path
    )
    assert proc.returncode == 1
    reason = "step_tol must be a finite number >= 0, got 'abc' (config: lm)"
    assert proc.stderr.strip().splitlines()[-2:] == [
        f"track.py: 1 of 3 jobs failed (the other 2 ran to the end; sweep dir {sweep}):",
        f"  job 1 [lm.tol=abc]: {reason}",
    ]
    for job in (0, 2):  # the jobs before and after the bad one ran to the end
        assert len(pd.read_csv(sweep / str(job) / "waypoints.csv")) == 3
        assert not (sweep / str(job) / "job_failed.txt").exists()
    assert (sweep / "1" / "job_failed.txt").read_text() == reason + "\n"
    assert not (sweep / "1" / "waypoints.csv").exists()
    assert f"[ERROR] - track.py: error: {reason}" in (sweep / "1" / "track.log").read_text()


def _fake_job(sweep, num: int, overrides: list[str], files=(), log: str = ""):
    """A job directory of a sweep as Hydra and a run leave it: .hydra/overrides.yaml, the
    job's log, ``files``."""
    job = sweep / str(num)
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    (job / "track.log").write_text(log)
    for name in files:
        (job / name).write_text("x\n")
    return job


def _script_main(main, monkeypatch):
    from cdpr_fk.cli import script_main

    monkeypatch.setattr(sys, "argv", ["track.py"])
    with pytest.raises(SystemExit) as err:
        script_main(main, "track.py", ROOT / "conf", TRACK_TABLES)
    return err.value.code


def test_a_sweep_stopped_by_ctrl_c_names_the_jobs_without_their_tables(
    tmp_path, started, monkeypatch, capsys
):
    """A joblib sweep stopped by Ctrl-C: its workers are killed, one maybe after logging that
    its tables are in its directory and before writing them."""
    sweep = tmp_path / "sweep"
    (sweep / ".hydra").mkdir(parents=True)
    said = "[2026-01-01 00:00:00,000][cdpr_fk.experiment][WARNING] - PARTIAL RUN (KeyboardInterrupt); the tables of the finished waypoints are in ...\n"
    _fake_job(sweep, 0, ["ufknn.hidden=40", "path.num_waypoints=3"], TRACK_TABLES)
    one = _fake_job(
        sweep, 1, ["ufknn.hidden=80", "path.num_waypoints=3"], ["waypoints.partial.csv"], said
    )
    two = _fake_job(sweep, 2, ["ufknn.hidden=160", "path.num_waypoints=3"], TRACK_TABLES[:3])
    _fake_job(sweep, 3, ["ufknn.hidden=320", "path.num_waypoints=3"], ["job_failed.txt"])

    def main():
        started.append(("sweep", sweep, "track"))
        raise KeyboardInterrupt

    assert _script_main(main, monkeypatch) == 130
    assert capsys.readouterr().err == (
        f"track.py: interrupted (Ctrl-C); sweep dir {sweep}; 2 of 3 without all their tables:\n"
        f"  {one}: interrupted before writing waypoints.csv, cables.csv, summary.csv, summary.txt"
        " (waypoints.partial.csv holds its finished waypoints)\n"
        f"  {two}: interrupted before writing summary.txt\n"
    )
    log = (one / "track.log").read_text().splitlines()
    assert log[0] == said.strip()  # the log's last word corrects it
    assert log[-1].endswith(
        "[cdpr_fk.cli][WARNING] - interrupted before writing waypoints.csv, cables.csv,"
        " summary.csv, summary.txt (waypoints.partial.csv holds its finished waypoints)"
    )
    assert (two / "track.log").read_text().endswith("interrupted before writing summary.txt\n")


def test_a_run_stopped_by_ctrl_c_says_its_tables_are_there(tmp_path, started, monkeypatch, capsys):
    run = tmp_path / "run"
    run.mkdir()
    for name in TRACK_TABLES:
        (run / name).write_text("x\n")

    def main():
        started.append(("run", run, "track"))
        raise KeyboardInterrupt

    assert _script_main(main, monkeypatch) == 130
    assert capsys.readouterr().err == (
        f"track.py: interrupted (Ctrl-C); run dir {run}: the tables of the run are there\n"
    )


def test_the_failed_jobs_of_a_sweep_are_named_even_when_the_sweeper_gives_up(
    tmp_path, started, monkeypatch, capsys
):
    """Optuna raises when no trial finished: the failed jobs are named before its error."""
    sweep = tmp_path / "sweep"
    (sweep / ".hydra").mkdir(parents=True)
    for num in (0, 1):
        _fake_job(
            sweep, num, [f"ufknn.hidden={num + 4}", "ufknn.max_steps=abc"], ["job_failed.txt"]
        )

    def main():
        started.append(("sweep", sweep, "track"))
        raise SystemExit(1)

    assert _script_main(main, monkeypatch) == 1
    assert capsys.readouterr().err == (
        f"track.py: 2 of 2 jobs failed (none ran to the end; sweep dir {sweep}):\n"
        "  job 0 [ufknn.hidden=4]: x\n"
        "  job 1 [ufknn.hidden=5]: x\n"
    )
