"""Physical validity flags: slack, over-tension, stability (issue 8), on hand-built equilibria.

Exact equilibria are made without a solver: craft4 hanging level at the frame centre is
symmetric (equal tensions balance gravity exactly); for robots with m >= 6 cables the
least-squares tensions of W(s) t = w_e solve it exactly at any pose. The lengths are then
xi(s, t). The stiffness is checked against an autograd oracle written here from the model's
public functions (cable_lengths, rotation): the Hessian of the potential energy.
"""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from conftest import CONF, TOL, assert_close
from hydra.utils import instantiate
from omegaconf import OmegaConf

from cdpr_fk import CableRobot, ElasticCable, RigidCable
from cdpr_fk.analysis.validity import flag_result, physical_flags, stiffness_matrix
from cdpr_fk.core import FKResult, Status
from cdpr_fk.model import FKObjective, least_squares_tensions, rotation_matrix

D = torch.float64
LEVEL = torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype=D)  # craft4: frame centre, level
CRAFT8_HOME = torch.tensor([1.783945, 2.229656, 0.868886, -0.025, -0.05, 0.032], dtype=D)


def robot_from_yaml(name: str, **changes) -> CableRobot:
    """The robot of ``conf/robot/<name>.yaml``, with constructor arguments replaced."""
    robot = instantiate(OmegaConf.load(CONF / "robot" / f"{name}.yaml"))
    return robot.replace(**changes)


def equilibrium(robot: CableRobot, pose: torch.Tensor):
    """Tensions and lengths making ``pose`` an exact gravity equilibrium (checked)."""
    t = least_squares_tensions(robot, pose)
    lengths = robot.unstrained_lengths(pose, t)
    assert float(FKObjective(robot).residuals(pose, t, lengths).abs().max()) < TOL[D]["atol"]
    return t, lengths


def scale(robot: CableRobot) -> torch.Tensor:
    r = robot.characteristic_length
    return torch.tensor([1.0, 1.0, 1.0, 1.0 / r, 1.0 / r, 1.0 / r], dtype=D)


def potential_hessian(robot: CableRobot, pose, lengths) -> torch.Tensor:
    """Autograd oracle: scaled Hessian of U(s) = m g z_G + sum EA/(2 (l_a + H)) (l - l_a)^2."""
    ea = robot.cable.stiffness()
    h = torch.as_tensor(robot.cable.drum_length, dtype=D).expand(robot.num_cables)

    def energy(s):
        l = robot.cable_lengths(s)
        z_g = s[2] + (rotation_matrix(s[3:]) @ robot.com)[2]
        return robot.weight * z_g + (ea / (2 * (lengths + h)) * (l - lengths) ** 2).sum()

    d = scale(robot)
    return torch.func.hessian(energy)(pose) * d[:, None] * d


def generalized_stiffness(robot: CableRobot, pose, tensions, wrench) -> torch.Tensor:
    """Autograd oracle for a constant wrench (f, tau): K = -dQ/ds, Q the generalized force.

    Q = -sum_i t_i(s) grad l_i(s) + [f ; E(s)^T tau], t_i(s) = t_i + k_i (l_i(s) - l_i(s0)),
    E the Euler-rate to angular-velocity map, omega^ = dR R^T.
    """
    l0 = robot.cable_lengths(pose)
    ea = robot.cable.stiffness()
    lengths = robot.unstrained_lengths(pose, tensions)
    k = ea / lengths  # eq. 3 (H = 0)

    def q(s):
        grad_l = torch.func.jacrev(robot.cable_lengths)(s)  # (m, 6)
        ts = tensions + k * (robot.cable_lengths(s) - l0)
        dr = torch.func.jacfwd(lambda a: rotation_matrix(a))(s[3:])  # (3, 3, 3 angles)
        omega = torch.einsum("ikj,lk->ilj", dr, rotation_matrix(s[3:]))  # dR_j R^T
        e = torch.stack([omega[2, 1], omega[0, 2], omega[1, 0]], 0)  # (3 xyz, 3 angles)
        ext = torch.cat([wrench[:3], e.T @ wrench[3:]])
        return -(ts[:, None] * grad_l).sum(0) + ext

    d = scale(robot)
    return -torch.func.jacrev(q)(pose) * d[:, None] * d


# ---------------------------------------------------------------- the stiffness itself
@pytest.mark.parametrize(
    "name, pose, changes",
    [
        ("craft4", LEVEL, {}),
        ("craft4", LEVEL, {"com": [0.0, 0.0, -0.05]}),
        ("craft8_measured", CRAFT8_HOME, {}),
        ("craft8_measured", CRAFT8_HOME, {"com": [0.01, -0.02, -0.03]}),
        (
            "craft8_measured",
            CRAFT8_HOME,
            {"cable": ElasticCable(45e9, 0.7e-3, [0.5, 1.0, 1.5, 2.0, 0.5, 1.0, 1.5, 2.0])},
        ),
    ],
    ids=["craft4", "craft4-com", "craft8", "craft8-com", "craft8-drum-eq23"],
)
def test_elastic_stiffness_is_the_autograd_hessian_of_the_potential(name, pose, changes):
    robot = robot_from_yaml(name, **changes)
    t, lengths = equilibrium(robot, pose)
    _, k, a = stiffness_matrix(robot, pose, t, lengths)
    assert a is None
    oracle = potential_hessian(robot, pose, lengths)
    top = float(oracle.abs().max())
    torch.testing.assert_close(k, oracle, atol=1e-12 * top, rtol=0)
    # the Hessian of a potential is symmetric: so is K at an equilibrium
    assert float((k - k.T).abs().max()) < 1e-12 * top


def test_constant_wrench_stiffness_matches_the_generalized_force_jacobian():
    robot = robot_from_yaml("craft4")
    pose = torch.tensor([0.3, -0.2, 1.1, 0.05, -0.08, 0.1], dtype=D)
    t = torch.tensor([30.0, 25.0, 35.0, 28.0], dtype=D)  # fixed-tension ground truth (§6)
    wrench = robot.dehomogenize(robot.wrench_matrix(pose) @ t)
    lengths = robot.unstrained_lengths(pose, t)
    assert (
        float(FKObjective(robot).residuals(pose, t, lengths, wrench).abs().max()) < TOL[D]["atol"]
    )
    _, k, _ = stiffness_matrix(robot, pose, t, lengths, wrench)
    oracle = generalized_stiffness(robot, pose, t, wrench)
    top = float(oracle.abs().max())
    torch.testing.assert_close(k, oracle, atol=1e-11 * top, rtol=0)
    flags = physical_flags(robot, pose, t, lengths, wrench)
    sym = 0.5 * (oracle + oracle.T)
    expected = torch.linalg.eigvalsh(sym)[0]
    torch.testing.assert_close(flags.min_eigenvalue, expected, atol=1e-9 * top, rtol=0)


def test_rigid_reduced_hessian_is_the_limit_of_stiffer_and_stiffer_elastic_cables():
    rigid = robot_from_yaml("craft4", cable=RigidCable())
    t, lengths = equilibrium(rigid, LEVEL)
    reduced = physical_flags(rigid, LEVEL, t, lengths).min_eigenvalue
    gaps = []
    for e0 in (45e9, 45e11, 45e13):
        robot = robot_from_yaml("craft4", cable=ElasticCable(e0, 0.7e-3))
        te, le = equilibrium(robot, LEVEL)
        gaps.append(float((physical_flags(robot, LEVEL, te, le).min_eigenvalue - reduced).abs()))
    # the elastic soft mode converges to the rigid one like 1/E0
    assert gaps[0] < 1e-3 * float(reduced)
    assert gaps[1] < 2e-2 * gaps[0]
    assert gaps[2] < 2e-2 * gaps[1]


def test_rigid_reduced_hessian_by_hand_null_space():
    """Reduced Hessian of the Lagrangian on the null space of the taut cables' gradients."""
    robot = robot_from_yaml("craft4", cable=RigidCable())
    pose = LEVEL
    t, lengths = equilibrium(robot, pose)
    d = scale(robot)

    def lagrangian(s):
        return robot.weight * s[2] + (t * (robot.cable_lengths(s) - lengths)).sum()

    hess = torch.func.hessian(lagrangian)(pose) * d[:, None] * d
    grads = torch.func.jacrev(robot.cable_lengths)(pose) * d  # (4, 6)
    z = torch.linalg.svd(grads, full_matrices=True).Vh[4:].T  # 2 free motions
    expected = torch.linalg.eigvalsh(z.T @ hess @ z)[0]
    flags = physical_flags(robot, pose, t, lengths)
    assert_close(flags.min_eigenvalue, expected)
    assert bool(flags.stable)


def test_six_or_more_taut_rigid_cables_leave_no_free_motion():
    robot = robot_from_yaml("craft8_measured", cable=RigidCable())
    t, lengths = equilibrium(robot, CRAFT8_HOME)
    flags = physical_flags(robot, CRAFT8_HOME, t, lengths)
    assert bool((t > 0).all())
    assert math.isinf(float(flags.min_eigenvalue)) and bool(flags.stable)


# ---------------------------------------------------------------- hand cases
@pytest.mark.parametrize("cable", [ElasticCable(45e9, 0.7e-3), RigidCable()], ids=repr)
def test_hanging_platform_is_stable_and_feasible(cable):
    robot = robot_from_yaml("craft4", cable=cable)
    t, lengths = equilibrium(robot, LEVEL)
    flags = physical_flags(robot, LEVEL, t, lengths)
    assert not bool(flags.slack) and not bool(flags.over_tension)
    assert bool(flags.stable) and bool(flags.valid)
    # the soft (pendulum-like) mode: hundreds of N/m, far above the tolerance
    assert 300.0 < float(flags.min_eigenvalue) < 500.0
    assert float(flags.tolerance) < 1e-4


@pytest.mark.parametrize("cable", [ElasticCable(45e9, 0.7e-3), RigidCable()], ids=repr)
def test_inverted_platform_is_an_unstable_equilibrium(cable):
    """Upside down (phi = pi) the anchors are 0.1 m below the centre of mass: it topples.

    The tensions are positive and within bounds, W t = w_e holds exactly: only the
    second-order test tells this equilibrium from the upright one.
    """
    robot = robot_from_yaml("craft4", cable=cable)
    pose = torch.tensor([0.0, 0.0, 1.0, math.pi, 0.0, 0.0], dtype=D)
    t, lengths = equilibrium(robot, pose)
    flags = physical_flags(robot, pose, t, lengths)
    assert bool((t > 1.0).all()) and not bool(flags.slack) and not bool(flags.over_tension)
    assert not bool(flags.stable) and not bool(flags.valid)
    assert float(flags.min_eigenvalue) < -100.0


def test_centre_of_mass_high_above_the_anchors_is_unstable():
    pose = LEVEL
    low = robot_from_yaml("craft4", com=[0.0, 0.0, 0.0])
    high = robot_from_yaml("craft4", com=[0.0, 0.0, 0.5])
    for robot, expected in ((low, True), (high, False)):
        t, lengths = equilibrium(robot, pose)
        assert bool(physical_flags(robot, pose, t, lengths).stable) is expected


def test_platform_above_the_exit_plane_needs_pushing_cables():
    robot = robot_from_yaml("craft4")
    pose = torch.tensor([0.0, 0.0, 3.2, 0.0, 0.0, 0.0], dtype=D)  # exit points at z = 2.76
    t, lengths = equilibrium(robot, pose)
    assert bool((t < 0).all())
    flags = physical_flags(robot, pose, t, lengths)
    assert bool(flags.slack) and not bool(flags.over_tension) and not bool(flags.stable)
    assert not bool(flags.taut.any())


def test_slack_is_any_tension_below_the_lower_bound():
    robot = robot_from_yaml("craft4", tension_bounds=(34.4, 86.0))  # level: t = 34.309 N
    t, lengths = equilibrium(robot, LEVEL)
    flags = physical_flags(robot, LEVEL, t, lengths)
    assert bool(flags.slack) and not bool(flags.over_tension)
    assert bool(flags.stable)  # stability does not depend on the bounds
    just = t.clone()
    just[2] = 34.4  # on the bound is not slack
    just[[0, 1, 3]] = 40.0
    assert not bool(physical_flags(robot, LEVEL, just, lengths).slack)
    just[1] = 34.39
    assert bool(physical_flags(robot, LEVEL, just, lengths).slack)


def test_over_tension_is_any_tension_above_the_upper_bound():
    robot = robot_from_yaml("craft4", tension_bounds=(1.0, 34.3))
    t, lengths = equilibrium(robot, LEVEL)
    flags = physical_flags(robot, LEVEL, t, lengths)
    assert bool(flags.over_tension) and not bool(flags.slack) and bool(flags.stable)
    assert not bool(flags.feasible) and not bool(flags.valid)


def test_a_negative_tension_is_never_stable_even_if_the_rest_is_stiff():
    robot = robot_from_yaml("craft8_measured")
    t, lengths = equilibrium(robot, CRAFT8_HOME)
    bad = t.clone()
    bad[3] = -0.5
    flags = physical_flags(robot, CRAFT8_HOME, bad, lengths)
    assert bool(flags.slack) and not bool(flags.stable)
    assert not bool(flags.taut[3]) and bool(flags.taut[[0, 1, 2, 4, 5, 6, 7]].all())


# ---------------------------------------------------------------- batching and bad rows
def test_batched_flags_equal_row_by_row_and_non_finite_rows_are_flagged():
    robot = robot_from_yaml("craft8_measured")
    gen = torch.Generator().manual_seed(7)
    poses = CRAFT8_HOME + torch.cat(
        [
            0.2 * torch.rand(5, 3, generator=gen, dtype=D) - 0.1,
            0.2 * torch.rand(5, 3, generator=gen, dtype=D) - 0.1,
        ],
        -1,
    )
    t = least_squares_tensions(robot, poses)
    lengths = robot.unstrained_lengths(poses, t)
    t[2, 0] = float("nan")
    poses[4, 1] = float("inf")
    batched = physical_flags(robot, poses, t, lengths)
    assert batched.stable.shape == (5,) and batched.taut.shape == (5, 8)
    for i in range(5):
        one = physical_flags(robot, poses[i], t[i], lengths[i])
        for f in ("slack", "over_tension", "stable"):
            assert bool(getattr(one, f)) == bool(getattr(batched, f)[i])
        torch.testing.assert_close(one.min_eigenvalue, batched.min_eigenvalue[i], equal_nan=True)
    assert bool(batched.slack[2]) and bool(batched.over_tension[2]) and not bool(batched.stable[2])
    assert not bool(batched.stable[4]) and math.isnan(float(batched.min_eigenvalue[4]))
    assert bool(batched.stable[[0, 1, 3]].all())


@pytest.mark.parametrize("cable", ["elastic", "rigid"])
@pytest.mark.parametrize("gravity", [True, False])
def test_large_batches_stiffness_by_the_batch_last_form_is_the_reference(
    monkeypatch, cable, gravity
):
    # from BATCH_LAST_MIN problems the blocks' Jacobian is the batch-last closed form
    from cdpr_fk.model import evaluation, stiffness

    robot = robot_from_yaml("craft8_measured")
    if cable == "rigid":
        robot = robot.replace(cable=RigidCable())
    gen = torch.Generator().manual_seed(11)
    n = evaluation.BATCH_LAST_MIN + 44
    poses = CRAFT8_HOME + 0.2 * torch.rand(n, 6, generator=gen, dtype=D) - 0.1
    t = 50.0 + 100.0 * torch.rand(n, 8, generator=gen, dtype=D)
    t[:7, 3] = -2.0  # some non-taut cables: left out of both forms
    lengths = robot.unstrained_lengths(poses, t.clamp_min(1.0))
    wrench = None if gravity else torch.tensor([3.0, -2.0, -90.0, 1.0, 0.5, -0.2], dtype=D)
    calls = []
    batch_last = stiffness.evaluate_flat
    monkeypatch.setattr(
        stiffness, "evaluate_flat", lambda *a, **k: calls.append(1) or batch_last(*a, **k)
    )
    fast = stiffness.stiffness_matrix(robot, poses, t, lengths, wrench)
    assert calls == [1]  # the batch-last form was used
    monkeypatch.setattr(evaluation, "BATCH_LAST_MIN", n + 1)
    ref = stiffness.stiffness_matrix(robot, poses, t, lengths, wrench)
    assert (fast[2] is None) == (ref[2] is None) == (cable == "elastic")
    for a, b in zip(fast, ref, strict=True):
        if b is not None:
            assert_close(a, b, rtol=0, atol=1e-13 * float(b.abs().max()))


def test_leading_batch_dimensions_broadcast():
    robot = robot_from_yaml("craft4")
    t, lengths = equilibrium(robot, LEVEL)
    flags = physical_flags(robot, LEVEL.expand(2, 3, 6), t, lengths)
    assert flags.stable.shape == (2, 3) and bool(flags.stable.all())


def test_wrong_shapes_name_the_argument():
    robot = robot_from_yaml("craft4")
    t, lengths = equilibrium(robot, LEVEL)
    with pytest.raises(ValueError, match="tensions must have shape"):
        physical_flags(robot, LEVEL, t[:3], lengths)
    with pytest.raises(ValueError, match="lengths must have shape"):
        physical_flags(robot, LEVEL, t, torch.ones(8, dtype=D))
    with pytest.raises(ValueError, match="pose must have shape"):
        physical_flags(robot, LEVEL[:5], t, lengths)
    with pytest.raises(ValueError, match="wrench must have shape"):
        physical_flags(robot, LEVEL, t, lengths, torch.zeros(3, dtype=D))


# ---------------------------------------------------------------- flag_result
def _result(pose, t, lengths, robot):
    batch = pose.shape[:-1]
    return FKResult(
        pose=pose,
        tensions=t,
        loss=FKObjective(robot).loss(pose, t, lengths),
        iterations=torch.zeros(batch, dtype=torch.long),
        converged=torch.ones(batch, dtype=torch.bool),
        status=torch.full(batch, int(Status.RESIDUAL_TOLERANCE)),
    )


def test_flag_result_fills_the_three_flags_batched_and_unbatched():
    robot = robot_from_yaml("craft4")
    up = LEVEL
    down = torch.tensor([0.0, 0.0, 1.0, math.pi, 0.0, 0.0], dtype=D)
    above = torch.tensor([0.0, 0.0, 3.2, 0.0, 0.0, 0.0], dtype=D)
    poses = torch.stack([up, down, above])
    t = least_squares_tensions(robot, poses)
    lengths = robot.unstrained_lengths(poses, t)
    result = _result(poses, t, lengths, robot)
    flagged = flag_result(robot, result, lengths)
    assert result.stable is None  # the input is untouched
    assert flagged.stable.dtype == torch.bool and flagged.stable.shape == (3,)
    assert flagged.stable.tolist() == [True, False, False]
    assert flagged.slack.tolist() == [False, False, True]
    assert flagged.over_tension.tolist() == [False, False, False]
    assert flagged.converged.tolist() == [True, True, True]  # solver's status left alone
    one = flag_result(robot, result[1], lengths[1])
    assert one.stable.shape == () and not bool(one.stable)
    for f in dataclasses.fields(FKResult):
        if f.name not in ("slack", "over_tension", "stable"):
            assert getattr(flagged, f.name) is getattr(result, f.name)


def test_flag_result_claims_stability_only_for_converged_rows():
    robot = robot_from_yaml("craft4")
    t, lengths = equilibrium(robot, LEVEL)
    result = _result(LEVEL.expand(2, 6), t.expand(2, 4), lengths, robot)
    result.converged = torch.tensor([True, False])
    result.status = torch.tensor([int(Status.RESIDUAL_TOLERANCE), int(Status.MAX_ITERATIONS)])
    flagged = flag_result(robot, result, lengths)
    assert flagged.stable.tolist() == [True, False]
    assert flagged.slack.tolist() == [False, False]  # tensions are judged whatever the status


def test_flag_result_rejects_lengths_of_another_batch():
    robot = robot_from_yaml("craft4")
    t, lengths = equilibrium(robot, LEVEL)
    result = _result(LEVEL, t, lengths, robot)
    with pytest.raises(ValueError, match="batch"):
        flag_result(robot, result, lengths.expand(3, 4))


def test_large_batches_of_other_inputs_take_the_checked_general_path():
    # a list wrench, broadcast tensions, lengths of the wrong width: as for a small batch
    from cdpr_fk.model import evaluation, stiffness

    robot = robot_from_yaml("craft4")
    n = evaluation.BATCH_LAST_MIN
    pose = LEVEL.expand(n, 6).clone()
    t, lengths = equilibrium(robot, LEVEL)
    w = [0.0, 0.0, -robot.weight, 0.0, 0.0, 0.0]
    listed = stiffness.stiffness_matrix(robot, pose, t, lengths, w)
    tensor = stiffness.stiffness_matrix(robot, pose, t, lengths, torch.tensor(w, dtype=D))
    assert_close(listed[1], tensor[1], rtol=0, atol=1e-12 * float(tensor[1].abs().max()))
    two = stiffness.stiffness_matrix(robot, pose, t.expand(2, n, 4), lengths)
    assert two[1].shape == (2, n, 6, 6)
    with pytest.raises(ValueError, match=r"lengths must have shape \(\.\.\., 4\) for this 4-cable"):
        stiffness.stiffness_matrix(robot, pose, t, lengths.expand(n, 4)[:, :3])
