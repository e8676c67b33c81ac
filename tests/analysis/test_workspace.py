"""The workspace's point-by-point physics: FK sensitivity against finite differences of FK, the
covariance against a Monte-Carlo of noisy readings, the flags against the single-point ones."""

from __future__ import annotations

import math

import pytest
import torch
from conftest import load_robot

from cdpr_fk.analysis import physical_flags
from cdpr_fk.analysis.workspace import (
    _cold_start,
    default_bounds,
    fk_sensitivity,
    other_equilibria,
    robot_sensors,
    sample_points,
    workspace_columns,
    workspace_points,
)
from cdpr_fk.model import FKObjective, inverse_geometrico_static, sensor_blocks
from cdpr_fk.solvers import LevenbergMarquardt

D = torch.float64
# craft4 (elastic) and irma4u (rigid, swivel pulleys): near the centre, level-ish, hanging
POINTS = {
    "craft4": torch.tensor([[0.0, 0.0, 1.0], [0.6, -0.4, 1.5], [-0.9, 0.5, 0.4]], dtype=D),
    "irma4u": torch.tensor([[0.0, 0.0, -0.1], [0.3, -0.2, 0.3], [-0.4, 0.3, -0.5]], dtype=D),
}


@pytest.fixture(scope="module", params=sorted(POINTS))
def case(request):
    robot = load_robot(request.param)
    p = POINTS[request.param]
    res = inverse_geometrico_static(robot, p, 0.0)
    assert bool(res.converged.all())
    lengths = robot.unstrained_lengths(res.poses, res.tensions)
    return robot, res.poses, res.tensions, lengths


def _solve(objective, lengths, pose, tensions, sensors=None):
    lm = LevenbergMarquardt(objective, tol=1e-14, max_iters=200, compile=False)
    return lm.solve(lengths, init_pose=pose, init_tensions=tensions, sensors=sensors)


def test_sensitivity_is_the_finite_difference_of_fk(case):
    robot, pose, t, lengths = case
    d, _ = fk_sensitivity(FKObjective(robot), pose, t, lengths)
    h = 1e-6  # [m]
    for i in range(robot.num_cables):
        step = torch.zeros_like(lengths)
        step[:, i] = h
        plus = _solve(robot, lengths + step, pose, t)
        minus = _solve(robot, lengths - step, pose, t)
        assert bool(plus.converged.all() & minus.converged.all())
        fd = (plus.pose - minus.pose) / (2 * h)
        assert torch.allclose(d[..., i], fd, rtol=1e-4, atol=1e-5), (i, d[..., i], fd)


def test_covariance_matches_a_monte_carlo_of_noisy_readings(case):
    robot, pose, t, lengths = case
    names = robot_sensors(robot)
    objective = FKObjective(robot).with_blocks(sensor_blocks(names))
    _, cov = fk_sensitivity(objective, pose, t, lengths)
    gen = torch.Generator().manual_seed(7)
    n, std = 400, robot.sensor_std
    for k in range(pose.shape[0]):
        noisy_l = lengths[k] + std["lengths"] * torch.randn(
            n, robot.num_cables, generator=gen, dtype=D
        )
        readings = {}
        for block in objective.extra_blocks:
            z = block.predict(robot, pose[k], t[k], False)[0]
            noise = torch.randn((n,) + z.shape, generator=gen, dtype=D)
            readings[block.name] = z + std[block.name] * noise
        res = _solve(objective, noisy_l, pose[k].expand(n, 6), t[k].expand(n, -1), readings)
        assert bool(res.converged.all())
        mc = torch.cov((res.pose - pose[k]).T)
        # the standard deviation of a 400-sample estimate is ~3.5 %: 12 % on sqrt(trace)
        for sl in (slice(0, 3), slice(3, 6)):
            want = cov[k, sl, sl].diagonal().sum().sqrt()
            got = mc[sl, sl].diagonal().sum().sqrt()
            assert abs(float(got / want) - 1.0) < 0.12, (k, sl, float(got), float(want))


def test_lengths_alone_std_is_the_sensitivity_times_the_length_deviation(case):
    robot, pose, t, lengths = case
    d, cov = fk_sensitivity(FKObjective(robot), pose, t, lengths)
    want = robot.sensor_std["lengths"] ** 2 * d @ d.transpose(-1, -2)
    assert torch.allclose(cov, want, rtol=1e-9, atol=1e-15)


def test_map_columns_equal_the_single_point_flags(case):
    robot, pose, _, _ = case
    bounds = default_bounds(robot)
    pts = torch.cat(
        [sample_points(bounds, 0, 24, seed=3), torch.cat([pose[:, :3], pose[:, 5:]], -1)]
    )
    cols = workspace_points(robot, pts)
    assert list(cols) == workspace_columns(robot.num_cables)[:-1]
    m = robot.num_cables
    conv = cols["igsp_converged"]
    assert bool(conv[-3] & cols["feasible"][-3] & cols["stable"][-3])  # the frame centre
    for k in conv.nonzero().flatten().tolist():
        s = torch.tensor(
            [float(cols[c][k]) for c in ("x", "y", "z", "phi", "theta", "psi")], dtype=D
        )
        tk = torch.stack([cols[f"t_{i + 1}"][k] for i in range(m)])
        lk = torch.stack([cols[f"l_{i + 1}"][k] for i in range(m)])
        one = physical_flags(robot, s, tk, lk)
        assert bool(cols["feasible"][k]) == bool(one.feasible), k
        assert bool(cols["stable"][k]) == bool(one.stable), k
        assert bool(cols["slack"][k]) == bool(one.slack), k
        assert math.isclose(float(cols["min_eig"][k]), float(one.min_eigenvalue), rel_tol=1e-9)
    assert not bool((cols["feasible"] | cols["stable"] | cols["cold_start"])[~conv].any())
    assert bool(torch.isnan(cols["phi"][~conv]).all())
    # the cold start finds the equilibrium at the centre of the frame
    assert bool(cols["cold_start"][-3])


def test_map_sensitivities_are_each_objectives_own(case):
    """The map evaluates one Jacobian (every sensor) and reads the lengths-alone rows from it:
    the same columns as each objective's own :func:`fk_sensitivity` (to roundoff: a batch of
    another size)."""
    robot, pose, _, _ = case
    cols = workspace_points(robot, torch.cat([pose[:, :3], pose[:, 5:]], -1))
    ok = cols["igsp_converged"]
    assert int(ok.sum()) >= 2
    m = robot.num_cables
    s = torch.stack([cols[c] for c in ("x", "y", "z", "phi", "theta", "psi")], -1)[ok]
    t = torch.stack([cols[f"t_{i + 1}"] for i in range(m)], -1)[ok]
    lengths = torch.stack([cols[f"l_{i + 1}"] for i in range(m)], -1)[ok]
    plain = FKObjective(robot)
    every = plain.with_blocks(sensor_blocks(robot_sensors(robot)))
    for objective, which in ((plain, "lengths"), (every, "sensors")):
        d, cov = fk_sensitivity(objective, s, t, lengths)
        got = torch.stack([cols[f"{q}_{which}"][ok] for q in ("pos_sens", "ang_sens", "pos_std")])
        want = torch.stack(
            [
                torch.linalg.matrix_norm(d[:, :3], ord=2),
                torch.linalg.matrix_norm(d[:, 3:], ord=2) * math.degrees(1.0) * 1e-3,
                cov.diagonal(dim1=-2, dim2=-1)[:, :3].sum(-1).sqrt(),
            ]
        )
        torch.testing.assert_close(got, want, rtol=1e-12, atol=0, msg=which)


def test_cold_start_is_asked_at_the_valid_points_only(case):
    """FK of a state the robot cannot sit in is not asked: ``cold_start`` is False and its error
    NaN off the valid points; on them, the cold start of every converged point (the map's
    earlier rule) gives the same flags and errors (to 1e-9 m: in a batch of another size the LM
    may stop one step apart, its answers within its tolerance)."""
    robot = case[0]
    cols = workspace_points(robot, sample_points(default_bounds(robot), 0, 64, seed=5))
    valid, conv = cols["feasible"] & cols["stable"], cols["igsp_converged"]
    assert bool(valid.any()) and bool((conv & ~valid).any())
    assert not bool(cols["cold_start"][~valid].any())
    assert bool(cols["cold_start_error"][~valid].isnan().all())
    m = robot.num_cables
    pose = torch.stack([cols[c] for c in ("x", "y", "z", "phi", "theta", "psi")], -1)
    lengths = torch.stack([cols[f"l_{i + 1}"] for i in range(m)], -1)
    lm = LevenbergMarquardt(robot, compile=False)
    found, error = _cold_start(lm, robot, pose, lengths, conv, 1e-6, 1e-6)
    assert bool((found & conv & ~valid).any())  # what the map no longer computes
    assert torch.equal(found[valid], cols["cold_start"][valid])
    torch.testing.assert_close(error[valid], cols["cold_start_error"][valid], rtol=0, atol=1e-9)


def test_other_equilibria_at_the_centre_is_zero():
    robot = load_robot("craft4")
    res = inverse_geometrico_static(robot, POINTS["craft4"][:1], 0.0)
    lengths = robot.unstrained_lengths(res.poses, res.tensions)
    assert other_equilibria(robot, res.poses[0], lengths[0], num_starts=16) == 0


def test_bad_points_and_sensors_name_the_culprit():
    robot = load_robot("craft4")
    with pytest.raises(ValueError, match=r"points must be finite with shape \(N, 4\)"):
        workspace_points(robot, torch.zeros(3, 3, dtype=D))
    with pytest.raises(ValueError, match="swivels: this robot has no swivel pulleys"):
        robot_sensors(robot, ["swivels"])
    with pytest.raises(ValueError, match="unknown sensor"):
        robot_sensors(robot, ["gps"])
    assert robot_sensors(robot) == ["inclinometer", "yaw", "load_cells"]
    assert robot_sensors(load_robot("irma4u"))[0] == "swivels"


def test_sobol_points_do_not_depend_on_the_chunks():
    bounds = {"x": (-1, 1), "y": (0, 2), "z": (-3, -1), "psi": (-0.1, 0.1)}
    whole = sample_points(bounds, 0, 100, seed=5)
    parts = torch.cat([sample_points(bounds, 0, 37, 5), sample_points(bounds, 37, 63, 5)])
    assert torch.equal(whole, parts)
    lo = torch.tensor([-1, 0, -3, -0.1], dtype=D)
    assert bool((whole >= lo).all() & (whole <= lo + torch.tensor([2, 2, 2, 0.2], dtype=D)).all())
