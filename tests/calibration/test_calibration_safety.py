"""Calibration that does not pick a swing or write a wrong robot: static samples from every
reading's rate (not cable speeds alone), and the refusal to write a robot whose parameters the
data cannot separate from the pose (``force`` writes it, with a warning). The real IRMA4U runs
(a platform swung by hand with the winches locked, with motion capture; a slow path with rests)
are skipped when absent."""

from __future__ import annotations

import importlib.util
import math
import re

import pandas as pd
import pytest
import torch
from conftest import ROOT, compose_config, load_robot

from cdpr_fk.calibration import (
    STATIC_RATES,
    CalibrationRefused,
    calibrate,
    pick_samples,
    robot_verdict,
    static_mask,
    static_samples,
    write_calibration,
)
from cdpr_fk.data import PathData, load_recording, simulate_recording

D = torch.float64
IRMA4U_DATA = ROOT.parent / "shared" / "reference" / "irma4u"
FREEMOTION = IRMA4U_DATA / "freemotion02"
needs_freemotion = pytest.mark.skipif(
    not (FREEMOTION / "recording_part1.csv").is_file(),
    reason=f"the real IRMA4U FreeMotion02 run is not here ({FREEMOTION} is absent)",
)
needs_recording = pytest.mark.skipif(
    not (IRMA4U_DATA / "recording_8_final.csv").is_file(),
    reason=f"the real IRMA4U recording is not here ({IRMA4U_DATA} is absent)",
)
LENGTHS_ONLY = {name: 1e9 for name in ("swivels", "inclinometer", "yaw", "load_cells")}
"""Rates no sensor reaches: the rule of cable speeds alone (what static_samples was)."""
SCRIPT = ROOT / "scripts" / "calibrate.py"


@pytest.fixture(scope="module")
def irma4u():
    return load_robot("irma4u")


# ---------------------------------------------------------------- static samples
def _locked_winches(moving: str):
    """10 s at 10 Hz, cable lengths constant throughout (winches locked); the platform rests
    for 3 s, swings for 4 s, rests for 3 s: only ``moving`` sees the swing."""
    time = torch.arange(0.0, 10.0, 0.1, dtype=D)
    n = len(time)
    swing = ((time > 3.0) & (time < 7.0)).to(D) * torch.sin(2 * math.pi * time / 1.6)
    size = {"swivels": (4, 0.1), "inclinometer": (2, 0.2), "yaw": (1, 0.2), "load_cells": (4, 20)}
    sensors = {}
    for name, (k, amplitude) in size.items():
        base = torch.linspace(0.5, 1.0, k, dtype=D).expand(n, k)
        sensors[name] = base + (amplitude * swing[:, None] if name == moving else 0.0)
    return PathData(lengths=torch.ones(n, 4, dtype=D), time=time, sensors=sensors)


@pytest.mark.parametrize("moving", ["swivels", "inclinometer", "yaw", "load_cells"])
def test_a_swing_with_locked_winches_is_not_static(moving):
    data = _locked_winches(moving)
    old = static_samples(data, rates=LENGTHS_ONLY)
    assert old.tolist() == [49]  # every sample looked static: the middle, mid-swing
    still = static_mask(data)
    time = data.time
    assert bool(still[time <= 1.9].all()) and bool(still[time >= 8.1].all())
    assert not bool(still[(time > 2.1) & (time < 7.9)].any())
    rows = static_samples(data).tolist()
    assert len(rows) == 2 and time[rows[0]] < 2.0 and time[rows[1]] > 8.0
    # a threshold above the swing's rate lets it through again
    fast = {moving: 1e3}
    assert static_samples(data, rates=fast).tolist() == [49]


def test_the_static_rates_are_checked_by_name():
    data = _locked_winches("swivels")
    with pytest.raises(ValueError, match=r"^static_samples: rates.swivel: not a sensor \(known: "):
        static_mask(data, rates={"swivel": 1e-3})
    with pytest.raises(
        ValueError,
        match=r"^static_samples: rates.load_cells must be a number > 0 \[unit/s\], got 0",
    ):
        static_mask(data, rates={"load_cells": 0})
    with pytest.raises(ValueError, match=r"^static_samples: rates must be a mapping"):
        static_mask(data, rates=0.002)
    with pytest.raises(ValueError, match="^static_samples: window_s must be a number > 0"):
        static_mask(data, window_s=-1.0)
    # a sensor the data lacks is not used; the config's thresholds are the library's
    still = static_mask(data.replace(sensors={"swivels": data.sensors["swivels"]}))
    assert still.tolist() == static_mask(data).tolist()
    cfg = compose_config("dataset.path=x.csv", config_name="calibrate").calibrate
    assert {"lengths": cfg.static_speed, **cfg.static_rates} == STATIC_RATES


def test_pick_samples_names_a_recording_without_a_rest():
    data = _locked_winches("swivels")
    assert pick_samples(data, None) is None and pick_samples(data, [1, 2]) == [1, 2]
    assert pick_samples(data, "static").tolist() == static_samples(data).tolist()
    with pytest.raises(
        ValueError, match=r"^calibrate.samples must be null, static or row indices, got 'rest'$"
    ):
        pick_samples(data, "rest")
    swinging = data[30:70].replace(path="swing.csv")
    with pytest.raises(ValueError) as err:
        pick_samples(swinging, "static")
    assert str(err.value) == (
        "calibrate: swing.csv: none of the 40 samples, 3.9 s is static: over ±1 s some reading"
        " (cable lengths, swivels, inclinometer, yaw or load cells) always changes faster than"
        " its threshold (calibrate.static_speed, calibrate.static_rates); record rests of a few"
        " seconds or give rows (calibrate.samples=[...])"
    )


@needs_freemotion
def test_freemotion02_static_samples_against_motion_capture(irma4u):
    """The winches hold every cable while a person swings the platform: by cable speeds every
    sample looked static and the one chosen was mid-swing (0.9 m/s, 232 deg/s); by every
    reading the static samples are the first rest's, one of them chosen, at rest."""
    data = load_recording(FREEMOTION / "recording_part1.csv", irma4u)
    vicon = pd.read_csv(FREEMOTION / "vicon_part1.csv")
    truth = torch.tensor(vicon["static"].to_numpy() == 1)
    old = static_samples(data, rates=LENGTHS_ONLY).tolist()
    assert old == [1228] and vicon["speed_m_s"][1228] > 0.9 and vicon["omega_deg_s"][1228] > 200
    still = static_mask(data)
    counts = [int((still & truth).sum()), int((still & ~truth).sum())]
    counts += [int((~still & truth).sum()), int((~still & ~truth).sum())]
    assert counts == [15, 15, 78, 2350]  # TP, FP, FN, TN against the motion capture's flag
    # every sample the rule calls static lies in the first rest (4.42-5.58 s) and is slow
    at = still.numpy()
    assert vicon["time"][at].max() < 4.75 and vicon["speed_m_s"][at].max() < 0.03
    assert vicon["omega_deg_s"][at].max() < 7.5
    rows = static_samples(data).tolist()
    assert rows == [14] and vicon["static"][14] == 1 and vicon["speed_m_s"][14] < 0.005


@needs_recording
def test_the_slow_recording_keeps_its_eight_rests(irma4u):
    data = load_recording(IRMA4U_DATA / "recording_8_final.csv", irma4u)
    old = static_samples(data, rates=LENGTHS_ONLY)
    new = static_samples(data)
    assert len(old) == len(new) == 8
    assert int((new - old).abs().max()) <= 1, (old.tolist(), new.tolist())
    assert int(static_mask(data).sum()) >= 0.99 * int(static_mask(data, rates=LENGTHS_ONLY).sum())


# ---------------------------------------------------------------- refusing a wrong robot
OFFSETS = {
    "lengths": [5e-3, -3e-3, 2e-3, -4e-3],
    "swivels": [math.radians(d) for d in (1.0, -0.5, 0.7, -1.0)],
}


@pytest.fixture(scope="module")
def files(irma4u, tmp_path_factory):
    """Two simulated static files of irma4u (every sensor, the simulator's default noise):
    12 poses spread over half the frame with raw readings off by :data:`OFFSETS` (well posed),
    5 poses within 5 % of the frame (the common length offset trades with the height)."""
    out = tmp_path_factory.mktemp("safety")
    sensors = ["swivels", "inclinometer", "load_cells"]
    for name, n, region, seed in (("spread", 12, 0.5, 5), ("huddled", 5, 0.05, 3)):
        simulate_recording(
            irma4u.replace(sensor_offsets=OFFSETS) if name == "spread" else irma4u,
            out / f"{name}.csv",
            num_poses=n,
            ground_truth="pose",
            sensors=sensors,
            region=region,
            z_range=(0.8, 1.0),
            seed=seed,
        )
    return out / "spread.csv", out / "huddled.csv"


PARAMS = ["length_offsets", "swivel_offsets"]
NUMBER = r"[0-9.e+-]+"
REFUSED = (
    rf"calibrate: length_offsets \+ pose: the calibrated poses move {NUMBER} mm and {NUMBER} deg"
    rf" \(RMS\) from the uncalibrated ones; the parameters' deviations allow at most {NUMBER} mm"
    rf" and {NUMBER} deg \(3 deviations\); the data cannot separate them: 1 combination moves"
    r" the poses by more than 1 mm or 0.25 deg per deviation, the largest \(weak, deviation"
    rf" {NUMBER} of its scale: ±{NUMBER} mm, ±{NUMBER} deg of pose\) common length offset:"
    r"( \+0\.\d\d length_offsets\[\d\]){4}; not writing robot.yaml; force=True writes it anyway"
)


def test_a_well_posed_calibration_writes_its_robot(irma4u, files, tmp_path):
    data = load_recording(files[0], irma4u)
    res = calibrate(irma4u, data, PARAMS)
    verdict = robot_verdict(res)
    assert all(m.kind == "observable" for m in res.modes)
    assert not verdict.refused and verdict.message is None and verdict.coupled == ()
    truth = torch.tensor(OFFSETS["lengths"] + OFFSETS["swivels"], dtype=D)
    assert float(((res.theta - truth) / res.std).abs().max()) <= 3.0
    # a real correction moves the poses by more than 3 deviations, towards the truth: that
    # is what makes it significant, not a reason to refuse
    assert verdict.position_move > verdict.position_allowed > 1e-3
    before = (res.poses_before[:, :3] - data.poses[:, :3]).norm(dim=-1).median()
    after = (res.poses[:, :3] - data.poses[:, :3]).norm(dim=-1).median()
    assert float(after) < 0.3 * float(before)
    written = write_calibration(res, tmp_path, tensorboard=False)
    assert "WARNING" not in written["robot.yaml"].read_text()
    assert "Every combination that moves the poses is decided by the data." in (
        written["identifiability.txt"].read_text()
    )


def test_an_ill_posed_calibration_is_refused_unless_forced(irma4u, files, tmp_path):
    res = calibrate(irma4u, load_recording(files[1], irma4u), PARAMS)
    verdict = robot_verdict(res)
    assert verdict.refused and len(verdict.coupled) == 1
    (mode,) = verdict.coupled
    assert mode.kind == "weak" and "common length offset" in mode.words
    assert mode.std * mode.position_motion > 1e-3  # its pose deviation: above 1 mm
    with pytest.raises(CalibrationRefused) as err:
        write_calibration(res, tmp_path, tensorboard=False)
    assert re.fullmatch(REFUSED, str(err.value)), str(err.value)
    move = f"move {verdict.position_move * 1e3:.3g} mm and"
    assert move in str(err.value) and err.value.verdict == verdict
    # every other file is written (the report says why), never the robot
    assert set(err.value.files) == {
        "parameters.csv",
        "poses.csv",
        "residuals.csv",
        "identifiability.txt",
        "figures/residuals.png",
    }
    assert not (tmp_path / "robot.yaml").exists() and not (tmp_path / "conf").exists()
    assert "  Refused: the data cannot separate length_offsets from the pose: 1 combination" in (
        (tmp_path / "identifiability.txt").read_text()
    )
    forced = write_calibration(res, tmp_path, tensorboard=False, force=True)
    header = forced["robot.yaml"].read_text().split("\n_target_")[0]
    assert "# WARNING: written with force=True although length_offsets + pose: the calibrated" in (
        header
    )
    assert "conf/robot/irma4u_calibrated.yaml" in forced
    with pytest.raises(ValueError, match=r"^force must be true or false, got 'yes'$"):
        write_calibration(res, tmp_path, tensorboard=False, force="yes")


def test_a_prior_decides_what_the_data_cannot(irma4u, files, tmp_path):
    data = load_recording(files[1], irma4u)
    res = calibrate(irma4u, data, PARAMS, prior={"length_offsets": 1e-3})
    verdict = robot_verdict(res)
    assert not verdict.refused and any(m.kind == "weak" for m in res.modes)
    assert math.isfinite(verdict.position_allowed)
    assert (write_calibration(res, tmp_path, tensorboard=False)["robot.yaml"]).is_file()


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("calibrate_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_script_refuses_with_one_line_and_force_writes(script, files, tmp_path, capsys):
    args = [f"dataset.path={files[1]}", "tensorboard=false", f"calibrate.parameters={PARAMS}"]
    cfg = compose_config(*(a.replace("'", "") for a in args), config_name="calibrate")
    with pytest.raises(SystemExit) as exit_:
        script.main.__wrapped__(cfg, tmp_path / "refused")
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("calibrate: length_offsets + pose: ")
    assert err.endswith("; not writing robot.yaml; calibrate.force=true writes it anyway\n")
    assert (tmp_path / "refused" / "identifiability.txt").is_file()
    assert not (tmp_path / "refused" / "robot.yaml").exists()
    cfg = compose_config(
        *(a.replace("'", "") for a in args), "calibrate.force=true", config_name="calibrate"
    )
    res = script.main.__wrapped__(cfg, tmp_path / "forced")
    assert robot_verdict(res).refused
    assert "# WARNING: written with calibrate.force=true although length_offsets + pose" in (
        (tmp_path / "forced" / "robot.yaml").read_text()
    )
    assert "not separated from the pose" in capsys.readouterr().out


@needs_freemotion
def test_freemotion02_length_offsets_are_refused(irma4u, tmp_path):
    """Swivel and length offsets at the swung run's rest: the common length offset runs off
    (the poses move about 26 cm, the loss drops 90 %) — refused without force; the swivel
    offsets alone are written."""
    data = load_recording(FREEMOTION / "recording_part1.csv", irma4u)
    rows = static_samples(data)
    res = calibrate(irma4u, data, ["swivel_offsets", "length_offsets"], samples=rows)
    assert res.loss_after < 0.5 * res.loss_before
    with pytest.raises(CalibrationRefused) as err:
        write_calibration(res, tmp_path, tensorboard=False)
    verdict = err.value.verdict
    assert str(err.value).startswith("calibrate: length_offsets + pose: the calibrated poses move")
    assert verdict.position_move > 0.2 and "common length offset" in verdict.coupled[0].words
    assert not (tmp_path / "robot.yaml").exists()
    good = calibrate(irma4u, data, ["swivel_offsets"], samples=rows)
    assert not robot_verdict(good).refused
    assert write_calibration(good, tmp_path / "ok", tensorboard=False)["robot.yaml"].is_file()
