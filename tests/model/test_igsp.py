"""Inverse geometrico-static problem (eq. 4) and the gravity ground truth."""

from __future__ import annotations

import logging
import math

import pytest
import torch
from conftest import TOL, assert_close, close, load_robot

from cdpr_fk import CableRobot, RigidCable
from cdpr_fk.data import frame_centre, gravity_ground_truth, spiral
from cdpr_fk.model import FKObjective, inverse_geometrico_static

D = torch.float64


def _equilibrium_error(robot, sol, wrench=None):
    """``max |W t - w_e|`` [N]; the tests hold it to 1e-10 N, the IGSP's target (its default
    ``tol = 1e-12`` times ``m_E g``), a documented threshold rather than roundoff."""
    w = (
        robot.gravity_wrench(sol.poses)
        if wrench is None
        else robot.as_tensor(wrench).expand(len(sol), 6)
    )
    wt = (robot.wrench_matrix(sol.poses) @ sol.tensions[..., None])[..., 0]
    return (wt - robot.homogenize(w)).abs().amax()


def _spiral_positions(robot, n=12):
    path = spiral(n, centre=frame_centre(robot))
    return path[:, :3]


@pytest.mark.parametrize("name", ["craft4", "craft4_measured", "craft8_measured"])
def test_equilibrium_to_1e_10(name):
    robot = load_robot(name)
    yaw = torch.linspace(-0.1, 0.1, 12, dtype=D)
    sol = inverse_geometrico_static(robot, _spiral_positions(robot), yaw=yaw)
    assert bool(sol.converged.all()), sol.message
    assert float(_equilibrium_error(robot, sol)) <= 1e-10
    assert float(sol.residual.max()) <= 1e-10
    # position and yaw are kept, roll and pitch are what the equilibrium gives
    torch.testing.assert_close(sol.poses[:, :3], _spiral_positions(robot), rtol=0, atol=0)
    torch.testing.assert_close(sol.poses[:, 5], yaw, rtol=0, atol=0)


@pytest.mark.parametrize("z", [0.8, 1.2, 1.6])
def test_symmetric_case_by_hand(craft4, z):
    """craft4 at (0, 0, z): level, four equal tensions m g / (4 cos alpha)."""
    sol = inverse_geometrico_static(craft4, [[0.0, 0.0, z]])
    assert bool(sol.converged.all())
    assert_close(sol.poses[0, 3:], torch.zeros(3, dtype=D))
    # by hand from the config numbers: exit (2.12, 1.835, 2.76), anchor (0.14, 0.14, 0.10)
    dx, dy, dz = 2.12 - 0.14, 1.835 - 0.14, 2.76 - (z + 0.10)
    cos_alpha = dz / math.sqrt(dx * dx + dy * dy + dz * dz)
    expected = 7.515 * 9.81 / (4.0 * cos_alpha)
    torch.testing.assert_close(sol.tensions[0], torch.full((4,), expected, dtype=D), **close(D))
    # a swapped sign convention (pitch for roll, or tilted) would not give equal tensions
    t = sol.tensions[0]
    assert_close(t, t.mean().expand(4))


def test_craft4_measured_tensions_near_home(craft4_measured):
    sol = inverse_geometrico_static(craft4_measured, [[1.8, 2.13, 1.0]])
    assert bool(sol.converged.all())
    t = sol.tensions[0]
    assert bool(((t > 30.5) & (t < 33.5)).all()), t.tolist()
    assert float(sol.poses[0, 3:5].abs().max()) < 0.1  # a slight tilt, measured geometry


def test_craft8_converges_min_norm(craft8):
    pos = _spiral_positions(craft8, 20)
    sol = inverse_geometrico_static(craft8, pos)
    assert bool(sol.converged.all()), sol.message
    assert "minimum-norm" in sol.message
    t_min, t_max = craft8.tension_bounds
    assert bool(((sol.tensions >= t_min) & (sol.tensions <= t_max)).all())
    # from the mid-range start the min-norm step gives another solution than another start
    other = inverse_geometrico_static(craft8, pos, init_tensions=torch.linspace(5, 60, 8))
    assert bool(other.converged.all())
    assert float(_equilibrium_error(craft8, other)) <= 1e-10
    assert float((other.tensions - sol.tensions).abs().max()) > 1.0


@pytest.fixture(scope="module")
def craft4_measured():
    return load_robot("craft4_measured")


def _tripod(com=None):
    a = [
        [2 * math.cos(k * 2 * math.pi / 3), 2 * math.sin(k * 2 * math.pi / 3), 3.0]
        for k in range(3)
    ]
    b = [
        [0.2 * math.cos(k * 2 * math.pi / 3), 0.2 * math.sin(k * 2 * math.pi / 3), 0.05]
        for k in range(3)
    ]
    return CableRobot(a, b, 5.0, RigidCable(), com=com)


def test_three_cables_solve_yaw():
    robot = _tripod()
    sol = inverse_geometrico_static(robot, [[0.0, 0.0, 1.0], [0.3, -0.2, 1.5]], yaw=0.3)
    assert bool(sol.converged.all()), sol.message
    assert "yaw" in sol.message
    assert float(_equilibrium_error(robot, sol)) <= 1e-10
    # symmetric position: untwisted, level, equal tensions
    assert_close(sol.poses[0, 3:], torch.zeros(3, dtype=D))
    t = sol.tensions[0]
    assert_close(t, t.mean().expand(3))


def test_off_centre_com_and_external_wrench(craft4):
    robot = CableRobot(
        craft4.exit_points,
        craft4.anchor_points,
        craft4.mass,
        RigidCable(),
        com=[0.01, -0.02, -0.05],
    )
    pos = _spiral_positions(robot, 6)
    sol = inverse_geometrico_static(robot, pos, yaw=0.0)
    assert bool(sol.converged.all())
    assert float(_equilibrium_error(robot, sol)) <= 1e-10
    w = torch.tensor([1.0, -2.0, -70.0, 0.3, -0.2, 0.1], dtype=D)
    sol_w = inverse_geometrico_static(craft4, pos, wrench=w)
    assert bool(sol_w.converged.all())
    assert float(_equilibrium_error(craft4, sol_w, w)) <= 1e-10


def test_unreachable_is_flagged(craft4_measured, caplog):
    # near the frame edge the only equilibria at zero yaw hang the platform upside down
    pos = [[1.8, 2.13, 1.0], [0.92, 0.81, 0.97]]
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.model.igsp"):
        sol = inverse_geometrico_static(craft4_measured, pos)
    assert sol.converged.tolist() == [True, False]
    assert float(sol.poses[1, 3:5].abs().max()) >= math.pi / 2
    assert "rows [1]" in caplog.text and "90 deg" in sol.message
    with pytest.raises(ValueError, match=r"waypoints \[1\]"):
        gravity_ground_truth(craft4_measured, pos)
    # an iteration cap is flagged too, never returned as converged
    capped = inverse_geometrico_static(craft4_measured, pos[:1], max_iters=1, tol=1e-15)
    assert capped.converged.tolist() == [False]


def test_gravity_ground_truth(craft4, caplog):
    pos = torch.tensor([[0.0, 0.0, 1.0], [0.3, 0.2, 1.2], [1.5, 1.2, 0.5]], dtype=D)
    with caplog.at_level(logging.WARNING):
        gt = gravity_ground_truth(craft4, pos, yaw=0.0)
    assert gt.source == "gravity" and len(gt) == 3
    torch.testing.assert_close(gt.lengths, craft4.unstrained_lengths(gt.poses, gt.tensions))
    torch.testing.assert_close(gt.wrenches, craft4.gravity_wrench(gt.poses))
    # the third waypoint needs a negative tension: kept and flagged, with a warning
    assert gt.in_bounds.tolist() == [True, True, False]
    assert float(gt.tensions[2].min()) < 0
    assert "waypoints [2]" in caplog.text
    # the lengths are consistent with the model: zero objective (to roundoff) at the truth
    loss = FKObjective(craft4).loss(gt.poses, gt.tensions, gt.lengths)
    assert float(loss.max()) < TOL[D]["atol"] ** 2


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(positions=torch.zeros(2, 6)), r"positions must have shape \(N, 3\)"),
        (dict(positions=[[0.0, float("nan"), 1.0]]), "positions must be finite, row 0"),
        (dict(positions=[[0.0, 0.0, 1.0]], yaw=[0.1, 0.2]), "yaw must be a float or have shape"),
        (dict(positions=[[0.0, 0.0, 1.0]], wrench=[1.0, 2.0]), "wrench must have shape"),
        (dict(positions=[[0.0, 0.0, 1.0]], tol=-1.0), "tol must be"),
        (dict(positions=[[0.0, 0.0, 1.0]], init_tensions=[1.0, 2.0]), "init_tensions must be"),
    ],
)
def test_bad_input(craft4, kwargs, match):
    with pytest.raises(ValueError, match=match):
        inverse_geometrico_static(craft4, **kwargs)


def _frame_points(robot, n, seed=0):
    """``n`` positions [m] and yaws [rad] spread over the frame (many need a negative tension,
    many defeat Newton from the level pose): the workspace map's kind of batch."""
    gen = torch.Generator().manual_seed(seed)
    lo, hi = robot.exit_points.amin(0), robot.exit_points.amax(0)
    u = torch.rand(n, 4, generator=gen, dtype=D)
    p = lo + (hi - lo) * u[:, :3]
    p[:, 2] = hi[2] - 0.1 - 4.0 * u[:, 2]
    return p, math.radians(5.0) * (2 * u[:, 3] - 1)


def test_lu_newton_step_gives_the_least_squares_answers(craft4, monkeypatch):
    """The square Newton step by LU finds the same equilibria as the minimum-norm least-squares
    step (LAPACK gelsd) it replaced: the same rows converge, to the same poses (1e-12 rad) and
    tensions (1e-9 N)."""
    from cdpr_fk.model import igsp

    p, yaw = _frame_points(craft4, 400)
    new = inverse_geometrico_static(craft4, p, yaw, restart=False)

    def least_squares(a, f, driver):
        return torch.linalg.lstsq(a, f[..., None], driver=driver).solution[..., 0]

    monkeypatch.setattr(igsp, "_newton_direction", least_squares)
    old = inverse_geometrico_static(craft4, p, yaw, restart=False)
    conv = new.converged
    assert torch.equal(conv, old.converged) and 50 < int(conv.sum()) < 350
    torch.testing.assert_close(new.poses[conv], old.poses[conv], rtol=0, atol=1e-12)
    torch.testing.assert_close(new.tensions[conv], old.tensions[conv], rtol=0, atol=1e-9)


def test_grouped_line_search_is_the_one_by_one_search(craft4, monkeypatch):
    """The step lengths tried in batched groups give bit for bit the answers of trying them one
    at a time (the residual does not depend on the batch)."""
    from cdpr_fk.model import igsp

    p, yaw = _frame_points(craft4, 300, seed=1)
    grouped = inverse_geometrico_static(craft4, p, yaw, restart=False)
    monkeypatch.setattr(igsp, "_STEP_GROUPS", tuple((j,) for j in range(igsp.MAX_HALVINGS + 1)))
    single = inverse_geometrico_static(craft4, p, yaw, restart=False)
    assert not bool(grouped.converged.all()) and bool(grouped.converged.any())
    for a, b in ((grouped.poses, single.poses), (grouped.tensions, single.tensions)):
        assert torch.equal(a.nan_to_num(7.0), b.nan_to_num(7.0))
    assert torch.equal(grouped.iterations, single.iterations)
