"""A robot's config as YAML: the writer that makes ``robot/NAME.yaml`` from a
:class:`~cdpr_fk.model.robot.CableRobot` (the inverse of instantiating one), next to the robot.

The text instantiates back to the same robot (every constructor argument, floats exact), so a
calibrated robot — or any robot built in code — becomes a config ``track.py`` and
``calibrate.py`` read with ``--config-dir DIR robot=NAME``.
"""

from __future__ import annotations

import json
import math
import re

from .cables import ElasticCable, RigidCable

__all__ = ["robot_yaml"]

_RESERVED = {"null", "true", "false", "yes", "no", "on", "off", "y", "n", "~"}


def _float(value) -> str:
    """A float as YAML 1.1 reads it back exactly: ``repr``, with a ``.0`` before a bare
    exponent (``1e-05`` → ``1.0e-05``; PyYAML reads ``1e-05`` as a string)."""
    x = float(value)
    if math.isnan(x):
        return ".nan"
    if math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    text = repr(x)
    mantissa, e, exponent = text.partition("e")
    if e and "." not in mantissa:
        text = f"{mantissa}.0e{exponent}"
    return text


def _value(value) -> str:
    """A number or a (nested) list of numbers in flow style."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    return _float(value)


def _string(text) -> str:
    if text is None:
        return "null"
    if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.\-]*", text) and text.lower() not in _RESERVED:
        return text
    return json.dumps(text)  # a JSON string is a YAML double-quoted scalar


def _cable_lines(cable) -> list[str]:
    if type(cable) is RigidCable:
        return ["cable:", "  _target_: cdpr_fk.RigidCable"]
    if type(cable) is ElasticCable:
        lines = ["cable:", "  _target_: cdpr_fk.ElasticCable"]
        for name in ("youngs_modulus", "diameter", "axial_stiffness", "drum_length"):
            if getattr(cable, name) is not None:
                lines.append(f"  {name}: {_value(getattr(cable, name).tolist())}")
        return lines
    raise ValueError(
        f"robot_yaml: cannot write a {type(cable).__name__} cable (RigidCable and ElasticCable"
        " only)"
    )


def _rows(name: str, matrix) -> list[str]:
    if matrix is None:
        return [f"{name}: null"]
    return [f"{name}:"] + [f"  - {_value(row)}" for row in matrix.tolist()]


def _pulley_lines(robot) -> list[str]:
    if robot.pulleys is None:
        return ["pulleys: null"]
    lines = ["pulleys:"]
    for spec in robot.pulleys.specs:
        if spec is None:
            lines.append("  - null")
        else:
            fields = ", ".join(f"{k}: {_value(spec[k])}" for k in ("axis", "i", "j", "radius"))
            lines.append(f"  - {{{fields}}}")
    return lines


def robot_yaml(robot, header: str | None = None) -> str:
    """A robot config YAML (``_target_: cdpr_fk.CableRobot``) that instantiates to ``robot``.

    Every constructor argument is written: exit and anchor points [m], mass [kg], centre of
    mass [m], the inertia [kg m^2] when given, the cable with its ``_target_`` and parameters
    (per-cable values as lists), tension bounds [N], ``characteristic_length`` [m] (``null`` when the robot derives it),
    gravity [m/s^2], markers [m], pulleys, sensor deviations, sensor offsets and the name.
    Floats are written as ``repr`` (exact; YAML 1.1 reads them as floats, e.g.
    ``45000000000.0``). ``dtype`` and ``device`` are not written (a config makes a float64
    robot on the CPU).

    Args:
        robot: a :class:`~cdpr_fk.CableRobot`.
        header: optional text written first as ``#`` comment lines.

    Returns:
        the YAML text (for ``DIR/robot/NAME.yaml`` and ``--config-dir DIR robot=NAME``).

    Raises:
        ValueError: a cable model other than ``RigidCable`` or ``ElasticCable``.
    """
    lines = [f"# {line}".rstrip() for line in (header or "").splitlines()]
    lines += ["_target_: cdpr_fk.CableRobot", f"name: {_string(robot.name)}"]
    lines += _rows("exit_points", robot.exit_points) + _rows("anchor_points", robot.anchor_points)
    lines += _pulley_lines(robot)
    lines += [f"mass: {_float(robot.mass)}", f"com: {_value(robot.com.tolist())}"]
    if robot.inertia is not None:
        lines += [f"inertia: {_value(robot.inertia.tolist())}"]
    lines += _cable_lines(robot.cable_spec)
    r = _float(robot.characteristic_length) if robot._explicit_r else "null"
    lines += [
        f"tension_bounds: {_value(list(robot.tension_bounds))}",
        f"characteristic_length: {r}",
        f"gravity: {_float(robot.gravity)}",
    ]
    lines += _rows("markers", robot.markers)
    lines += ["sensors:"] + [f"  {k}: {_float(v)}" for k, v in robot.sensor_std.items()]
    lines += ["sensor_offsets:"]
    lines += [f"  {k}: {_value(list(v))}" for k, v in robot.sensor_offsets.items()]
    return "\n".join(lines) + "\n"
