"""The batched Levenberg–Marquardt baseline: accuracy targets, scipy oracle, batching, inputs,
statuses, the path tracker and its callbacks, the Hydra config."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from conftest import (
    TOL,
    Recorder,
    assert_callback_order,
    assert_close,
    compose_config,
    load_robot,
)
from hydra.utils import instantiate

from cdpr_fk import (
    CableRobot,
    ElasticCable,
    FKResult,
    LevenbergMarquardt,
    PathTracker,
    RigidCable,
    Status,
    flag_result,
)
from cdpr_fk.data import fixed_tension_ground_truth, frame_centre, spiral
from cdpr_fk.model import FKObjective, least_squares_tensions, orientation_error
from cdpr_fk.solvers import FactorDamping, NielsenDamping, StoppingRule

D = torch.float64
# The accuracy tests run in each dtype on each device: the robot and the inputs are moved with
# robot.to(device, dtype) / .to(device, dtype), the answers compared with the float64 truth.


def lm_from_config(robot, *overrides):
    cfg = compose_config(*overrides)
    return instantiate(cfg.lm, objective=instantiate(cfg.objective, robot=robot)), cfg


def track(lm, *args, **kwargs):
    """A path tracked by the one path loop, with the LM as its waypoint solver."""
    return PathTracker(lm).track(*args, **kwargs)


def on(x, device, dtype):
    return None if x is None else x.to(device=device, dtype=dtype)


@pytest.fixture(scope="module")
def spiral_gt(craft4):
    return fixed_tension_ground_truth(craft4, spiral())


def random_robot(m: int, gen: torch.Generator) -> CableRobot:
    """An m-cable suspended robot: exits on a 2 m circle at 2.8 m, anchors on a 0.15 m circle."""
    a_ang = (
        2 * math.pi * (torch.arange(m, dtype=D) + 0.3 * torch.rand(m, generator=gen, dtype=D)) / m
    )
    b_ang = a_ang + 0.2 * (torch.rand(m, generator=gen, dtype=D) - 0.5)
    exits = torch.stack(
        [2.0 * torch.cos(a_ang), 2.0 * torch.sin(a_ang), 2.8 + 0.2 * torch.rand(m, generator=gen)],
        -1,
    )
    anchors = torch.stack(
        [0.15 * torch.cos(b_ang), 0.15 * torch.sin(b_ang), 0.1 * torch.rand(m, generator=gen)], -1
    )
    return CableRobot(exits, anchors, 5.0, ElasticCable(45e9, 0.7e-3))


def random_problems(robot, n, gen):
    """Feasible problems: random pose and positive tensions, their wrench and lengths, a guess."""
    pos = torch.tensor([0.0, 0.0, 1.3], dtype=D) + 0.4 * (2 * torch.rand(n, 3, generator=gen) - 1)
    ang = 0.15 * (2 * torch.rand(n, 3, generator=gen, dtype=D) - 1)
    pose = torch.cat([pos, ang], -1)
    t = 10.0 + 30.0 * torch.rand(n, robot.num_cables, generator=gen, dtype=D)
    wrench = robot.dehomogenize((robot.wrench_matrix(pose) @ t[..., None])[..., 0])
    lengths = robot.unstrained_lengths(pose, t)
    guess_pose = pose + torch.cat(
        [
            0.01 * (2 * torch.rand(n, 3, generator=gen, dtype=D) - 1),
            0.02 * (2 * torch.rand(n, 3, generator=gen, dtype=D) - 1),
        ],
        -1,
    )
    guess_t = t + (2 * torch.rand(n, robot.num_cables, generator=gen, dtype=D) - 1)
    return pose, t, lengths, wrench, guess_pose, guess_t


# ---------------------------------------------------------------------------- accuracy targets
def test_spiral_tracking_meets_targets_with_table1_config(craft4, spiral_gt, dtype, device):
    robot = craft4.to(device, dtype)
    lm, cfg = lm_from_config(robot)
    assert isinstance(lm, LevenbergMarquardt)
    assert cfg.lm.tol == 1e-10 and cfg.lm.max_iters == 200_000 and lm.mu == 50.0
    gt = spiral_gt  # float64 truth; the solver sees its inputs in `dtype`
    lengths, wrenches = on(gt.lengths, device, dtype), on(gt.wrenches, device, dtype)
    path = track(
        lm, lengths, wrenches, on(gt.poses[0], device, dtype), on(gt.tensions[0], device, dtype)
    )
    res = flag_result(robot, path.result, lengths, wrenches)
    assert path.solver == "lm" and len(path) == 50
    assert res.pose.dtype == dtype and res.pose.device.type == torch.device(device).type
    assert bool(res.converged.all()), res.status_names
    pose, tensions = res.pose.cpu().to(D), res.tensions.cpu().to(D)
    solve, tension = TOL[dtype]["solve"], TOL[dtype]["tension"]
    pos_err = (pose[:, :3] - gt.poses[:, :3]).norm(dim=-1)
    assert float(pos_err.max()) <= solve
    assert float((pose[:, 3:] - gt.poses[:, 3:]).abs().max()) <= solve
    assert float(orientation_error(pose[:, 3:], gt.poses[:, 3:]).max()) <= solve
    assert float((tensions - gt.tensions).abs().max()) <= tension
    # L_hat = |rho|^2: the residuals vanish to roundoff (float64: L_hat <= 1e-20)
    assert float(res.loss.max()) <= TOL[dtype]["atol"] ** 2
    if dtype == torch.float64:
        # quadratic convergence from the previous waypoint; in float32 every solve ends in
        # roundoff noise instead (the damping climbs to its bound: ~15 rejected trials more)
        assert int(res.iterations[1:].max()) <= 10
    assert bool(res.stable.all()) and not bool(res.slack.any())


def test_cold_start_converges_on_the_craft4_spiral(craft4, spiral_gt):
    gt = spiral_gt
    res = LevenbergMarquardt(craft4).solve(gt.lengths, gt.wrenches)
    assert bool(res.converged.all()), res.status_names
    assert float((res.pose - gt.poses).abs().max()) <= TOL[D]["solve"]
    assert float((res.tensions - gt.tensions).abs().max()) <= TOL[D]["tension"]
    assert int(res.iterations.max()) <= 30


def test_factor_damping_also_reaches_the_targets(craft4, spiral_gt):
    gt = spiral_gt
    lm = LevenbergMarquardt(craft4, damping=FactorDamping(initial=1e-2))
    res = track(lm, gt.lengths, gt.wrenches, gt.poses[0], gt.tensions[0]).result
    assert bool(res.converged.all())
    assert float((res.pose - gt.poses).abs().max()) <= TOL[D]["solve"]


# ---------------------------------------------------------------------------- scipy oracle
def scipy_problem(robot, lengths, wrench):
    """Residual and Jacobian of eq. 10 for scipy, through the torch model (test-only oracle)."""

    def fun(y):
        yt = torch.as_tensor(y, dtype=D)
        return FKObjective(robot).residuals(yt[:6], yt[6:], lengths, wrench).numpy()

    def jac(y):
        yt = torch.as_tensor(y, dtype=D)
        return FKObjective(robot).jacobian(yt[:6], yt[6:], lengths, wrench).numpy()

    return fun, jac


def test_agrees_with_scipy_least_squares_on_random_problems_3_to_8_cables(gen):
    least_squares = pytest.importorskip("scipy.optimize").least_squares
    count = 0
    for m in range(3, 9):
        robot = random_robot(m, gen)
        pose, t, lengths, wrench, gp, gt_ = random_problems(robot, 18, gen)
        res = LevenbergMarquardt(robot).solve(lengths, wrench, gp, gt_)
        assert bool(res.converged.all()), (m, res.status_names)
        for i in range(pose.shape[0]):
            fun, jac = scipy_problem(robot, lengths[i], wrench[i])
            y0 = torch.cat([gp[i], gt_[i]]).numpy()
            sp = least_squares(fun, y0, jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
            ours = torch.cat([res.pose[i], res.tensions[i]]).numpy()
            np.testing.assert_allclose(ours[:6], sp.x[:6], rtol=0, atol=TOL[D]["solve"])
            np.testing.assert_allclose(ours[6:], sp.x[6:], rtol=0, atol=TOL[D]["tension"])
            # and both found the problem's solution
            np.testing.assert_allclose(ours[:6], pose[i].numpy(), rtol=0, atol=TOL[D]["solve"])
            count += 1
    assert count >= 100


# ---------------------------------------------------------------------------- batching, inputs
def test_batched_solve_equals_one_by_one(gen, dtype, device):
    robot = random_robot(5, gen)
    pose, t, lengths, wrench, gp, gt_ = random_problems(robot, 8, gen)
    gp[3] = gp[3] + torch.tensor([0.2, -0.1, 0.1, 0.1, 0.0, 0.2], dtype=D)  # a slower row
    lengths, wrench, gp, gt_ = (on(x, device, dtype) for x in (lengths, wrench, gp, gt_))
    lm = LevenbergMarquardt(robot.to(device, dtype))
    batch = lm.solve(lengths, wrench, gp, gt_)
    assert len(set(batch.iterations.tolist())) > 1  # rows finish at different iterations
    assert bool(batch.converged.all()), batch.status_names
    solve, tension = TOL[dtype]["solve"], TOL[dtype]["tension"]
    assert float((batch.pose.cpu().to(D) - pose).abs().max()) <= solve
    assert float((batch.tensions.cpu().to(D) - t).abs().max()) <= tension
    for i in range(8):
        one = lm.solve(lengths[i], wrench[i], gp[i], gt_[i])
        assert int(one.status) == int(batch.status[i])
        if dtype == torch.float64:
            # the same iterates, to roundoff: the same answer after the same iterations
            assert_close(one.pose, batch.pose[i])
            assert_close(one.tensions, batch.tensions[i])
            assert int(one.iterations) == int(batch.iterations[i])
        else:
            # float32 solves end in roundoff noise (accepted / rejected trials decided by the
            # last bits, which batched kernels round differently): the same answer to the
            # solver's accuracy, not the same iterates
            torch.testing.assert_close(one.pose, batch.pose[i], atol=solve, rtol=0)
            torch.testing.assert_close(one.tensions, batch.tensions[i], atol=tension, rtol=0)


def test_unbatched_list_numpy_and_leading_dims(craft4, spiral_gt):
    gt = spiral_gt
    lm = LevenbergMarquardt(craft4)
    one = lm.solve(gt.lengths[3].tolist(), gt.wrenches[3].tolist(), gt.poses[2].tolist())
    assert isinstance(one, FKResult)
    assert one.pose.shape == (6,) and one.tensions.shape == (4,) and one.loss.shape == ()
    assert one.stable is None  # raw: the flags are a post-step
    one = flag_result(craft4, one, gt.lengths[3], gt.wrenches[3])
    assert one.converged.shape == () and bool(one.converged) and one.stable.shape == ()
    torch.testing.assert_close(one.pose, gt.poses[3], atol=TOL[D]["solve"], rtol=0)
    arr = lm.solve(gt.lengths[:6].numpy(), gt.wrenches[:6].numpy(), gt.poses[:6].numpy())
    assert arr.pose.shape == (6, 6) and arr.status.shape == (6,)
    grid = lm.solve(gt.lengths[:6].reshape(2, 3, 4), gt.wrenches[:6].reshape(2, 3, 6))
    assert grid.pose.shape == (2, 3, 6) and grid.converged.shape == (2, 3)
    torch.testing.assert_close(grid.pose.reshape(6, 6), arr.pose, atol=TOL[D]["solve"], rtol=0)
    # one initial pose broadcast to every row; gravity alone when wrench is None
    hang = lm.solve(gt.lengths[:2], None, gt.poses[0])
    assert hang.pose.shape == (2, 6) and bool(hang.converged.all())
    empty = lm.solve(torch.ones(0, 4, dtype=D))
    assert empty.pose.shape == (0, 6) and empty.status.shape == (0,)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(lengths=[1.0, float("nan"), 1.0, 1.0]), "lengths must be finite"),
        (dict(lengths=[1.0, 1.0, float("inf"), 1.0]), "lengths must be finite"),
        (dict(lengths=[1.0, 0.0, 1.0, 1.0]), r"lengths must be > 0"),
        (dict(lengths=[1.0, -2.0, 1.0, 1.0]), r"lengths must be > 0"),
        (dict(lengths=[1.0, 1.0, 1.0]), r"lengths must have shape \(\.\.\., 4\)"),
        (dict(lengths=[[1.0] * 5]), "4 cables"),
        (dict(lengths=2.0), "lengths must have shape"),
        (dict(lengths=[2.0] * 4, wrench=[0, 0, float("nan"), 0, 0, 0]), "wrench must be finite"),
        (dict(lengths=[2.0] * 4, wrench=[0, 0, -9.8]), r"wrench must have shape"),
        (dict(lengths=[2.0] * 4, init_pose=[0, 0, 1]), r"init_pose must have shape"),
        (dict(lengths=[2.0] * 4, init_tensions=[1, 2, 3]), r"init_tensions must have shape"),
        (dict(lengths=[[2.0] * 4] * 3, init_pose=[[0.0] * 6] * 2), "batch shape"),
        (dict(lengths=[["a"] * 4]), "lengths must be numeric"),
    ],
)
def test_bad_inputs_raise_naming_the_culprit(craft4, kwargs, match):
    with pytest.raises(ValueError, match=match):
        LevenbergMarquardt(craft4).solve(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(tol=-1.0), "step_tol"),
        (dict(max_iters=0), "max_iters"),
        (dict(damping="nielsen"), "damping"),
        (dict(stopping={"tol": 1}), "stopping"),
    ],
)
def test_bad_constructor_arguments(craft4, kwargs, match):
    with pytest.raises(ValueError, match=match):
        LevenbergMarquardt(craft4, **kwargs)


def test_bad_track_inputs(craft4, spiral_gt):
    lm = LevenbergMarquardt(craft4)
    with pytest.raises(ValueError, match=r"lengths must have shape \(N, 4\)"):
        track(lm, spiral_gt.lengths[0])
    with pytest.raises(ValueError, match=r"wrenches must have shape \(50, 6\)"):
        track(lm, spiral_gt.lengths, spiral_gt.wrenches[:10])
    with pytest.raises(ValueError, match="init_pose must be one vector"):
        track(lm, spiral_gt.lengths, init_pose=spiral_gt.poses[:2])


def test_damping_and_stopping_validation():
    with pytest.raises(ValueError, match="initial"):
        NielsenDamping(initial=0.0)
    with pytest.raises(ValueError, match="up"):
        FactorDamping(up=1.0)
    with pytest.raises(ValueError, match="residual_tol"):
        StoppingRule(residual_tol=float("inf"))


def test_nielsen_update_by_hand():
    lam = torch.tensor([1.0, 1.0, 1.0, 1.0], dtype=D)
    nu = torch.tensor([2.0, 2.0, 4.0, 2.0], dtype=D)
    acc = torch.tensor([True, True, False, True])
    gain = torch.tensor([1.0, 0.5, -1.0, 0.75], dtype=D)
    lam2, nu2 = NielsenDamping().update(lam, nu, acc, gain)
    # MNT 2004 eq. 2.21: 1 - (2g - 1)^3 floored at 1/3; rejection multiplies by nu, doubles nu
    torch.testing.assert_close(lam2, torch.tensor([1 / 3, 1.0, 4.0, 0.875], dtype=D))
    torch.testing.assert_close(nu2, torch.tensor([2.0, 2.0, 8.0, 2.0], dtype=D))


# ---------------------------------------------------------------------------- statuses
def rigid_craft4(craft4):
    return CableRobot(craft4.exit_points, craft4.anchor_points, craft4.mass, RigidCable())


def test_unreachable_lengths_are_flagged_not_converged(craft4):
    rigid = rigid_craft4(craft4)
    res = LevenbergMarquardt(rigid).solve([[0.5] * 4, [3.0] * 4])
    assert res.converged.tolist() == [False, True]
    assert int(res.status[0]) == Status.UNREACHABLE
    assert float(res.loss[0]) > 1.0
    # elastic cables: the same lengths have a solution at absurd strain, flagged over-tension
    el = flag_result(craft4, LevenbergMarquardt(craft4).solve([0.5] * 4), [0.5] * 4)
    assert bool(el.converged) and bool(el.over_tension)
    assert float(el.tensions.min()) > craft4.tension_bounds[1]


def test_status_values(craft4, spiral_gt):
    gt = spiral_gt
    lm = LevenbergMarquardt(craft4)
    exact = lm.solve(gt.lengths[5], gt.wrenches[5], gt.poses[5], gt.tensions[5])
    assert int(exact.status) == Status.RESIDUAL_TOLERANCE and int(exact.iterations) == 0
    # only the step test may stop it (the gradient sits at the roundoff floor, ~1e-14, here)
    step = LevenbergMarquardt(craft4, stopping=StoppingRule(residual_tol=0.0, gradient_tol=0.0))
    res = step.solve(gt.lengths[5], gt.wrenches[5], gt.poses[4], gt.tensions[4])
    assert int(res.status) == Status.STEP_TOLERANCE and bool(res.converged)
    assert float((res.pose - gt.poses[5]).abs().max()) <= TOL[D]["solve"]
    capped = LevenbergMarquardt(craft4, max_iters=1).solve(gt.lengths[5])
    assert int(capped.status) == Status.MAX_ITERATIONS and not bool(capped.converged)
    assert int(capped.iterations) == 1
    grad = LevenbergMarquardt(
        craft4, stopping=StoppingRule(gradient_tol=1e6, unreachable_loss=1e6)
    ).solve(gt.lengths[5], gt.wrenches[5], gt.poses[4], gt.tensions[4])
    assert int(grad.status) == Status.GRADIENT_TOLERANCE and int(grad.iterations) == 0
    # an anchor on its exit point: zero cable length, the residual is not finite
    on_exit = torch.cat([craft4.exit_points[0] - craft4.anchor_points[0], torch.zeros(3)])
    bad = lm.solve(gt.lengths[5], None, on_exit, gt.tensions[5])
    assert int(bad.status) == Status.NOT_FINITE and not bool(bad.converged)
    assert set(exact.status_names) == {"RESIDUAL_TOLERANCE"}


# ---------------------------------------------------------------------------- tracker
def test_track_callbacks_fire_in_order(craft4, spiral_gt):
    gt = spiral_gt[:4]
    rec = Recorder()
    path = track(
        LevenbergMarquardt(craft4),
        gt.lengths,
        gt.wrenches,
        gt.poses[0] + 0.01,
        None,
        callbacks=[rec],
    )
    assert_callback_order(rec.events, path, "lm")
    # what the harness leaves open: the LM reports exactly one step per iteration, from 1
    steps = [e for e in rec.events if e[0] == "step"]
    expected = [
        ("step", k, j) for k in range(4) for j in range(1, int(path.result.iterations[k]) + 1)
    ]
    assert [e[:3] for e in steps] == expected
    assert path.time_s.shape == (4,) and bool((path.time_s > 0).all())
    assert path.warmup_time_s == float(path.time_s[0])
    assert path.warmup_steps == int(path.result.iterations[0]) > 0


def test_track_restarts_from_last_good_waypoint(craft4):
    rigid = rigid_craft4(craft4)
    poses = spiral(5, radius=0.1)
    t = torch.full((4,), 20.0, dtype=D)
    gt = fixed_tension_ground_truth(rigid, poses, t)
    lengths = gt.lengths.clone()
    lengths[2] = 0.5  # no pose fits
    path = track(LevenbergMarquardt(rigid), lengths, gt.wrenches, gt.poses[0], gt.tensions[0])
    res = path.result
    assert res.converged.tolist() == [True, True, False, True, True]
    assert int(res.status[2]) == Status.UNREACHABLE
    keep = torch.tensor([0, 1, 3, 4])
    assert float((res.pose[keep] - gt.poses[keep]).abs().max()) <= TOL[D]["solve"]


def test_every_lm_config_override_reaches_the_constructor(craft4):
    lm, cfg = lm_from_config(
        craft4, "lm.tol=1e-12", "lm.max_iters=7", "lm.damping.initial=1e-6", "mu=10.0"
    )
    assert lm.stopping.step_tol == 1e-12 and lm.stopping.max_iters == 7
    assert lm.damping.initial == 1e-6 and lm.mu == 10.0
    # the flags are a post-step of the run now (top-level `flags`), not an LM setting
    assert isinstance(lm.damping, NielsenDamping) and cfg.flags and lm.compile == "auto"
    assert "flags" not in cfg.lm


def test_craft8_measured_solves_from_a_nearby_guess():
    robot = load_robot("craft8_measured")
    cx, cy = frame_centre(robot)
    pose = torch.tensor([cx, cy, 1.2, 0.0, 0.0, 0.0], dtype=D)
    t = least_squares_tensions(robot, pose)
    lengths = robot.unstrained_lengths(pose, t)
    wrench = robot.dehomogenize((robot.wrench_matrix(pose) @ t[:, None])[:, 0])
    res = LevenbergMarquardt(robot).solve(lengths, wrench, pose + 0.01, t + 1.0)
    assert bool(res.converged)
    torch.testing.assert_close(res.pose, pose, atol=TOL[D]["solve"], rtol=0)


def test_compiled_solver_builds_every_table_before_compiling(craft4):
    # no compiled graph may fill a table (that would recompile on the next call): the solver's
    # objective holds every variant from its construction, and nothing is cached on the robot
    robot = craft4.replace()
    lm = LevenbergMarquardt(robot, compile=True)
    assert set(lm.objective.tables._fast) == {False, True}
    assert not hasattr(robot, "evaluation_cache")
