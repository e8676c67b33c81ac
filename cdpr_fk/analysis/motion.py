"""Is the platform at rest? The test of the static-equilibrium hypothesis of a multi-sensor FK.

At rest the platform's pose is a static equilibrium (eq. 4): some tensions balance gravity. A
platform that accelerates needs the inertial wrench as well, which the cables of an
under-constrained robot cannot in general give at its pose; the part of it outside the span of
``W(s)`` is the static residual ``min_t |W(s) t - w_e|`` (:func:`cdpr_fk.model.static_residual`).
The pose to test is the one the kinematic sensors (swivels, inclinometer, yaw) see: the answer
of the moving mode (:func:`cdpr_fk.model.moving_objective`, a soft equilibrium). An answer of
the static mode is an equilibrium by construction (its residual is near zero, whatever the
motion), so for it the samples are solved once more, batched, with the moving mode's objective
and the same sensors, warm-started at the answers; the residual is taken there.
"""

from __future__ import annotations

import torch

from ..model import (
    MOVING_FORCE_STD,
    CableRobot,
    FKObjective,
    equilibrium_std,
    moving_objective,
    static_residual,
)
from ..solvers import LevenbergMarquardt

__all__ = [
    "KINEMATIC_SENSORS",
    "MOVING_RESIDUAL",
    "at_rest_testable",
    "kinematic_poses",
    "rest_residual",
]

MOVING_RESIDUAL = 2.0
"""The static residual [N] above which an answer is flagged ``moving`` (not at rest): the wrench
no tensions can balance at the pose the kinematic sensors see (:func:`rest_residual`). On the
real IRMA4U swung by hand with motion capture, it is 0.82 N median (1.2 N p95) at the rests and
16.6 N median in the swing; above 2 N (1.6 % of its weight) 2 of its 93 rests are flagged (stops
that still accelerate) and 97.9 % of the samples faster than 0.3 m/s. It is computed only with
a kinematic sensor (swivels, inclinometer, yaw): without one the pose comes from the statics
and is an equilibrium by construction."""

KINEMATIC_SENSORS = ("swivels", "inclinometer", "yaw")


def at_rest_testable(readings) -> bool:
    """Whether ``readings`` (sensor readings by name, or ``None``) hold a kinematic sensor: what
    the rest test and the moving mode need."""
    return bool(readings) and any(name in readings for name in KINEMATIC_SENSORS)


def kinematic_poses(
    objective: FKObjective, pose, tensions, lengths, wrenches, readings
) -> torch.Tensor:
    """The poses the kinematic sensors see: ``pose`` itself for an objective whose equilibrium
    is as soft as the moving mode's (deviation >= :data:`~cdpr_fk.model.MOVING_FORCE_STD`),
    else the batched LM's answers with :func:`~cdpr_fk.model.moving_objective` and the same
    sensors, warm-started at ``(pose, tensions)``.

    Args:
        objective: the FK's objective; pose ``(N, 6)`` [m, rad], tensions ``(N, m)`` [N]: its
            answers; lengths ``(N, m)`` [m]; wrenches ``(N, 6)`` or ``None`` (gravity);
            readings: the sensor readings by name (``(N, k)`` each).

    Returns:
        ``(N, 6)`` [m, rad].
    """
    robot: CableRobot = objective.robot
    if equilibrium_std(robot, objective.mu) >= MOVING_FORCE_STD * (1.0 - 1e-12):
        return pose
    solver = LevenbergMarquardt(moving_objective(robot), compile=False, name="rest_test")
    return solver.solve(lengths, wrenches, pose, tensions, sensors=readings).pose


def rest_residual(
    objective: FKObjective, pose, tensions, lengths, wrenches, readings
) -> torch.Tensor | None:
    """The static residual [N] at the poses the kinematic sensors see (:func:`kinematic_poses`),
    ``None`` without a kinematic sensor among ``readings`` (see the module doc) or on a sagging
    robot (its statics are not the straight cables' wrench balance: not tested).

    Args: as :func:`kinematic_poses`.

    Returns:
        ``(N,)`` [N, homogenized], or ``None``.
    """
    if objective.sagging or not at_rest_testable(readings):
        return None
    poses = kinematic_poses(objective, pose, tensions, lengths, wrenches, readings)
    return static_residual(objective.robot, poses, wrenches)
