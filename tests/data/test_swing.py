"""The platform's dynamics (Newton–Euler with the robot's inertia) and the swing simulator: a
moving platform with its true pose, on which the moving mode's FK is checked without data."""

from __future__ import annotations

import pytest
import torch
from conftest import load_robot
from hydra.utils import instantiate
from omegaconf import OmegaConf

from cdpr_fk import LevenbergMarquardt, PathTracker
from cdpr_fk.analysis import MOVING_RESIDUAL, rest_residual
from cdpr_fk.data import load_recording, simulate_swing
from cdpr_fk.model import (
    CableRobot,
    ElasticCable,
    FKObjective,
    inertial_wrench,
    inverse_geometrico_static,
    moving_objective,
    net_wrench,
    orientation_error,
    platform_accelerations,
    robot_yaml,
    rotation_matrix,
    static_residual,
)
from cdpr_fk.model.checks import check_inertia

D = torch.float64
EA = 5e4  # [N]: about 2 mm per 100 N on a 1 m cable
REST = (0.0, 0.0, 0.8)


@pytest.fixture(scope="module")
def lab3():
    """IRMA4U of the motion-capture run (swivel pulleys, inertia), with elastic cables."""
    return load_robot("irma4u_lab3").replace(cable=ElasticCable(axial_stiffness=EA))


# ------------------------------------------------------------------------------ the dynamics
def test_equilibrium_has_no_net_wrench_and_no_acceleration(lab3):
    sol = inverse_geometrico_static(lab3, torch.tensor([REST, (0.1, -0.05, 0.9)], dtype=D))
    w = net_wrench(lab3, sol.poses, sol.tensions)
    assert float(w.abs().max()) < 1e-9
    acc = platform_accelerations(lab3, sol.poses, torch.zeros(2, 3, dtype=D), w)
    assert float(acc.abs().max()) < 1e-9


def test_inertial_wrench_inverts_newton_euler(lab3):
    gen = torch.Generator().manual_seed(3)
    pose = torch.cat(
        [torch.rand(5, 3, generator=gen, dtype=D), 0.3 * torch.rand(5, 3, generator=gen, dtype=D)],
        -1,
    )
    omega = torch.randn(5, 3, generator=gen, dtype=D)
    acc = torch.randn(5, 6, generator=gen, dtype=D)
    wrench = inertial_wrench(lab3, pose, omega, acc)
    torch.testing.assert_close(
        platform_accelerations(lab3, pose, omega, wrench), acc, atol=1e-12, rtol=0
    )


def test_inertial_wrench_known_cases(lab3):
    pose = torch.tensor([0.0, 0.0, 0.8, 0.0, 0.0, 0.0], dtype=D)
    c = lab3.com  # (0, 0, 0.173) above P
    # pure translation: f = m a, and about P the moment c x f
    acc = torch.tensor([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], dtype=D)
    w = inertial_wrench(lab3, pose, torch.zeros(3, dtype=D), acc)
    f = lab3.mass * acc[:3]
    torch.testing.assert_close(w, torch.cat([f, torch.linalg.cross(c, f)]), atol=1e-14, rtol=0)
    # a steady spin about a principal axis needs no moment (omega x I omega = 0)
    w = inertial_wrench(lab3, pose, torch.tensor([0.0, 0.0, 2.0], dtype=D), torch.zeros(6, dtype=D))
    assert float(w.abs().max()) < 1e-14
    # about another axis it does: omega x I omega with I = diag(0.184, 0.115, 0.186)
    omega = torch.tensor([1.0, 1.0, 0.0], dtype=D)
    w = inertial_wrench(lab3, pose, omega, torch.zeros(6, dtype=D))
    want = torch.linalg.cross(omega, lab3.inertia @ omega)
    torch.testing.assert_close(w[3:], want, atol=1e-14, rtol=0)
    assert float(want[2]) == pytest.approx(0.11544751 - 0.18396111)


def test_a_robot_without_inertia_has_no_dynamics():
    robot = load_robot("irma4u")
    pose = torch.tensor([0.0, 0.0, 0.8, 0.0, 0.0, 0.0], dtype=D)
    with pytest.raises(ValueError, match=r"robot 'irma4u' has no inertia: give it 'inertia:'"):
        platform_accelerations(robot, pose, torch.zeros(3, dtype=D), torch.zeros(6, dtype=D))


# ---------------------------------------------------------------------------- the inertia key
@pytest.mark.parametrize(
    ("value", "message"),
    [
        (
            [1.0, 2.0],
            r"inertia must be 3 principal moments or a 3 x 3 matrix \[kg m\^2\], got shape \(2,\)",
        ),
        ([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], r"inertia must be symmetric"),
        ([0.2, -0.1, 0.2], r"inertia must be positive definite"),
        ([0.1, 0.1, 0.5], r"break the triangle inequality I1 \+ I2 >= I3"),
        ("0.1", r"inertia"),
        ([0.1, float("nan"), 0.1], r"inertia"),
    ],
)
def test_bad_inertia_is_refused(value, message):
    with pytest.raises(ValueError, match=message):
        check_inertia(value, D, "cpu")


def test_inertia_principal_moments_and_yaml_round_trip(lab3):
    diagonal = check_inertia([1.0, 2.0, 2.5], D, "cpu")
    torch.testing.assert_close(diagonal, torch.diag(torch.tensor([1.0, 2.0, 2.5], dtype=D)))
    back = instantiate(OmegaConf.create(robot_yaml(lab3)))
    torch.testing.assert_close(back.inertia, lab3.inertia, atol=0, rtol=0)
    assert lab3.replace(mass=13.0).inertia is not None
    assert "inertia" not in robot_yaml(load_robot("craft4"))


# ------------------------------------------------------------------------------- the simulator
def _energy(robot: CableRobot, poses, velocity, locked) -> tuple[torch.Tensor, torch.Tensor]:
    """Kinetic and potential (gravity + cables ``EA / (2 l0) (l - l0)^2`` when taut) energies
    [J]; ``velocity`` (N, 6) is ``(v_C, omega)``."""
    rot = rotation_matrix(poses[:, 3:])
    inertia = rot @ robot.inertia @ rot.transpose(-1, -2)
    om = velocity[:, 3:]
    kinetic = 0.5 * robot.mass * (velocity[:, :3] ** 2).sum(-1)
    kinetic = kinetic + 0.5 * (om[:, None, :] @ inertia @ om[:, :, None])[:, 0, 0]
    height = poses[:, 2] + (rot @ robot.com)[:, 2]
    stretch = (robot.cable_lengths(poses) - locked).clamp_min(0.0)
    return kinetic, robot.weight * height + (EA / (2.0 * locked) * stretch**2).sum(-1)


def _locked(robot):
    rest = inverse_geometrico_static(robot, torch.tensor([REST], dtype=D))
    return rest, robot.unstrained_lengths(rest.poses[0], rest.tensions[0])


def test_an_undamped_swing_keeps_its_energy(lab3):
    _, locked = _locked(lab3)
    velocity = (0.1, 0.05, 0.0, 0.0, 0.0, 0.1)
    sim = simulate_swing(lab3, REST, velocity=velocity, duration=0.4, rate=50, substeps=10)
    assert len(sim.poses) == 21 and bool((sim.tensions > 0).all())
    kinetic, potential = _energy(lab3, sim.poses, sim.velocities, locked)
    total = kinetic + potential
    assert float(kinetic[0]) > 0.05 and float(kinetic.min()) < 0.5 * float(kinetic[0])  # it swings
    assert float((total - total[0]).abs().max()) < 1e-6 * float(kinetic[0])


def test_a_damped_swing_loses_energy_and_its_push_keeps_the_lengths(lab3):
    rest, locked = _locked(lab3)
    velocity = (0.1, 0.05, 0.0, 0.0, 0.0, 0.1)
    sim = simulate_swing(
        lab3, REST, velocity=velocity, duration=0.4, rate=50, substeps=5, cable_damping=200.0
    )
    kinetic, potential = _energy(lab3, sim.poses, sim.velocities, locked)
    total = kinetic + potential
    assert bool((total[1:] < total[:-1]).all())  # every sample below the one before
    # at t = 0 no cable changes length: the damping adds nothing to the rest tensions
    torch.testing.assert_close(sim.tensions[0], rest.tensions[0], atol=1e-9, rtol=0)
    assert sim.velocities[0, :2].tolist() == [0.1, 0.05]  # the push's horizontal velocity kept
    assert float(sim.velocities[0, 5]) != 0.1  # the rest adjusted to keep the lengths
    # the encoders read the locked lengths all along
    lengths = torch.tensor(sim.table[[f"l_{i}" for i in range(1, 5)]].to_numpy())
    torch.testing.assert_close(lengths, locked.expand(21, 4), atol=1e-12, rtol=0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            {"robot": "rigid"},
            r"simulate_swing needs cables with an axial stiffness .* use"
            r" robot.replace\(cable=ElasticCable\(axial_stiffness=\.\.\.\)\)",
        ),
        ({"robot": "no_inertia"}, r"simulate_swing needs the platform's inertia: irma4u has no"),
        ({"duration": 0.0}, r"duration must be > 0, got 0.0"),
        ({"rate": float("nan")}, r"rate must be > 0, got nan"),
        ({"substeps": 1.5}, r"substeps must be an integer >= 1, got 1.5"),
        ({"cable_damping": -1.0}, r"cable_damping must be >= 0 \[N s/m\], got -1.0"),
        ({"velocity": (0.1, 0.0, 0.0)}, r"velocity must be 6 numbers \(m/s, rad/s\), got \(3,\)"),
        ({"rest_position": (0.0, 0.0)}, r"rest_position must be 3 numbers \[m\], got \[0.0, 0.0\]"),
        (
            {"rest_position": (0.0, 0.0, 3.0)},
            r"rest_position \[0.0, 0.0, 3.0\]: no equilibrium with every tension in the bounds",
        ),
        ({"tension_noise": -1.0}, r"tension_noise must be >= 0, got -1.0"),
    ],
)
def test_bad_swing_options_are_refused(lab3, change, message):
    robots = {
        "rigid": load_robot("irma4u_lab3"),
        "no_inertia": load_robot("irma4u").replace(cable=ElasticCable(axial_stiffness=EA)),
    }
    change = dict(change)
    robot = robots[change.pop("robot")] if "robot" in change else lab3
    args = {"rest_position": REST, "duration": 0.1, "rate": 20, **change}
    with pytest.raises(ValueError, match=message):
        simulate_swing(robot, **args)


# ------------------------------------------------------------ the moving mode on a known swing
@pytest.fixture(scope="module")
def swing(lab3, tmp_path_factory):
    path = tmp_path_factory.mktemp("swing") / "swing.csv"
    velocity = (0.2, 0.1, 0.0, 0.0, 0.0, 0.3)
    sim = simulate_swing(
        lab3,
        REST,
        path,
        velocity=velocity,
        duration=1.2,
        rate=40,
        substeps=5,
        cable_damping=200.0,
        seed=1,
    )
    return sim, load_recording(path, lab3)


def _errors(answers, truth):
    position = torch.linalg.vector_norm(answers[:, :3] - truth[:, :3], dim=-1)
    return position, torch.rad2deg(orientation_error(answers[:, 3:], truth[:, 3:]))


def test_the_moving_mode_follows_a_simulated_swing(lab3, swing):
    sim, path = swing
    answers, results = {}, {}
    for name, objective in (("static", lab3), ("moving", moving_objective(lab3))):
        tracker = PathTracker(LevenbergMarquardt(objective, compile=False), progress=False)
        results[name] = tracker.track(path.lengths, init_pose=path.poses[0], sensors=path.sensors)
        answers[name] = results[name].result.pose
    static_pos, static_deg = _errors(answers["static"], sim.poses)
    moving_pos, moving_deg = _errors(answers["moving"], sim.poses)
    assert float(moving_pos.median()) < 2e-3 and float(moving_deg.median()) < 0.5
    assert float(static_pos.median()) > 3.0 * float(moving_pos.median())
    assert float(static_deg.median()) > 3.0 * float(moving_deg.median())
    # the static-equilibrium test: at rest (t = 0) passed, in the swing mostly failed; on the
    # static mode's answers (equilibria by construction) at the poses the sensors see
    residual = static_residual(lab3, answers["moving"])
    assert float(residual[0]) < MOVING_RESIDUAL
    assert float((residual[1:] > MOVING_RESIDUAL).float().mean()) > 0.8
    assert float(static_residual(lab3, answers["static"]).max()) < MOVING_RESIDUAL
    for name, objective in (("static", FKObjective(lab3)), ("moving", moving_objective(lab3))):
        run = results[name].result
        args = (run.pose, run.tensions, path.lengths, None, path.sensors)
        tested = rest_residual(objective, *args)
        assert float(tested[0]) < MOVING_RESIDUAL, name
        assert float((tested[1:] > MOVING_RESIDUAL).float().mean()) > 0.8, name
    assert (
        rest_residual(FKObjective(lab3), *args[:4], {"load_cells": path.sensors["load_cells"]})
        is None
    )
