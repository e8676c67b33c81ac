"""scripts/track.py and cdpr_fk.experiment: configs, a tiny end-to-end run, files and columns, sweeps."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import CONF, ROOT, compose_config, run_script
from hydra.utils import instantiate
from omegaconf import OmegaConf

from cdpr_fk.analysis import PAPER_FIGURES, format_summary, load_run, summary_table
from cdpr_fk.analysis.tables import cable_table, waypoint_table
from cdpr_fk.core import FKResult, PathResult, Status
from cdpr_fk.data import PathData, frame_centre, line_ground_truth, spiral_ground_truth

SCRIPT = ROOT / "scripts" / "track.py"
# A run small enough for the test suite: 5 waypoints, a small network, low caps.
TINY = [
    "solvers=[lm,ufknn]",
    "path.num_waypoints=5",
    "ufknn.hidden=16",
    "ufknn.max_steps=50",
    "ufknn.warmup_max_steps=100",
    "tensorboard=true",
]
BASE_COLUMNS = ["solver", "waypoint", "time_s", "iterations", "loss", "converged"]
POSE = ["x", "y", "z", "phi", "theta", "psi"]
TRUTH_METRICS = [
    "position_error_m",
    "orientation_error_deg",
    "length_error_max_m",
    "tension_error_max_n",
    "wrench_residual",
]


def _track_module():
    spec = importlib.util.spec_from_file_location("track_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _expected_columns(m: int) -> list[str]:
    return (
        BASE_COLUMNS
        + POSE
        + [f"t_{i}" for i in range(1, m + 1)]
        + [f"{p}_true" for p in POSE]
        + [f"t_true_{i}" for i in range(1, m + 1)]
        + TRUTH_METRICS
        + ["in_bounds"]
    )


# ---------------------------------------------------------------------------- configs
def _group(name: str) -> list[str]:
    return sorted(p.stem for p in (CONF / name).glob("*.yaml"))


@pytest.mark.parametrize("experiment", _group("experiment"))
def test_every_experiment_config_composes_and_instantiates(experiment):
    cfg = compose_config(f"experiment={experiment}")
    robot = instantiate(cfg.robot)
    gt = instantiate(cfg.path, robot=robot)
    rows = ["lm_paper_regime", "ufknn", "lm", "ufknn_closed_form", "ufknn_gn"]
    assert list(cfg.solvers) == rows
    for name, solver_cfg in cfg.solvers.items():
        solver = instantiate(solver_cfg, objective=instantiate(cfg.objective, robot=robot))
        assert solver.name == name
    groups = OmegaConf.to_container(cfg.report_groups)
    assert groups == {
        "faithful reproduction": ["lm_paper_regime", "ufknn"],
        "our improvements": ["lm", "ufknn_closed_form", "ufknn_gn"],
    }
    # Table 1, in the defaults; eq. 5's r on the paper's square (Table 1's 0.396 m in the other)
    r = {"paper": 0.14 * 2**0.5, "paper_table1_r": 0.396}[experiment]
    assert robot.characteristic_length == pytest.approx(r, rel=1e-15)
    assert (cfg.mu, cfg.ufknn.hidden, cfg.ufknn.threshold) == (50.0, 160, 0.0015)
    assert (cfg.lm.max_iters, cfg.lm.tol, cfg.ufknn.optimizer.lr) == (200000, 1e-10, 1e-4)
    assert len(gt) == 50 and gt.source == "fixed_tension"
    # the faithful rows: Algorithm 1's warm-up, the LM stopped at the paper's objective level
    assert cfg.solvers.ufknn.warmup == "algorithm1" and cfg.solvers.ufknn.warmup_max_steps >= 1e5
    assert cfg.solvers.lm_paper_regime.stopping.residual_tol == 1e-3
    assert cfg.solvers.lm.stopping.residual_tol == 1e-24
    # our improvements: the closed-form warm-up, Gauss-Newton on the output layer
    assert cfg.solvers.ufknn_closed_form.warmup == "closed_form"
    assert cfg.solvers.ufknn_gn.optimizer._target_ == "cdpr_fk.solvers.GaussNewton"


@pytest.mark.parametrize("search", _group("hparams_search"))
def test_every_hparams_search_config_composes(search):
    cfg = compose_config(f"hparams_search={search}", hydra_cfg=True)
    assert cfg.hydra.sweeper._target_.endswith("OptunaSweeper")
    assert cfg.hydra.sweeper.direction == "minimize"
    for key in cfg.hydra.sweeper.params:  # every searched key exists in the config
        assert OmegaConf.select(cfg, key) is not None, key


@pytest.mark.parametrize("launcher", _group("hydra/launcher"))
def test_every_launcher_config_composes(launcher):
    cfg = compose_config(f"hydra/launcher={launcher}", hydra_cfg=True)
    assert "_target_" in cfg.hydra.launcher


@pytest.mark.parametrize("path", _group("path"))
@pytest.mark.parametrize("robot", ["craft4", "craft8_measured"])
def test_every_path_config_instantiates_for_every_cable_count(path, robot):
    cfg = compose_config(f"robot={robot}", f"path={path}", "path.num_waypoints=4")
    r = instantiate(cfg.robot)
    gt = instantiate(cfg.path, robot=r)
    assert gt.lengths.shape == (4, r.num_cables) and gt.tensions.shape == (4, r.num_cables)
    # the fixed-tension ground truth balances its wrench: W(s) t = w_e exactly
    w = (r.wrench_matrix(gt.poses) @ gt.tensions[..., None])[..., 0]
    torch.testing.assert_close(w, r.homogenize(gt.wrenches), atol=1e-12, rtol=0)


def test_dataset_config_composes():
    cfg = compose_config("dataset=hardware", "dataset.path=rec.csv")
    assert cfg.dataset._target_ == "cdpr_fk.data.load_recording" and cfg.dataset.path == "rec.csv"


# ---------------------------------------------------------------------------- paths
def test_spiral_is_centred_on_the_frame(craft8):
    gt = spiral_ground_truth(craft8, num_waypoints=9, radius=0.5, turns=2.0)
    cx, cy = frame_centre(craft8)
    # 9 waypoints over 2 turns: angles 0, pi/2, ..., 4 pi -> positions repeat every 4
    p = gt.poses[:, :2]
    torch.testing.assert_close(
        p[:8].mean(0), torch.tensor([cx, cy], dtype=p.dtype), atol=1e-12, rtol=0
    )
    torch.testing.assert_close(
        p[0], torch.tensor([cx + 0.5, cy], dtype=p.dtype), atol=1e-12, rtol=0
    )
    torch.testing.assert_close(gt.poses[[0, -1], 2], torch.tensor([0.8, 1.6], dtype=p.dtype))


def test_line_is_relative_to_the_frame_centre(craft8):
    gt = line_ground_truth(craft8, start=(0.1, 0.2, 0.9), end=(0.3, -0.2, 1.1), num_waypoints=3)
    cx, cy = frame_centre(craft8)
    expected = torch.tensor(
        [[cx + 0.1, cy + 0.2, 0.9], [cx + 0.2, cy, 1.0], [cx + 0.3, cy - 0.2, 1.1]],
        dtype=torch.float64,
    )
    torch.testing.assert_close(gt.poses[:, :3], expected, atol=1e-12, rtol=0)


def test_path_bad_input_names_the_culprit(craft4):
    with pytest.raises(ValueError, match="^mode must be one of"):
        spiral_ground_truth(craft4, num_waypoints=3, mode="magic")
    with pytest.raises(ValueError, match=r"^centre must be None or \(x, y\)"):
        spiral_ground_truth(craft4, num_waypoints=3, centre="middle")
    with pytest.raises(ValueError, match="4 values"):
        spiral_ground_truth(craft4, num_waypoints=3, tensions=[10.0, 10.0])
    with pytest.raises(ValueError, match=r"PathData\.poses"):
        PathData(lengths=torch.ones(3, 4), poses=torch.zeros(2, 6))


# ---------------------------------------------------------------------------- report numerics
def _path_result(gt, dpos, dtension):
    n, m = gt.tensions.shape
    pose = gt.poses.clone()
    pose[:, 0] += dpos
    res = FKResult(
        pose=pose,
        tensions=gt.tensions + dtension,
        loss=torch.full((n,), 1e-3, dtype=torch.float64),
        iterations=torch.arange(n) + 1,
        converged=torch.tensor([True] * (n - 1) + [False]),
        status=torch.tensor([int(Status.STEP_TOLERANCE)] * (n - 1) + [int(Status.MAX_ITERATIONS)]),
    )
    return PathResult("x", res, time_s=torch.tensor([5.0] + [1.0, 2.0, 3.0][: n - 1]))


def test_summary_matches_hand_computed_errors(craft4):
    data = gt = spiral_ground_truth(craft4, num_waypoints=4)
    path = _path_result(gt, 2e-3, torch.tensor([0.1, -0.2, 0.3, -0.4], dtype=torch.float64))
    w = waypoint_table(craft4, data, "a", path)
    c = cable_table(craft4, data, "a", path)
    s = summary_table(w, c).loc["a"]
    assert list(w.columns[:13]) == BASE_COLUMNS + ["status"] + POSE
    assert w["status"].tolist()[-1] == "MAX_ITERATIONS"
    assert s["warmup_time_s"] == 5.0 and s["time_median_s"] == 2.0 and s["time_mean_s"] == 2.0
    assert s["iterations_mean"] == 3.0 and s["converged"] == 3 and s["num_waypoints"] == 4
    assert s["position_error_mean_m"] == pytest.approx(2e-3, abs=1e-15)
    assert s["tension_error_mean_n"] == pytest.approx(0.25, abs=1e-12)
    assert s["tension_error_max_n"] == pytest.approx(0.4, abs=1e-12)
    assert s["orientation_error_mean_deg"] == pytest.approx(0.0, abs=1e-5)
    # length error: xi(s', t') - l_hat computed independently with the model
    lerr = craft4.unstrained_lengths(path.result.pose, path.result.tensions) - gt.lengths
    assert s["length_error_max_m"] == pytest.approx(float(lerr.abs().max()), rel=1e-12)
    assert s["length_error_mean_m"] == pytest.approx(float(lerr.abs().mean()), rel=1e-12)
    assert c.shape == (16, 6) and c["cable"].tolist()[:4] == [1, 2, 3, 4]
    assert math.isnan(s["slack"])  # flags not filled by this result -> not counted


def test_table_puts_the_paper_beside_ours(craft4):
    data = gt = spiral_ground_truth(craft4, num_waypoints=4)
    z = torch.zeros(4, dtype=torch.float64)
    tables = [
        (waypoint_table(craft4, data, name, _path_result(gt, 1e-3, z)), name)
        for name in ("lm", "ufknn")
    ]
    w = pd.concat([t for t, _ in tables], ignore_index=True)
    c = pd.concat(
        [cable_table(craft4, data, n, _path_result(gt, 1e-3, z)) for n in ("lm", "ufknn")],
        ignore_index=True,
    )
    groups = {"faithful reproduction": ["ufknn"], "our improvements": ["lm"]}
    text = format_summary(summary_table(w, c), groups=groups)
    top, header, _, *rows = text.splitlines()
    # the paper's columns first, then the groups in the given order, each under its label
    assert [g.strip() for g in top.split("|")[1:]] == [
        "paper §6 (MATLAB)",
        "faithful reproduction",
        "our improvements",
    ]
    assert header.split("|")[0].strip() == "measure"
    assert [x.split() for x in header.split("|")[1:]] == [["lsqnonlin", "UFKNN"], ["ufknn"], ["lm"]]
    pos = next(r for r in rows if r.startswith("position error, mean [mm]"))
    assert _values(pos) == ["≈ 6.7", "≈ 5.7", "1", "1"]
    wrench = next(r for r in rows if r.startswith("wrench residual / (m_E g), mean [-]"))
    assert _values(wrench)[:2] == ["≈ 1.00e-03", "≈ 1.00e-03"]
    assert PAPER_FIGURES["UFKNN"]["position_error_mean_m"] == 5.7e-3
    # without groups every solver is in one group, "ours"
    plain = format_summary(summary_table(w, c)).splitlines()[0]
    assert [g.strip() for g in plain.split("|")[1:]] == ["paper §6 (MATLAB)", "ours"]


def _values(row: str) -> list[str]:
    """The cells of a table row after the measure, as printed (``≈ 6.7`` is one cell)."""
    return [c.strip() for part in row.split("|")[1:] for c in part.split("  ") if c.strip()]


def test_no_ground_truth_gives_nan_truth_measures(craft4):
    gt = spiral_ground_truth(craft4, num_waypoints=3)
    data = PathData(lengths=gt.lengths, wrenches=gt.wrenches)
    path = _path_result(gt, 0.0, torch.zeros(4, dtype=torch.float64))
    w = waypoint_table(craft4, data, "lm", path)
    assert "x_true" not in w and "position_error_m" not in w and "length_error_max_m" in w
    s = summary_table(w, cable_table(craft4, data, "lm", path))
    assert math.isnan(s.loc["lm", "position_error_mean_m"])
    assert s.loc["lm", "length_error_max_m"] < 1e-12


# ---------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("track")
    cfg = compose_config(*TINY)
    metric = _track_module().run(cfg, out)
    return out, metric


def test_tiny_run_writes_every_file_and_column(tiny_run):
    out, metric = tiny_run
    for name in ("waypoints.csv", "cables.csv", "summary.csv", "summary.txt"):
        assert (out / name).is_file(), name
    figures = sorted(p.stem for p in (out / "figures").glob("*.png"))
    assert figures == [
        "axis_errors",
        "length_errors",
        "path_3d",
        "pose_errors",
        "pose_track",
        "tension_errors",
        "time_objective",
    ]
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(out / "tensorboard")).Reload()
    assert {f"figures/{name}" for name in figures} <= set(events.Tags()["images"])
    assert {"lm/position_error_mm", "ufknn/loss"} <= set(events.Tags()["scalars"])
    run = load_run(out)
    w = run.waypoints
    missing = [c for c in _expected_columns(4) if c not in w]
    assert not missing
    assert w["solver"].tolist() == ["lm"] * 5 + ["ufknn"] * 5
    assert w["waypoint"].tolist() == list(range(5)) * 2
    for flag in ("slack", "over_tension", "stable"):
        assert flag in w and w[flag].dtype == bool
    # the Fig. 11 per-axis errors: p - p_true and the wrapped angle differences
    for axis in "xyz":
        err = w[f"position_error_{axis}_m"] - (w[axis] - w[f"{axis}_true"])
        assert err.abs().max() < 1e-15
    for angle in ("phi", "theta", "psi"):
        diff = np.degrees(w[angle] - w[f"{angle}_true"])
        assert (w[f"orientation_error_{angle}_deg"] - diff).abs().max() < 1e-9
    assert list(run.summary.index) == ["lm", "ufknn"]
    lm = w[w["solver"] == "lm"]
    assert lm["converged"].all() and lm["position_error_m"].max() <= 1e-9
    assert lm["tension_error_max_n"].max() <= 1e-7
    assert metric == pytest.approx(run.summary.loc["ufknn", "position_error_mean_m"], rel=1e-12)
    assert "paper §6 (MATLAB)" in (out / "summary.txt").read_text()


@pytest.mark.parametrize("mode", ["fixed_tension", "gravity"])
def test_eight_cables_run(tmp_path, mode):
    cfg = compose_config(
        "robot=craft8_measured", f"path.mode={mode}", "path.num_waypoints=4", "solvers=[lm]"
    )
    assert list(cfg.solvers) == ["lm"]
    cfg.figures = False
    cfg.tensorboard = False
    metric = _track_module().run(cfg, tmp_path)
    w = pd.read_csv(tmp_path / "waypoints.csv")
    assert not [c for c in _expected_columns(8) if c not in w]
    assert "t_9" not in w
    assert w["converged"].all() and w["position_error_m"].max() <= 1e-9
    assert metric == pytest.approx(w["position_error_m"].mean(), rel=1e-12, abs=1e-18)


def _script(*args, cwd):
    return run_script(SCRIPT, *args, cwd=cwd)


@pytest.mark.slow
def test_bad_input_exits_nonzero_with_one_line(tmp_path):
    proc = _script(
        "path.num_waypoints=1", "solvers=[lm]", f"hydra.run.dir={tmp_path}", cwd=tmp_path
    )
    assert proc.returncode != 0
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines == [
        "track.py: error: num_waypoints must be an integer >= 2, got 1 (config: path)"
    ], proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_two_job_multirun(tmp_path):
    proc = _script(
        "-m",
        "ufknn.hidden=4,8",
        "solvers=[ufknn]",
        "path.num_waypoints=3",
        "ufknn.max_steps=50",
        "ufknn.warmup_max_steps=100",
        "figures=false",
        f"hydra.sweep.dir={tmp_path}",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    for job, hidden in ((0, 4), (1, 8)):
        run = load_run(tmp_path / str(job))
        assert run.summary.index.tolist() == ["ufknn"] and len(run.waypoints) == 3
        overrides = (tmp_path / str(job) / ".hydra" / "overrides.yaml").read_text()
        assert f"ufknn.hidden={hidden}" in overrides


@pytest.mark.slow
def test_optuna_sweep_minimises_the_returned_metric(tmp_path):
    proc = _script(
        "hparams_search=ufknn_optuna",
        "hydra.sweeper.n_trials=2",
        "hydra.sweeper.sampler.n_startup_trials=1",
        "path.num_waypoints=3",
        "ufknn.max_steps=50",
        "ufknn.warmup_max_steps=50",
        "tensorboard=false",
        "figures=false",
        f"hydra.sweep.dir={tmp_path}",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    values = [
        load_run(tmp_path / str(j)).summary.loc["ufknn", "position_error_mean_m"] for j in (0, 1)
    ]
    best = OmegaConf.load(tmp_path / "optimization_results.yaml")
    assert best.best_value == pytest.approx(min(values), rel=1e-12)
    assert set(best.best_params) == {"ufknn.hidden", "ufknn.optimizer.lr", "ufknn.threshold"}


def test_a_recording_without_ground_truth_is_tracked(tmp_path, craft4):
    from cdpr_fk import LevenbergMarquardt
    from cdpr_fk.experiment import run_tracking

    gt = spiral_ground_truth(craft4, num_waypoints=3)
    data = PathData(lengths=gt.lengths, wrenches=gt.wrenches, init_pose=gt.poses[0])
    run = run_tracking(craft4, data, {"lm": LevenbergMarquardt(craft4)}, tmp_path, figures=True)
    w = pd.read_csv(tmp_path / "waypoints.csv")
    assert "x_true" not in w and "position_error_m" not in w
    assert w["converged"].all() and w["length_error_max_m"].max() < 1e-9
    assert run.metric("position_error_mean_m") is None
    assert run.metric("length_error_max_m") < 1e-9
    figures = sorted(p.stem for p in (tmp_path / "figures").glob("*.png"))
    assert figures == ["length_errors", "path_3d", "pose_track", "time_objective"]


def test_paper_is_the_default_experiment_and_yields_to_the_command_line():
    cfg = compose_config()
    assert cfg.robot.name == "craft4_paper"
    assert cfg.robot.characteristic_length == pytest.approx(0.198, abs=1e-3)
    other = compose_config("robot=craft8_measured")
    assert other.robot.name == "craft8_measured" and other.robot.characteristic_length is None
    adam = compose_config("ufknn/optimizer=adam")
    assert adam.ufknn.optimizer._target_ == "torch.optim.Adam" and adam.ufknn.optimizer.lr == 1e-3
    assert list(compose_config("solvers=[lm]").solvers) == ["lm"]
    plain = compose_config("~experiment", "robot=craft4")
    assert plain.robot.characteristic_length is None
    assert list(plain.solvers) == ["lm", "ufknn"] and plain.ufknn.warmup == "closed_form"
    # the Table 1 values are the defaults' own
    assert (plain.mu, plain.ufknn.hidden, plain.ufknn.threshold) == (50.0, 160, 0.0015)
    assert (plain.lm.max_iters, plain.lm.tol, plain.ufknn.optimizer.lr) == (2000, 1e-10, 1e-4)
    assert plain.path.num_waypoints == 50 and plain.path.mode == "fixed_tension"


def test_a_simulated_hardware_recording_through_track_py(tmp_path):
    """dataset=hardware end to end: markers -> pose, Fig. 11 figures, the §7 summary measures."""
    from cdpr_fk.data.simulate import simulate_recording

    robot = instantiate(compose_config("robot=craft4_measured").robot)
    rec = tmp_path / "rec.csv"
    simulate_recording(robot, rec, num_poses=4, seed=3)  # default noise: laser tracker, load cells
    out = tmp_path / "run"
    cfg = compose_config(
        "robot=craft4_measured", "dataset=hardware", f"dataset.path={rec}", "solvers=[lm]"
    )
    _track_module().run(cfg, out)
    s = pd.read_csv(out / "summary.csv", index_col="solver")
    for axis in "xyz":
        assert 0 <= s.loc["lm", f"orientation_error_max_deg_{axis}"] < 1.0
        assert 0 <= s.loc["lm", f"position_error_max_m_{axis}"] < 3e-3  # a few mm at most
    assert 0 <= s.loc["lm", "position_error_rel_max_pct"] < 0.1
    # the summary's hardware measures are hardware_summary's, from the same answers
    from cdpr_fk.analysis.hardware import hardware_errors, hardware_summary
    from cdpr_fk.data import load_recording

    data = load_recording(rec, robot)
    w = pd.read_csv(out / "waypoints.csv")
    pose = torch.tensor(w[POSE].to_numpy())
    tens = torch.tensor(w[[f"t_{i}" for i in range(1, 5)]].to_numpy())
    ref = hardware_summary(hardware_errors(robot, pose, tens, data.lengths, data.poses))
    for key in (
        "position_error_rel_max_pct",
        "position_error_max_m_y",
        "orientation_error_mean_deg_z",
    ):
        assert s.loc["lm", key] == pytest.approx(ref[key], rel=1e-9, abs=1e-12), key
    assert "position error / frame size, max [%]" in (out / "summary.txt").read_text()
    figures = sorted(p.stem for p in (out / "figures").glob("*.png"))
    assert {"axis_errors", "length_errors", "pose_errors"} <= set(figures)


@pytest.mark.slow
def test_a_users_own_robot_from_config_dir(tmp_path):
    """README: `python scripts/track.py --config-dir DIR robot=NAME` with DIR/robot/NAME.yaml."""
    robot_dir = tmp_path / "my_lab" / "robot"
    robot_dir.mkdir(parents=True)
    (robot_dir / "myrobot.yaml").write_text(
        "_target_: cdpr_fk.CableRobot\n"
        "name: myrobot\n"
        "exit_points: [[2.0, -1.5, 3.0], [2.0, 1.5, 3.0], [-2.0, 1.5, 3.0], [-2.0, -1.5, 3.0], [0.0, 2.0, 3.1]]\n"
        "anchor_points: [[0.1, -0.1, 0.05], [0.1, 0.1, 0.05], [-0.1, 0.1, 0.05], [-0.1, -0.1, 0.05], [0.0, 0.12, 0.0]]\n"
        "mass: 5.0\n"
        "cable: {_target_: cdpr_fk.ElasticCable, youngs_modulus: 45.0e+9, diameter: 1.0e-3}\n"
    )
    out = tmp_path / "run"
    proc = _script(
        "--config-dir",
        str(tmp_path / "my_lab"),
        "robot=myrobot",
        "solvers=[lm]",
        "path.num_waypoints=4",
        "path.radius=0.3",
        "figures=false",
        f"hydra.run.dir={out}",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    w = pd.read_csv(out / "waypoints.csv")
    assert [f"t_{i}" for i in range(1, 6)] == [
        c for c in w.columns if c.startswith("t_") and c[2:].isdigit()
    ]
    assert w["converged"].all() and w["position_error_m"].max() < 1e-9


def test_the_paper_columns_are_for_the_craft_robot_on_a_simulated_path():
    from cdpr_fk.analysis import paper_figures_for

    assert paper_figures_for("craft4_paper", recorded=False) is None  # the §6 figures
    assert paper_figures_for("craft4", recorded=False) is None
    assert paper_figures_for("craft4", recorded=True) == {}  # a recording: none
    for other in ("skycam4", "expo2015", "irma4u", "craft8_measured", "myrobot", None):
        assert paper_figures_for(other, recorded=False) == {}, other
