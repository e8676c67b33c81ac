"""Input checks of the model and the solvers, once: numbers that keep their meaning, tensors of
the right shape with finite entries, a robot's ``sensors:`` deviations and ``sensor_offsets:``.

Every check raises a ``ValueError`` that names the culprit (the argument, the entry, the key) —
never a silent conversion: strings, booleans, complex or low-precision numbers are refused, a
non-finite entry is reported with its index, an offset beyond its physical range is refused
(a swivel offset above 30 degrees, physically possible, is logged as a warning).
:class:`~cdpr_fk.model.robot.CableRobot`, the sensor blocks, the LM's, the path loop's and the
network's input checks all call these.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping

import torch

__all__ = [
    "MAX_INCLINOMETER_OFFSET",
    "MAX_LOAD_CELL_GAIN",
    "MAX_SWIVEL_OFFSET",
    "OFFSET_FIELDS",
    "SENSOR_DEFAULTS",
    "SENSOR_UNITS",
    "SUSPICIOUS_SWIVEL_OFFSET",
    "as_tensor",
    "check_finite",
    "check_inertia",
    "check_numbers",
    "check_sensor_offsets",
    "check_sensor_std",
    "checked_tensor",
    "is_positive_number",
]

log = logging.getLogger(__name__)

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


def check_inertia(inertia, dtype, device) -> torch.Tensor | None:
    """A platform's inertia tensor about its centre of mass, in platform axes, checked.

    Args:
        inertia: ``None`` (no inertia given), 3 principal moments ``(Ixx, Iyy, Izz)`` (a
            diagonal tensor) or a symmetric ``(3, 3)`` matrix [kg m^2].

    Returns:
        ``(3, 3)`` of ``dtype`` on ``device``, or ``None``.

    Raises:
        ValueError: naming ``inertia`` and the value: not 3 or 3 x 3 finite numbers, not
            symmetric (to 1e-9 of its largest entry), not positive definite, or principal
            moments that break the triangle inequality ``I1 + I2 >= I3`` (no rigid body has
            them: often a moment about another point, or a typo).
    """
    if inertia is None:
        return None
    check_numbers(inertia, "inertia")
    i = as_tensor(inertia, "inertia", dtype, device)
    if i.shape == (3,):
        i = torch.diag(i)
    if i.shape != (3, 3):
        raise ValueError(
            f"inertia must be 3 principal moments or a 3 x 3 matrix [kg m^2], got shape"
            f" {tuple(i.shape)}"
        )
    check_finite(i, "inertia")
    scale = float(i.abs().max())
    if float((i - i.T).abs().max()) > 1e-9 * scale:
        raise ValueError(f"inertia must be symmetric, got {i.tolist()}")
    moments = torch.linalg.eigvalsh(i)
    if float(moments[0]) <= 0.0:
        raise ValueError(
            f"inertia must be positive definite [kg m^2], got principal moments {moments.tolist()}"
        )
    if float(moments[0] + moments[1]) < float(moments[2]) * (1.0 - 1e-9):
        raise ValueError(
            f"inertia: principal moments {moments.tolist()} [kg m^2] break the triangle"
            " inequality I1 + I2 >= I3 of a rigid body (a moment about another point than the"
            " centre of mass?)"
        )
    return i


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
for ``load_cell_gains`` ``(m,)`` [dimensionless]. The yaw sensor has no offset (its zero is the
heading at home)."""

MAX_SWIVEL_OFFSET = math.pi
"""Largest swivel offset [rad]: half a turn. An offset beyond it is the same correction as its
equivalent in ``[-pi, pi]`` (the swivel residuals are wrapped), so a larger one is a typing or
unit error (1 degree typed as radians reads 57 degrees, 180 degrees reads 3.2 turns)."""

SUSPICIOUS_SWIVEL_OFFSET = math.pi / 6
"""Swivel offsets [rad] above 30 degrees are accepted with a warning. The additive offset is exact
for a rotation about the swivel axis, so any zero is physically possible; but the pulley's
reference directions ``i, j`` should put the encoder's zero within a few degrees of the model's
(a calibrated zero error: IRMA4U's are below 0.6 degrees), and an offset of 0.52 or more typed
in radians is 30 degrees or more: most likely degrees typed as radians (0.5 degrees typed as 0.5
reads 29 degrees), or ``i, j`` that do not match the encoder."""

MAX_LOAD_CELL_GAIN = 0.5
"""Largest magnitude of a load-cell gain correction (dimensionless; tension = (1 + gain) x
reading): a load cell calibrated to within a few percent needs gains of order 0.01; a gain of
half the reading or more is no calibration of it (a gain typed in percent, 2 for +2 %, would
triple the tensions) and one of -1 or less would make a tension zero or negative."""

MAX_INCLINOMETER_OFFSET = math.pi / 6
"""Largest inclinometer offset [rad], 30 degrees: the offset models a mounting tilt of the sensor
on the platform by adding to roll and pitch, which is a small-angle approximation of the mounting
rotation (its error grows as the product of the two tilts: about 0.2 degrees, the sensor's own
deviation, at 5 degrees each). A mounting tilted by more than 30 degrees is beyond both that
model and any levelled mounting: such an offset is a unit error (0.5 degrees typed as radians
reads 29 degrees; 1 degree reads 57) or a sensor that must be remounted."""

_warned: set = set()  # (key, values) of the suspicious offsets already logged


def _offset_values(key: str, value, size: int) -> tuple[float, ...]:
    """``sensor_offsets.<key>`` as ``size`` finite floats; ``ValueError`` naming the key and the
    value for a string, a boolean (``True`` would read as 1 m), a wrong count or a non-finite
    entry."""
    unit = OFFSET_FIELDS[key]
    if isinstance(value, (str, bytes)):
        raise ValueError(
            f"sensor_offsets.{key} must be a list of {size} numbers [{unit}], got the string"
            f" {value!r}"
        )
    if isinstance(value, Mapping):  # a list() of it would be its keys
        raise ValueError(
            f"sensor_offsets.{key} must be a list of {size} numbers [{unit}], got a mapping"
            f" {dict(value)!r}"
        )
    try:
        entries = list(value)
    except TypeError:
        raise ValueError(
            f"sensor_offsets.{key} must be a list of {size} numbers [{unit}], got {value!r}"
        ) from None
    values = []
    for i, v in enumerate(entries, start=1):
        kind = getattr(getattr(v, "dtype", None), "kind", None)
        boolean = kind == "b" or getattr(v, "dtype", None) is torch.bool
        if isinstance(v, (str, bytes, bool)) or boolean or kind in ("U", "S", "O"):
            raise ValueError(
                f"sensor_offsets.{key}: entry {i} is {v!r}, not a number [{unit}]"
                f" (sensor_offsets.{key} = {_shown(entries)})"
            )
        try:
            values.append(float(v))
        except (TypeError, ValueError):
            raise ValueError(
                f"sensor_offsets.{key}: entry {i} is {v!r}, not a number [{unit}]"
            ) from None
    if len(values) != size or not all(math.isfinite(v) for v in values):
        raise ValueError(
            f"sensor_offsets.{key} must be {size} finite numbers [{unit}], got {_shown(entries)}"
        )
    return tuple(values)


def _shown(entries) -> list:
    """The entries as plain Python values for a message."""
    return [v.item() if hasattr(v, "item") else v for v in entries]


def _check_offset_ranges(out: dict[str, tuple]) -> None:
    """Refuse a load-cell gain of magnitude :data:`MAX_LOAD_CELL_GAIN` or more and angle offsets
    beyond their range
    (:data:`MAX_SWIVEL_OFFSET`, :data:`MAX_INCLINOMETER_OFFSET`); warn once for a swivel offset
    above :data:`SUSPICIOUS_SWIVEL_OFFSET`."""
    gains = enumerate(out["load_cell_gains"], start=1)
    bad = [(c, g) for c, g in gains if abs(g) >= MAX_LOAD_CELL_GAIN]
    if bad:
        c, g = bad[0]
        effect = "zero or negative" if g <= -1.0 else f"{1 + g:g} x the reading"
        raise ValueError(
            f"sensor_offsets.load_cell_gains: cable {c} has gain {g!r}, |gain| >="
            f" {MAX_LOAD_CELL_GAIN:g}: the tension (1 + gain) x reading would be {effect} (a gain"
            f" is a small scale correction, dimensionless: 0.02 is +2 %, not 2)"
        )
    names = ("roll", "pitch")
    for i, v in enumerate(out["inclinometer"]):
        if abs(v) > MAX_INCLINOMETER_OFFSET:
            raise ValueError(
                f"sensor_offsets.inclinometer: the {names[i]} offset {v!r} rad"
                f" ({math.degrees(v):.4g} deg) is beyond 30 deg (pi/6), a mounting tilt the"
                " additive offset cannot model: the offsets are in radians (degrees x pi/180)"
            )
    for c, v in enumerate(out["swivels"], start=1):
        if abs(v) > MAX_SWIVEL_OFFSET:
            raise ValueError(
                f"sensor_offsets.swivels: cable {c} has offset {v!r} rad, beyond half a turn"
                f" (|offset| <= pi): the offsets are in radians (degrees x pi/180)"
            )
    big = [
        (c, v) for c, v in enumerate(out["swivels"], start=1) if abs(v) > SUSPICIOUS_SWIVEL_OFFSET
    ]
    if big and ("swivels", out["swivels"]) not in _warned:
        _warned.add(("swivels", out["swivels"]))
        log.warning(
            "sensor_offsets.swivels: cable(s) %s have offsets %s rad (%s deg), above 30 deg: the"
            " offsets are in radians (degrees x pi/180); a real encoder zero this far off is"
            " better set by the pulley's reference directions i, j",
            [c for c, _ in big],
            [v for _, v in big],
            [round(math.degrees(v), 2) for _, v in big],
        )


def check_sensor_offsets(offsets, num_cables: int, pulley_cables=None) -> dict[str, tuple]:
    """A robot's ``sensor_offsets:`` (see :data:`OFFSET_FIELDS`), validated; missing keys zero.

    Args:
        offsets: the mapping, or ``None``; num_cables: ``m``; pulley_cables: the 0-based
            cables with a swivel pulley (a swivel offset elsewhere is refused).

    Returns:
        ``{key: tuple of floats}`` for every key of :data:`OFFSET_FIELDS` (``lengths``,
        ``swivels``, ``load_cell_gains`` ``(m,)``, ``inclinometer`` ``(2,)``).

    Raises:
        ValueError: naming ``sensor_offsets.<key>`` and the value: an unknown key, a string
            (``"1234"`` is not four offsets) or a boolean entry, a wrong count, a non-finite
            value, a swivel offset of a cable without a pulley, a load-cell gain of magnitude
            0.5 or more (:data:`MAX_LOAD_CELL_GAIN`), a swivel offset beyond half a turn
            (:data:`MAX_SWIVEL_OFFSET`) or an inclinometer offset beyond 30 degrees
            (:data:`MAX_INCLINOMETER_OFFSET`). A swivel offset above 30 degrees
            (:data:`SUSPICIOUS_SWIVEL_OFFSET`) is logged as a warning, once.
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
        out[key] = _offset_values(key, value, sizes[key])
    pulleys = set(pulley_cables or ())
    stray = [c + 1 for c, v in enumerate(out["swivels"]) if v != 0.0 and c not in pulleys]
    if stray:
        raise ValueError(
            f"sensor_offsets.swivels: cable(s) {stray} have no swivel pulley, their offset must"
            " be 0"
        )
    _check_offset_ranges(out)
    return out
