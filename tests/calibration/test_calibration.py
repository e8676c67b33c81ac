"""Self-calibration: recovery of known offsets on a simulated pulley robot, honest
identifiability (refusal, weak modes), deviations that account for correlated samples and
repeated rows, the prior's checks, and IRMA4U's real static poses and recording (skipped
without them)."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import pandas as pd
import pytest
import torch
from conftest import load_robot

from cdpr_fk import LevenbergMarquardt, flag_result
from cdpr_fk.calibration import (
    ParameterLayout,
    autocorrelation_time,
    calibrate,
    check_prior,
    static_samples,
)
from cdpr_fk.data import PathData, load_recording, simulate_recording
from cdpr_fk.data.paths import frame_centre
from cdpr_fk.loops import PathTracker

D = torch.float64
IRMA4U_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "reference" / "irma4u"
SWIVELS_PUBLISHED_DEG = (0.61, -0.10, 0.27, -0.54)  # an independent joint calibration


@pytest.fixture(scope="module")
def irma4u():
    return load_robot("irma4u")


@pytest.fixture(scope="module")
def simulated(irma4u, tmp_path_factory):
    """27 static poses of irma4u, readings with known offsets (lengths mm, swivels deg) and
    noise (0.3 mm, 0.05 deg swivels and inclinometer, 1 N load cells)."""
    path = tmp_path_factory.mktemp("cal") / "static.csv"
    simulate_recording(
        irma4u,
        path,
        num_poses=27,
        ground_truth="pose",
        sensors=["swivels", "inclinometer", "load_cells"],
        tension_noise=0.0,
        swivel_noise=0.0,
        inclinometer_noise=0.0,
        region=0.5,
        z_range=(0.6, 1.2),
        seed=4,
    )
    truth = load_recording(path, irma4u)
    gen = torch.Generator().manual_seed(7)
    n = len(truth)

    def noise(k, std):
        return torch.randn(n, k, generator=gen, dtype=D) * std

    dl = torch.tensor([5e-3, -3e-3, 2e-3, -4e-3], dtype=D)
    ds = torch.deg2rad(torch.tensor([1.0, -0.5, 0.7, -1.0], dtype=D))
    sensors = dict(truth.sensors)
    sensors["swivels"] = sensors["swivels"] - ds + noise(4, math.radians(0.05))
    sensors["inclinometer"] = sensors["inclinometer"] + noise(2, math.radians(0.05))
    sensors["load_cells"] = sensors["load_cells"] + noise(4, 1.0)
    raw = truth.replace(lengths=truth.lengths - dl + noise(4, 0.3e-3), sensors=sensors)
    return truth, raw, dl, ds


def test_known_offsets_are_recovered_within_their_deviations(irma4u, simulated):
    truth, raw, dl, ds = simulated
    res = calibrate(irma4u, raw, ["length_offsets", "swivel_offsets"])
    assert res.converged
    lengths, swivels = res.theta[:4], res.theta[4:]
    assert float((lengths - dl).abs().max()) <= 1e-3
    assert float((swivels - ds).abs().max()) <= math.radians(0.06)
    z = (res.theta - torch.cat([dl, ds])).abs() / res.std
    assert float(z.max()) <= 3.0, z.tolist()
    error = torch.linalg.vector_norm(res.poses[:, :3] - truth.poses[:, :3], dim=-1)
    assert float(error.median()) <= 1.5e-3
    before = LevenbergMarquardt(irma4u).solve(raw.lengths, sensors=raw.sensors)
    error0 = torch.linalg.vector_norm(before.pose[:, :3] - truth.poses[:, :3], dim=-1)
    assert float(error.median()) < 0.5 * float(error0.median())
    # the calibrated robot corrects raw readings: FK alone then lands near the truth too
    lhat = raw.lengths + torch.tensor(res.robot.sensor_offsets["lengths"], dtype=D)
    rows = [r["name"] for r in res.table()]
    assert rows == ["length_offsets"] * 4 + ["swivel_offsets"] * 4
    torch.testing.assert_close(lhat, raw.lengths + res.theta[:4], atol=1e-15, rtol=0)


def test_lengths_alone_cannot_see_the_length_offsets(irma4u, simulated):
    _, raw, _, _ = simulated
    with pytest.raises(ValueError, match=r"calibrate: the data cannot determine .*length_offsets"):
        calibrate(irma4u, raw, ["length_offsets"], sensors=[])
    # a prior decides them (towards zero), and the result says how little the data knows
    res = calibrate(irma4u, raw, ["length_offsets"], sensors=[], prior={"length_offsets": 0.01})
    assert res.prior == {"length_offsets": 0.01}
    assert sum(m.kind == "unobservable" for m in res.modes) == 4
    assert float(res.theta.abs().max()) < 1e-6  # nothing in the data moves them


def test_bad_requests_are_refused_by_name(irma4u, simulated):
    _, raw, _, _ = simulated
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['mass_offsets'\]"):
        calibrate(irma4u, raw, ["mass_offsets"])
    with pytest.raises(ValueError, match="load_cell_gains needs the 'load_cells' sensor"):
        calibrate(irma4u, raw, ["load_cell_gains"], sensors=["swivels"])
    with pytest.raises(ValueError, match=r"the data has no \['yaw'\] readings"):
        calibrate(irma4u, raw, ["swivel_offsets"], sensors=["swivels", "yaw"])
    with pytest.raises(ValueError, match=r"samples must be row indices in \[0, 27\)"):
        calibrate(irma4u, raw, ["swivel_offsets"], samples=[0, 99])
    with pytest.raises(ValueError, match="prior for 'swivel_offsets', which is not estimated"):
        calibrate(irma4u, raw, ["length_offsets"], prior={"swivel_offsets": 0.01})
    layout = ParameterLayout.build(irma4u, ["swivel_offsets", "length_offsets"], ["swivels"])
    assert layout.names == ("length_offsets", "swivel_offsets") and layout.size == 8


def test_static_samples_of_a_recording():
    time = torch.arange(0.0, 10.0, 0.1, dtype=D)
    lengths = torch.ones(len(time), 4, dtype=D)
    lengths[30:60] += (time[30:60] - 3.0)[:, None] * 0.05  # moving at 5 cm/s for 3 s
    lengths[60:] += 0.15
    data = PathData(lengths=lengths, time=time)
    rows = static_samples(data, speed=2e-3, window_s=0.5).tolist()
    assert len(rows) == 2 and rows[0] < 30 and rows[1] > 60
    with pytest.raises(ValueError, match="static_samples: speed must be a number > 0"):
        static_samples(data, speed=0.0)


# ---------------------------------------------------------------- IRMA4U, real static poses
@pytest.fixture(scope="module")
def static(irma4u):
    if not IRMA4U_DATA.is_dir():
        pytest.skip(f"the real IRMA4U measurements are not here ({IRMA4U_DATA} is absent)")
    return load_recording(IRMA4U_DATA / "static_8_final.csv", irma4u)


def _distance(poses, reference):
    return float(torch.linalg.vector_norm(poses[:, :3] - reference[:, :3], dim=-1).median())


def test_real_swivel_calibration(irma4u, static):
    res = calibrate(irma4u, static, ["swivel_offsets"])
    assert res.converged
    published = torch.deg2rad(torch.tensor(SWIVELS_PUBLISHED_DEG, dtype=D))
    assert float((res.theta - published).abs().max()) <= math.radians(0.25), res.theta
    plain = LevenbergMarquardt(irma4u).solve(static.lengths, sensors=static.sensors)
    assert _distance(res.poses, static.reference_poses) < _distance(
        plain.pose, static.reference_poses
    )
    assert all(m.kind == "observable" for m in res.modes)


def test_real_length_and_swivel_calibration_names_its_weak_modes(irma4u, static):
    res = calibrate(irma4u, static, ["swivel_offsets", "length_offsets"])
    assert res.converged
    assert res.loss_after <= 0.75 * res.loss_before  # the sensors agree better
    weak = [m for m in res.modes if m.kind == "weak"]
    assert len(weak) >= 2
    assert any("common length offset" in m.words and " in z " in m.words for m in weak)
    # ... and those modes move the poses away from the authors' estimate
    assert _distance(res.poses, static.reference_poses) > 0.008


@pytest.fixture(scope="module")
def recording(irma4u, static):
    return load_recording(IRMA4U_DATA / "recording_8_final.csv", irma4u)


def test_a_recording_is_no_more_certain_than_its_static_poses(irma4u, static, recording):
    """Every one of the recording's 1 280 consecutive samples (the default ``samples``) was
    ±0.2 mm and "observable" for the length offsets, against ±2.7 mm and "weak" from its 8
    static poses: the samples' correlation now counts (5-12 effective samples per mode)."""
    params = ["swivel_offsets", "length_offsets"]
    rec, sta = calibrate(irma4u, recording, params), calibrate(irma4u, static, params)
    assert len(rec.samples) == 1280 and len(sta.samples) == 8
    for res in (rec, sta):
        assert [m.kind for m in res.modes] == ["weak"] * 3 + ["observable"] * 5
        assert any("common length offset" in m.words for m in res.modes[:3])
    ratio = rec.std / sta.std
    assert float(ratio.min()) >= 0.8 and float(ratio.max()) <= 1.0, ratio  # was 0.08
    assert float(rec.std[:4].min()) >= 2.2e-3  # length offsets [m]: was 0.20 mm
    assert float(rec.std[4:].min()) >= math.radians(0.18)  # swivel offsets: was 0.016 deg
    effective = [1280 / m.correlation_time for m in rec.modes]
    assert 4.0 <= min(effective) and max(effective) <= 12.0, effective
    assert [m.correlation_time for m in sta.modes] == [1.0] * 8


def test_tracking_the_recording_with_the_calibrated_robot(irma4u, static):
    calibrated = calibrate(irma4u, static, ["swivel_offsets"]).robot
    data = load_recording(IRMA4U_DATA / "recording_8_final.csv", calibrated)[::4]
    path = PathTracker(LevenbergMarquardt(calibrated), progress=False).track(
        data.lengths, sensors=data.sensors
    )
    res = flag_result(calibrated, path.result, data.lengths)
    assert res.converged.all() and float(res.tensions.min()) > 0.0 and not res.slack.any()


def test_samples_must_be_distinct_whole_row_indices(irma4u, simulated):
    _, raw, _, _ = simulated
    for samples, why in (
        ([True] * 27, "row indices"),
        ([0.5, 1.7], "row indices"),
        ([0, 0, 1, 2], "distinct rows"),
    ):
        with pytest.raises(ValueError, match=f"calibrate: samples must be {why}"):
            calibrate(irma4u, raw, ["swivel_offsets"], samples=samples)
    res = calibrate(irma4u, raw, ["swivel_offsets"], samples=torch.arange(0, 27, 2))
    assert res.samples.tolist() == list(range(0, 27, 2)) and res.converged


def test_calibrating_a_calibrated_robot_again_changes_nothing(irma4u, simulated, tmp_path):
    _, raw, _, _ = simulated
    first = calibrate(irma4u, raw, ["length_offsets", "swivel_offsets"])
    # the calibrated robot's readings are the raw ones corrected: calibrate those again
    lengths = raw.lengths + torch.tensor(first.robot.sensor_offsets["lengths"], dtype=D)
    swivels = raw.sensors["swivels"] + torch.tensor(first.robot.sensor_offsets["swivels"], dtype=D)
    again = calibrate(
        first.robot,
        raw.replace(lengths=lengths, sensors={**raw.sensors, "swivels": swivels}),
        ["length_offsets", "swivel_offsets"],
    )
    assert again.converged and float(again.theta.abs().max()) <= 1e-9
    with pytest.raises(ValueError, match=r"sensor_offsets.swivels: cable\(s\) \[2\] have no"):
        specs = list(irma4u.pulleys.specs)
        irma4u.replace(
            pulleys=[specs[0], None, *specs[2:]], sensor_offsets={"swivels": [0, 1, 0, 0]}
        )


# ---------------------------------------------------------------- geometry parameters
GEOMETRY_GROUPS = ["exit_points", "anchor_points", "com", "mass"]


def _geometry_problem(robot, sensors, gen, k=3):
    from cdpr_fk.model import FKObjective, sensor_blocks

    objective = FKObjective(robot, extra_blocks=sensor_blocks(sensors))
    centre = robot.exit_points[:, :2].mean(0)
    s = torch.cat(
        [
            centre + 0.1 * torch.randn(k, 2, generator=gen, dtype=D),
            torch.full((k, 1), 1.0, dtype=D),
            0.05 * torch.randn(k, 3, generator=gen, dtype=D),
        ],
        -1,
    )
    t = 50 + 10 * torch.rand(k, robot.num_cables, generator=gen, dtype=D)
    lengths = robot.unstrained_lengths(s, t) + 0.002
    meas = {}
    if "swivels" in sensors:
        meas["swivels"] = torch.zeros(k, len(robot.pulleys.index), dtype=D)
    if "load_cells" in sensors:
        meas["load_cells"] = t + 1.0
    return objective, s, t, lengths, meas


def _moved_residuals(robot, objective, group, point, meas, x):
    """The objective's residuals with the robot's ``group`` set to ``x`` (``r`` held)."""
    moved = robot.replace(**{group: x, "characteristic_length": robot.characteristic_length})
    return type(objective)(moved, objective.mu, objective.extra_blocks).residuals(*point, **meas)


def test_geometry_columns_match_autograd_on_a_routed_robot(irma4u):
    gen = torch.Generator().manual_seed(2)
    specs = list(irma4u.pulleys.specs)
    for robot in (
        irma4u.replace(com=[0.01, -0.02, 0.17]),
        irma4u.replace(pulleys=[specs[0], None, specs[2], None]),  # mixed routing
    ):
        sensors = ["swivels", "load_cells"]
        objective, s, t, lengths, meas = _geometry_problem(robot, sensors, gen)
        layout = ParameterLayout.build(robot, GEOMETRY_GROUPS, sensors)
        theta = torch.zeros(layout.size, dtype=D)
        got = layout.jacobian(objective, theta, meas, torch.cat([s, t], -1))
        base = {"exit_points": robot.exit_points, "anchor_points": robot.anchor_points}
        base["com"] = robot.com
        for group, value in base.items():
            residuals = functools.partial(
                _moved_residuals, robot, objective, group, (s, t, lengths), meas
            )
            ref = torch.autograd.functional.jacobian(residuals, value.clone())
            ref = ref.flatten(-len(value.shape))  # (K, n, k) cable-major like the layout
            torch.testing.assert_close(got[:, :, layout.slices[group]], ref, atol=1e-10, rtol=0)


def test_geometry_columns_match_finite_differences(irma4u):
    """Every geometry group, with a fixed-exit robot (the fast path) too; the mass is a float
    of the robot, so its column is checked this way."""
    gen = torch.Generator().manual_seed(3)
    for robot, sensors in (
        (irma4u, ["swivels", "load_cells"]),
        (load_robot("craft4_measured"), []),
    ):
        objective, s, t, lengths, meas = _geometry_problem(robot, sensors, gen)
        layout = ParameterLayout.build(robot, GEOMETRY_GROUPS, sensors)
        theta = torch.zeros(layout.size, dtype=D)
        got = layout.jacobian(objective, theta, meas, torch.cat([s, t], -1))
        h = 1e-6
        for j in range(layout.size):
            step = torch.zeros_like(theta)
            step[j] = h
            plus = layout.objective_at(objective, theta + step).residuals(s, t, lengths, **meas)
            minus = layout.objective_at(objective, theta - step).residuals(s, t, lengths, **meas)
            fd = (plus - minus) / (2 * h)
            assert float((fd - got[:, :, j]).abs().max()) <= 1e-7, layout.labels[j]


@pytest.fixture(scope="module")
def heavier(irma4u, tmp_path_factory):
    """Static poses of irma4u whose true mass is 0.21 kg more and centre of mass 2 mm off in x
    and 3 mm lower, with noisy swivels, inclinometer and load cells."""
    true = irma4u.replace(mass=irma4u.mass + 0.208, com=[0.002, 0.0, 0.170])
    path = tmp_path_factory.mktemp("geo") / "static.csv"
    simulate_recording(
        true,
        path,
        num_poses=40,
        ground_truth="pose",
        sensors=["swivels", "inclinometer", "load_cells"],
        tension_noise=0.5,
        swivel_noise=math.radians(0.02),
        inclinometer_noise=math.radians(0.02),
        region=0.6,
        z_range=(0.5, 1.2),
        seed=3,
    )
    return load_recording(path, irma4u)


def test_mass_and_centre_of_mass_are_recovered(irma4u, heavier):
    res = calibrate(irma4u, heavier, ["com", "mass"])
    assert res.converged
    truth = torch.tensor([0.002, 0.0, -0.003, 0.208], dtype=D)
    assert float(((res.theta - truth).abs() / res.std).max()) <= 3.0, res.table()
    assert abs(res.robot.mass - (irma4u.mass + 0.208)) <= 0.05
    torch.testing.assert_close(res.robot.com, irma4u.com + res.theta[:3], atol=1e-15, rtol=0)
    assert [r["unit"] for r in res.table()] == ["m", "m", "m", "kg"]


def test_exit_points_need_a_prior_for_the_translations(irma4u, heavier):
    with pytest.raises(ValueError, match=r"the data cannot determine .*exit_points_"):
        calibrate(irma4u, heavier, ["exit_points"])
    res = calibrate(irma4u, heavier, ["exit_points"], prior={"exit_points": 0.005})
    assert res.converged and sum(m.kind == "unobservable" for m in res.modes) == 3
    assert res.robot.exit_points.shape == (4, 3)


# ---------------------------------------------------------------- correlated samples, repeats
def test_the_autocorrelation_time_of_independent_and_correlated_series():
    gen = torch.Generator().manual_seed(11)
    white = torch.randn(4000, 6, generator=gen, dtype=D)
    assert float(autocorrelation_time(white).max()) <= 1.1  # within Bartlett's band: 1
    # AR(1) with phi = 0.9: tau = (1 + phi) / (1 - phi) = 19
    noise = torch.randn(40000, 3, generator=gen, dtype=D)
    ar = torch.zeros_like(noise)
    for k in range(1, len(noise)):
        ar[k] = 0.9 * ar[k - 1] + noise[k]
    tau = autocorrelation_time(ar)
    assert float((tau / 19.0 - 1.0).abs().max()) <= 0.15, tau
    # a constant series, two samples: no correlation to measure
    assert autocorrelation_time(torch.ones(50, 2, dtype=D)).tolist() == [1.0, 1.0]
    assert autocorrelation_time(torch.randn(2, 3, generator=gen, dtype=D)).tolist() == [1.0] * 3
    ramp = torch.arange(100, dtype=D)[:, None]  # one slow trend: every lag correlated
    assert float(autocorrelation_time(ramp)) >= 30.0


@pytest.fixture(scope="module")
def slow_path(irma4u, tmp_path_factory):
    """150 consecutive samples (10 Hz) of a slow path of irma4u whose exit points are 3 mm off
    (a model error that changes smoothly along the path), with swivels, inclinometer and
    load cells (their default noise)."""
    cx, cy = frame_centre(irma4u)
    u = torch.linspace(0, 1, 150, dtype=D)
    positions = torch.stack([cx + 0.5 * (u - 0.5), cy + 0.3 * torch.sin(2 * math.pi * u)], -1)
    positions = torch.cat([positions, (0.9 + 0.3 * u)[:, None]], -1)
    path = tmp_path_factory.mktemp("path") / "path.csv"
    sensors = ["swivels", "inclinometer", "load_cells"]
    simulate_recording(
        irma4u,
        path,
        positions=positions,
        ground_truth="pose",
        sensors=sensors,
        calibration_error=0.003,
        sample_period=0.1,
        seed=1,
    )
    return load_recording(path, irma4u)


def test_consecutive_samples_do_not_shrink_the_deviations(irma4u, slow_path):
    every = calibrate(irma4u, slow_path, ["swivel_offsets"])
    fifth = calibrate(irma4u, slow_path, ["swivel_offsets"], samples=torch.arange(0, 150, 5))
    # the same path sampled 5 times as densely: about the same deviations, not sqrt(5) smaller
    ratio = every.std / fifth.std
    assert float(ratio.min()) >= 0.8 and float(ratio.max()) <= 1.4, ratio
    taus = [m.correlation_time for m in every.modes]
    assert max(taus) >= 20.0, taus  # ... because the samples' contributions are correlated
    for mode in every.modes:  # each deviation is inflated by sqrt(tau), the verdict on that
        independent = math.sqrt(every.loss_after / _dof(every, slow_path)) / math.sqrt(
            mode.eigenvalue
        )
        assert mode.std == pytest.approx(math.sqrt(mode.correlation_time) * independent, rel=1e-9)
        assert mode.kind == ("weak" if mode.std > 1.0 else "observable")


def _dof(res, data):
    """The joint problem's degrees of freedom (samples x residuals - unknowns)."""
    k, n = len(res.samples), res.after["lengths"][0].shape[-1]
    residuals = sum(r.shape[-1] for r, _ in res.after.values())
    return k * residuals - k * (6 + n) - res.layout.size


def test_independent_static_poses_keep_their_deviations(irma4u, simulated):
    """27 random poses, exact model, independent noise: no correlation to find, except what
    Bartlett's band lets through by chance (2.5 % a mode: here one of 8, tau 2.07)."""
    _, raw, _, _ = simulated
    res = calibrate(irma4u, raw, ["length_offsets", "swivel_offsets"])
    taus = sorted(m.correlation_time for m in res.modes)
    assert taus[:7] == [1.0] * 7 and taus[7] == pytest.approx(2.07, abs=0.01), taus


def test_repeated_rows_are_counted_once_with_a_warning(irma4u, simulated, tmp_path, caplog):
    _, raw, _, _ = simulated
    once = calibrate(irma4u, raw, ["swivel_offsets"])
    twice = raw[torch.cat([torch.arange(27), torch.tensor([3, 5])])]
    with caplog.at_level("WARNING", logger="cdpr_fk.calibration.solve"):
        res = calibrate(irma4u, twice, ["swivel_offsets"])
    assert res.repeats.tolist() == [[27, 3], [28, 5]]
    assert res.samples.tolist() == list(range(27))
    torch.testing.assert_close(res.std, once.std, atol=0, rtol=1e-12)
    torch.testing.assert_close(res.theta, once.theta, atol=1e-15, rtol=1e-12)
    assert (
        "data rows 28 (= 4), 29 (= 6) (1-based, the first row after the header) repeat an earlier"
        " row's readings exactly: each reading is counted once" in caplog.text
    )
    # a file with a row written twice: its 1-based data rows, with the file's name
    once = calibrate(irma4u, load_recording(raw.path, irma4u), ["swivel_offsets"])
    table = pd.read_csv(raw.path)
    path = tmp_path / "twice.csv"
    pd.concat([table.iloc[:3], table.iloc[[2]], table.iloc[3:]]).to_csv(path, index=False)
    caplog.clear()
    with caplog.at_level("WARNING", logger="cdpr_fk.calibration.solve"):
        res = calibrate(irma4u, load_recording(path, irma4u), ["swivel_offsets"])
    assert "calibrate: twice.csv: data rows 4 (= 3) (1-based" in caplog.text
    assert res.repeats.tolist() == [[3, 2]] and len(res.samples) == 27
    torch.testing.assert_close(res.theta, once.theta, atol=1e-12, rtol=0)
    # only the readings used count: rows that differ in an unused sensor are repeats too
    same = twice.replace(sensors={**twice.sensors, "load_cells": twice.sensors["load_cells"] + 1})
    res = calibrate(irma4u, same, ["swivel_offsets"], sensors=["swivels"])
    assert res.repeats.tolist() == [[27, 3], [28, 5]]


@pytest.mark.parametrize(
    ("prior", "message"),
    [
        (
            [0.01],
            "calibrate: prior must be a mapping {group: deviation} in the group's unit, e.g."
            " {length_offsets: 0.005} [m] or {swivel_offsets: 0.002} [rad], or null; got [0.01]",
        ),
        (
            0.01,
            "calibrate: prior must be a mapping {group: deviation} in the group's unit, e.g."
            " {length_offsets: 0.005} [m] or {swivel_offsets: 0.002} [rad], or null; got 0.01",
        ),
        (
            "abc",
            "calibrate: prior must be a mapping {group: deviation} in the group's unit, e.g."
            " {length_offsets: 0.005} [m] or {swivel_offsets: 0.002} [rad], or null; got 'abc'",
        ),
        (
            {"swivel_offsets": "abc"},
            "calibrate: prior.swivel_offsets must be a deviation, a"
            " finite number > 0 in the group's unit, got 'abc'",
        ),
        (
            {"swivel_offsets": math.inf},
            "calibrate: prior.swivel_offsets must be a deviation, a"
            " finite number > 0 in the group's unit, got inf",
        ),
        (
            {"swivel_offsets": True},
            "calibrate: prior.swivel_offsets must be a deviation, a"
            " finite number > 0 in the group's unit, got True",
        ),
    ],
)
def test_a_bad_prior_is_refused_naming_it(irma4u, simulated, prior, message):
    _, raw, _, _ = simulated
    with pytest.raises(ValueError) as err:
        calibrate(irma4u, raw, ["swivel_offsets"], prior=prior)
    assert str(err.value) == message
    assert check_prior(None) is None and check_prior({}) is None
    assert check_prior({"swivel_offsets": 1}, "calibrate.prior") == {"swivel_offsets": 1}


def test_a_prior_with_correlated_samples(irma4u, slow_path):
    """With a prior, each mode's information from the data is divided by its correlation
    time too: a tight prior gives its own deviation, a loose one the data's."""
    data = calibrate(irma4u, slow_path, ["swivel_offsets"])
    loose = calibrate(irma4u, slow_path, ["swivel_offsets"], prior={"swivel_offsets": 1.0})
    torch.testing.assert_close(loose.std, data.std, atol=0, rtol=1e-3)
    tight = calibrate(irma4u, slow_path, ["swivel_offsets"], prior={"swivel_offsets": 1e-6})
    assert float((tight.std / data.std).max()) <= 1e-3
