"""The inclinometer and yaw on a robot with sagging cables: functions of the pose alone."""

from __future__ import annotations

import pytest
import torch

from cdpr_fk import FKObjective, LevenbergMarquardt
from cdpr_fk.model import CableRobot, SaggingCable, sensor_blocks
from cdpr_fk.model.sag_igsp import sag_inverse_kinematics

F64 = torch.float64
FIELD = [[30, 20, 20], [-30, 20, 20], [-30, -20, 20], [30, -20, 20.0]]
CAMERA = [[0.3, 0.3, 0.1], [-0.3, 0.3, 0.1], [-0.3, -0.3, 0.1], [0.3, -0.3, 0.1]]
POSES = torch.tensor([[4.0, -2.0, 10.0, 0, 0, 0.1], [-3.0, 1.0, 12.0, 0, 0, 0.0]], dtype=F64)
SENSORS = ["inclinometer", "yaw", "load_cells"]


def _robot(dtype=F64):
    cable = SaggingCable(axial_stiffness=2e5, linear_density=0.1, drum_length=[0, 5, 10, 0])
    return CableRobot(
        FIELD, CAMERA, 25.0, cable, com=[0.02, -0.01, -0.2], tension_bounds=(1, 5000), dtype=dtype
    )


def _readings(robot, poses, exit_tensions):
    """The model's inclinometer, yaw and load-cell readings at ``poses``."""
    blocks = {b.name: b for b in sensor_blocks(SENSORS)}
    out = {n: blocks[n].predict(robot, poses, None, False)[0] for n in ("inclinometer", "yaw")}
    return {**out, "load_cells": exit_tensions}


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_pose_sensor_jacobian_matches_autograd(dtype, gen):
    robot = _robot(dtype)
    ik = sag_inverse_kinematics(_robot(), POSES)
    objective = FKObjective(robot, extra_blocks=sensor_blocks(SENSORS))
    assert objective.block_slices["inclinometer"] == slice(14, 16)
    assert objective.block_slices["yaw"] == slice(16, 17)
    assert objective.block_slices["load_cells"] == slice(17, 21)
    s = (ik.poses + 0.01 * torch.randn(ik.poses.shape, generator=gen, dtype=F64)).to(dtype)
    f = (ik.forces * 1.05).to(dtype)
    meas = {
        k: (v + 0.01).to(dtype) for k, v in _readings(_robot(), ik.poses, ik.exit_tensions).items()
    }
    lengths = ik.lengths.to(dtype)
    rho, jac = objective.residuals_and_jacobian(s, f, lengths, **meas)
    assert rho.shape == (2, 21) and jac.shape == (2, 21, 14)
    # the pose sensors' rows have no force columns
    assert float(jac[:, 14:17, 6:].abs().max()) == 0.0

    def fn(y, lk, incl, yaw, cells):
        return objective.residuals(y[:6], y[6:], lk, inclinometer=incl, yaw=yaw, load_cells=cells)

    y = torch.cat([s, f], -1)
    auto = torch.func.vmap(torch.func.jacrev(fn))(y, lengths, *(meas[k] for k in SENSORS))
    tol = {"rtol": 1e-9, "atol": 1e-11} if dtype == F64 else {"rtol": 1e-3, "atol": 2e-4}
    torch.testing.assert_close(jac, auto, **tol)


def test_lm_with_the_pose_sensors_recovers_the_pose():
    robot = _robot()
    ik = sag_inverse_kinematics(robot, POSES)
    assert float(ik.poses[:, 3:5].abs().max()) > 1e-3  # an off-centre mass: the platform tilts
    meas = _readings(robot, ik.poses, ik.exit_tensions)
    lm = LevenbergMarquardt(robot, compile=False)
    res = lm.solve(ik.lengths, init_pose=ik.poses + 0.02, sensors=meas)
    assert res.converged.all(), res.status_names
    assert float((res.pose - ik.poses).abs().max()) <= 1e-9
    assert float(res.loss.max()) < 1e-20
    # a wrong inclinometer reading pulls the answer: the block is in the objective
    tilted = {**meas, "inclinometer": meas["inclinometer"] + 0.01}
    off = lm.solve(ik.lengths, init_pose=ik.poses, sensors=tilted)
    assert float(off.loss.min()) > 1e-6
