"""Input checks of the model and the solvers, once: numbers that keep their meaning, tensors of
the right shape with finite entries, a robot's ``sensors:`` deviations and ``sensor_offsets:``.

Every check raises a ``ValueError`` that names the culprit (the argument, the entry, the key) —
never a silent conversion: strings, booleans, complex or low-precision numbers are refused, a
non-finite entry is reported with its index. :class:`~cdpr_fk.model.robot.CableRobot`, the
sensor blocks, the LM's, the path loop's and the network's input checks all call these.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch

__all__ = [
    "OFFSET_FIELDS",
    "SENSOR_DEFAULTS",
    "SENSOR_UNITS",
    "as_tensor",
    "check_finite",
    "check_numbers",
    "check_sensor_offsets",
    "check_sensor_std",
    "checked_tensor",
    "is_positive_number",
]

_REFUSED_DTYPES = (torch.float16, torch.bfloat16, torch.bool)


def check_numbers(value, name: str) -> None:
    """``ValueError`` naming ``name`` for inputs that would silently lose meaning when converted
    to float64: strings, low-precision floats (float16, bfloat16), complex numbers, booleans."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be numbers, got the string {value!r}")
    dtype = getattr(value, "dtype", None)
    if isinstance(dtype, torch.dtype) and (dtype in _REFUSED_DTYPES or dtype.is_complex):
        raise ValueError(
            f"{name} must be real numbers of float32 or float64 precision, got a {dtype} tensor"
            " (low-precision, complex or boolean inputs would silently change the answer)"
        )
    kind = getattr(dtype, "kind", None)  # numpy
    if kind in ("b", "c", "U", "S", "O") or str(dtype) == "float16":
        raise ValueError(
            f"{name} must be real numbers of float32 or float64 precision, got {dtype}"
        )


def as_tensor(value, name: str, dtype: torch.dtype, device) -> torch.Tensor:
    """``value`` as a tensor of ``dtype`` on ``device`` (no copy when it already is one).

    Raises:
        ValueError: naming ``name``, for strings, low-precision floats, complex numbers or
            booleans (:func:`check_numbers`), or anything that is not numeric.
    """
    check_numbers(value, name)
    try:
        return torch.as_tensor(value, dtype=dtype, device=device)
    except (TypeError, ValueError, RuntimeError) as exc:
        raise ValueError(f"{name} must be numeric: {exc}") from None


def is_positive_number(value) -> bool:
    """Whether ``value`` is a real number (an int or a float, not a bool), finite and > 0: the
    rule of every positive setting (a deviation, a radius, ``mu``, a mass, a time limit)."""
    return (
        not isinstance(value, bool)
        and isinstance(value, (int, float))
        and math.isfinite(value)
        and value > 0
    )


def check_finite(x: torch.Tensor, name: str) -> torch.Tensor:
    """``x`` if every entry is finite; else ``ValueError: <name> must be finite, found <value>
    at <index>`` (the first bad entry)."""
    if not torch.isfinite(x).all():
        bad = (~torch.isfinite(x)).nonzero()[0].tolist()
        raise ValueError(f"{name} must be finite, found {x[tuple(bad)].item()} at {bad}")
    return x


def checked_tensor(value, name: str, dtype, device, last: int, what: str = "") -> torch.Tensor:
    """``value`` as a finite ``(..., last)`` tensor (:func:`as_tensor`, :func:`check_finite`).

    Raises:
        ValueError: ``<name> must have shape (..., <last>) (<what>), got <shape>``, or the
            checks above.
    """
    x = as_tensor(value, name, dtype, device)
    if x.ndim == 0 or x.shape[-1] != last:
        detail = f" ({what})" if what else ""
        raise ValueError(f"{name} must have shape (..., {last}){detail}, got {tuple(x.shape)}")
    return check_finite(x, name)


# ---------------------------------------------------------------------------- a robot's sensors
SENSOR_DEFAULTS = {
    "lengths": 2e-3,
    "swivels": math.radians(0.5),
    "inclinometer": math.radians(0.3),
    "yaw": math.radians(1.0),
    "load_cells": 15.0,
}
"""Default standard deviations: lengths [m], swivels / inclinometer / yaw [rad], load cells [N]."""

SENSOR_UNITS = {
    "lengths": "m",
    "swivels": "rad",
    "inclinometer": "rad",
    "yaw": "rad",
    "load_cells": "N",
    "equilibrium": "N",
}


def check_sensor_std(sensors) -> dict[str, float]:
    """A robot's ``sensors:`` config: standard deviations by sensor, defaults filled in.

    Raises:
        ValueError: an unknown sensor name or a deviation that is not a finite number > 0.
    """
    out = dict(SENSOR_DEFAULTS)
    if sensors is None:
        return out
    if not isinstance(sensors, Mapping):
        raise ValueError(f"sensors must be a mapping sensor -> standard deviation, got {sensors!r}")
    for key, value in sensors.items():
        if key not in SENSOR_DEFAULTS:
            raise ValueError(f"sensors: unknown sensor {key!r} (known: {list(SENSOR_DEFAULTS)})")
        if not is_positive_number(value):
            raise ValueError(
                f"sensors.{key} must be a finite standard deviation > 0"
                f" [{SENSOR_UNITS[key]}], got {value!r}"
            )
        out[key] = float(value)
    return out


OFFSET_FIELDS = {
    "lengths": "m",
    "swivels": "rad",
    "inclinometer": "rad",
    "load_cell_gains": "-",
}
"""Sensor calibration of a robot (``sensor_offsets:``): ``model value = raw reading + offset``
for ``lengths`` ``(m,)`` [m], ``swivels`` ``(m,)`` [rad] (0 for cables without a pulley) and
``inclinometer`` ``(2,)`` [rad] (roll, pitch); ``tension = (1 + gain) x raw load-cell reading``
for ``load_cell_gains`` ``(m,)``."""


def check_sensor_offsets(offsets, num_cables: int, pulley_cables=None) -> dict[str, tuple]:
    """A robot's ``sensor_offsets:`` (see :data:`OFFSET_FIELDS`), validated; missing keys zero.

    Args:
        offsets: the mapping, or ``None``; num_cables: ``m``; pulley_cables: the 0-based
            cables with a swivel pulley (a swivel offset elsewhere is refused).

    Raises:
        ValueError: an unknown key, a wrong count, a non-finite value, or a swivel offset of a
            cable without a pulley, naming them.
    """
    sizes = {
        "lengths": num_cables,
        "swivels": num_cables,
        "inclinometer": 2,
        "load_cell_gains": num_cables,
    }
    out = {k: (0.0,) * n for k, n in sizes.items()}
    if offsets is None:
        return out
    if not isinstance(offsets, Mapping):
        raise ValueError(f"sensor_offsets must be a mapping, got {offsets!r}")
    for key, value in offsets.items():
        if key not in sizes:
            raise ValueError(f"sensor_offsets: unknown key {key!r} (known: {list(OFFSET_FIELDS)})")
        try:
            values = tuple(float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(
                f"sensor_offsets.{key} must be {sizes[key]} numbers, got {value!r}"
            ) from None
        if len(values) != sizes[key] or not all(math.isfinite(v) for v in values):
            raise ValueError(
                f"sensor_offsets.{key} must be {sizes[key]} finite numbers"
                f" [{OFFSET_FIELDS[key]}], got {list(value)}"
            )
        out[key] = values
    pulleys = set(pulley_cables or ())
    stray = [c + 1 for c, v in enumerate(out["swivels"]) if v != 0.0 and c not in pulleys]
    if stray:
        raise ValueError(
            f"sensor_offsets.swivels: cable(s) {stray} have no swivel pulley, their offset must"
            " be 0"
        )
    return out
