"""A platform swinging on locked cables, simulated: a recording of a moving platform with its
true pose, for the FK of a moving platform (``motion=moving``) without a motion-capture system.

The winches are locked at the unstrained lengths of a rest equilibrium (the IGSP at
``rest_position``); the platform is pushed (an initial velocity) and moves under gravity and the
cables' pull, by Newton–Euler (:mod:`cdpr_fk.model.dynamics`, with the robot's ``inertia``),
integrated with fourth-order Runge–Kutta. The tensions follow from the cable law at the locked
lengths (a cable needs an axial stiffness: ``ElasticCable``), never negative (a cable that would
push is slack, and counted), plus an optional viscous damping along the cable. The recording
has the columns of :func:`~cdpr_fk.data.simulate_recording` (raw readings with the robot's
offsets and noise, and the true pose): the encoders read the locked lengths, the load cells the
dynamic tensions, the swivels and the inclinometer the model's values at the true pose (an
ideal inclinometer: the tilt of gravity, not of the accelerometer's specific force).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path

import pandas as pd
import torch

from ..model import (
    CableRobot,
    inverse_geometrico_static,
    net_wrench,
    platform_accelerations,
    rotation_matrix,
    tension_bound_violations,
)
from ..model import pose_rates as angle_rates
from .simulate import (
    _NOISE_OPTIONS,
    ANGLE_NOISE,
    TENSION_NOISE,
    SimulatedRecording,
    _check_options,
    _ground_truth_columns,
    _length_columns,
    _sensor_columns,
    _sensor_names,
    _write,
)

__all__ = ["simulate_swing"]

log = logging.getLogger(__name__)

_NEWTON_STEPS = 6  # tension from the cable law at a locked length: Newton, quadratic


def _tensions(robot: CableRobot, pose, velocity, locked, damping: float):
    """Tensions [N] of cables locked at unstrained lengths ``locked`` at ``pose``: the cable law
    solved for ``t`` (Newton), plus ``damping`` times the elongation rate, clipped at 0.

    The elongation rate is ``u_i . v_{B_i}`` (``u_i`` the cable's direction at its anchor, also
    over a pulley: the wrapped arc's change cancels; ``v_{B_i} = v_P + omega x R b_i``), with
    ``velocity = (v_P, omega)``."""
    routing = robot.routing(pose)
    elongated = routing.length
    t = torch.zeros_like(elongated)
    for _ in range(_NEWTON_STEPS):
        d_t = robot.cable.derivatives(elongated, t)[1]
        t = t - (robot.cable.unstrained(elongated, t) - locked) / d_t
    if damping > 0.0:
        lever = robot.anchors_in_base(pose) - pose[..., None, :3]
        anchor_velocity = velocity[..., None, :3] + torch.linalg.cross(
            velocity[..., None, 3:].expand_as(lever), lever
        )
        t = t + damping * (routing.direction * anchor_velocity).sum(-1)
    return t.clamp_min(0.0)


def _state_pose(robot: CableRobot, state):
    """The pose ``(P, angles)`` of a state ``(C, angles, v_C, omega)`` and its rate."""
    rot = rotation_matrix(state[..., 3:6])
    c = rot @ robot.com
    omega = state[..., 9:12]
    pose = torch.cat([state[..., :3] - c, state[..., 3:6]], dim=-1)
    v_p = state[..., 6:9] - torch.linalg.cross(omega, c)
    return pose, torch.cat([v_p, angle_rates(pose, omega)], dim=-1)


def _derivative(robot: CableRobot, state, locked, damping: float):
    """``d state / dt`` and the tensions, the state being ``(C, angles, v_C, omega)``."""
    pose, rates = _state_pose(robot, state)
    v_p = torch.cat([rates[..., :3], state[..., 9:12]], dim=-1)
    t = _tensions(robot, pose, v_p, locked, damping)
    acc = platform_accelerations(robot, pose, state[..., 9:12], net_wrench(robot, pose, t))
    return torch.cat([state[..., 6:9], rates[..., 3:], acc], dim=-1), t


def _integrate(robot, state, locked, damping, steps: int, dt: float, every: int):
    """RK4 over ``steps`` steps of ``dt`` [s]; the states and tensions every ``every`` steps."""
    states, tensions = [], []
    for k in range(steps + 1):
        if k % every == 0:
            states.append(state)
            tensions.append(_derivative(robot, state, locked, damping)[1])
        if k == steps:
            break
        k1, _ = _derivative(robot, state, locked, damping)
        k2, _ = _derivative(robot, state + 0.5 * dt * k1, locked, damping)
        k3, _ = _derivative(robot, state + 0.5 * dt * k2, locked, damping)
        k4, _ = _derivative(robot, state + dt * k3, locked, damping)
        state = state + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return torch.stack(states), torch.stack(tensions)


def _swing_push(robot: CableRobot, state, push):
    """``push`` with its horizontal velocity of the centre of mass kept and its other four
    components ``(v_z, omega)`` changed the least (least squares) so that no cable's length
    changes (``dl/dt = J v = 0``): a swing, as a hand gives it, not a jerk along the cables."""
    pose = _state_pose(robot, state)[0]
    d_length = torch.autograd.functional.jacobian(robot.cable_lengths, pose)  # (m, 6)
    d_rates = torch.autograd.functional.jacobian(
        lambda velocity: _state_pose(robot, torch.cat([state[:6], velocity]))[1], push
    )  # (6, 6): the pose rates from (v_C, omega), linear
    jac = d_length @ d_rates
    change = torch.linalg.lstsq(jac[:, 2:], -(jac @ push)[:, None]).solution[:, 0]
    return torch.cat([push[:2], push[2:] + change])


def _rest(robot: CableRobot, rest_position):
    """The rest equilibrium (pose, tensions) at ``rest_position`` (IGSP)."""
    position = robot.as_tensor(rest_position, "rest_position")
    if position.shape != (3,):
        raise ValueError(f"rest_position must be 3 numbers [m], got {position.tolist()}")
    position = position.reshape(1, 3)
    sol = inverse_geometrico_static(robot, position)
    if not bool(sol.converged.all()):
        raise ValueError(f"rest_position {position[0].tolist()}: no equilibrium: {sol.message}")
    slack, over = tension_bound_violations(robot, sol.tensions)
    if bool(slack[0] | over[0]):
        raise ValueError(
            f"rest_position {position[0].tolist()}: no equilibrium with every tension in the"
            f" bounds {list(robot.tension_bounds)} N (it needs {sol.tensions[0].tolist()} N)"
        )
    return sol.poses[0], sol.tensions[0]


def _check_swing(robot: CableRobot, duration, rate, substeps, cable_damping) -> None:
    """``ValueError`` naming the first bad option of :func:`simulate_swing`."""
    if robot.cable.stiffness() is None:
        raise ValueError(
            "simulate_swing needs cables with an axial stiffness (their pull holds the swinging"
            f" platform): {robot.name or 'the robot'} has {robot.cable_spec!r}; use"
            " robot.replace(cable=ElasticCable(axial_stiffness=...))"
        )
    if robot.inertia is None:
        raise ValueError(
            f"simulate_swing needs the platform's inertia: {robot.name or 'the robot'} has no"
            " 'inertia:' (about the centre of mass, platform axes, kg m^2)"
        )
    for name, value in (("duration", duration), ("rate", rate)):
        if not (math.isfinite(float(value)) and float(value) > 0):
            raise ValueError(f"{name} must be > 0, got {value!r}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    if not (math.isfinite(float(cable_damping)) and float(cable_damping) >= 0):
        raise ValueError(f"cable_damping must be >= 0 [N s/m], got {cable_damping!r}")


def simulate_swing(
    robot: CableRobot,
    rest_position,
    output: str | Path | None = None,
    velocity: Sequence[float] = (0.3, 0.2, 0.0, 0.0, 0.0, 0.5),
    duration: float = 5.0,
    rate: float = 100.0,
    substeps: int = 10,
    cable_damping: float = 0.0,
    keep_lengths: bool = True,
    sensors: Sequence[str] | None = None,
    tension_noise: float = TENSION_NOISE,
    swivel_noise: float = ANGLE_NOISE,
    inclinometer_noise: float = ANGLE_NOISE,
    yaw_noise: float = ANGLE_NOISE,
    seed: int = 0,
) -> SimulatedRecording:
    """Simulate the platform of ``robot`` swinging on locked cables and write the recording.

    Args:
        robot: the robot, with elastic cables (``ElasticCable``) and ``inertia``.
        rest_position: ``(3,)`` [m] where the cables are locked at rest (IGSP).
        output: file to write (``.csv`` or ``.parquet``); ``None`` writes nothing.
        velocity: the push at ``t = 0``: the centre of mass's velocity [m/s] and the angular
            velocity [rad/s], base frame, ``(6,)``.
        duration: [s]; rate: samples per second [Hz] (a ``time`` column from 0).
        substeps: Runge–Kutta steps per sample (``dt = 1 / (rate substeps)``; 10 at 100 Hz
            resolves a 4 x 50 kN/m cable's 20 Hz axial mode).
        cable_damping: viscous damping along each cable [N s/m] (0: none; the energy is then
            kept to the integrator's accuracy).
        keep_lengths: keep the push's horizontal velocity of the centre of mass and change its
            other components (least squares) so that no cable changes length at ``t = 0`` (a
            swing, as a hand gives it; default), else use it as given (it rings the cables'
            axial modes, and a cable may go slack).
        sensors, tension_noise, swivel_noise, inclinometer_noise, yaw_noise, seed: as
            :func:`~cdpr_fk.data.simulate_recording`.

    Returns:
        :class:`~cdpr_fk.data.simulate.SimulatedRecording` with the true poses and tensions;
        ``true_robot`` is ``robot`` (no calibration error).

    Raises:
        ValueError: a robot without an axial stiffness or without inertia, a bad option, a
            rest position without an equilibrium.
    """
    values = (tension_noise, swivel_noise, inclinometer_noise, yaw_noise)
    noise = dict(zip(_NOISE_OPTIONS, values, strict=True))
    _check_options(robot, 1, "pose", (0.0, 0.0), 0.0, noise)
    _check_swing(robot, duration, rate, substeps, cable_damping)
    names = _sensor_names(robot, sensors)
    push = robot.as_tensor(velocity, "velocity")
    if push.shape != (6,):
        raise ValueError(f"velocity must be 6 numbers (m/s, rad/s), got {tuple(push.shape)}")
    pose0, t0 = _rest(robot, rest_position)
    locked = robot.unstrained_lengths(pose0, t0)
    centre = pose0[:3] + rotation_matrix(pose0[3:]) @ robot.com
    state = torch.cat([centre, pose0[3:], push])
    if keep_lengths:
        state = torch.cat([state[:6], _swing_push(robot, state, push)])
    samples = int(round(float(duration) * float(rate)))
    dt = 1.0 / (float(rate) * int(substeps))
    states, tensions = _integrate(
        robot, state, locked, float(cable_damping), samples * int(substeps), dt, int(substeps)
    )
    poses = _state_pose(robot, states)[0]
    slack = int((tensions <= 0.0).any(-1).sum())
    if slack:
        log.warning("simulate_swing: %d of %d samples have a slack cable", slack, len(poses))
    gen = torch.Generator().manual_seed(int(seed))
    rest = (pose0.expand(len(poses), 6), t0.expand(len(poses), robot.num_cables))
    columns = _length_columns(robot, *rest, 0.0, 1.0 / float(rate))  # the locked lengths
    columns.update(_ground_truth_columns(robot, poses, "pose", (0.0, 0.0), (0, 0, 0), gen))
    sensor_columns, readings = _sensor_columns(robot, poses, tensions, names, noise, gen)
    columns.update(sensor_columns)
    table = pd.DataFrame({k: v.detach().cpu().numpy() for k, v in columns.items()})
    path = None if output is None else _write(table, Path(output))
    if path is not None:
        log.info("wrote %d swinging samples of %s to %s", len(table), robot.name or "robot", path)
    return SimulatedRecording(table, path, poses, tensions, robot, readings, states[:, 6:])
