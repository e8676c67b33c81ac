"""Hardware recordings (paper §7): loader, validation and laser-tracker marker registration.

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

Every problem raises :class:`DatasetError` naming the file, the data row (1-based, the first row
after the header is row 1) and the column.
"""

from __future__ import annotations

import csv
import gzip
import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ..model import POSE_CONVENTIONS, SENSORS, CableRobot, convert_angles, euler_from_rotation
from ..model.sensors import check_sensor_names, corrected_readings
from .dataset import PathData

__all__ = [
    "DatasetError",
    "load_recording",
    "register_markers",
    "INCLINOMETER_COLUMNS",
    "POSE_COLUMNS",
    "WRENCH_COLUMNS",
    "XYZ_POSE_COLUMNS",
    "YAW_COLUMN",
]

log = logging.getLogger(__name__)

POSE_COLUMNS = ("x", "y", "z", "phi", "theta", "psi")
XYZ_POSE_COLUMNS = ("x", "y", "z", "a", "b", "c")
WRENCH_COLUMNS = ("f_x", "f_y", "f_z", "tau_x", "tau_y", "tau_z")
INCLINOMETER_COLUMNS = ("incl_roll", "incl_pitch")
YAW_COLUMN = "incl_yaw"
_ANGLES = {"zyx": POSE_COLUMNS[3:], "xyz": XYZ_POSE_COLUMNS[3:]}
_REF = "_ref"
_UNIT_RATIO = 4.0  # a median length above this many frame sizes is in another unit than metres
_TYPICAL_RATIO = 0.7  # median cable length / frame size of a suspended robot, in metres
_UNITS = (("decimetres", 10), ("centimetres", 100), ("millimetres", 1000))
_LENGTH = re.compile(r"^l_(\d+)$")
_TENSION = re.compile(r"^t_(\d+)$")
_MARKER = re.compile(r"^marker_(\d+)_([xyz])$")
_SWIVEL = re.compile(r"^swivel_(\d+)$")
_ROW = "data row {row} (1-based, the first row after the header)"


class DatasetError(ValueError):
    """A recording that cannot be used as it is; the message names file, row and column."""


# ------------------------------------------------------------------------- registration
def register_markers(body_points, measured) -> tuple[torch.Tensor, torch.Tensor]:
    """Least-squares rigid registration of markers (Kabsch / SVD): the platform pose.

    Finds ``R, p`` minimising ``sum_k |p + R m_k - q_k|^2`` over the marker positions ``m_k``
    (platform frame) and their measurements ``q_k`` (base frame), with ``det R = +1``:
    ``H = sum_k (m_k - m_bar)(q_k - q_bar)^T = U S V^T``, ``R = V diag(1, 1, det(V U^T)) U^T``,
    ``p = q_bar - R m_bar``.

    Args:
        body_points: ``(K, 3)`` marker positions in the platform frame [m], K >= 3, not collinear.
        measured: ``(..., K, 3)`` measured marker positions in the base frame [m].

    Returns:
        ``(pose (..., 6) [m, rad], residual (...,) [m])``: the pose ``(x, y, z, phi, theta, psi)``
        of the platform frame and the RMS fit residual ``sqrt(mean_k |p + R m_k - q_k|^2)``.
    """
    q = torch.as_tensor(measured)
    m = torch.as_tensor(body_points, dtype=q.dtype, device=q.device)
    if m.ndim != 2 or m.shape[-1] != 3 or m.shape[0] < 3:
        raise ValueError(f"body_points must have shape (K, 3) with K >= 3, got {tuple(m.shape)}")
    if q.shape[-2:] != m.shape:
        raise ValueError(
            f"measured must have shape (..., {m.shape[0]}, 3) to match the {m.shape[0]} markers,"
            f" got {tuple(q.shape)}"
        )
    mc = m - m.mean(0)
    if torch.linalg.matrix_rank(mc) < 2:
        raise ValueError("body_points: the markers are collinear, the orientation is undefined")
    q_bar = q.mean(-2, keepdim=True)
    h = mc.transpose(-1, -2) @ (q - q_bar)  # (..., 3, 3)
    u, _, vh = torch.linalg.svd(h)
    v = vh.transpose(-1, -2)
    d = torch.linalg.det(v @ u.transpose(-1, -2))
    ones = torch.ones_like(d)
    rot = v @ torch.diag_embed(torch.stack([ones, ones, d], -1)) @ u.transpose(-1, -2)
    p = q_bar[..., 0, :] - (rot @ m.mean(0)[:, None])[..., 0]
    fitted = p[..., None, :] + m @ rot.transpose(-1, -2)
    residual = torch.sqrt(((fitted - q) ** 2).sum(-1).mean(-1))
    return torch.cat([p, euler_from_rotation(rot)], dim=-1), residual


# ------------------------------------------------------------------------- loading
def _read_table(path: Path) -> tuple[list[str], dict[str, pd.Series]]:
    """Column names (as in the file, duplicates kept) and the columns as pandas Series."""
    suffix = path.suffix.lower()
    if suffix in (".csv", ".gz"):
        text = _decode(path, path.read_bytes())
        lines = text.splitlines()
        sep = _separator(lines[0] if lines else "")
        if sep != ",":
            log.info("%s: columns separated by %r", path, sep)
        rows = list(csv.reader(lines, delimiter=sep))
        rows = [r for r in rows if any(cell.strip() for cell in r)]
        if not rows:
            raise DatasetError(f"{path}: the file is empty (no header, no data rows)")
        names = [c.strip() for c in rows[0]]
        data = rows[1:]
        for i, r in enumerate(data, start=1):
            if len(r) != len(names):
                raise DatasetError(
                    f"{path}: {_ROW.format(row=i)} has {len(r)} cells but the header has "
                    f"{len(names)} columns"
                )
        _check_duplicates(path, names)
        columns = {
            name: pd.Series([r[j].strip() for r in data], dtype=object)
            for j, name in enumerate(names)
        }
        return names, columns
    if suffix in (".parquet", ".pq"):
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(path)
        except Exception as exc:  # pyarrow raises many types for a bad file
            raise DatasetError(f"{path}: cannot read as parquet: {exc}") from None
        names = [str(c).strip() for c in table.column_names]
        _check_duplicates(path, names)
        columns = {
            name: pd.Series(table.column(j).to_pylist(), dtype=object)
            for j, name in enumerate(names)
        }
        return names, columns
    raise DatasetError(f"{path}: unsupported format {suffix!r} (use .csv or .parquet)")


def _decode(path: Path, raw: bytes) -> str:
    """The text of a CSV file: gzip-compressed or not, UTF-8 (with or without BOM) or UTF-16
    (with BOM); anything else is a DatasetError saying what was found."""
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise DatasetError(f"{path}: a damaged gzip file: {exc}") from None
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return raw.decode("utf-16")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        bad = raw[exc.start]
        raise DatasetError(
            f"{path}: not UTF-8 text (byte 0x{bad:02x} at offset {exc.start}; e.g. latin-1 or a"
            " spreadsheet's own format): save it as UTF-8 CSV"
        ) from None


def _separator(header: str) -> str:
    """The column separator of a header line: ',' unless it has none and ';' or a tab."""
    counts = {sep: header.count(sep) for sep in (",", ";", "\t")}
    return "," if counts[","] else max(counts, key=counts.get) if any(counts.values()) else ","


def _check_duplicates(path: Path, names: list[str]) -> None:
    seen: dict[str, int] = {}
    for j, name in enumerate(names, start=1):
        if name in seen:
            raise DatasetError(
                f"{path}: duplicate column {name!r} (columns {seen[name]} and {j} of the header)"
            )
        seen[name] = j


def _numeric(path: Path, name: str, series: pd.Series) -> np.ndarray:
    """A column as float64, or a DatasetError at its first non-numeric / NaN / inf cell."""
    values = pd.to_numeric(series, errors="coerce").astype(float).to_numpy(copy=True)
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raw = series.iloc[i]
        where = f"{path}: {_ROW.format(row=i + 1)}, column {name!r}"
        if raw is None or (isinstance(raw, str) and raw == ""):
            raise DatasetError(f"{where}: empty cell (NaN)")
        try:
            number = float(raw)
        except (TypeError, ValueError):
            raise DatasetError(f"{where}: non-numeric value {raw!r}") from None
        kind = "NaN" if math.isnan(number) else "infinite value"
        raise DatasetError(f"{where}: {kind} {raw!r}")
    return values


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


def _checked_lengths(p: Path, lengths: torch.Tensor, frame: float) -> torch.Tensor:
    """The ``(N, m)`` lengths, refused when not positive or in another unit than metres (a
    median far above the frame size ``frame`` [m]: the hint names dm, cm or mm)."""
    m = lengths.shape[-1]
    nonpos = (lengths <= 0).nonzero()
    if len(nonpos):
        i, j = nonpos[0].tolist()
        raise DatasetError(
            f"{p}: {_ROW.format(row=i + 1)}, column 'l_{j + 1}': non-positive length "
            f"{float(lengths[i, j])!r} m"
        )
    median = float(lengths.median())
    ratio = median / frame
    if ratio > _UNIT_RATIO:
        unit, factor = min(_UNITS, key=lambda u: abs(math.log10(ratio / u[1] / _TYPICAL_RATIO)))
        raise DatasetError(
            f"{p}: columns l_1..l_{m}: median length {median:g} looks like {unit} for a frame of"
            f" {frame:.3g} m; the lengths must be in metres (divide by {factor})"
        )

    return lengths


def _marker_poses(p: Path, robot: CableRobot, markers: dict, tensor, n_rows: int):
    """Poses and fit residuals from the marker columns (:func:`register_markers`)."""
    kk = sorted(markers)
    if len(kk) < 3 or kk != list(range(1, len(kk) + 1)):
        raise DatasetError(
            f"{p}: markers must be numbered marker_1..marker_K with K >= 3, got {kk}"
        )
    if robot.markers is None:
        raise DatasetError(
            f"{p}: columns marker_1_x..marker_{len(kk)}_z are given but the robot config has no"
            " 'markers:' (their platform-frame positions)"
        )
    if robot.markers.shape[0] != len(kk):
        raise DatasetError(
            f"{p}: {len(kk)} markers in the file but the robot config lists "
            f"{robot.markers.shape[0]}"
        )
    cols = [f"marker_{k}_{a}" for k in kk for a in "xyz"]
    measured = tensor(cols).reshape(n_rows, len(kk), 3)
    try:
        return register_markers(robot.markers, measured)
    except ValueError as exc:
        raise DatasetError(f"{p}: robot markers: {exc}") from None


def _pose_tensor(tensor, group) -> torch.Tensor | None:
    """The ``(N, 6)`` poses [m, rad] of a pose column group, in cdpr_fk's convention."""
    if group is None:
        return None
    cols, convention = group
    pose = tensor(cols)
    if convention == "zyx":
        return pose
    return torch.cat([pose[:, :3], convert_angles(pose[:, 3:], convention, "zyx")], -1)


def _poses(p: Path, robot: CableRobot, lay: _Layout, tensor, n_rows: int):
    """``(poses (N, 6) or None, marker fit residual (N,) or None, pose source)``: the pose
    columns, else the markers' registration."""
    poses = _pose_tensor(tensor, lay.pose)
    marker_residual = None
    if lay.markers:
        marker_poses, marker_residual = _marker_poses(p, robot, lay.markers, tensor, n_rows)
        if poses is None:
            poses = marker_poses
        else:
            log.info("%s: both pose and marker columns; the pose columns are used", p)
    pose_source = "pose" if lay.pose else ("markers" if lay.markers else None)
    return poses, marker_residual, pose_source


def _samples(p: Path, values: np.ndarray) -> torch.Tensor:
    """The ``sample`` column as int64; a DatasetError at its first non-integer cell."""
    bad = np.flatnonzero(values != np.round(values))
    if len(bad):
        i = int(bad[0])
        raise DatasetError(
            f"{p}: {_ROW.format(row=i + 1)}, column 'sample': non-integer index {float(values[i])!r}"
        )
    return torch.as_tensor(values.astype(np.int64))


def _check_arguments(robot: CableRobot, init_pose, pose_convention) -> torch.Tensor | None:
    """The checked ``init_pose`` (or ``None``); a DatasetError for a bad argument."""
    if pose_convention is not None and pose_convention not in POSE_CONVENTIONS:
        raise DatasetError(
            f"pose_convention must be null or one of {list(POSE_CONVENTIONS)}, got "
            f"{pose_convention!r}"
        )
    if init_pose is None:
        return None
    guess = robot.as_tensor(init_pose, "init_pose")
    if guess.shape != (6,) or not torch.isfinite(guess).all():
        raise DatasetError(f"init_pose must be 6 finite numbers [m, rad], got {guess.tolist()}")
    return guess


def _calibrated(p: Path, robot: CableRobot, lengths, lay, tensor, tensions):
    """Lengths, sensor readings and tensions corrected by the robot's ``sensor_offsets``."""
    readings = {s: tensor(cols) for s, cols in lay.sensors.items()} or None
    raw = lengths
    lengths, readings = corrected_readings(robot, lengths, readings)
    if lengths is not raw:
        log.info("%s: the readings are corrected by the robot's sensor_offsets", p)
        if tensions is not None:
            tensions = tensions * (1.0 + robot.as_tensor(robot.sensor_offsets["load_cell_gains"]))
    return lengths, readings, tensions


def load_recording(
    path, robot: CableRobot, init_pose=None, sensors=None, pose_convention=None
) -> PathData:
    """Read and validate a hardware recording (paper §7) for ``robot``.

    Args:
        path: a ``.csv`` or ``.parquet`` file (columns in the module docstring).
        robot: the robot the recording was made on (its cable count, its ``markers``, its
            swivel pulleys).
        init_pose: optional ``(6,)`` first initial guess [m, rad] for the solvers.
        sensors: which sensor readings enter ``PathData.sensors``: ``None`` every sensor whose
            columns are in the file and that the robot can use (swivels only on a robot with
            pulleys; swivel columns for a robot without pulleys are ignored with a warning),
            or a list of names of :data:`~cdpr_fk.model.SENSORS` (``"swivels"``,
            ``"inclinometer"``, ``"yaw"``, ``"load_cells"``). Columns of a sensor not read are
            not parsed; ``t_1..t_m`` always fill ``tensions``.
        pose_convention: the angle convention of the pose and reference-pose columns:
            ``None`` by their names (``phi, theta, psi``: ``"zyx"``, ``a, b, c``: ``"xyz"``);
            ``"xyz"`` reads columns named ``phi, theta, psi`` as ``R = Rx Ry Rz`` angles (a
            file that names them so); ``"zyx"`` with ``a, b, c`` columns is refused. The
            poses are converted to cdpr_fk's ``"zyx"``.

    Returns:
        :class:`~cdpr_fk.data.PathData` (``source = "hardware:<file name>"``; ``init_pose``
        the argument, else the first ground-truth pose (never the reference pose);
        ``init_tensions`` the first measured tensions; ``time``, ``marker_residual``,
        ``pose_source``, ``path``, ``sensors`` (``None`` when none is read),
        ``reference_poses``, ``samples`` filled when known).

    Raises:
        DatasetError: missing file, empty file, missing or duplicate columns, more or fewer
            cables than the robot, non-numeric / NaN / infinite cells, non-positive lengths,
            lengths in another unit (a median above 4 frame sizes: the message names dm, cm or
            mm), text that is not UTF-8 / UTF-16, markers without the robot's
            ``markers`` or with another count, degenerate marker sets, pose columns of both
            conventions, an incomplete inclinometer pair, a swivel column of a fixed-exit cable
            or of no cable, a sensor asked for whose columns are missing, a non-integer
            ``sample``, a bad ``sensors`` / ``pose_convention`` / ``init_pose`` argument.
    """
    p = Path(path)
    guess = _check_arguments(robot, init_pose, pose_convention)
    if not p.is_file():
        raise DatasetError(f"{p}: no such file")
    names, columns = _read_table(p)
    n_rows = len(next(iter(columns.values()))) if columns else 0
    if n_rows == 0:
        raise DatasetError(f"{p}: the file is empty (a header but no data rows)")
    m = robot.num_cables

    lay = _layout(p, names, robot, sensors, pose_convention)
    skipped = set(lay.unknown) | {n for n in names if _SWIVEL.match(n) or n.startswith("incl_")}
    used = (set(names) - skipped) | {c for cols in lay.sensors.values() for c in cols}
    num = {n: _numeric(p, n, columns[n]) for n in names if n in used}

    def tensor(cols) -> torch.Tensor:
        return robot.as_tensor(np.stack([num[c] for c in cols], axis=-1))

    frame = float((robot.exit_points.amax(0) - robot.exit_points.amin(0)).max().clamp_min(1.0))
    lengths = _checked_lengths(p, tensor([f"l_{i}" for i in range(1, m + 1)]), frame)
    poses, marker_residual, pose_source = _poses(p, robot, lay, tensor, n_rows)
    tensions = tensor([f"t_{i}" for i in range(1, m + 1)]) if lay.tension_idx else None
    if guess is None and poses is not None:
        guess = poses[0]
    lengths, readings, tensions = _calibrated(p, robot, lengths, lay, tensor, tensions)
    return PathData(
        source=f"hardware:{p.name}",
        lengths=lengths,
        wrenches=tensor(WRENCH_COLUMNS) if lay.has_wrench else None,
        poses=poses,
        tensions=tensions,
        time=robot.as_tensor(num["time"]) if "time" in num else None,
        marker_residual=marker_residual,
        pose_source=pose_source,
        path=str(p),
        init_pose=guess,
        init_tensions=None if tensions is None else tensions[0],
        sensors=readings,
        reference_poses=_pose_tensor(tensor, lay.reference),
        samples=_samples(p, num["sample"]) if "sample" in num else None,
    )
