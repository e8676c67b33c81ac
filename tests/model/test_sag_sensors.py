"""Load cells on a robot with sagging cables: they read the tension at the exit."""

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


def _robot(dtype=F64):
    cable = SaggingCable(axial_stiffness=2e5, linear_density=0.1, drum_length=[0, 5, 10, 0])
    return CableRobot(FIELD, CAMERA, 25.0, cable, tension_bounds=(1, 5000), dtype=dtype)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_load_cell_jacobian_matches_autograd(dtype, gen):
    robot = _robot(dtype)
    ik = sag_inverse_kinematics(_robot(), POSES)
    objective = FKObjective(robot, extra_blocks=sensor_blocks(["load_cells"]))
    assert objective.block_slices["load_cells"] == slice(14, 18)
    s = (ik.poses + 0.01 * torch.randn(ik.poses.shape, generator=gen, dtype=F64)).to(dtype)
    f = (ik.forces * 1.05).to(dtype)
    lengths, cells = ik.lengths.to(dtype), (ik.exit_tensions + 3.0).to(dtype)
    rho, jac = objective.residuals_and_jacobian(s, f, lengths, load_cells=cells)
    assert rho.shape == (2, 18) and jac.shape == (2, 18, 14)

    def fn(y, lk, ck):
        return objective.residuals(y[:6], y[6:], lk, load_cells=ck)

    auto = torch.func.vmap(torch.func.jacrev(fn))(torch.cat([s, f], -1), lengths, cells)
    tol = {"rtol": 1e-9, "atol": 1e-11} if dtype == F64 else {"rtol": 1e-3, "atol": 2e-4}
    torch.testing.assert_close(jac, auto, **tol)


def test_the_cells_read_the_exit_tension():
    robot = _robot()
    ik = sag_inverse_kinematics(robot, POSES)
    lm = LevenbergMarquardt(robot, compile=False)
    res = lm.solve(ik.lengths, init_pose=ik.poses + 0.02, sensors={"load_cells": ik.exit_tensions})
    assert res.converged.all(), res.status_names
    assert float((res.pose - ik.poses).abs().max()) <= 1e-9
    assert float(res.loss.max()) < 1e-20  # consistent readings: nothing to disagree
    torch.testing.assert_close(res.exit_tensions, ik.exit_tensions, rtol=1e-9, atol=1e-7)
    # readings of the platform-end tension (the straight model's one tension) do not fit
    low = lm.solve(ik.lengths, init_pose=ik.poses, sensors={"load_cells": ik.tensions})
    assert float(low.loss.min()) > 1e-6


def test_other_sensor_blocks_are_refused():
    message = r"but load_cells, inclinometer and yaw \(sensors: \['swivels'\]\): the sag model"
    with pytest.raises(ValueError, match=message):
        FKObjective(_robot(), extra_blocks=sensor_blocks(["load_cells", "swivels"]))
