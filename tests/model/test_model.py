"""The differentiable model: hand-computed cases, conventions, derivatives, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from conftest import (
    ROBOT_CONFIGS,
    TOL,
    assert_close,
    close,
    jacrev_reference,
    load_robot,
)

from cdpr_fk import CableRobot, ElasticCable, RigidCable
from cdpr_fk.model import FKObjective, rotation_and_derivatives, rotation_matrix

D = torch.float64
# Every model computation below runs in each dtype on each device (the robot built with
# robot.to(device, dtype)); it is compared with the float64 reference to TOL[dtype].


def on(x, device, dtype):
    """A float64 CPU reference input, moved to the device and dtype under test."""
    return torch.as_tensor(x, dtype=D).to(device=device, dtype=dtype)


def check(got, expected, dtype, device):
    """``got`` (computed in ``dtype`` on ``device``) agrees with the float64 ``expected``."""
    assert got.dtype == dtype and got.device.type == torch.device(device).type
    torch.testing.assert_close(
        got.cpu().to(D), torch.as_tensor(expected, dtype=D).cpu(), **close(dtype)
    )


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=D)


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=D)


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=D)


def random_poses(gen, n, centre=(0.0, 0.0, 1.2), spread=0.4, tilt=0.3):
    pos = torch.tensor(centre, dtype=D) + spread * (
        2 * torch.rand(n, 3, generator=gen, dtype=D) - 1
    )
    ang = tilt * (2 * torch.rand(n, 3, generator=gen, dtype=D) - 1)
    return torch.cat([pos, ang], -1)


def three_cable_robot(mass=3.0, rigid=True):
    """Three vertical cables at 120 degrees around a hanging platform (anchors right below exits)."""
    ang = torch.tensor([0.0, 2 * math.pi / 3, 4 * math.pi / 3], dtype=D)
    b = torch.stack([0.2 * torch.cos(ang), 0.2 * torch.sin(ang), torch.zeros(3, dtype=D)], -1)
    a = b + torch.tensor([0.0, 0.0, 3.0], dtype=D)
    cable = RigidCable() if rigid else ElasticCable(45e9, 0.7e-3)
    return CableRobot(a, b, mass, cable)


# ---------------------------------------------------------------- hand-computed cases
def test_vertical_cable_above_anchor_at_p_has_unit_downward_column(dtype, device):
    robot = CableRobot(
        [[0, 0, 3], [2, 0, 3], [0, 2, 3]], [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], 1.0, RigidCable()
    ).to(device, dtype)
    w = robot.wrench_matrix(on([0, 0, 1.0, 0, 0, 0], device, dtype))
    check(w[:, 0], [0, 0, -1.0, 0, 0, 0], dtype, device)


@pytest.mark.parametrize("rigid", [True, False])
def test_three_cables_share_weight_equally(rigid, dtype, device):
    robot = three_cable_robot(mass=3.0, rigid=rigid).to(device, dtype)
    pose = on([0, 0, 1.0, 0, 0, 0], device, dtype)
    w = robot.wrench_matrix(pose)
    we = robot.homogenize(robot.gravity_wrench(pose))
    t = torch.linalg.lstsq(w, we[:, None]).solution[:, 0]
    check(t, torch.full((3,), 3.0 * 9.81 / 3, dtype=D), dtype, device)
    check(w @ t, we.cpu(), dtype, device)


def test_symmetric_craft4_hangs_level_with_equal_tensions(craft4, dtype, device):
    robot = craft4.to(device, dtype)
    pose = on([0, 0, 1.0, 0, 0, 0], device, dtype)
    w = robot.wrench_matrix(pose)
    we = robot.homogenize(robot.gravity_wrench(pose))
    t = torch.linalg.lstsq(w, we[:, None]).solution[:, 0]
    # level pose is an exact equilibrium (to roundoff relative to the weight)
    check(w @ t, we.cpu(), dtype, device)
    check(t, t.mean().expand(4).cpu(), dtype, device)
    # vertical components carry the weight: 4 t cos(alpha) = m g
    vec = robot.cable_vectors(pose)
    cos_a = -vec[:, 2] / vec.norm(dim=-1)
    check((t * cos_a).sum(), 7.515 * 9.81, dtype, device)


def test_characteristic_length_default_and_paper_value(craft4):
    assert craft4.characteristic_length == pytest.approx(
        math.sqrt(0.14**2 * 2 + 0.1**2), abs=TOL[D]["atol"], rel=TOL[D]["rtol"]
    )
    table1 = load_robot("craft4_table1")
    assert table1.characteristic_length == 0.396
    torch.testing.assert_close(table1.exit_points, craft4.exit_points, atol=0, rtol=0)


def test_r_from_eq5_on_the_papers_anchor_square(craft4):
    """Eq. 5's r^2 = (1/m) sum |b_i|^2 on the 0.28 m x 0.28 m square is 0.198 m; Table 1's
    0.396 m is the square root of the sum instead of the mean."""
    square = [[0.14, -0.14, 0.0], [0.14, 0.14, 0.0], [-0.14, 0.14, 0.0], [-0.14, -0.14, 0.0]]
    derived = craft4.replace(anchor_points=square, characteristic_length=None)
    assert derived.characteristic_length == pytest.approx(0.19799, abs=1e-5)
    paper = load_robot("craft4_paper")
    assert paper.characteristic_length == pytest.approx(derived.characteristic_length, rel=1e-15)
    table1 = load_robot("craft4_table1").characteristic_length  # the sum, not the mean
    assert table1 == pytest.approx(math.sqrt(sum(0.14**2 * 2 for _ in square)), abs=1e-3)
    torch.testing.assert_close(paper.exit_points, craft4.exit_points, atol=0, rtol=0)
    assert paper.mass == 7.515  # Table 1 (the text says 5.6 kg)


# ---------------------------------------------------------------- rotation convention
def test_rotation_is_rz_ry_rx_and_not_rx_ry_rz(craft4, dtype, device):
    phi, theta, psi = 0.3, -0.2, 0.7
    pose = on([0, 0, 1, phi, theta, psi], device, dtype)
    got = craft4.to(device, dtype).rotation(pose)
    check(got, _rz(psi) @ _ry(theta) @ _rx(phi), dtype, device)
    swapped = _rx(phi) @ _ry(theta) @ _rz(psi)
    assert (got.cpu().to(D) - swapped).abs().max() > 1e-2


def test_rotation_derivatives_match_autograd(gen, dtype, device):
    ang = on(0.5 * torch.randn(7, 3, generator=gen, dtype=D), device, dtype)
    stacked = rotation_and_derivatives(ang)
    assert_close(stacked[:, 0], rotation_matrix(ang))
    jac = torch.func.vmap(torch.func.jacrev(rotation_matrix))(ang)  # (7, 3, 3, 3 angles)
    assert_close(stacked[:, 1:], jac.permute(0, 3, 1, 2))
    eye = torch.eye(3, dtype=dtype, device=device).expand(7, 3, 3)
    r = stacked[:, 0]
    assert_close(r @ r.transpose(-1, -2), eye)


def test_anchor_uses_r_times_b(craft4, dtype, device):
    robot = craft4.to(device, dtype)
    pose64 = torch.tensor([0.1, -0.2, 1.3, 0.2, 0.1, -0.4], dtype=D)
    pose = on(pose64, device, dtype)
    r = craft4.rotation(pose64)
    expected = pose64[:3] + craft4.anchor_points @ r.T
    check(robot.anchors_in_base(pose), expected, dtype, device)
    lengths = (expected - craft4.exit_points).norm(dim=-1)
    check(robot.cable_lengths(pose), lengths, dtype, device)


# ---------------------------------------------------------------- cable models
def test_elastic_elongation_eq2(craft4, gen, dtype, device):
    robot = craft4.to(device, dtype)
    pose = on(random_poses(gen, 16), device, dtype)
    t = on(1 + 85 * torch.rand(16, 4, generator=gen, dtype=D), device, dtype)
    le = robot.cable_lengths(pose)
    la = robot.unstrained_lengths(pose, t)
    ea = 45e9 * math.pi * 0.7e-3**2 / 4
    check(le - la, (t * la / ea).cpu(), dtype, device)  # eq. 2: dl = t l_a / EA


def test_eq23_reduces_to_eq3_when_h_is_zero_and_matches_formula(gen, dtype, device):
    a = [[2, -2, 3], [2, 2, 3], [-2, 2, 3], [-2, -2, 3]]
    b = [[0.1, -0.1, 0], [0.1, 0.1, 0], [-0.1, 0.1, 0], [-0.1, -0.1, 0]]
    h = torch.tensor([0.5, 1.0, 1.5, 2.0], dtype=D)
    r0 = CableRobot(a, b, 5.0, ElasticCable(45e9, 0.7e-3))
    r0h = CableRobot(a, b, 5.0, ElasticCable(45e9, 0.7e-3, drum_length=0.0))
    rh = CableRobot(a, b, 5.0, ElasticCable(45e9, 0.7e-3, drum_length=h))
    pose64 = random_poses(gen, 8, spread=0.5)
    t64 = 1 + 85 * torch.rand(8, 4, generator=gen, dtype=D)
    le = r0.cable_lengths(pose64)
    ea = 45e9 * math.pi * 0.7e-3**2 / 4
    pose, t = on(pose64, device, dtype), on(t64, device, dtype)
    for robot in (r0h, r0):
        check(
            robot.to(device, dtype).unstrained_lengths(pose, t), le / (1 + t64 / ea), dtype, device
        )
    expected = (le - t64 * h / ea) / (1 + t64 / ea)
    check(rh.to(device, dtype).unstrained_lengths(pose, t), expected, dtype, device)


def test_rigid_cable_and_per_cable_values(gen, dtype, device):
    a = [[2, -2, 3], [2, 2, 3], [-2, 2, 3], [-2, -2, 3]]
    b = [[0.1, -0.1, 0], [0.1, 0.1, 0], [-0.1, 0.1, 0], [-0.1, -0.1, 0]]
    rigid = CableRobot(a, b, 5.0, RigidCable()).to(device, dtype)
    pose = on(random_poses(gen, 4), device, dtype)
    t = on(10 + torch.rand(4, 4, generator=gen, dtype=D), device, dtype)
    torch.testing.assert_close(
        rigid.unstrained_lengths(pose, t), rigid.cable_lengths(pose), atol=0, rtol=0
    )
    per = CableRobot(a, b, 5.0, ElasticCable([45e9, 90e9, 45e9, 90e9], 0.7e-3)).to(device, dtype)
    ea = torch.tensor([45e9, 90e9, 45e9, 90e9], dtype=D) * math.pi * 0.7e-3**2 / 4
    expected = per.cable_lengths(pose).cpu().to(D) / (1 + t.cpu().to(D) / ea)
    check(per.unstrained_lengths(pose, t), expected, dtype, device)


# ---------------------------------------------------------------- objective and derivatives
def test_residual_norm_is_eq10_term_by_term(craft4, gen, dtype, device):
    robot = craft4.to(device, dtype)
    pose64 = random_poses(gen, 5)
    t64 = 5 + 30 * torch.rand(5, 4, generator=gen, dtype=D)
    lhat64 = craft4.unstrained_lengths(random_poses(gen, 5), t64)
    wrench64 = torch.randn(5, 6, generator=gen, dtype=D) * 10
    pose, t, lhat, wrench = (on(x, device, dtype) for x in (pose64, t64, lhat64, wrench64))
    mu, r, mg = 50.0, craft4.characteristic_length, 7.515 * 9.81
    xi = craft4.unstrained_lengths(pose64, t64)
    w = craft4.wrench_matrix(pose64)
    we = torch.cat([wrench64[:, :3], wrench64[:, 3:] / r], -1)
    term1 = ((lhat64 - xi) ** 2).sum(-1) / r**2
    term2 = mu * (torch.linalg.vector_norm((w @ t64[..., None])[..., 0] - we, dim=-1) / mg) ** 2
    rho = FKObjective(robot, mu).residuals(pose, t, lhat, wrench)
    check((rho[:, :4] ** 2).sum(-1), term1, dtype, device)
    check((rho[:, 4:] ** 2).sum(-1), term2, dtype, device)
    check(FKObjective(robot, mu).loss(pose, t, lhat, wrench), term1 + term2, dtype, device)
    # wrench=None is gravity
    torch.testing.assert_close(
        FKObjective(robot).loss(pose, t, lhat),
        FKObjective(robot).loss(pose, t, lhat, robot.gravity_wrench(pose)),
        atol=0,
        rtol=0,
    )


def test_gravity_wrench_with_offset_com(dtype, device):
    robot = CableRobot(
        [[2, -2, 3], [2, 2, 3], [-2, 2, 3], [-2, -2, 3]],
        [[0.1, -0.1, 0], [0.1, 0.1, 0], [-0.1, 0.1, 0], [-0.1, -0.1, 0]],
        2.0,
        RigidCable(),
        com=[0.0, 0.0, -0.1],
    ).to(device, dtype)
    w = robot.gravity_wrench(on([0, 0, 1.0, 0.2, 0, 0], device, dtype))
    rc = _rx(0.2) @ torch.tensor([0, 0, -0.1], dtype=D)
    f = torch.tensor([0, 0, -2 * 9.81], dtype=D)
    check(w, torch.cat([f, torch.linalg.cross(rc, f)]), dtype, device)


def _robots_for_jacobian():
    a = [[2, -2, 3], [2, 2, 3], [-2, 2, 3], [-2, -2, 3], [0, 2.5, 3.1]]
    b = [[0.1, -0.1, 0.05], [0.1, 0.1, -0.05], [-0.1, 0.1, 0.05], [-0.1, -0.1, -0.05], [0, 0.12, 0]]
    return {
        "elastic_h_com": CableRobot(
            a,
            b,
            6.0,
            ElasticCable(45e9, 0.7e-3, [0.3, 0.5, 0.7, 0.9, 1.1]),
            com=[0.01, -0.02, -0.05],
        ),
        "rigid": CableRobot(a[:4], b[:4], 6.0, RigidCable()),
    }


@pytest.mark.parametrize("batch", [1, 32])
@pytest.mark.parametrize("name", ["elastic_h_com", "rigid"])
@pytest.mark.parametrize("with_wrench", [False, True])
def test_analytic_jacobian_matches_jacrev(batch, name, with_wrench, gen, dtype, device):
    robot = _robots_for_jacobian()[name]
    m = robot.num_cables
    pose64 = random_poses(gen, batch)
    t64 = 5 + 30 * torch.rand(batch, m, generator=gen, dtype=D)
    lhat64 = robot.unstrained_lengths(random_poses(gen, batch), t64) + 0.01
    wrench64 = 10 * torch.randn(batch, 6, generator=gen, dtype=D) if with_wrench else None
    robot = robot.to(device, dtype)
    pose, t, lhat = (on(x, device, dtype) for x in (pose64, t64, lhat64))
    wrench = on(wrench64, device, dtype) if with_wrench else None

    ref = jacrev_reference(robot, pose, t, lhat, wrench)
    res, jac = FKObjective(robot).residuals_and_jacobian(pose, t, lhat, wrench)
    assert jac.shape == (batch, m + 6, m + 6)
    assert jac.dtype == dtype and jac.device.type == torch.device(device).type
    assert_close(jac, ref)
    torch.testing.assert_close(
        res, FKObjective(robot).residuals(pose, t, lhat, wrench), atol=0, rtol=0
    )
    torch.testing.assert_close(
        FKObjective(robot).jacobian(pose, t, lhat, wrench), jac, atol=0, rtol=0
    )


def test_gradcheck_loss(craft4, gen):
    pose = random_poses(gen, 3).requires_grad_()
    t = (5 + 30 * torch.rand(3, 4, generator=gen, dtype=D)).requires_grad_()
    lhat = craft4.unstrained_lengths(random_poses(gen, 3), t.detach())
    assert torch.autograd.gradcheck(lambda s, tt: FKObjective(craft4).loss(s, tt, lhat), (pose, t))
    assert torch.autograd.gradcheck(lambda s: craft4.wrench_matrix(s), (pose,))


def test_batch_shapes_broadcast(craft4, gen, dtype, device):
    robot = craft4.to(device, dtype)
    pose = on(random_poses(gen, 6).reshape(2, 3, 6), device, dtype)
    t = torch.full((4,), 20.0, dtype=dtype, device=device)
    lhat = torch.full((4,), 3.0, dtype=dtype, device=device)
    assert robot.rotation(pose).shape == (2, 3, 3, 3)
    assert robot.cable_lengths(pose).shape == (2, 3, 4)
    assert robot.wrench_matrix(pose).shape == (2, 3, 6, 4)
    assert robot.gravity_wrench(pose).shape == (2, 3, 6)
    assert FKObjective(robot).residuals(pose, t, lhat).shape == (2, 3, 10)
    assert FKObjective(robot).jacobian(pose, t, lhat).shape == (2, 3, 10, 10)
    assert FKObjective(robot).loss(pose, t, lhat).shape == (2, 3)
    assert FKObjective(robot).residuals(pose, t, lhat).dtype == dtype
    # batched equals one-by-one
    flat = pose.reshape(6, 6)
    one = torch.stack([FKObjective(robot).residuals(p, t, lhat) for p in flat])
    assert_close(FKObjective(robot).residuals(flat, t, lhat), one)
    one_jac = torch.stack([FKObjective(robot).jacobian(p, t, lhat) for p in flat])
    assert_close(FKObjective(robot).jacobian(flat, t, lhat), one_jac)


def test_accepts_lists_numpy_tensors(craft4):
    pose = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    ref = craft4.cable_lengths(torch.tensor(pose, dtype=D))
    torch.testing.assert_close(craft4.cable_lengths(pose), ref, atol=0, rtol=0)
    torch.testing.assert_close(craft4.cable_lengths(np.array(pose)), ref, atol=0, rtol=0)
    assert ref.dtype == torch.float64
    robot = CableRobot(
        np.asarray(craft4.exit_points), craft4.anchor_points.tolist(), 7.515, RigidCable()
    )
    assert robot.num_cables == 4


# ---------------------------------------------------------------- configs
@pytest.mark.parametrize("name", ROBOT_CONFIGS)
def test_every_robot_config_composes_and_instantiates(name):
    robot = load_robot(name)
    assert isinstance(robot, CableRobot)
    assert robot.num_cables >= 3
    assert robot.exit_points.dtype == torch.float64
    pose = torch.cat([robot.exit_points[:, :2].mean(0), torch.tensor([1.0, 0, 0, 0], dtype=D)])
    assert torch.isfinite(robot.wrench_matrix(pose)).all()


def test_craft_configs_have_expected_sizes():
    assert ROBOT_CONFIGS == [
        "craft4",
        "craft4_measured",
        "craft4_paper",
        "craft4_sag",
        "craft4_table1",
        "craft8_measured",
        "expo2015",
        "irma4u",
        "irma4u_lab3",
        "skycam4",
    ]
    assert load_robot("craft8_measured").num_cables == 8
    assert load_robot("expo2015").num_cables == 8 and load_robot("skycam4").num_cables == 4
    r4 = load_robot("craft4_measured")
    r8 = load_robot("craft8_measured")
    torch.testing.assert_close(r4.exit_points, r8.exit_points[[0, 3, 4, 7]], atol=0, rtol=0)


def test_craft4_measured_equilibrium_tensions_near_31_33_n():
    robot = load_robot("craft4_measured")
    # fixed roll/pitch found by solving W t = gravity at (1.8, 2.13, 1.0), yaw 0
    from scipy.optimize import least_squares

    def res(v):
        s = torch.tensor([1.8, 2.13, 1.0, v[0], v[1], 0.0], dtype=D)
        w = robot.wrench_matrix(s) @ torch.tensor(v[2:], dtype=D)
        return (w - robot.homogenize(robot.gravity_wrench(s))).numpy()

    sol = least_squares(res, [0, 0, 30, 30, 30, 30], xtol=1e-14, ftol=1e-14, gtol=1e-14)
    assert np.abs(sol.fun).max() < 1e-9
    assert np.all((sol.x[2:] > 30.5) & (sol.x[2:] < 33.5))


# ---------------------------------------------------------------- validation
A4 = [[2, -2, 3], [2, 2, 3], [-2, 2, 3], [-2, -2, 3]]
B4 = [[0.1, -0.1, 0], [0.1, 0.1, 0], [-0.1, 0.1, 0], [-0.1, -0.1, 0]]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (
            dict(exit_points=[[0, 0, 3]] * 2 + [[1, 1, 1], [2, 2, 2]]),
            "exit_points: points 0 and 1 coincide",
        ),
        (dict(anchor_points=[[0, 0, 0]] * 4), "anchor_points: points 0 and 1 coincide"),
        (
            dict(exit_points=[[2, -2, 3], [2, 2, 3]], anchor_points=[[0.1, 0, 0], [0, 0.1, 0]]),
            "m >= 3",
        ),
        (
            dict(exit_points=[[2, -2], [2, 2], [-2, 2], [-2, -2]]),
            r"exit_points must have shape \(m, 3\)",
        ),
        (
            dict(anchor_points=B4[:3]),
            r"anchor_points has shape \(3, 3\) but exit_points has \(4, 3\)",
        ),
        (dict(exit_points=[[2, -2, float("nan")]] + A4[1:]), "exit_points must be finite, row 0"),
        (
            dict(anchor_points=B4[:3] + [[0, 0, float("inf")]]),
            "anchor_points must be finite, row 3",
        ),
        (dict(mass=0.0), "mass must be a finite number > 0"),
        (dict(mass=-1.0), "mass must be a finite number > 0"),
        (dict(mass=float("nan")), "mass must be a finite number > 0"),
        (dict(tension_bounds=(5.0, 1.0)), "tension_bounds must satisfy 0 <= t_min < t_max"),
        (dict(tension_bounds=(-1.0, 10.0)), "tension_bounds must satisfy 0 <= t_min < t_max"),
        (dict(tension_bounds=(1.0,)), "tension_bounds must be"),
        (dict(characteristic_length=0.0), "characteristic_length must be a finite number > 0"),
        (dict(gravity=0.0), "gravity must be a finite number > 0"),
        (dict(com=[0.0, 0.0]), "com must be 3 finite numbers"),
        (dict(cable="steel"), "cable must be a CableModel"),
        (dict(exit_points="abc"), "exit_points must be an"),
    ],
)
def test_cable_robot_validation(kwargs, match):
    args = dict(exit_points=A4, anchor_points=B4, mass=5.0, cable=RigidCable())
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        CableRobot(**args)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(youngs_modulus=0.0, diameter=1e-3), r"youngs_modulus must be > 0"),
        (dict(youngs_modulus=45e9, diameter=-1e-3), r"diameter must be > 0"),
        (dict(youngs_modulus=45e9, diameter=1e-3, drum_length=-0.1), r"drum_length must be >= 0"),
        (dict(youngs_modulus=float("inf"), diameter=1e-3), r"youngs_modulus must be finite"),
        (
            dict(youngs_modulus=[[1.0]], diameter=1e-3),
            r"youngs_modulus must be a scalar or a per-cable vector",
        ),
    ],
)
def test_elastic_cable_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ElasticCable(**kwargs)


def test_per_cable_count_mismatch():
    with pytest.raises(ValueError, match="diameter has 3 values but the robot has 4 cables"):
        CableRobot(A4, B4, 5.0, ElasticCable(45e9, [1e-3, 1e-3, 1e-3]))


def test_method_input_shapes_are_checked(craft4):
    with pytest.raises(ValueError, match=r"pose must have shape \(\.\.\., 6\), got \(5,\)"):
        craft4.cable_lengths([0, 0, 1, 0, 0])
    with pytest.raises(
        ValueError,
        match=r"tensions must have shape \(\.\.\., 4\) for this 4-cable robot, got \(3,\)",
    ):
        craft4.unstrained_lengths([0, 0, 1, 0, 0, 0], [1, 2, 3])
    with pytest.raises(ValueError, match=r"lengths must have shape \(\.\.\., 4\)"):
        FKObjective(craft4).residuals([0, 0, 1, 0, 0, 0], [1, 2, 3, 4], [3.0] * 5)
    with pytest.raises(ValueError, match=r"wrench must have shape \(\.\.\., 6\)"):
        FKObjective(craft4).residuals(
            [0, 0, 1, 0, 0, 0], [1, 2, 3, 4], [3.0] * 4, wrench=[0, 0, -1]
        )


@pytest.mark.parametrize(
    "shapes",
    [((), ()), ((3,), (3,)), ((1,), (5,)), ((2, 1), (4,)), ((4,), (3, 1), (1, 1, 4)), ((0,), (1,))],
)
def test_fast_broadcast_shapes_matches_torch(shapes):
    from cdpr_fk.model.shapes import broadcast_shapes

    assert broadcast_shapes(*(torch.Size(s) for s in shapes)) == torch.broadcast_shapes(*shapes)


def test_fast_broadcast_shapes_refuses_what_torch_refuses():
    from cdpr_fk.model.shapes import broadcast_shapes

    with pytest.raises(RuntimeError, match="cannot be broadcast"):
        broadcast_shapes(torch.Size([3]), torch.Size([4]))


def test_wrap_angle():
    from cdpr_fk.model import wrap_angle

    a = torch.tensor([0.0, math.pi / 2, 3 * math.pi / 2, -3 * math.pi, 7.0], dtype=D)
    w = wrap_angle(a)
    assert bool(((w >= -math.pi) & (w < math.pi)).all())
    assert_close(torch.cos(w), torch.cos(a))
    assert_close(torch.sin(w), torch.sin(a))


def test_evaluate_tensor_fast_path_matches_checked_inputs(craft4):
    """Tensors already of the robot's dtype skip the input checks: the same answer as lists
    and as float32 tensors (which go through them), and bad shapes still raise."""
    from cdpr_fk.model.evaluation import evaluate

    s = torch.tensor([0.02, -0.01, 0.45, 0.03, -0.02, 0.1], dtype=torch.float64)
    t = torch.tensor([20.0, 25.0, 22.0, 18.0], dtype=torch.float64)
    lengths = craft4.cable_lengths(s)
    fast = evaluate(craft4, s, t, lengths)
    slow = evaluate(craft4, s.tolist(), t.tolist(), lengths.tolist())
    for a, b in zip(fast, slow, strict=True):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match="tensions"):
        evaluate(craft4, s, t[:3], lengths)
    with pytest.raises(ValueError, match="pose"):
        evaluate(craft4, s[:5], t, lengths)
