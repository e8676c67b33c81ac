"""A robot's *structure* and its *numbers*: what a compiled kernel is specialised on, and what
it takes as inputs.

A compiled kernel (:mod:`cdpr_fk.solvers.kernels`) runs the same evaluation of eq. 10 as the
eager code (:func:`cdpr_fk.model.evaluation.evaluate`). What changes that code is the robot's
*structure* (:func:`robot_spec`): the number of cables ``m``, each cable's routing (a fixed exit
point or a swivel pulley), the cable law (rigid, elastic or sagging: a sagging robot's kernel runs
:func:`cdpr_fk.model.sag_evaluation.evaluate_sag` instead, never a straight robot's evaluation,
and the other way round), the dtype and the device type.
Everything else is a *number* (:func:`robot_numbers`): exit and anchor points [m], the
pulleys' axes, reference directions and radii, the centre of mass [m], the weight ``m_E g``
[N], the characteristic length ``r`` [m], the cable compliances ``1 / (E0 A0)`` [1/N] and drum
lengths [m], and the evaluation's constant table ``C`` (its structural non-zeros; for sagging
cables instead their linear densities [kg/m] and ``g`` [m/s^2]). A kernel
traced on :func:`robot_from_numbers` — a copy of the robot whose numbers are the kernel's input
tensors — runs for every robot of the same structure: two robots that differ only in numbers
(another design, a calibrated robot, another mass) share one kernel file.

Inside a kernel the centre of mass is always treated as general (a centre of mass at ``P`` is
the same code with ``c = 0``), so it too is a number. A multi-sensor objective's sensor blocks
are structure (which blocks), their standard deviations numbers (:func:`sensor_numbers`).
"""

from __future__ import annotations

import copy
import dataclasses

import torch

from .cables import ElasticCable, RigidCable, SaggingCable
from .evaluation import EvaluationTables, tables
from .linalg import sparse_columns
from .robot import CableRobot

__all__ = [
    "objective_from_numbers",
    "objective_numbers",
    "robot_from_numbers",
    "robot_numbers",
    "robot_spec",
    "sensor_numbers",
]

_CABLE_LAWS = {RigidCable: "rigid", ElasticCable: "elastic", SaggingCable: "sagging"}
_PATTERNS: dict = {}


def robot_spec(robot: CableRobot) -> tuple:
    """The structure of ``robot``: ``(m, routing per cable ("fixed" | "swivel"), cable law
    ("rigid" | "elastic" | "sagging"), dtype, device type)``. ``TypeError`` for a cable law
    other than :class:`~cdpr_fk.model.cables.RigidCable`,
    :class:`~cdpr_fk.model.cables.ElasticCable` and :class:`~cdpr_fk.model.cables.SaggingCable`
    (its code is unknown to a kernel: such a robot is solved eagerly)."""
    law = _CABLE_LAWS.get(type(robot.cable))
    if law is None:
        raise TypeError(f"no kernel for the cable law {type(robot.cable).__name__}")
    m = robot.num_cables
    routing = ["fixed"] * m
    if robot.pulleys is not None:
        for i in robot.pulleys.index.tolist():
            routing[i] = "swivel"
    return (m, tuple(routing), law, str(robot.dtype), robot.device.type)


def _pattern(robot: CableRobot, gravity: bool) -> torch.Tensor:
    """The structural non-zero rows ``(K, P)`` of the evaluation table ``C`` (108, K) of robots
    with ``m`` cables: those of a generic robot (random points, centre of mass, weight and
    ``r``), a superset of every robot's (an entry of ``C`` is a polynomial in the numbers, zero
    for all robots or for almost none)."""
    key = (robot.num_cables, gravity, robot.device)
    if key not in _PATTERNS:
        gen = torch.Generator().manual_seed(12345)
        m = robot.num_cables
        generic = CableRobot(
            torch.rand(m, 3, generator=gen, dtype=torch.float64) * 4.0 - 2.0,
            torch.rand(m, 3, generator=gen, dtype=torch.float64) - 0.5,
            mass=1.0 + float(torch.rand(1, generator=gen)),
            com=torch.rand(3, generator=gen, dtype=torch.float64) - 0.5,
            characteristic_length=0.3 + float(torch.rand(1, generator=gen)),
        )
        rows, _ = sparse_columns(tables(generic, gravity)[0])
        _PATTERNS[key] = rows.to(robot.device)
    return _PATTERNS[key]


def robot_numbers(robot: CableRobot, gravity: bool) -> dict[str, torch.Tensor]:
    """The numbers of ``robot`` a kernel takes as inputs (module docstring), by name, in the
    robot's dtype and device: ``exit_points`` (m, 3), ``anchor_points`` (m, 3), ``com`` (3,)
    [m], ``weight`` () [N], ``r`` () [m], ``table`` (K, P) the values of ``C`` at its structural
    non-zeros (``gravity``: the table with the gravity pseudo-cable, for solves without an
    external wrench; none for sagging cables, whose evaluation reads no table), then
    ``compliance``, ``drum`` (m,) for an elastic cable, the same and ``density`` (m,) [kg/m],
    ``gravity`` () [m/s^2] for a sagging one, ``reach_gap`` (m, m) [m] for a rigid one
    (:attr:`~cdpr_fk.model.robot.CableRobot.reach_gap`) and ``axis``, ``i``, ``j`` (P, 3),
    ``radius`` (P,) for swivel pulleys."""
    kw = {"dtype": robot.dtype, "device": robot.device}
    out = {
        "exit_points": robot.exit_points,
        "anchor_points": robot.anchor_points,
        "com": robot.com,
        "weight": torch.tensor(robot.weight, **kw),
        "r": torch.tensor(robot.characteristic_length, **kw),
    }
    if isinstance(robot.cable, SaggingCable):
        out["compliance"], out["drum"], out["density"] = robot.cable._bound()
        out["gravity"] = torch.tensor(robot.gravity, **kw)
    else:
        coef = tables(robot, gravity)[0]
        out["table"] = torch.gather(coef, 0, _pattern(robot, gravity).T).T.contiguous()
    if isinstance(robot.cable, ElasticCable):
        out["compliance"], out["drum"] = robot.cable._bound()
    elif isinstance(robot.cable, RigidCable):  # the up-front reachability test reads it
        out["reach_gap"] = robot.reach_gap
    if robot.pulleys is not None:
        for field in ("axis", "i", "j", "radius"):
            out[field] = getattr(robot.pulleys, field)
    return {k: v.contiguous() for k, v in out.items()}


def robot_from_numbers(robot: CableRobot, numbers) -> CableRobot:
    """A copy of ``robot`` (same structure) whose numbers are the tensors ``numbers`` (the
    names of :func:`robot_numbers`): what a kernel is traced on. Not validated (the numbers are
    placeholders while tracing); ``sensor_std.<name>`` numbers (:func:`sensor_numbers`) replace
    those deviations, and it treats its centre of mass as general."""
    n = dict(numbers)
    clone = object.__new__(CableRobot)
    fields = dict(vars(robot))
    fields.update(
        exit_points=n["exit_points"],
        anchor_points=n["anchor_points"],
        com=n["com"],
        com_at_origin=False,
        _weight=n["weight"],
        _r=n["r"],
    )
    if "reach_gap" in n:
        fields["_reach_gap"] = n["reach_gap"]
    if isinstance(robot.cable, ElasticCable):
        cable = copy.copy(robot.cable)
        cable._compliance, cable._drum = n["compliance"], n["drum"]
        fields["cable"] = cable
    if isinstance(robot.cable, SaggingCable):
        cable, elastic = copy.copy(robot.cable), copy.copy(robot.cable._elastic)
        elastic._compliance, elastic._drum = n["compliance"], n["drum"]
        cable._elastic, cable._density = elastic, n["density"]
        fields["cable"], fields["gravity"] = cable, n["gravity"]
    if robot.pulleys is not None:
        changes = {f: n[f] for f in ("axis", "i", "j", "radius")}
        fields["pulleys"] = dataclasses.replace(robot.pulleys, **changes)
    std = {k[len("sensor_std.") :]: v for k, v in n.items() if k.startswith("sensor_std.")}
    if std:  # the deviations of a sensor objective (sensor_numbers)
        fields["sensor_std"] = {**robot.sensor_std, **std}
    for key, value in fields.items():
        object.__setattr__(clone, key, value)
    return clone


def objective_from_numbers(objective, numbers, gravity: bool):
    """A copy of ``objective`` (an :class:`~cdpr_fk.model.objective.FKObjective`: the same
    blocks) on :func:`robot_from_numbers`, with ``mu`` and the evaluation tables from
    ``numbers`` (:func:`robot_numbers`, :func:`objective_numbers`): the table ``C`` from its
    structural non-zeros (``gravity``: the variant of solves without an external wrench), the
    robot-independent rotation tables shared with ``objective``'s, the gravity wrench and the
    homogenizing scale derived from the numbers' ``m_E g`` and ``r``."""
    robot = robot_from_numbers(objective.robot, numbers)
    tables = EvaluationTables(robot)  # its gravity wrench and scale from the numbers
    # (a robot with swivel pulleys or sagging cables reads no table)
    if objective.robot.pulleys is None and "table" in numbers:
        coef, rot27, _, one, (_, rot_columns) = objective.tables.fast(gravity)
        rows, values = _pattern(objective.robot, gravity), numbers["table"]
        dense = torch.zeros_like(coef).scatter(0, rows.T, values.T)  # eager use only
        sparse = ((rows, values), rot_columns)
        tables.set_fast(gravity, (dense, rot27, tables.gravity_wrench, one, sparse))
    clone = copy.copy(objective)
    clone.robot, clone.mu, clone.tables = robot, numbers["mu"], tables
    return clone


def sensor_numbers(robot: CableRobot, names) -> dict[str, torch.Tensor]:
    """The standard deviations of the lengths and of the sensors ``names`` (the robot's
    ``sensors:``, in their units [m, rad, N]) as kernel inputs ``sensor_std.<name>`` () in the
    robot's dtype and device: a sensor objective's block weights (``sigma_l / r / sigma_s``)
    are computed from them, so a robot with other deviations shares the kernel."""
    kw = {"dtype": robot.dtype, "device": robot.device}
    std = robot.sensor_std
    return {f"sensor_std.{k}": torch.tensor(std[k], **kw) for k in ("lengths", *names)}


def objective_numbers(objective) -> dict[str, torch.Tensor]:
    """The numbers of an :class:`~cdpr_fk.model.objective.FKObjective` beyond its robot's:
    ``mu`` () in the robot's dtype and device, and with sensor blocks the deviations of
    :func:`sensor_numbers`."""
    robot = objective.robot
    out = {"mu": torch.tensor(objective.mu, dtype=robot.dtype, device=robot.device)}
    if objective.extra_blocks:
        out.update(sensor_numbers(robot, [b.name for b in objective.extra_blocks]))
    return out
