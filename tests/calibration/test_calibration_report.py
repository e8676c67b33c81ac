"""A calibration run's files: the robot config round trip, write_calibration's files and columns,
the report's words and units, the residual figure of many samples, an interrupted write, and
scripts/calibrate.py (a bad prior: exit 2, Ctrl-C: exit 130, each with one line; end to end,
tracking with the calibrated robot). Tests on IRMA4U's real static poses skip without them."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import os

import pandas as pd
import pytest
import torch
import yaml
from conftest import CONF, ROOT, compose_config, load_robot, run_script
from hydra.utils import instantiate
from omegaconf import OmegaConf

from cdpr_fk import CableRobot, ElasticCable, RigidCable
from cdpr_fk.calibration import (
    CalibrationRefused,
    Mode,
    calibrate,
    calibration_summary,
    identifiability_report,
    report,
    robot_yaml,
    solve,
    write_calibration,
)
from cdpr_fk.data import load_recording, simulate_recording

IRMA4U_DATA = ROOT.parent / "shared" / "reference" / "irma4u"
STATIC = IRMA4U_DATA / "static_8_final.csv"
needs_irma4u_data = pytest.mark.skipif(
    not STATIC.is_file(), reason=f"the real IRMA4U static poses are not here ({STATIC} is absent)"
)
SCRIPT = ROOT / "scripts" / "calibrate.py"
TRACK = ROOT / "scripts" / "track.py"
POSE = ["x", "y", "z", "phi", "theta", "psi"]
FILES = {
    "parameters.csv",
    "poses.csv",
    "residuals.csv",
    "identifiability.txt",
    "robot.yaml",
    "conf/robot/irma4u_calibrated.yaml",
    "figures/residuals.png",
    "tensorboard",
}
OFFSETS = {
    "lengths": [1.5e-3, -2e-3, 1e-05, 0.0],
    "swivels": [0.01, -0.005, 3e-07, -0.0123456789012345],
    "inclinometer": [1e-3, -2e-4],
    "load_cell_gains": [0.02, -0.01, 0.0, 5e-3],
}


@pytest.fixture(scope="module")
def irma4u():
    return load_robot("irma4u")


@pytest.fixture(scope="module")
def simulated(irma4u, tmp_path_factory):
    """10 static poses of irma4u with swivels, inclinometer and load cells (the default noise)."""
    path = tmp_path_factory.mktemp("sim") / "static.csv"
    sensors = ["swivels", "inclinometer", "load_cells"]
    simulate_recording(irma4u, path, ground_truth="pose", num_poses=10, sensors=sensors, seed=5)
    return path, load_recording(path, irma4u)


@pytest.fixture(scope="module")
def result(irma4u, simulated):
    return calibrate(irma4u, simulated[1], ["swivel_offsets"])


# ---------------------------------------------------------------------------- robot YAML
def assert_same_robot(a: CableRobot, b: CableRobot) -> None:
    """Every constructor argument equal, exactly."""
    for name in ("exit_points", "anchor_points", "com"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert (a.markers is None) == (b.markers is None)
    if a.markers is not None:
        assert torch.equal(a.markers, b.markers)
    assert (a.mass, a.gravity, a.tension_bounds) == (b.mass, b.gravity, b.tension_bounds)
    assert (a.characteristic_length, a._explicit_r) == (b.characteristic_length, b._explicit_r)
    assert type(a.cable_spec) is type(b.cable_spec)
    if isinstance(a.cable_spec, ElasticCable):
        for name in ("youngs_modulus", "diameter", "drum_length"):
            assert torch.equal(getattr(a.cable_spec, name), getattr(b.cable_spec, name)), name
    specs = [None if p is None else p.specs for p in (a.pulleys, b.pulleys)]
    assert specs[0] == specs[1]
    assert a.sensor_std == b.sensor_std
    assert a.sensor_offsets == b.sensor_offsets
    assert a.name == b.name


def _robots(irma4u):
    craft = load_robot("craft4_measured")
    specs = list(irma4u.pulleys.specs)
    mixed = irma4u.replace(
        pulleys=[specs[0], None, specs[2], specs[3]],
        cable=ElasticCable([45e9, 46e9, 47e9, 48e9], 1.5e-3, [0.1, 0.2, 0.0, 1e-05]),
        characteristic_length=0.3,
        sensors={"lengths": 1e-3, "load_cells": 2.5},
        # cable 2 has no pulley: its swivel offset must be 0
        sensor_offsets={**OFFSETS, "swivels": [0.01, 0.0, 3e-07, -0.0123456789012345]},
        name="irma4u: mixed (test)",
    )
    return {
        "irma4u_offsets": irma4u.replace(sensor_offsets=OFFSETS),
        "craft4_measured": craft,
        "mixed": mixed,
    }


@pytest.mark.parametrize("which", ["irma4u_offsets", "craft4_measured", "mixed"])
def test_the_robot_yaml_instantiates_to_the_same_robot(irma4u, which):
    robot = _robots(irma4u)[which]
    text = robot_yaml(robot, header="a header\nof two lines")
    assert text.startswith("# a header\n# of two lines\n_target_: cdpr_fk.CableRobot\n")
    plain = yaml.safe_load(text)  # YAML 1.1: every number is read as a number
    assert_same_robot(instantiate(OmegaConf.create(plain)), robot)
    for key in ("mass", "gravity"):
        assert isinstance(plain[key], float), key
    assert all(isinstance(v, float) for vs in plain["sensor_offsets"].values() for v in vs)
    assert plain["characteristic_length"] == (0.3 if which == "mixed" else None)


def test_the_robot_yaml_writes_floats_that_yaml_1_1_reads_as_floats(irma4u):
    text = robot_yaml(_robots(irma4u)["mixed"])
    assert "youngs_modulus: [45000000000.0, 46000000000.0, 47000000000.0, 48000000000.0]" in text
    assert "drum_length: [0.1, 0.2, 0.0, 1.0e-05]" in text
    assert "lengths: [0.0015, -0.002, 1.0e-05, 0.0]" in text
    assert "e9" not in text and "\n  - null\n" in text
    assert 'name: "irma4u: mixed (test)"' in text
    plain = yaml.safe_load(text)
    assert plain["cable"]["drum_length"] == [0.1, 0.2, 0.0, 1e-05]
    assert plain["pulleys"][1] is None


def test_the_robot_yaml_through_a_config_dir(irma4u, tmp_path):
    """As ``--config-dir DIR robot=NAME`` composes it: DIR/robot/NAME.yaml on the search path."""
    robot = load_robot("craft4_measured").replace(sensor_offsets={"lengths": [1e-3, 0, 0, 2e-3]})
    (tmp_path / "robot").mkdir()
    (tmp_path / "robot" / "mine.yaml").write_text(robot_yaml(robot))
    cfg = compose_config(f"hydra.searchpath=[file://{tmp_path}]", "robot=mine")
    assert_same_robot(instantiate(cfg.robot), robot)


def test_the_robot_yaml_refuses_a_cable_model_it_cannot_write(irma4u):
    class MyCable(RigidCable):
        pass

    with pytest.raises(ValueError) as err:
        robot_yaml(irma4u.replace(cable=MyCable()))
    assert str(err.value) == (
        "robot_yaml: cannot write a MyCable cable (RigidCable and ElasticCable only)"
    )


# ---------------------------------------------------------------------------- write_calibration
def test_write_calibration_writes_every_file_and_column(irma4u, result, tmp_path):
    files = write_calibration(result, tmp_path)
    assert set(files) == FILES
    assert all(path.exists() for path in files.values())
    p = pd.read_csv(files["parameters.csv"])
    assert list(p.columns) == ["name", "index", "value", "std", "unit"]
    assert p.to_dict("records") == result.table()  # exactly: floats are written as repr
    assert p["index"].tolist() == [1, 2, 3, 4] and set(p["unit"]) == {"rad"}
    poses = pd.read_csv(files["poses.csv"])
    assert list(poses.columns) == ["sample", *POSE, "t_1", "t_2", "t_3", "t_4"]
    assert poses["sample"].tolist() == list(range(10))
    got = torch.tensor(poses[POSE + ["t_1", "t_2", "t_3", "t_4"]].to_numpy())
    want = torch.cat([result.poses, result.tensions], -1)
    torch.testing.assert_close(got, want, atol=0, rtol=0)
    r = pd.read_csv(files["residuals.csv"])
    assert list(r.columns) == ["sample", "sensor", "unit", "rms_before", "rms_after"]
    sensors = ["lengths", "equilibrium", "swivels", "inclinometer", "load_cells"]
    assert r["sensor"].tolist() == sensors * 10 and r["sample"].tolist() == sorted(
        list(range(10)) * 5
    )
    swivels = r[r["sensor"] == "swivels"]
    rms = torch.sqrt((result.after["swivels"][0] ** 2).mean(-1))
    torch.testing.assert_close(torch.tensor(swivels["rms_after"].to_numpy()), rms, atol=0, rtol=0)
    assert set(swivels["unit"]) == {"rad"}
    assert files["figures/residuals.png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    robot = instantiate(OmegaConf.load(files["robot.yaml"]))
    assert_same_robot(robot, result.robot)
    calibrated = instantiate(OmegaConf.load(files["conf/robot/irma4u_calibrated.yaml"]))
    assert_same_robot(calibrated, result.robot.replace(name="irma4u_calibrated"))
    assert not list(tmp_path.rglob("*.tmp"))


def test_write_calibration_logs_tensorboard_scalars(result, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    files = write_calibration(result, tmp_path)
    events = EventAccumulator(str(files["tensorboard"])).Reload()
    scalars = {tag: events.Scalars(tag)[0].value for tag in events.Tags()["scalars"]}
    assert scalars["calibrate/loss_before"] == pytest.approx(result.loss_before, rel=1e-6)
    assert scalars["calibrate/loss_after"] == pytest.approx(result.loss_after, rel=1e-6)
    for i in range(1, 5):
        value = float(result.theta[i - 1])
        assert scalars[f"calibrate/swivel_offsets_{i}"] == pytest.approx(value, rel=1e-6)
        assert f"calibrate/swivel_offsets_{i}_std" in scalars
    for sensor in ("lengths", "swivels", "load_cells"):
        for when in ("before", "after"):
            assert f"calibrate/{sensor}_median_rms_{when}" in scalars


def test_write_calibration_with_sample_ids_and_without_tensorboard(result, tmp_path):
    ids = [100 + 7 * k for k in range(10)]
    files = write_calibration(result, tmp_path, sample_ids=ids, tensorboard=False)
    assert "tensorboard" not in files and not (tmp_path / "tensorboard").exists()
    assert pd.read_csv(files["poses.csv"])["sample"].tolist() == ids
    assert pd.read_csv(files["residuals.csv"])["sample"].unique().tolist() == ids
    # a name that is no config option name: the calibrated config's is made one
    named = dataclasses.replace(result, robot=result.robot.replace(name="my robot (v2)"))
    files = write_calibration(named, tmp_path / "named", tensorboard=False)
    path = files["conf/robot/my_robot_v2_calibrated.yaml"]
    assert yaml.safe_load(path.read_text())["name"] == "my_robot_v2_calibrated"
    assert yaml.safe_load(files["robot.yaml"].read_text())["name"] == "my robot (v2)"
    with pytest.raises(ValueError) as err:
        write_calibration(result, tmp_path, sample_ids=ids[:3])
    assert str(err.value) == (
        "write_calibration: sample_ids has 3 entries but the calibration used 10 samples"
    )


def test_the_report_says_what_the_data_cannot_decide(irma4u, simulated, result):
    text = identifiability_report(result)
    assert "Singular values of the scaled reduced parameter Jacobian" in text
    assert "swivel_offsets 0.25 deg" in text and "observable, deviation" in text
    for k in range(1, 5):
        assert f"swivel_offsets[{k}]" in text
    assert "lengths" in text and "→" in text
    # a weak mode: its sentence and what it trades with
    weak = Mode(torch.ones(4) / 2, 1e-3, 3.2, "weak", "common: +0.50 a ↔ poses move by 1 mm in z")
    text = identifiability_report(dataclasses.replace(result, modes=[weak]))
    assert "  1. weak, deviation 3.2: common: +0.50 a\n" in text
    assert "The data cannot decide this combination well: its deviation is 3.2 times" in text
    assert "(poses move by 1 mm in z)" in text
    # unobservable length offsets, decided by a prior alone
    prior = calibrate(irma4u, simulated[1], ["length_offsets"], [], prior={"length_offsets": 5e-3})
    n = sum(m.kind == "unobservable" for m in prior.modes)
    assert n >= 1
    text = identifiability_report(prior)
    assert text.count("The data cannot decide this combination at all") == n
    assert text.count(". unobservable, deviation unbounded: ") == n
    assert "prior: length_offsets 0.005" in text
    summary = calibration_summary(prior)
    assert summary.count("unobservable (deviation unbounded of its scale): ") == n


def test_the_summary_is_in_mm_deg_and_percent_next_to_what_robot_yaml_holds(irma4u, result):
    theta = torch.tensor([1e-3, math.radians(0.5), 0.03], dtype=torch.float64)
    layout = dataclasses.replace(
        result.layout,
        labels=(("length_offsets", 1), ("swivel_offsets", 1), ("load_cell_gains", 1)),
        units=("m", "rad", "-"),
    )
    offsets = {"lengths": [1e-3, 0, 0, 0], "swivels": [math.radians(0.5), 0, 0, 0]}
    robot = irma4u.replace(sensor_offsets={**offsets, "load_cell_gains": [0.03, 0, 0, 0]})
    fake = dataclasses.replace(
        result, layout=layout, theta=theta, std=theta / 10, modes=[], robot=robot
    )
    lines = calibration_summary(fake).splitlines()
    assert lines[0].endswith(
        "(shown in mm, deg, %; robot.yaml's sensor_offsets and parameters.csv are in SI: m, rad, -)"
    )
    assert (
        lines[1].split()
        == (
            "length_offsets[1] +1.0000 ± 0.1000 mm -> robot.yaml sensor_offsets.lengths[1] = +0.001 m"
        ).split()
    )
    assert (
        lines[2].split()
        == (
            "swivel_offsets[1] +0.5000 ± 0.0500 deg -> robot.yaml sensor_offsets.swivels[1] ="
            " +0.00872665 rad"
        ).split()
    )
    assert (
        lines[3].split()
        == (
            "load_cell_gains[1] +3.0000 ± 0.3000 % -> robot.yaml sensor_offsets.load_cell_gains[1] ="
            " +0.03 -"
        ).split()
    )
    text = identifiability_report(fake)
    assert "\n".join(lines[1:4]) in text
    assert "Estimates (± one standard deviation; shown in mm, deg, %; robot.yaml's" in text


def test_the_report_gives_the_effective_samples_and_the_repeats(result):
    summary = calibration_summary(result)
    assert "effective samples: all 10 (no significant correlation between consecutive ones)" in (
        summary
    )
    modes = [
        dataclasses.replace(m, correlation_time=t)
        for m, t in zip(result.modes, (4, 2, 1, 1), strict=True)
    ]
    repeated = dataclasses.replace(result, modes=modes, repeats=torch.tensor([[10, 2], [11, 4]]))
    summary = calibration_summary(repeated)
    assert (
        "effective samples per mode: 2.5–10 of 10 (consecutive samples are correlated:"
        " deviations × 1–2)" in summary
    )
    line = "data rows 11 (= 3), 12 (= 5) (1-based; each repeats an earlier row exactly)"
    assert f"repeated readings counted once: {line}" in summary
    text = identifiability_report(repeated)
    assert f"Repeated readings counted once: {line}" in text
    assert "correlation time 4: 2.5 effective samples of 10 (deviation × 2)" in text


def _tiled(result, k):
    """``result`` with its per-sample residuals repeated to ``k`` samples."""
    reps = -(-k // len(result.samples))

    def tile(fit):
        return {n: (r.repeat(reps, 1)[:k], *rest) for n, (r, *rest) in fit.items()}

    return dataclasses.replace(
        result, samples=torch.arange(k), before=tile(result.before), after=tile(result.after)
    )


def test_the_figure_of_many_samples_is_a_few_curves_that_keep_every_spike(result):
    k = 9001
    many = _tiled(result, k)
    spike = many.after["swivels"][0].clone()
    spike[4321] = math.radians(3.0)  # one sample 3 deg off on every swivel
    many.after["swivels"] = (spike, *many.after["swivels"][1:])
    fig = report._residual_figure(many, list(range(k)))
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 5
    step = math.ceil(k / report.FIGURE_POINTS)  # 5: the largest of every 5 samples
    for ax in axes:
        assert not ax.patches and len(ax.get_xticks()) < 20  # no bar, no label per sample
        lines = ax.get_lines()
        assert [line.get_label() for line in lines] == ["before", "after"]
        assert all(len(line.get_xdata()) == math.ceil(k / step) for line in lines)
        assert ax.get_title().endswith(f"(largest of every {step} samples)")
    swivels = next(ax for ax in axes if ax.get_title().startswith("swivels"))
    after = swivels.get_lines()[1]
    assert max(after.get_ydata()) == pytest.approx(3.0, rel=1e-12)  # [deg]: the spike is kept
    assert after.get_xdata()[4321 // step] == 4320  # at the first sample of its run
    # few samples: a labelled bar pair per sample
    fig = report._residual_figure(result, list(range(10)))
    ax = fig.axes[0]
    assert len(ax.patches) == 20 and [t.get_text() for t in ax.get_xticklabels()][:2] == ["0", "1"]


def test_the_residual_table_of_many_samples(result):
    many = _tiled(result, 25)
    table = report._residual_table(many, list(range(100, 125)))
    assert len(table) == 25 * 5 and table["sample"].tolist()[:6] == [100] * 5 + [101]
    rms = torch.sqrt((many.after["load_cells"][0] ** 2).mean(-1))
    got = table[table["sensor"] == "load_cells"]["rms_after"].to_numpy()
    torch.testing.assert_close(torch.tensor(got), rms, atol=0, rtol=0)


def test_an_interrupted_write_leaves_no_robot_yaml(result, tmp_path, monkeypatch):
    """Not an earlier run's either: the calibrated robot's files are removed first and
    written last; no ``.tmp`` is left."""
    (tmp_path / "conf" / "robot").mkdir(parents=True)
    for stale in ("robot.yaml", "conf/robot/irma4u_calibrated.yaml"):
        (tmp_path / stale).write_text("# an earlier run's\n")

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "_residual_figure", interrupt)
    with pytest.raises(KeyboardInterrupt):
        write_calibration(result, tmp_path, tensorboard=False)
    assert not (tmp_path / "robot.yaml").exists()
    assert not (tmp_path / "conf" / "robot" / "irma4u_calibrated.yaml").exists()
    assert (tmp_path / "parameters.csv").is_file() and not list(tmp_path.rglob("*.tmp"))
    monkeypatch.undo()
    # a write interrupted inside write_atomic: neither the file nor its .tmp
    monkeypatch.setattr(os, "replace", lambda *a: interrupt())
    with pytest.raises(KeyboardInterrupt):
        write_calibration(result, tmp_path / "again", tensorboard=False)
    assert list((tmp_path / "again").rglob("*")) == []


def test_a_weak_calibration_says_so_in_its_robot_yaml(result, tmp_path):
    weak = Mode(torch.ones(4) / 2, 1e-3, 3.2, "weak", "common: +0.50 a ↔ poses move")
    files = write_calibration(
        dataclasses.replace(result, modes=[weak]), tmp_path, tensorboard=False
    )
    text = files["robot.yaml"].read_text()
    assert "\n# WARNING: 1 weakly observable combination(s) of these values: see" in text
    ok = write_calibration(result, tmp_path / "ok", tensorboard=False)["robot.yaml"]
    assert "WARNING" not in ok.read_text()


@needs_irma4u_data
def test_write_calibration_on_the_real_static_poses(irma4u, tmp_path):
    data = load_recording(STATIC, irma4u)
    res = calibrate(irma4u, data, ["swivel_offsets", "length_offsets"])
    # the length offsets trade with the poses: refused without force (test_calibration_safety)
    with pytest.raises(CalibrationRefused, match=r"^calibrate: length_offsets \+ pose: "):
        write_calibration(res, tmp_path, data.samples[res.samples], tensorboard=False)
    assert not (tmp_path / "robot.yaml").exists()
    files = write_calibration(
        res, tmp_path, data.samples[res.samples], tensorboard=False, force=True
    )
    assert "# WARNING: written with force=True although length_offsets + pose: " in (
        files["robot.yaml"].read_text()
    )
    table = pd.read_csv(STATIC)
    assert pd.read_csv(files["poses.csv"])["sample"].tolist() == table["sample"].tolist()
    text = files["identifiability.txt"].read_text()
    kinds = {m.kind for m in res.modes}
    assert kinds == {"observable", "weak"}
    for kind in kinds:
        assert f". {kind}, deviation" in text
    assert "The data cannot decide this combination well" in text
    assert "common length offset" in text


# ---------------------------------------------------------------------------- the script
_run = run_script


@pytest.fixture(scope="module")
def script():
    """scripts/calibrate.py as a module (its ``main.__wrapped__``: without Hydra, here)."""
    spec = importlib.util.spec_from_file_location("calibrate_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


PRIOR_EXPECTED = (
    "calibrate: calibrate.prior must be a mapping {group: deviation} in the group's unit, e.g."
    " {length_offsets: 0.005} [m] or {swivel_offsets: 0.002} [rad], or null; got "
)


@pytest.mark.parametrize(
    ("override", "shown"), [("[0.01]", "[0.01]"), ("0.01", "0.01"), ("abc", "'abc'")]
)
def test_a_bad_prior_exits_2_with_one_line(script, simulated, tmp_path, capsys, override, shown):
    cfg = compose_config(
        f"dataset.path={simulated[0]}", f"calibrate.prior={override}", config_name="calibrate"
    )
    with pytest.raises(SystemExit) as exit_:
        script.main.__wrapped__(cfg, tmp_path)
    assert exit_.value.code == 2
    assert capsys.readouterr().err == PRIOR_EXPECTED + shown + "\n"
    assert not list(tmp_path.iterdir())


def test_a_prior_number_in_a_config_file_exits_2_with_one_line(script, simulated, tmp_path, capsys):
    text = (CONF / "calibrate.yaml").read_text()
    assert "  prior: null " in text
    (tmp_path / "mine.yaml").write_text(text.replace("  prior: null ", "  prior: 0.01 "))
    cfg = compose_config(
        f"hydra.searchpath=[file://{CONF}]",
        f"dataset.path={simulated[0]}",
        config_name="mine",
        conf_dir=tmp_path,
    )
    assert cfg.calibrate.prior == 0.01
    with pytest.raises(SystemExit) as exit_:
        script.main.__wrapped__(cfg, tmp_path / "run")
    assert exit_.value.code == 2 and capsys.readouterr().err == PRIOR_EXPECTED + "0.01\n"
    # a mapping works: the prior is a deviation per group, in its unit
    cfg = compose_config(
        f"dataset.path={simulated[0]}",
        "calibrate.prior={swivel_offsets:0.01}",
        "tensorboard=false",
        config_name="calibrate",
    )
    res = script.main.__wrapped__(cfg, tmp_path / "run")
    assert res.prior == {"swivel_offsets": 0.01} and (tmp_path / "run" / "robot.yaml").is_file()
    assert "-> robot.yaml sensor_offsets.swivels[1] = " in capsys.readouterr().out


INTERRUPTED = "calibrate: interrupted; no robot.yaml from an unfinished run\n"


@pytest.mark.parametrize("where", ["solve", "figure"])
def test_ctrl_c_exits_130_with_one_line_and_no_robot_yaml(
    script, simulated, tmp_path, capsys, monkeypatch, where
):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    module, name = (solve, "_step") if where == "solve" else (report, "_residual_figure")
    monkeypatch.setattr(module, name, interrupt)
    cfg = compose_config(
        f"dataset.path={simulated[0]}", "tensorboard=false", config_name="calibrate"
    )
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exit_:
        script.main.__wrapped__(cfg, out)
    assert exit_.value.code == 130
    assert capsys.readouterr().err == INTERRUPTED
    assert not (out / "robot.yaml").exists() and not list(out.rglob("*.tmp"))
    if where == "solve":
        assert not out.exists()  # nothing written from an unfinished solve
    else:
        assert (out / "parameters.csv").is_file()


def test_the_calibrate_config_defaults():
    cfg = compose_config("dataset.path=x.csv", config_name="calibrate")
    assert cfg.robot.name == "irma4u" and cfg.dataset._target_ == "cdpr_fk.data.load_recording"
    assert OmegaConf.to_container(cfg.calibrate) == {
        "parameters": ["swivel_offsets"],
        "sensors": None,
        "samples": None,
        "static_speed": 2e-3,
        "static_window_s": 1.0,
        "static_rates": {"swivels": 2e-3, "inclinometer": 0.02, "yaw": 0.02, "load_cells": 5.0},
        "force": False,
        "prior": None,
        "max_iters": 100,
        "tol": 1e-10,
    }
    assert cfg.tensorboard is True
    assert len(SCRIPT.read_text().splitlines()) <= 60
    assert (CONF / "calibrate.yaml").is_file()


@pytest.mark.slow
def test_the_script_end_to_end(irma4u, simulated, tmp_path):
    path, data = simulated
    out = tmp_path / "run"
    proc = _run(SCRIPT, f"dataset.path={path}", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "swivel_offsets[4]" in proc.stdout and "deg" in proc.stdout
    assert f"--config-dir {out}/conf robot=irma4u_calibrated" in proc.stdout
    p = pd.read_csv(out / "parameters.csv")
    assert p["name"].tolist() == ["swivel_offsets"] * 4
    assert p["index"].tolist() == [1, 2, 3, 4] and set(p["unit"]) == {"rad"}
    text = (out / "identifiability.txt").read_text()
    for kind in {m.kind for m in calibrate(irma4u, data, ["swivel_offsets"]).modes}:
        assert f". {kind}, deviation" in text
    for name in FILES:
        assert (out / name).exists(), name


@pytest.mark.slow
def test_an_unobservable_request_exits_2_with_one_line(simulated, tmp_path):
    args = [f"dataset.path={simulated[0]}", f"hydra.run.dir={tmp_path / 'run'}"]
    proc = _run(
        SCRIPT, *args, "calibrate.parameters=[length_offsets]", "calibrate.sensors=[]", cwd=tmp_path
    )
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("calibrate: the data cannot determine ")
    assert lines[0].endswith("or give a prior for them (prior={group: deviation})")
    proc = _run(SCRIPT, *args, "calibrate.samples=resting", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        "calibrate: calibrate.samples must be null, static or row indices, got 'resting'"
    )


@pytest.mark.slow
def test_the_script_refuses_a_bad_prior_and_stops_on_ctrl_c(simulated, tmp_path):
    """Through the real entry (Hydra's main, in a fresh process): a list prior exits 2 with
    one line; Ctrl-C in the joint solve (its step raising KeyboardInterrupt) exits 130 with
    one line and writes nothing."""
    args = [f"dataset.path={simulated[0]}", f"hydra.run.dir={tmp_path / 'run'}"]
    proc = _run(SCRIPT, *args, "calibrate.prior=[0.01]", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr == PRIOR_EXPECTED + "[0.01]\n"
    wrapper = tmp_path / "interrupted.py"
    wrapper.write_text(
        "import runpy, sys\n"
        "from cdpr_fk.calibration import solve\n"
        "def interrupt(*args, **kwargs):\n"
        "    raise KeyboardInterrupt\n"
        "solve._step = interrupt\n"
        f"sys.argv[0] = {str(SCRIPT)!r}\n"
        f"runpy.run_path({str(SCRIPT)!r}, run_name='__main__')\n"
    )
    out = tmp_path / "stopped"
    proc = _run(wrapper, f"dataset.path={simulated[0]}", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 130 and proc.stderr == INTERRUPTED, proc.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == [".hydra", "calibrate.log"]


@pytest.mark.slow
@needs_irma4u_data
def test_track_py_runs_with_the_calibrated_robot(tmp_path):
    out = tmp_path / "cal"
    proc = _run(SCRIPT, f"dataset.path={STATIC}", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    few = tmp_path / "few.csv"
    pd.read_csv(STATIC).head(3).to_csv(few, index=False)
    track = tmp_path / "track"
    proc = _run(
        TRACK,
        "--config-dir",
        str(out / "conf"),
        "robot=irma4u_calibrated",
        "dataset=hardware",
        f"dataset.path={few}",
        "solvers=[lm]",
        "figures=false",
        "tensorboard=false",
        f"hydra.run.dir={track}",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    w = pd.read_csv(track / "waypoints.csv")
    assert len(w) == 3 and w["converged"].all()
    used = OmegaConf.load(track / ".hydra" / "config.yaml").robot
    assert used.name == "irma4u_calibrated"
    theta = pd.read_csv(out / "parameters.csv")["value"].tolist()
    assert list(used.sensor_offsets.swivels) == theta  # the offsets as calibrated, exactly
