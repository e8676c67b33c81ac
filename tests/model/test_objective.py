"""FKObjective: named blocks, the one mu, and a new block appended as the docs describe."""

from __future__ import annotations

import pytest
import torch
from conftest import assert_close, close

from cdpr_fk import FKObjective, LevenbergMarquardt, PathTracker
from cdpr_fk.core import FKResult, Status

D = torch.float64
POSE = torch.tensor([0.1, -0.2, 1.1, 0.02, -0.03, 0.1], dtype=D)
T = torch.tensor([20.0, 22.0, 18.0, 21.0], dtype=D)


class PositionPrior:
    """A toy sensor block: ``(p - p_measured) / sigma`` (3 residuals)."""

    name = "position"

    def __init__(self, sigma: float):
        self.sigma = sigma

    def size(self, robot) -> int:
        return 3

    def evaluate(self, robot, pose, tensions, measurement, jacobian: bool):
        rho = (pose[..., :3] - measurement) / self.sigma
        if not jacobian:
            return rho, None
        jac = torch.zeros(rho.shape + (6 + robot.num_cables,), dtype=rho.dtype)
        jac[..., :, :3] = torch.eye(3, dtype=rho.dtype) / self.sigma
        return rho, jac


def test_the_blocks_split_the_residuals_and_the_jacobian_rows(craft4):
    objective = FKObjective(craft4, mu=50.0)
    lengths = craft4.unstrained_lengths(POSE, T) + 0.01
    rho, jac = objective.residuals_and_jacobian(POSE, T, lengths)
    parts = objective.split(rho)
    rows = objective.split(jac, dim=-2)
    assert [tuple(parts[k].shape) for k in ("lengths", "equilibrium")] == [(4,), (6,)]
    assert [tuple(rows[k].shape) for k in ("lengths", "equilibrium")] == [(4, 10), (6, 10)]
    blocks = objective.blocks(POSE, T, lengths)  # unweighted: mu applies to the objective only
    torch.testing.assert_close(
        parts["equilibrium"], 50.0**0.5 * blocks["equilibrium"][0], **close(D)
    )
    assert_close(rows["lengths"], blocks["lengths"][1])
    eq, d_eq = objective.equilibrium(POSE, T)
    assert_close(eq, blocks["equilibrium"][0])
    assert_close(d_eq, blocks["equilibrium"][1])


def test_an_extra_block_is_appended_with_its_measurement(craft4):
    prior = PositionPrior(sigma=0.01)
    objective = FKObjective(craft4, extra_blocks=[prior])
    assert objective.block_names == ("lengths", "equilibrium", "position")
    assert objective.num_residuals == 13
    lengths = craft4.unstrained_lengths(POSE, T)
    measured = POSE[:3] + torch.tensor([0.001, 0.0, -0.002], dtype=D)
    rho, jac = objective.residuals_and_jacobian(POSE, T, lengths, position=measured)
    torch.testing.assert_close(objective.split(rho)["position"], (POSE[:3] - measured) / 0.01)

    def residuals(y):
        return objective.residuals(y[:6], y[6:], lengths, position=measured)

    auto = torch.func.jacrev(residuals)(torch.cat([POSE, T]))
    assert_close(jac, auto)
    with pytest.raises(ValueError, match=r"residual block 'position' needs its measurement"):
        objective.residuals(POSE, T, lengths)
    with pytest.raises(ValueError, match=r"residual block names must be distinct"):
        FKObjective(craft4, extra_blocks=[prior, prior])
    with pytest.raises(ValueError, match=r"mu must be a finite number > 0, got -1"):
        FKObjective(craft4, mu=-1)


class Spy:
    """A waypoint solver that converges on a given pattern and records the loop's calls."""

    name = "spy"

    def __init__(self, robot, converged):
        self.robot, self.converged, self.calls = robot, converged, []

    def start_path(self, lengths, wrenches, init_pose, init_tensions):
        self.calls.append("start")

    def solve_waypoint(self, index, on_step):
        self.calls.append(f"solve {index}")
        ok = self.converged[index]
        status = Status.RESIDUAL_TOLERANCE if ok else Status.MAX_ITERATIONS
        return FKResult(
            POSE,
            T,
            torch.tensor(0.0, dtype=D),
            torch.tensor(1),
            torch.tensor(ok),
            torch.tensor(int(status)),
        )

    def commit(self):
        self.calls.append("commit")

    def rollback(self):
        self.calls.append("rollback")


def test_the_path_loop_commits_good_waypoints_and_rolls_back_the_others(craft4):
    spy = Spy(craft4, [True, False, True])
    lengths = craft4.unstrained_lengths(POSE, T).expand(3, 4)
    path = PathTracker(spy).track(lengths)
    assert spy.calls == ["start", "solve 0", "commit", "solve 1", "rollback", "solve 2", "commit"]
    assert path.result.converged.tolist() == [True, False, True]
    # an untrusted converged answer is rolled back too; a solver with retry_waypoint is retried
    lm = LevenbergMarquardt(craft4)
    untrusting = PathTracker(lm, trust=lambda res, k: k != 1)
    path = untrusting.track(lengths, init_pose=POSE, init_tensions=T)
    assert path.extra["retried"] == [1]


def test_a_solvers_sensor_blocks_are_added_to_the_objectives_own(craft4):
    from conftest import load_robot

    from cdpr_fk.model import sensor_blocks

    irma = load_robot("irma4u")
    own = FKObjective(irma, 10.0, sensor_blocks(["inclinometer"]))
    both = own.with_blocks(sensor_blocks(["swivels", "inclinometer"]))
    assert both.block_names == ("lengths", "equilibrium", "inclinometer", "swivels")
    assert both.mu == 10.0 and both.tables is own.tables
    lm = LevenbergMarquardt(own)
    objective, _ = lm.objective_for(("swivels",))
    assert objective.block_names == ("lengths", "equilibrium", "inclinometer", "swivels")


def test_one_set_of_evaluation_tables_per_robot_across_threads(craft4):
    import threading

    robot = craft4.replace(mass=3.0)
    got, barrier = [], threading.Barrier(8)

    def make():
        barrier.wait()
        got.append(FKObjective(robot).tables)

    threads = [threading.Thread(target=make) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 8 and all(t is got[0] for t in got)
    assert not got[0]._fast  # built on first use only
    rho = FKObjective(robot).residuals(
        torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), [20.0] * 4, [2.0] * 4
    )
    assert rho.shape == (10,) and set(got[0]._fast) == {False}  # gravity at P: one variant


@pytest.mark.parametrize("gravity", [True, False])
@pytest.mark.parametrize("cable", ["elastic", "rigid", "com"])
def test_a_large_batch_equilibrium_block_is_the_general_forms(craft4, monkeypatch, gravity, cable):
    # from BATCH_LAST_MIN rows, with the Jacobian: the closed form entry by entry, to roundoff
    from cdpr_fk import RigidCable
    from cdpr_fk.model import evaluation

    robot = {
        "elastic": craft4,
        "rigid": craft4.replace(cable=RigidCable()),
        "com": craft4.replace(com=torch.tensor([0.01, -0.02, -0.05], dtype=D)),
    }[cable]
    gen = torch.Generator().manual_seed(3)
    n = evaluation.BATCH_LAST_MIN + 9
    pose = torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype=D) + 0.2 * (
        torch.rand(n, 6, generator=gen, dtype=D) - 0.5
    )
    t = 20.0 + 30.0 * torch.rand(n, 4, generator=gen, dtype=D)
    wrench = None if gravity else torch.tensor([1.0, -2.0, -80.0, 0.3, -0.1, 0.2], dtype=D)
    obj = FKObjective(robot)
    calls = []
    fast_form = evaluation.evaluate_flat
    monkeypatch.setattr(
        "cdpr_fk.model.objective.evaluate_flat",
        lambda *a, **k: calls.append(1) or fast_form(*a, **k),
    )
    fast = obj.equilibrium(pose, t, wrench)
    assert calls == [1]
    monkeypatch.setattr(evaluation, "BATCH_LAST_MIN", n + 1)
    ref = obj.equilibrium(pose, t, wrench)
    for a, b in zip(fast, ref, strict=True):
        assert a.shape == b.shape
        assert_close(a, b, rtol=0, atol=1e-13 * float(b.abs().max()))
