"""Hardware recordings (paper §7): loader, validation and laser-tracker marker registration.

A recording is a table (CSV or parquet), one row per sample, with columns

* ``l_1..l_m`` [m], required: unstrained cable lengths from the encoders (eq. 3 / 23 input);
* ``f_x, f_y, f_z, tau_x, tau_y, tau_z`` [N, N·m], optional: external wrench, base frame, about
  ``P``; absent means gravity alone;
* optional ground truth: the pose ``x, y, z, phi, theta, psi`` [m, rad], or laser-tracker markers
  ``marker_<k>_x, marker_<k>_y, marker_<k>_z`` (k = 1..K, K >= 3, base frame [m]) whose
  platform-frame positions are the robot's ``markers`` (config key ``markers:``); the pose then
  comes from a least-squares rigid registration (Kabsch / SVD) with its fit residual. When both
  are given the pose columns win (the marker fit residual is still reported);
* optional ``t_1..t_m`` [N] measured tensions (load cells), optional ``time`` [s].

Every problem raises :class:`DatasetError` naming the file, the data row (1-based, the first row
after the header is row 1) and the column.
"""

from __future__ import annotations

import csv
import gzip
import logging
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ..model import CableRobot, euler_from_rotation
from .dataset import PathData

__all__ = [
    "DatasetError",
    "load_recording",
    "register_markers",
    "POSE_COLUMNS",
    "WRENCH_COLUMNS",
]

log = logging.getLogger(__name__)

POSE_COLUMNS = ("x", "y", "z", "phi", "theta", "psi")
WRENCH_COLUMNS = ("f_x", "f_y", "f_z", "tau_x", "tau_y", "tau_z")
_UNIT_RATIO = 4.0  # a median length above this many frame sizes is in another unit than metres
_TYPICAL_RATIO = 0.7  # median cable length / frame size of a suspended robot, in metres
_UNITS = (("decimetres", 10), ("centimetres", 100), ("millimetres", 1000))
_LENGTH = re.compile(r"^l_(\d+)$")
_TENSION = re.compile(r"^t_(\d+)$")
_MARKER = re.compile(r"^marker_(\d+)_([xyz])$")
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


def _layout(p: Path, names: list[str], robot: CableRobot):
    """Which column groups a recording has: ``(tension_idx, has_wrench, has_pose, markers,
    unknown)``; a DatasetError for a missing, incomplete or mis-sized group."""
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
    has_pose = _group(p, names, POSE_COLUMNS, "pose")
    markers: dict[int, set[str]] = {}
    for n in names:
        if mt := _MARKER.match(n):
            markers.setdefault(int(mt.group(1)), set()).add(mt.group(2))
    for k, axes in sorted(markers.items()):
        if axes != {"x", "y", "z"}:
            missing = [f"marker_{k}_{a}" for a in "xyz" if a not in axes]
            raise DatasetError(f"{p}: marker {k} is incomplete, missing column(s) {missing}")
    known = set(POSE_COLUMNS) | set(WRENCH_COLUMNS) | {"time"}
    unknown = [
        n
        for n in names
        if n not in known and not (_LENGTH.match(n) or _TENSION.match(n) or _MARKER.match(n))
    ]
    if unknown:
        log.warning("%s: ignoring unknown column(s) %s", p, unknown)

    return tension_idx, has_wrench, has_pose, markers, unknown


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


def load_recording(path, robot: CableRobot, init_pose=None) -> PathData:
    """Read and validate a hardware recording (paper §7) for ``robot``.

    Args:
        path: a ``.csv`` or ``.parquet`` file (columns in the module docstring).
        robot: the robot the recording was made on (its cable count, its ``markers``).
        init_pose: optional ``(6,)`` first initial guess [m, rad] for the solvers.

    Returns:
        :class:`~cdpr_fk.data.PathData` (``source = "hardware:<file name>"``; ``init_pose``
        the argument, else the first ground-truth pose; ``init_tensions`` the first measured
        tensions; ``time``, ``marker_residual``, ``pose_source``, ``path`` filled when known).

    Raises:
        DatasetError: missing file, empty file, missing or duplicate columns, more or fewer
            cables than the robot, non-numeric / NaN / infinite cells, non-positive lengths,
            lengths in another unit (a median above 4 frame sizes: the message names dm, cm or
            mm), text that is not UTF-8 / UTF-16, markers without the robot's
            ``markers`` or with another count, degenerate marker sets.
    """
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"{p}: no such file")
    names, columns = _read_table(p)
    n_rows = len(next(iter(columns.values()))) if columns else 0
    if n_rows == 0:
        raise DatasetError(f"{p}: the file is empty (a header but no data rows)")
    m = robot.num_cables

    tension_idx, has_wrench, has_pose, markers, unknown = _layout(p, names, robot)
    num = {n: _numeric(p, n, columns[n]) for n in names if n not in unknown}

    def tensor(cols) -> torch.Tensor:
        return robot.as_tensor(np.stack([num[c] for c in cols], axis=-1))

    frame = float((robot.exit_points.amax(0) - robot.exit_points.amin(0)).max().clamp_min(1.0))
    lengths = _checked_lengths(p, tensor([f"l_{i}" for i in range(1, m + 1)]), frame)
    poses = tensor(POSE_COLUMNS) if has_pose else None
    marker_residual = None
    if markers:
        marker_poses, marker_residual = _marker_poses(p, robot, markers, tensor, n_rows)
        if poses is None:
            poses = marker_poses
        else:
            log.info("%s: both pose and marker columns; the pose columns are used", p)
    pose_source = "pose" if has_pose else ("markers" if markers else None)

    tensions = tensor([f"t_{i}" for i in range(1, m + 1)]) if tension_idx else None
    if init_pose is not None:
        guess = robot.as_tensor(init_pose, "init_pose")
        if guess.shape != (6,) or not torch.isfinite(guess).all():
            raise DatasetError(f"init_pose must be 6 finite numbers [m, rad], got {guess.tolist()}")
    else:
        guess = None if poses is None else poses[0]
    return PathData(
        source=f"hardware:{p.name}",
        lengths=lengths,
        wrenches=tensor(WRENCH_COLUMNS) if has_wrench else None,
        poses=poses,
        tensions=tensions,
        time=robot.as_tensor(num["time"]) if "time" in num else None,
        marker_residual=marker_residual,
        pose_source=pose_source,
        path=str(p),
        init_pose=guess,
        init_tensions=None if tensions is None else tensions[0],
    )
