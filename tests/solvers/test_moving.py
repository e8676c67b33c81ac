"""A moving platform: the equilibrium as a force prior (motion=moving, cdpr_fk.model.moving_objective)
and the static residual that says a sample was not at rest, on the real IRMA4U swung by hand
with its winches locked, measured against motion capture."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import pandas as pd
import pytest
import torch
from conftest import assert_close, compose_config, load_robot
from hydra.utils import instantiate

from cdpr_fk import FKObjective, LevenbergMarquardt
from cdpr_fk.data import load_recording, spiral_ground_truth
from cdpr_fk.experiment import run_tracking
from cdpr_fk.model import (
    equilibrium_std,
    least_squares_tensions,
    moving_objective,
    mu_for_force_std,
    orientation_error,
    static_residual,
)

D = torch.float64
FREEMOTION = Path(__file__).resolve().parents[2].parent / "shared/reference/irma4u/freemotion02"
needs_freemotion = pytest.mark.skipif(
    not FREEMOTION.is_dir(),
    reason=f"the IRMA4U motion-capture run is not here ({FREEMOTION} is absent)",
)


def test_the_force_deviation_and_mu_are_one_weight(craft4):
    """sigma_F = m g sigma_l / (r sqrt(mu)), both ways; the equilibrium rows of the objective
    are then the wrench imbalance in units of sigma_F (torques of sigma_F r)."""
    for force_std in (0.5, 5.0, 50.0):
        mu = mu_for_force_std(craft4, force_std)
        assert equilibrium_std(craft4, mu) == pytest.approx(force_std, rel=1e-12)
    objective = moving_objective(craft4, 20.0)
    pose = torch.tensor([0.1, -0.2, 1.1, 0.05, -0.03, 0.2], dtype=D)
    t = torch.tensor([30.0, 40.0, 35.0, 25.0], dtype=D)
    lengths = craft4.unstrained_lengths(pose, t)
    rho = objective.residuals(pose, t, lengths)
    imbalance = (craft4.wrench_matrix(pose) @ t) - craft4.homogenize(craft4.gravity_wrench(pose))
    scale = craft4.sensor_std["lengths"] / craft4.characteristic_length / 20.0
    assert_close(rho[4:10], scale * imbalance, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match=r"^force_std must be a finite number > 0 \[N\], got 0$"):
        mu_for_force_std(craft4, 0)


def test_motion_moving_selects_the_force_prior_objective():
    cfg = compose_config("robot=craft4", "motion=moving")
    robot = instantiate(cfg.robot)
    objective = instantiate(cfg.objective, robot=robot)
    assert isinstance(objective, FKObjective)
    assert equilibrium_std(robot, objective.mu) == pytest.approx(50.0)
    default = instantiate(compose_config("robot=craft4").objective, robot=robot)
    assert default.mu == 50.0  # motion=static: eq. 10 with Table 1's mu


def test_the_static_residual_is_zero_at_equilibria_and_the_unbalanceable_wrench_elsewhere(craft4):
    from cdpr_fk.model import inverse_geometrico_static

    positions = torch.tensor([[0.0, 0.0, 1.2], [0.3, -0.2, 1.0]], dtype=D)
    eq = inverse_geometrico_static(craft4, positions)
    assert float(static_residual(craft4, eq.poses).max()) <= 1e-9 * craft4.weight
    tilted = eq.poses.clone()
    tilted[:, 3] += 0.2  # a roll the cables cannot hold without an extra torque
    r = static_residual(craft4, tilted)
    t = least_squares_tensions(craft4, tilted)
    w = craft4.homogenize(craft4.gravity_wrench(tilted))
    expected = torch.linalg.vector_norm(
        (craft4.wrench_matrix(tilted) @ t[..., None])[..., 0] - w, dim=-1
    )
    assert_close(r, expected, rtol=1e-12, atol=1e-12)
    assert float(r.min()) > 1e-3 * craft4.weight


@needs_freemotion
@pytest.mark.slow
def test_on_a_platform_swung_by_hand_the_moving_mode_follows_the_motion_capture(tmp_path):
    """IRMA4U with its winches locked, swung by hand (up to 1.3 m/s, 380 deg/s): every sensor
    with Table 1's statics is 22 mm / 12 deg off the motion capture; with the equilibrium a 50 N
    force prior, 3.3 mm / 1.1 deg (medians, the whole half after the registration block). Here
    every 12th sample after it, and the flag in both modes: the swing moving, the rests not."""
    robot = load_robot("irma4u_lab3")
    vicon = pd.read_csv(FREEMOTION / "vicon_part1.csv")
    data = load_recording(FREEMOTION / "recording_part1.csv", robot)
    later = vicon.index[vicon["registration_block"] == 0][::12]
    rests = vicon.index[(vicon["registration_block"] == 1) & (vicon["static"] == 1)][::6]
    rows = torch.tensor(list(rests) + list(later))
    truth = torch.tensor(vicon[["x", "y", "z", "phi", "theta", "psi"]].to_numpy(), dtype=D)[rows]
    sub = data[rows].replace(init_pose=truth[0])
    errors = {}
    for name, objective in (("static", FKObjective(robot)), ("moving", moving_objective(robot))):
        solver = LevenbergMarquardt(objective, name=name)
        run = run_tracking(robot, sub, {name: solver}, tmp_path / name, figures=False)
        pose = run.results[name].result.pose
        n = len(rests)
        position = torch.linalg.vector_norm(pose[n:, :3] - truth[n:, :3], dim=-1)
        angle = orientation_error(pose[n:, 3:], truth[n:, 3:]) * 180 / math.pi
        errors[name] = (float(position.median()), float(angle.median()))
        # the flag, in either mode (the static mode's answers tested at the moving mode's)
        moving = torch.tensor(run.waypoints["moving"].to_numpy())
        fast = torch.tensor(vicon["speed_m_s"].to_numpy())[rows] > 0.3
        assert float(moving[:n].double().mean()) <= 0.1  # the rests: at rest
        assert float(moving[fast].double().mean()) >= 0.9  # the swing: moving
        if name == "moving":
            assert run.metric("slack") == 0
    assert errors["moving"][0] <= 4e-3 and errors["moving"][1] <= 1.3
    assert errors["static"][0] >= 3 * errors["moving"][0]


def test_the_moving_mode_without_a_kinematic_sensor_warns_it_gives_the_static_answers(
    tmp_path, craft4, caplog
):
    gt = spiral_ground_truth(craft4, num_waypoints=3)
    solvers = {
        "static": LevenbergMarquardt(FKObjective(craft4), name="static"),
        "moving": LevenbergMarquardt(moving_objective(craft4), name="moving"),
    }
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.experiment"):
        run = run_tracking(craft4, gt, solvers, tmp_path, figures=False)
    warned = [r.getMessage() for r in caplog.records if "moving mode" in r.getMessage()]
    assert warned == [
        "moving: the moving mode (the equilibrium a 50 N force prior) needs a kinematic sensor"
        " (swivels, inclinometer, yaw) among the readings; without one the lengths fix the pose"
        " through the statics alone and its answers are the static mode's (use motion=static,"
        " or give the recording those sensors)"
    ]
    # and so they are: the same answers as the static mode's, to the solver's tolerance
    assert_close(
        run.results["moving"].result.pose, run.results["static"].result.pose, atol=1e-7, rtol=0
    )
