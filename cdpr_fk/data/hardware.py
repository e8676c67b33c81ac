"""Hardware recordings (paper §7): a CSV or parquet file read and validated into a
:class:`~cdpr_fk.data.PathData`.

The columns a recording may have are those of :mod:`cdpr_fk.data.columns`; a pose from
laser-tracker markers is their registration (:func:`cdpr_fk.data.markers.register_markers`).
A file is read as CSV (gzip-compressed or not, UTF-8, or UTF-16 with a byte-order mark;
separated by ``,``, ``;`` or a tab) or parquet; every cell that is read must be a finite number.

Every problem raises :class:`~cdpr_fk.data.columns.DatasetError` naming the file, the data row
(1-based, the first row after the header is row 1) and the column, including readings in
another unit than the model's (lengths in mm, angles in degrees, load cells in kilograms-force)
as far as their physical ranges and the platform's weight can tell.
"""

from __future__ import annotations

import csv
import gzip
import logging
import math
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ..model import POSE_CONVENTIONS, CableRobot, convert_angles
from ..model.sensors import corrected_readings
from .columns import _SWIVEL, WRENCH_COLUMNS, DatasetError, _Layout, _layout
from .dataset import PathData
from .markers import register_markers

__all__ = ["DatasetError", "load_recording"]

log = logging.getLogger(__name__)

_UNIT_RATIO = 4.0  # a median length above this many frame sizes is in another unit than metres
_TYPICAL_RATIO = 0.7  # median cable length / frame size of a suspended robot, in metres
_UNITS = (("decimetres", 10), ("centimetres", 100), ("millimetres", 1000))
_ROW = "data row {row} (1-based, the first row after the header)"

# Physical ranges of the angle readings [rad] (the sensor models of cdpr_fk.model.sensors).
# A swivel angle atan2(j.d, i.d) and a heading are angles of one turn: an encoder reports them in
# [-pi, pi) or in [0, 2 pi), so |angle| <= 2 pi covers both. Roll atan2(g_y, g_z) lies in
# [-pi, pi], pitch atan2(-g_x, |g_yz|) in [-pi/2, pi/2]: the tilt formulas give nothing else (a
# roll column within [0, 2 pi] beyond pi is named as such: an inclinometer reporting one turn).
# A reading beyond its range is no measurement of that angle; a column whose median |value| is
# beyond it is in degrees (factor 180/pi = 57.3). _ANGLE_SLACK [rad] absorbs a CSV's rounding of
# pi itself (3.14159265359 > math.pi).
_ANGLE_RANGES = {
    "swivels": 2 * math.pi,
    "incl_roll": math.pi,
    "incl_pitch": math.pi / 2,
    "yaw": 2 * math.pi,
}
_ANGLE_WHAT = {
    "swivels": "a swivel angle (one turn, |angle| <= 2 pi)",
    "incl_roll": "a roll angle (|roll| <= pi)",
    "incl_pitch": "a pitch angle (|pitch| <= pi/2)",
    "yaw": "a heading (one turn, |yaw| <= 2 pi)",
}
_ANGLE_SLACK = 1e-6
_DEGREES = 180.0 / math.pi

# Load cells [N]. The cables hold the platform: sum_i t_i u_i = -f (f the external force, the
# weight m g without wrench columns), and |u_i| = 1, so sum_i t_i >= |f| at every equilibrium.
# A sum below _WEIGHT_RATIO |f| (median over the rows) needs every load cell to read less than
# half of what it carries, far beyond a load cell's error; readings in kilograms-force are 9.81
# times too small, caught as long as the cables' tensions sum to less than 9.81 x 0.5 = 4.9 |f|
# (cables on average steeper than 12 degrees above the horizontal; IRMA4U's sum to 1.6-3.9 m g).
_WEIGHT_RATIO = 0.5
_KGF = 9.81  # [N per kilogram-force]
# A cable cannot push: a reading below -max(_PUSH_SIGMAS x the robot's load-cell deviation
# (sensors.load_cells, 15 N by default), _PUSH_FRACTION x t_max) is beyond the sensor's error
# and its zero drift (the real IRMA4U's slack cables read down to -4.7 N). A reading above
# _ABSURD_TENSION x the winch limit t_max is beyond the breaking load of a cable sized for it
# (wire ropes are rated with a safety factor of 5 or so).
_PUSH_SIGMAS = 3.0
_PUSH_FRACTION = 0.05
_ABSURD_TENSION = 10.0
# These load-cell checks refuse the file when the load cells are one of the sensors read (they
# enter the objective); otherwise the readings only give the first guess and the report's
# "answer - load cells", and the same findings are a warning.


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


def _first_cell(mask: torch.Tensor) -> tuple[int, int] | None:
    """``(row, column)`` (0-based) of the first true cell of an ``(N, m)`` mask, else None."""
    where = mask.nonzero()
    return tuple(where[0].tolist()) if len(where) else None


def _checked_lengths(p: Path, lengths: torch.Tensor, frame: float) -> torch.Tensor:
    """The ``(N, m)`` lengths, refused when not positive or in another unit than metres (a
    median far above the frame size ``frame`` [m]: the hint names dm, cm or mm)."""
    m = lengths.shape[-1]
    if (cell := _first_cell(lengths <= 0)) is not None:
        i, j = cell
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


def _angle_columns(lay: _Layout) -> dict[str, list[str]]:
    """The angle columns read, by their key of :data:`_ANGLE_RANGES`."""
    out = {}
    if "swivels" in lay.sensors:
        out["swivels"] = lay.sensors["swivels"]
    for c in lay.sensors.get("inclinometer", ()):
        out[c] = [c]
    if "yaw" in lay.sensors:
        out["yaw"] = lay.sensors["yaw"]
    return out


def _check_angles(p: Path, lay: _Layout, num: dict[str, np.ndarray]) -> None:
    """Refuse angle columns in degrees and angle readings beyond their physical range
    (:data:`_ANGLE_RANGES`, the raw readings of the file)."""
    for key, cols in _angle_columns(lay).items():
        bound = _ANGLE_RANGES[key] + _ANGLE_SLACK
        medians = {c: float(np.median(np.abs(num[c]))) for c in cols}
        degrees = [c for c in cols if medians[c] > bound]
        if degrees:
            c = degrees[0]
            if key == "incl_roll" and 0 <= num[c].min() and num[c].max() <= 2 * bound:
                raise DatasetError(
                    f"{p}: column {c!r}: median {medians[c]:g} is beyond a roll angle (|roll| <="
                    " pi) but every value is within [0, 2 pi]: a roll reported as one turn;"
                    " write it in [-pi, pi] (subtract 2 pi from the values above pi)"
                )
            others = f" (so do {degrees[1:]})" if len(degrees) > 1 else ""
            raise DatasetError(
                f"{p}: column {c!r}: median |value| {medians[c]:g} is beyond"
                f" {_ANGLE_WHAT[key]} in radians: looks like degrees, factor {_DEGREES:.1f}"
                f"{others}; the angles must be in radians (multiply by pi/180)"
            )
        for c in cols:
            beyond = np.flatnonzero(np.abs(num[c]) > bound)
            if len(beyond):
                i = int(beyond[0])
                v = float(num[c][i])
                raise DatasetError(
                    f"{p}: {_ROW.format(row=i + 1)}, column {c!r}: {v!r} is beyond"
                    f" {_ANGLE_WHAT[key]} in radians ({v / _DEGREES:.4g} if it is in degrees):"
                    f" not a reading of this angle; {len(beyond)} such row(s) in the column"
                )


def _refuse(p: Path, message: str, strict: bool) -> None:
    """A load-cell finding: a DatasetError when the load cells are a sensor read (``strict``),
    else a warning (they are not in the objective)."""
    if strict:
        raise DatasetError(message)
    log.warning("%s (the load cells are not one of the sensors read: a warning)", message)


def _check_load_cells(p: Path, robot: CableRobot, raw: torch.Tensor, strict: bool) -> None:
    """Refuse (``strict``; else warn about) load-cell readings ``(N, m)`` [N] (raw, as in the
    file) that push (below ``-max(3 sigma, 0.05 t_max)``) or exceed ``_ABSURD_TENSION`` x the
    winch limit."""
    sigma = robot.sensor_std["load_cells"]
    t_max = robot.tension_bounds[1]
    low = -max(_PUSH_SIGMAS * sigma, _PUSH_FRACTION * t_max)
    for bad, why in (
        (
            raw < low,
            f"a cable cannot push (a reading below {low:g} N, the larger of {_PUSH_SIGMAS:g} x"
            f" the load cells' deviation sensors.load_cells = {sigma:g} N and"
            f" {_PUSH_FRACTION:g} x t_max = {t_max:g} N, is beyond their error and drift)",
        ),
        (
            raw > _ABSURD_TENSION * t_max,
            f"more than {_ABSURD_TENSION:g} x the winch limit"
            f" t_max = {t_max:g} N, beyond what a cable sized for it can carry",
        ),
    ):
        if (cell := _first_cell(bad)) is not None:
            i, j = cell
            message = (
                f"{p}: {_ROW.format(row=i + 1)}, column 't_{j + 1}': load cell reading"
                f" {float(raw[i, j])!r} N: {why}"
            )
            _refuse(p, message, strict)
            return


def _check_weight(p: Path, robot: CableRobot, tensions: torch.Tensor, wrenches, strict) -> None:
    """Refuse (``strict``; else warn about) load cells ``(N, m)`` [N] (corrected) whose sum is
    far below the force the cables hold (:data:`_WEIGHT_RATIO`): the hint names
    kilograms-force (factor 9.81)."""
    if wrenches is None:
        force = torch.full_like(tensions[..., 0], robot.weight)
        what = f"the platform weight m g = {robot.weight:.4g} N"
    else:
        force = torch.linalg.vector_norm(wrenches[:, :3], dim=-1)
        what = "the force of the wrench columns f_x, f_y, f_z"
    held = force > 0
    if not bool(held.any()):
        return
    ratio = float((tensions.sum(-1)[held] / force[held]).median())
    if ratio >= _WEIGHT_RATIO:
        return
    m = tensions.shape[-1]
    hint = (
        f"looks like kilograms-force, factor {_KGF:.2f} (multiply by {_KGF})"
        if ratio * _KGF >= _WEIGHT_RATIO
        else "the load cells must be in newtons"
    )
    message = (
        f"{p}: columns t_1..t_{m}: the load cells sum to a median {ratio:.3g} x {what}; the"
        f" cables hold that force, so their tensions sum to at least it: {hint}"
    )
    _refuse(p, message, strict)


def _checked_readings(p: Path, robot: CableRobot, lengths, lay, num, tensions):
    """The sensor readings of the file judged against their physical ranges, corrected by the
    robot's ``sensor_offsets`` (:func:`_calibrated`), the load cells judged against the force
    they hold (the wrench columns' or the weight): ``(lengths, readings, tensions, wrenches)``.

    Raises:
        DatasetError: an angle column in degrees or one angle beyond its range (swivel and yaw
            ``2 pi``, roll ``2 pi``, pitch ``pi/2``: :func:`_check_angles`); with the load cells
            among the sensors read (else a warning), a load cell below ``-max(3 sigma, 0.05
            t_max)`` or above ``10 t_max`` (:func:`_check_load_cells`), load cells summing below
            half the force they hold (kilograms-force: :func:`_check_weight`); a length the
            offsets make non-positive; the module's constants say why each bound.
    """

    def tensor(cols) -> torch.Tensor:
        return robot.as_tensor(np.stack([num[c] for c in cols], axis=-1))

    _check_angles(p, lay, num)
    strict = "load_cells" in lay.sensors  # in the objective: refused, else warned about
    if tensions is not None:
        _check_load_cells(p, robot, tensions, strict)
    wrenches = tensor(WRENCH_COLUMNS) if lay.has_wrench else None
    lengths, readings, tensions = _calibrated(p, robot, lengths, lay, tensor, tensions)
    if tensions is not None:
        _check_weight(p, robot, tensions, wrenches, strict)
    return lengths, readings, tensions, wrenches


def _calibrated(p: Path, robot: CableRobot, lengths, lay, tensor, tensions):
    """Lengths, sensor readings and tensions corrected by the robot's ``sensor_offsets``
    (:func:`~cdpr_fk.model.sensors.corrected_readings`); a DatasetError for a length that the
    offsets make non-positive."""
    raw = {s: tensor(cols) for s, cols in lay.sensors.items()}
    if tensions is not None:
        raw.setdefault("load_cells", tensions)
    corrected_lengths, corrected = corrected_readings(robot, lengths, raw)
    if corrected_lengths is lengths:
        return lengths, {s: raw[s] for s in lay.sensors} or None, tensions
    log.info("%s: the readings are corrected by the robot's sensor_offsets", p)
    if (cell := _first_cell(corrected_lengths <= 0)) is not None:
        i, j = cell
        raise DatasetError(
            f"{p}: {_ROW.format(row=i + 1)}, column 'l_{j + 1}': length {float(lengths[i, j])!r}"
            f" m plus the robot's sensor_offsets.lengths of cable {j + 1},"
            f" {robot.sensor_offsets['lengths'][j]!r} m, is not positive (the offsets are in"
            " metres)"
        )
    readings = {s: corrected[s] for s in lay.sensors} or None
    return corrected_lengths, readings, None if tensions is None else corrected["load_cells"]


def load_recording(
    path, robot: CableRobot, init_pose=None, sensors=None, pose_convention=None
) -> PathData:
    """Read and validate a hardware recording (paper §7) for ``robot``.

    Args:
        path: a ``.csv`` or ``.parquet`` file (its columns: :mod:`cdpr_fk.data.columns`).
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
            lengths in another unit (a median above 4 frame sizes: named dm, cm or mm), text
            that is not UTF-8 / UTF-16, markers without the robot's ``markers`` or with another
            count, degenerate marker sets, pose columns of both conventions, an incomplete
            inclinometer pair, a swivel column of a fixed-exit cable or of no cable, a sensor
            asked for whose columns are missing, a non-integer ``sample``, a bad ``sensors`` /
            ``pose_convention`` / ``init_pose``; readings out of range (:func:`_checked_readings`).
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
    lengths, readings, tensions, wrenches = _checked_readings(p, robot, lengths, lay, num, tensions)
    return PathData(
        source=f"hardware:{p.name}",
        lengths=lengths,
        wrenches=wrenches,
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
