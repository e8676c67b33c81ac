"""UFKNN on a robot with sagging cables: its output is the pose and the 2m forces (H, V)."""

from __future__ import annotations

import pytest
import torch
from conftest import Recorder

from cdpr_fk import FKObjective, LevenbergMarquardt, UFKNNTracker
from cdpr_fk.core import Status
from cdpr_fk.data import spiral
from cdpr_fk.data.sag_ground_truth import sag_ground_truth
from cdpr_fk.loops import PathTracker
from cdpr_fk.model import CableRobot, SaggingCable
from cdpr_fk.model.sag_igsp import straight_twin
from cdpr_fk.solvers import UFKNN, GaussNewton, UFKNNModule

F64 = torch.float64
FIELD = [[60, 40, 40], [-60, 40, 40], [-60, -40, 40], [60, -40, 40.0]]
CAMERA = [[0.3, 0.3, 0.1], [-0.3, 0.3, 0.1], [-0.3, -0.3, 0.1], [0.3, -0.3, 0.1]]


@pytest.fixture(scope="module")
def robot():
    """A 4-cable field camera whose cables sag by metres (with drums: L_c != L0)."""
    cable = SaggingCable(axial_stiffness=3e5, linear_density=0.1, drum_length=[0, 5, 10, 0])
    return CableRobot(FIELD, CAMERA, 25.0, cable, tension_bounds=(1, 5000))


@pytest.fixture(scope="module")
def path(robot):
    """Eight waypoints of a spiral (radius 5 m, 10 -> 14 m up), the sag IK's equilibria."""
    return sag_ground_truth(robot, spiral(8, radius=5.0, z_start=10.0, z_end=14.0, turns=0.5))


@pytest.fixture(scope="module")
def lm_path(robot, path):
    lm = LevenbergMarquardt(robot, compile=False)
    return PathTracker(lm).track(path.lengths, path.wrenches, path.poses[0], path.tensions[0])


def _track(robot, path, **kwargs):
    settings = {"optimizer": GaussNewton, "threshold": 1e-20, "max_steps": 50, "compile": False}
    tracker = UFKNNTracker(robot, **{**settings, **kwargs})
    return tracker.track(path.lengths, path.wrenches, path.poses[0], path.tensions[0])


def test_the_network_outputs_the_pose_and_the_2m_forces(robot, path):
    net = UFKNN(robot, hidden=12, seed=3)
    assert net.num_forces == 8 and net.V.shape == (14, 12) and net.W.shape == (12, 10)
    y = net(net.inputs(path.lengths, path.wrenches))
    assert y.shape == (8, 14)
    assert "forces=8" in repr(net)
    straight = straight_twin(robot)
    with pytest.raises(ValueError, match=r"net outputs 8 force unknowns but the objective has 4"):
        UFKNNModule(FKObjective(straight), net)


def test_the_closed_form_gradient_is_autograds_through_the_sag_objective(robot, path):
    objective = FKObjective(robot)
    net = UFKNN(robot, hidden=20, seed=1)
    start = objective.start(path.poses[0], path.tensions[0])
    net.set_reference(start[:6], start[6:])
    module = UFKNNModule(objective, net)
    module.configure_optimizers()
    x = net.inputs(path.lengths, path.wrenches)
    batch = module.make_batch(x[2], path.lengths[2], path.wrenches[2])
    loss = module.training_step(batch)
    module.backward()
    grads = [p.grad.clone() for p in net.parameters()]
    net.zero_grad()
    y = net(x[2])
    ref = objective.loss(y[:6], y[6:], path.lengths[2], path.wrenches[2])
    ref.backward()
    torch.testing.assert_close(loss, ref.detach(), rtol=1e-10, atol=1e-14)
    for g, p in zip(grads, net.parameters(), strict=True):
        torch.testing.assert_close(g, p.grad, rtol=1e-9, atol=1e-12)


def test_ufknn_tracks_a_sagging_path_to_the_lms_answers(robot, path, lm_path):
    r, ref = _track(robot, path).result, lm_path.result
    assert bool(r.converged.all()) and set(r.status.tolist()) == {int(Status.THRESHOLD)}
    assert bool(ref.converged.all())
    assert float(r.loss.max()) <= 1e-20
    assert float((r.pose - ref.pose).abs().max()) <= 1e-9  # [m, rad]
    assert r.cable_forces.shape == (8, 4, 2) and r.exit_tensions.shape == (8, 4)
    torch.testing.assert_close(r.cable_forces, ref.cable_forces, rtol=0, atol=1e-7)  # [N]
    torch.testing.assert_close(r.tensions, ref.tensions, rtol=0, atol=1e-7)
    torch.testing.assert_close(r.exit_tensions, ref.exit_tensions, rtol=0, atol=1e-7)
    # the exit tensions are those of the answer's forces at the path's lengths (drums included)
    top = FKObjective(robot).exit_tensions(r, path.lengths)
    torch.testing.assert_close(r.exit_tensions, top, rtol=0, atol=1e-12)
    assert bool((r.exit_tensions > r.tensions).all())  # the exit carries the cable's weight


@pytest.mark.parametrize("warmup", ["closed_form", "algorithm1"])
def test_the_warmup_reaches_the_first_waypoint(robot, path, lm_path, warmup):
    recorder = Recorder()
    tracker = UFKNNTracker(
        robot, optimizer=GaussNewton, threshold=1e-20, warmup=warmup, max_steps=50, compile=False
    )
    short = path[:2]
    res = tracker.track(
        short.lengths,
        short.wrenches,
        short.poses[0],
        short.tensions[0],
        callbacks=[recorder],
    )
    r = res.result
    assert bool(r.converged.all())
    assert float((r.pose - lm_path.result.pose[:2]).abs().max()) <= 1e-9
    warm = [e[2:] for e in recorder.events if e[0] == "step" and e[1] == -1]
    assert warm[-1][1] <= 1e-20 < warm[0][1]
    # closed_form: step 0 is the fit (the first pose, the tensions along the chords)
    assert warm[0][0] == (0 if warmup == "closed_form" else 1)


def test_the_closed_form_fit_is_the_lms_start(robot, path):
    objective = FKObjective(robot)
    net = UFKNN(robot, hidden=30, seed=2)
    module = UFKNNModule(objective, net)
    start = objective.start(path.poses[0], path.tensions[0])  # (s, H, V) along the chords
    x = net.inputs(path.lengths[0], path.wrenches[0])
    module.fit_output(x, start[:6], start[6:])
    torch.testing.assert_close(net(x), start, rtol=0, atol=1e-10)


def test_load_cells_at_the_exits_join_ufknns_objective(robot, path, lm_path):
    tracker = UFKNNTracker(
        robot, optimizer=GaussNewton, threshold=1e-20, max_steps=50, compile=False
    )
    cells = lm_path.result.exit_tensions
    res = tracker.track(
        path.lengths,
        path.wrenches,
        path.poses[0],
        path.tensions[0],
        sensors={"load_cells": cells},
    )
    r = res.result
    assert bool(r.converged.all())
    assert float((r.pose - lm_path.result.pose).abs().max()) <= 1e-9
