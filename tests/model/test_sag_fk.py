"""The forward kinematics with sagging cables: objective, Jacobian, IK -> FK round trips."""

from __future__ import annotations

import pytest
import torch

from cdpr_fk import FKObjective, LevenbergMarquardt
from cdpr_fk.analysis.sag_validity import sag_physical_flags
from cdpr_fk.data import spiral_ground_truth
from cdpr_fk.model import CableRobot, ElasticCable, SaggingCable
from cdpr_fk.model.sag_igsp import sag_inverse_kinematics, straight_twin

F64 = torch.float64
FIELD = [[60, 40, 40], [-60, 40, 40], [-60, -40, 40], [60, -40, 40.0]]
CAMERA = [[0.3, 0.3, 0.1], [-0.3, 0.3, 0.1], [-0.3, -0.3, 0.1], [0.3, -0.3, 0.1]]
# an 8-cable frame of 12 m x 14 m x 7 m (the EXPO2015 layout, rounded)
FRAME8 = [
    [2.0, -6.9, 7.1], [-3.2, -6.2, 7.0], [-3.1, 6.2, 7.0], [2.2, 6.9, 7.1],
    [2.1, -6.9, 6.1], [-3.3, -6.1, 6.0], [-3.2, 6.1, 6.0], [2.2, 6.8, 6.1],
]  # fmt: skip
BODY8 = [
    [0.43, -0.22, 1.15], [-0.44, -0.22, 1.15], [-0.44, 0.22, 1.14], [0.43, 0.23, 1.15],
    [0.68, -0.44, 0.28], [-0.68, -0.44, 0.27], [-0.68, 0.43, 0.27], [0.68, 0.44, 0.27],
]  # fmt: skip


def _camera(dtype=F64, density=0.1, com=None):
    cable = SaggingCable(axial_stiffness=3e5, linear_density=density, drum_length=[0, 5, 10, 0])
    return CableRobot(FIELD, CAMERA, 25.0, cable, com=com, tension_bounds=(1, 5000), dtype=dtype)


def _frame8():
    cable = SaggingCable(1.77e9, 0.014, 0.198)
    return CableRobot(FRAME8, BODY8, 130.0, cable, com=[0, 0, 0.7], tension_bounds=(50, 3000))


def _point(robot, batch, seed=0):
    gen = torch.Generator().manual_seed(seed)
    m = robot.num_cables
    s = torch.tensor([5.0, 3, 10, 0.1, -0.05, 0.2], dtype=F64) + 0.1 * torch.randn(
        *batch, 6, generator=gen, dtype=F64
    )
    f = torch.cat(
        [
            torch.rand(*batch, m, generator=gen, dtype=F64) * 300 + 50,
            torch.rand(*batch, m, generator=gen, dtype=F64) * 200 - 50,
        ],
        -1,
    )
    lengths = torch.full((m,), 70.0, dtype=F64) + torch.arange(m, dtype=F64)
    return (x.to(robot.dtype) for x in (s, f, lengths))


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("batch", [(1,), (4,)])
@pytest.mark.parametrize("wrench", [False, True])
def test_jacobian_matches_autograd(dtype, batch, wrench):
    robot = _camera(dtype, com=[0.01, 0.02, -0.1])
    s, f, lengths = _point(robot, batch)
    w = torch.tensor([3.0, -2, 1, 0.5, 0.2, -0.1], dtype=dtype) if wrench else None
    objective = FKObjective(robot, mu=50.0)
    rho, jac = objective.residuals_and_jacobian(s, f, lengths, w)
    m = robot.num_cables
    assert rho.shape == (*batch, 2 * m + 6) and jac.shape == (*batch, 2 * m + 6, 6 + 2 * m)
    assert objective.block_slices == {"lengths": slice(0, 8), "equilibrium": slice(8, 14)}

    def fn(y):
        return objective.residuals(y[..., :6], y[..., 6:], lengths, w)

    y = torch.cat([s, f], -1)
    auto = torch.func.vmap(torch.func.jacrev(fn))(y)
    tol = {"rtol": 1e-9, "atol": 1e-11} if dtype == F64 else {"rtol": 1e-3, "atol": 2e-4}
    torch.testing.assert_close(jac, auto, **tol)
    eq_rho, eq_jac = objective.equilibrium(s, f, w)
    torch.testing.assert_close(eq_rho, rho[..., 2 * m :] / 50**0.5, **tol)
    torch.testing.assert_close(eq_jac, jac[..., 2 * m :, :] / 50**0.5, **tol)


@pytest.mark.parametrize("make", [_camera, _frame8])
def test_ik_fk_round_trip(make):
    robot = make()
    # poses where positive tensions hold the platform (for m = 4 the angles are solved)
    poses = torch.tensor([[0.0, 2.0, 3.5, 0.0, 0.0, 0.0], [-1.0, 1.0, 3.0, 0.0, 0.0, -0.05]])
    if robot.num_cables == 4:
        poses = poses * torch.tensor([5.0, 5, 5, 1, 1, 1])
    ik = sag_inverse_kinematics(robot, poses)
    assert ik.converged.all(), ik.residual
    lm = LevenbergMarquardt(robot, compile=False)
    for init in (ik.poses + 0.05, None):  # warm and cold starts
        res = lm.solve(ik.lengths, init_pose=init)
        assert res.converged.all(), res.status_names
        assert float((res.pose[:, :3] - ik.poses[:, :3]).abs().max()) <= 1e-9
        assert float((res.pose[:, 3:] - ik.poses[:, 3:]).abs().max()) <= 1e-9
        torch.testing.assert_close(res.tensions, ik.tensions, rtol=1e-7, atol=1e-6)
        torch.testing.assert_close(res.exit_tensions, ik.exit_tensions, rtol=1e-7, atol=1e-6)
        m = robot.num_cables
        torch.testing.assert_close(res.cable_forces[..., 0], ik.forces[:, :m], rtol=1e-7, atol=1e-6)
        assert bool((res.exit_tensions > res.tensions).all())  # the cable's weight hangs on it


def test_zero_density_is_the_elastic_straight_robot():
    robot = _camera(density=0.0)
    straight = straight_twin(robot)
    assert isinstance(straight.cable_spec, ElasticCable)
    pose = torch.tensor([[3.0, -2.0, 12.0, 0.0, 0.0, 0.05]], dtype=F64)
    ik = sag_inverse_kinematics(robot, pose)
    torch.testing.assert_close(
        straight.unstrained_lengths(ik.poses, ik.tensions), ik.lengths, rtol=0, atol=1e-9
    )
    a = LevenbergMarquardt(robot, compile=False).solve(ik.lengths)
    b = LevenbergMarquardt(straight, compile=False).solve(ik.lengths)
    assert float((a.pose - b.pose)[:, :3].abs().max()) <= 1e-9
    torch.testing.assert_close(a.tensions, b.tensions, rtol=1e-8, atol=1e-8)


def test_sagging_robot_refuses_what_it_cannot_do():
    robot = _camera()
    lm = LevenbergMarquardt(robot)  # (its kernels: tests/solvers/test_sag_kernels.py)
    with pytest.raises(
        ValueError,
        match=r"takes no extra residual blocks but load_cells, inclinometer and yaw \(sensors: \[.swivels.\]\)",
    ):
        lm.solve(torch.full((4,), 75.0), sensors={"swivels": torch.zeros(1)})
    pulleys = [{"axis": [1.0, 0, 0], "i": [0, 0, -1.0], "j": [0, 1.0, 0], "radius": 0.03}] * 4
    with pytest.raises(ValueError, match="swivel pulleys with a SaggingCable: not supported"):
        LevenbergMarquardt(robot.replace(pulleys=pulleys))
    with pytest.raises(ValueError, match="needs a robot with a SaggingCable"):
        sag_inverse_kinematics(straight_twin(robot), torch.zeros(1, 6))


@pytest.mark.parametrize(("com_height", "stable"), [(0.0, True), (3.0, False)])
def test_flags_of_a_stable_and_an_unstable_sagging_equilibrium(com_height, stable):
    # a centre of mass 3 m above the cables' anchors (0.3 m): an inverted pendulum
    robot = _camera(com=[0.0, 0.0, com_height])
    ik = sag_inverse_kinematics(robot, torch.tensor([[5.0, 2.0, 15.0, 0.0, 0.0, 0.0]]))
    assert ik.converged.all()
    flags = sag_physical_flags(robot, ik.poses, ik.forces, ik.lengths)
    assert bool(flags["stable"].all()) is stable
    assert not flags["slack"].any() and not flags["over_tension"].any()
    loose = ik.forces.clone()
    loose[:, 0] = 0.0  # cable 1 without horizontal force: vertical / loose, flagged slack
    assert bool(sag_physical_flags(robot, ik.poses, loose, ik.lengths)["slack"].all())


def test_sag_ground_truth_needs_the_gravity_mode():
    robot = _camera()
    with pytest.raises(ValueError, match="has only the gravity ground truth"):
        spiral_ground_truth(robot, num_waypoints=3, z_start=10.0, z_end=12.0)
    data = spiral_ground_truth(
        robot, num_waypoints=3, radius=5.0, z_start=10.0, z_end=12.0, mode="gravity"
    )
    assert data.source == "gravity_sag" and data.in_bounds.all()
    res = LevenbergMarquardt(robot, compile=False).solve(data.lengths, init_pose=data.poses)
    assert float((res.pose - data.poses).abs().max()) <= 1e-9
