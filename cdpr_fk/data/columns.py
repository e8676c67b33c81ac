"""The columns of a hardware recording (paper §7): their names, and which groups a header holds.

A recording is a table (CSV or parquet), one row per sample, with columns

* ``l_1..l_m`` [m], required: unstrained cable lengths from the encoders (eq. 3 / 23 input);
* ``f_x, f_y, f_z, tau_x, tau_y, tau_z`` [N, N·m], optional: external wrench, base frame, about
  ``P``; absent means gravity alone;
* optional ground truth: the pose ``x, y, z, phi, theta, psi`` [m, rad] (cdpr_fk's convention
  ``R = Rz(psi) Ry(theta) Rx(phi)``) or ``x, y, z, a, b, c`` [m, rad] (``R = Rx(a) Ry(b) Rz(c)``,
  converted to ours with :func:`~cdpr_fk.model.convert_angles`), or laser-tracker markers
  ``marker_<k>_x, marker_<k>_y, marker_<k>_z`` (k = 1..K, K >= 3, base frame [m]) whose
  platform-frame positions are the robot's ``markers`` (config key ``markers:``); the pose then
  comes from a least-squares rigid registration (Kabsch / SVD) with its fit residual. When both
  are given the pose columns win (the marker fit residual is still reported);
* optional reference pose, another estimate of the pose (e.g. the robot makers' own), not ground
  truth: the pose columns with the suffix ``_ref`` (``x_ref, y_ref, z_ref`` and ``a_ref, b_ref,
  c_ref`` or ``phi_ref, theta_ref, psi_ref``), read into ``PathData.reference_poses`` in our
  convention;
* optional sensors (``PathData.sensors``, :mod:`cdpr_fk.model.sensors`): ``swivel_i`` [rad]
  the swivel encoder of pulley cable ``i`` (one column for every pulley cable of the robot,
  none for a fixed-exit cable), ``incl_roll, incl_pitch`` [rad] the inclinometer (both or
  none), ``incl_yaw`` [rad] the yaw (heading) sensor, ``t_1..t_m`` [N] the load cells (which
  also fill ``PathData.tensions``);
* optional ``time`` [s] and ``sample`` (integer index of the row in a longer recording).

Any other column is reported once in the log (a warning listing them) and not used.

:func:`_layout` reads a header into its column groups (:class:`_Layout`); a missing, incomplete or
mis-numbered group is a :class:`DatasetError` naming the file and the columns.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..model import SENSORS, CableRobot
from ..model.sensors import check_sensor_names

__all__ = [
    "DatasetError",
    "INCLINOMETER_COLUMNS",
    "POSE_COLUMNS",
    "WRENCH_COLUMNS",
    "XYZ_POSE_COLUMNS",
    "YAW_COLUMN",
]

# warnings on a recording's columns go to the reader's logger, beside load_recording's own
log = logging.getLogger(__package__ + ".hardware")

POSE_COLUMNS = ("x", "y", "z", "phi", "theta", "psi")
XYZ_POSE_COLUMNS = ("x", "y", "z", "a", "b", "c")
WRENCH_COLUMNS = ("f_x", "f_y", "f_z", "tau_x", "tau_y", "tau_z")
INCLINOMETER_COLUMNS = ("incl_roll", "incl_pitch")
YAW_COLUMN = "incl_yaw"
_ANGLES = {"zyx": POSE_COLUMNS[3:], "xyz": XYZ_POSE_COLUMNS[3:]}
_REF = "_ref"
_LENGTH = re.compile(r"^l_(\d+)$")
_TENSION = re.compile(r"^t_(\d+)$")
_MARKER = re.compile(r"^marker_(\d+)_([xyz])$")
_SWIVEL = re.compile(r"^swivel_(\d+)$")


class DatasetError(ValueError):
    """A recording that cannot be used as it is; the message names file, row and column."""


def _indexed(path: Path, names: list[str], pattern: re.Pattern, prefix: str, what: str):
    idx = sorted(int(mt.group(1)) for n in names if (mt := pattern.match(n)))
    if idx and idx != list(range(1, len(idx) + 1)):
        missing = [f"{prefix}{i}" for i in sorted(set(range(1, max(idx) + 1)) - set(idx))]
        raise DatasetError(
            f"{path}: missing column(s) {missing} ({what} columns are numbered "
            f"{prefix}1..{prefix}n without gaps)"
        )
    return idx


def _group(path: Path, names: list[str], group: tuple[str, ...], what: str) -> bool:
    present = [c for c in group if c in names]
    if present and len(present) != len(group):
        missing = [c for c in group if c not in names]
        raise DatasetError(
            f"{path}: {what} columns are incomplete: have {present}, missing column(s) {missing}"
        )
    return bool(present)


@dataclass
class _Layout:
    """Which column groups a recording has and which of them are read."""

    tension_idx: list[int]
    has_wrench: bool
    pose: tuple[tuple[str, ...], str] | None  # (the 6 columns, their angle convention)
    reference: tuple[tuple[str, ...], str] | None
    markers: dict[int, set[str]]
    sensors: dict[str, list[str]]  # the sensors read, with their columns, in SENSORS order
    unknown: list[str]


def _pose_group(p: Path, names: list[str], suffix: str, convention: str | None):
    """The pose columns (with ``suffix``) and their angle convention, or ``None``."""
    what = "reference pose" if suffix else "pose"
    named = {
        c: [a + suffix for a in angles if a + suffix in names] for c, angles in _ANGLES.items()
    }
    if named["zyx"] and named["xyz"]:
        raise DatasetError(
            f"{p}: {what} angle columns of both conventions: {named['zyx']} (R = Rz Ry Rx) and "
            f"{named['xyz']} (R = Rx Ry Rz); keep one set"
        )
    by_name = "xyz" if named["xyz"] else "zyx"
    cols = tuple(c + suffix for c in POSE_COLUMNS[:3] + _ANGLES[by_name])
    if not _group(p, names, cols, what):
        return None
    if by_name == "xyz" and convention == "zyx":
        raise DatasetError(
            f"{p}: columns {list(cols[3:])} are angles of R = Rx(a) Ry(b) Rz(c) but "
            "pose_convention='zyx'; leave pose_convention null to read them by their names"
        )
    return cols, convention or by_name


def _swivel_columns(p: Path, names: list[str], robot: CableRobot) -> list[str] | None:
    """The swivel columns the robot needs (its pulley cables), ``None`` without pulleys; a
    DatasetError for a column of no cable or of a fixed-exit cable."""
    found = [n for n in names if _SWIVEL.match(n)]
    m = robot.num_cables
    beyond = [n for n in found if not 1 <= int(_SWIVEL.match(n).group(1)) <= m]
    if beyond:
        raise DatasetError(f"{p}: column(s) {beyond} name no cable (the robot has m = {m})")
    if robot.pulleys is None:
        if found:
            log.warning(
                "%s: %s has no swivel pulleys: ignoring column(s) %s",
                p,
                robot.name or "the robot",
                found,
            )
        return None
    need = [f"swivel_{i + 1}" for i in robot.pulleys.index.tolist()]
    fixed = [n for n in found if n not in need]
    if fixed:
        raise DatasetError(
            f"{p}: column(s) {fixed} are for cable(s) without a swivel pulley (fixed exit); "
            f"the robot's pulley cables have {need}"
        )
    return need


def _check_sensor_names(sensors) -> list[str] | None:
    """``sensors`` as a list of known, distinct sensor names (or ``None``)."""
    if sensors is None:
        return None
    if isinstance(sensors, (str, bytes)) or not isinstance(sensors, Sequence):
        raise DatasetError(f"sensors must be null or a list of sensor names, got {sensors!r}")
    try:
        return check_sensor_names(sensors, prefix="sensors: ")
    except ValueError as exc:
        raise DatasetError(str(exc)) from None


def _sensor_layout(p: Path, names: list[str], robot: CableRobot, sensors) -> dict[str, list]:
    """The sensors read (``sensors``: ``None`` for every one present) and their columns."""
    m = robot.num_cables
    need = {
        "swivels": _swivel_columns(p, names, robot),
        "inclinometer": list(INCLINOMETER_COLUMNS),
        "yaw": [YAW_COLUMN],
        "load_cells": [f"t_{i}" for i in range(1, m + 1)],
    }
    _group(p, names, INCLINOMETER_COLUMNS, "inclinometer")
    chosen = _check_sensor_names(sensors)
    if chosen is None:
        chosen = [s for s, cols in need.items() if cols and any(c in names for c in cols)]
    elif "swivels" in chosen and need["swivels"] is None:
        raise DatasetError(
            f"{p}: sensor 'swivels' is asked for but {robot.name or 'the robot'} has no swivel "
            "pulleys (pulleys: null)"
        )
    for s in chosen:
        missing = [c for c in need[s] if c not in names]
        if missing:
            raise DatasetError(
                f"{p}: sensor {s!r} needs column(s) {need[s]}: missing column(s) {missing}"
            )
    return {s: need[s] for s in SENSORS if s in chosen}


def _layout(p: Path, names: list[str], robot: CableRobot, sensors, convention) -> _Layout:
    """Which column groups a recording has (:class:`_Layout`); a DatasetError for a missing,
    incomplete or mis-sized group; a warning listing the unknown columns."""
    m = robot.num_cables
    lengths_idx = _indexed(p, names, _LENGTH, "l_", "cable length")
    if not lengths_idx:
        raise DatasetError(
            f"{p}: missing column(s) {[f'l_{i}' for i in range(1, m + 1)]} (cable lengths [m])"
        )
    if len(lengths_idx) != m:
        more = "more" if len(lengths_idx) > m else "fewer"
        raise DatasetError(
            f"{p}: {len(lengths_idx)} length columns l_1..l_{len(lengths_idx)}: {more} cables than"
            f" the robot ({robot.name or 'robot'} has m = {m})"
        )
    tension_idx = _indexed(p, names, _TENSION, "t_", "tension")
    if tension_idx and len(tension_idx) != m:
        raise DatasetError(
            f"{p}: {len(tension_idx)} tension columns t_1..t_{len(tension_idx)} but the robot has "
            f"m = {m} cables"
        )
    has_wrench = _group(p, names, WRENCH_COLUMNS, "wrench")
    pose = _pose_group(p, names, "", convention)
    reference = _pose_group(p, names, _REF, convention)
    markers: dict[int, set[str]] = {}
    for n in names:
        if mt := _MARKER.match(n):
            markers.setdefault(int(mt.group(1)), set()).add(mt.group(2))
    for k, axes in sorted(markers.items()):
        if axes != {"x", "y", "z"}:
            missing = [f"marker_{k}_{a}" for a in "xyz" if a not in axes]
            raise DatasetError(f"{p}: marker {k} is incomplete, missing column(s) {missing}")
    sensor_columns = _sensor_layout(p, names, robot, sensors)
    known = {*POSE_COLUMNS, *XYZ_POSE_COLUMNS, *WRENCH_COLUMNS, *INCLINOMETER_COLUMNS}
    known |= {c + _REF for c in (*POSE_COLUMNS, *XYZ_POSE_COLUMNS)} | {YAW_COLUMN, "time", "sample"}
    patterns = (_LENGTH, _TENSION, _MARKER, _SWIVEL)
    unknown = [n for n in names if n not in known and not any(r.match(n) for r in patterns)]
    if unknown:
        log.warning("%s: ignoring unknown column(s) %s", p, unknown)
    return _Layout(tension_idx, has_wrench, pose, reference, markers, sensor_columns, unknown)
