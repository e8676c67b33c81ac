"""A workspace map on disk: computed in chunks, resumable, merged, summarised and drawn.

:func:`map_workspace` samples ``num_points`` Sobol points (:func:`~.workspace.sample_points`)
and computes :func:`~.workspace.workspace_points` chunk by chunk, each chunk written at once to
``workspace_parts/chunk_<k>.parquet`` (complete or absent: written to a temporary file, then
renamed), so memory stays that of one chunk and a killed run keeps every finished chunk;
``resume=True`` computes only the missing ones (the map's spec, ``workspace_spec.json``, must be
the same). When every chunk is there they are merged into ``workspace.parquet`` (one row group
per chunk), and ``summary.txt``, ``figures/*.png`` and (optionally) TensorBoard are written.
A map can be split over jobs (``part`` of ``num_parts``: every ``num_parts``-th chunk), each
writing its chunks only; :func:`merge_workspace` merges the jobs' chunks into one map.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import torch

from ..core.files import write_atomic
from ..model import DEFAULT_MU, CableRobot, robot_yaml
from .figures import _figure
from .workspace import (
    BOUND_KEYS,
    default_bounds,
    other_equilibria,
    robot_sensors,
    sample_points,
    workspace_points,
)

__all__ = [
    "MAP_FILE",
    "format_summary",
    "load_spec",
    "map_workspace",
    "merge_workspace",
    "workspace_figures",
    "workspace_spec",
    "workspace_summary",
]

log = logging.getLogger(__name__)

MAP_FILE = "workspace.parquet"
SPEC_FILE = "workspace_spec.json"
PARTS = "workspace_parts"
FIGURE_POINTS = 100_000  # the figures draw the first points of the map (a Sobol prefix)
SLICES = 4  # height slices of the figures
PERCENTILES = (5, 50, 95)


def _bound(value, key: str, default):
    if value is None:
        return tuple(default)
    ok = isinstance(value, (list, tuple)) and len(value) == 2
    ok = ok and all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)
    if not ok or not value[0] < value[1]:
        raise ValueError(
            f"workspace.bounds.{key} must be null or [low, high] with low < high, got {value!r}"
        )
    return (float(value[0]), float(value[1]))


def _count(value, key: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"workspace.{key} must be an integer >= {low}, got {value!r}")
    return value


def workspace_spec(
    robot: CableRobot,
    num_points: int,
    seed: int = 0,
    chunk_size: int = 10_000,
    bounds: dict | None = None,
    sensors=None,
    mu: float = DEFAULT_MU,
    igsp_restart: bool = False,
    equilibria_points: int = 32,
    equilibria_starts: int = 64,
) -> dict:
    """What defines a map (JSON-able; a resumed or merged map must have the same).

    Args:
        robot: the model (its config's hash is part of the spec).
        num_points, seed: the Sobol sample; chunk_size: points per chunk (memory, resume).
        bounds: ``{x, y, z: [low, high] [m] or None, yaw_deg: [low, high] [deg] or None}``;
            ``None`` entries from :func:`~.workspace.default_bounds`.
        sensors, mu, igsp_restart: as :func:`~.workspace.workspace_points`.
        equilibria_points: about how many valid points get ``other_equilibria`` (0: none);
            equilibria_starts: the starts of each enumeration.

    Raises:
        ValueError: a bad value, naming its ``workspace.`` key.
    """
    bounds = dict(bounds or {})
    unknown = sorted(set(bounds) - {"x", "y", "z", "yaw_deg"})
    if unknown:
        raise ValueError(f"workspace.bounds: unknown key(s) {unknown} (known: x, y, z, yaw_deg)")
    yaw = bounds.get("yaw_deg")
    yaw = None if yaw is None else [math.radians(v) for v in _bound(yaw, "yaw_deg", ())]
    default = default_bounds(robot) if yaw is None else default_bounds(robot, yaw)
    box = {k: list(_bound(bounds.get(k), k, default[k])) for k in ("x", "y", "z")}
    box["psi"] = list(default["psi"])  # lists: the spec is what its JSON file reads back
    return {
        "robot": robot.name,
        "robot_sha256": hashlib.sha256(robot_yaml(robot).encode()).hexdigest(),
        "num_cables": robot.num_cables,
        "num_points": _count(num_points, "num_points", 1),
        "seed": _count(seed, "seed", 0),
        "chunk_size": _count(chunk_size, "chunk_size", 1),
        "bounds": box,
        "sensors": robot_sensors(robot, sensors),
        "mu": float(mu),
        "igsp_restart": bool(igsp_restart),
        "equilibria_points": _count(equilibria_points, "equilibria_points", 0),
        "equilibria_starts": _count(equilibria_starts, "equilibria_starts", 1),
    }


def load_spec(directory) -> dict:
    """The spec of the map in ``directory`` (its ``workspace_spec.json``)."""
    return json.loads((Path(directory) / SPEC_FILE).read_text())


def _chunks(spec: dict) -> list[tuple[int, int]]:
    n, c = spec["num_points"], spec["chunk_size"]
    return [(s, min(s + c, n)) for s in range(0, n, c)]


def _chunk_frame(robot: CableRobot, spec: dict, start: int, stop: int) -> pd.DataFrame:
    """One chunk's rows, ``other_equilibria`` on its first valid points (its share)."""
    pts = sample_points(
        {k: spec["bounds"][k] for k in BOUND_KEYS}, start, stop - start, spec["seed"]
    )
    cols = workspace_points(robot, pts, spec["sensors"], spec["mu"], spec["igsp_restart"])
    other = torch.full((stop - start,), -1, dtype=torch.long)
    share = math.ceil(spec["equilibria_points"] * (stop - start) / spec["num_points"])
    valid = (cols["feasible"] & cols["stable"]).nonzero().flatten()[:share]
    m = robot.num_cables
    for k in valid.tolist():
        pose = torch.stack([cols[c][k] for c in ("x", "y", "z", "phi", "theta", "psi")])
        lengths = torch.stack([cols[f"l_{i + 1}"][k] for i in range(m)])
        other[k] = other_equilibria(robot, pose, lengths, spec["equilibria_starts"], seed=start + k)
    cols["other_equilibria"] = other
    return pd.DataFrame({k: v.cpu().numpy() for k, v in cols.items()})


def _check_spec(directory: Path, spec: dict, resume: bool) -> None:
    path = directory / SPEC_FILE
    if path.is_file():
        old = json.loads(path.read_text())
        if not resume:
            raise ValueError(f"{directory} already holds a workspace map: resume=true continues it")
        diff = sorted(k for k in set(old) | set(spec) if old.get(k) != spec.get(k))
        if diff:
            raise ValueError(
                f"resume=true: the map in {directory} was made with other settings ({', '.join(diff)}:"
                f" {', '.join(f'{k}={old.get(k)!r}' for k in diff)})"
            )
    else:
        write_atomic(path, lambda tmp: tmp.write_text(json.dumps(spec, indent=1) + "\n"))


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
_MMAP_THRESHOLD_MAX = 32 << 20  # its largest mmap threshold on 64-bit systems [bytes]


def _reuse_freed_memory() -> bool:
    """Let glibc keep the memory torch frees for the next chunk (``mallopt``: blocks up to
    32 MiB from the heap, which is not trimmed), instead of unmapping it and page-faulting the
    same tensors in again: some 3 of 25 CPU seconds of a 10^5-point craft4 map, the peak memory
    unchanged. Returns whether it was set (not on other C libraries)."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    ok = mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX) == 1
    return bool(ok and mallopt(_M_TRIM_THRESHOLD, 1 << 30) == 1)  # trim above 1 GiB free only


def map_workspace(
    robot: CableRobot,
    spec: dict,
    directory,
    part: int = 0,
    num_parts: int = 1,
    resume: bool = False,
    tensorboard: bool = True,
    progress: bool | None = None,
) -> dict | None:
    """Compute the map of ``spec`` (:func:`workspace_spec`) in ``directory`` chunk by chunk.

    Under glibc this sets the process's ``malloc`` to keep freed blocks of up to 32 MiB and to
    return free memory to the system only above 1 GiB (:func:`_reuse_freed_memory`; for the rest
    of the process: a long session may hold up to that much freed heap after a map).

    Args:
        robot: the model of ``spec``; directory: the run directory.
        part, num_parts: this job computes chunks ``part, part + num_parts, ...`` only (and
            merges nothing unless ``num_parts == 1``: :func:`merge_workspace` does).
        resume: continue a map left unfinished in ``directory`` (its missing chunks).
        tensorboard: the figures and the summary also in ``directory/tensorboard``.
        progress: a progress bar over the points (``None``: only on a terminal).

    Returns:
        the summary (:func:`workspace_summary`) of the finished map, or ``None`` for a part.
    """
    from tqdm.auto import tqdm

    _count(num_parts, "num_parts", 1)
    kept = _reuse_freed_memory()  # (process-wide: malloc keeps freed blocks for the next chunk)
    log.debug("glibc keeps freed memory: %s", kept)
    if not (isinstance(part, int) and 0 <= part < num_parts):
        raise ValueError(f"workspace.part must be an integer in [0, {num_parts}), got {part!r}")
    out = Path(directory)
    (out / PARTS).mkdir(parents=True, exist_ok=True)
    _check_spec(out, spec, resume)
    if (out / MAP_FILE).is_file():  # a resumed map that was finished: its files again
        return _finish(out, [out], spec, tensorboard)
    mine = list(enumerate(_chunks(spec)))[part::num_parts]
    todo = [
        (k, a, b) for k, (a, b) in mine if not (out / PARTS / f"chunk_{k:06d}.parquet").is_file()
    ]
    hide = not sys.stderr.isatty() if progress is None else not progress
    total = sum(b - a for _, a, b in todo)
    with tqdm(total=total, desc="workspace", unit="pt", disable=hide) as bar:
        for k, a, b in todo:
            frame = _chunk_frame(robot, spec, a, b)
            write_atomic(
                out / PARTS / f"chunk_{k:06d}.parquet",
                lambda tmp, f=frame: f.to_parquet(tmp, index=False),
            )
            bar.update(b - a)
    return _finish(out, [out], spec, tensorboard) if num_parts == 1 else None


def merge_workspace(sources, directory, tensorboard: bool = True) -> dict:
    """Merge the chunks of the jobs of a split map (``sources``: their directories, or one sweep
    directory holding them) into one map in ``directory``; returns its summary.

    Raises:
        ValueError: no chunks, jobs of different specs, or a chunk missing (named).
    """
    roots = [Path(s) for s in ([sources] if isinstance(sources, (str, os.PathLike)) else sources)]
    jobs = sorted({p.parent for r in roots for p in r.rglob(SPEC_FILE)})
    if not jobs:
        raise ValueError(f"workspace.merge: no {SPEC_FILE} under {', '.join(map(str, roots))}")
    specs = [json.loads((j / SPEC_FILE).read_text()) for j in jobs]
    if any(s != specs[0] for s in specs):
        raise ValueError(
            f"workspace.merge: the jobs {[str(j) for j in jobs]} mapped different specs"
        )
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / SPEC_FILE, lambda tmp: tmp.write_text(json.dumps(specs[0], indent=1) + "\n"))
    return _finish(out, jobs, specs[0], tensorboard, keep_parts=True)


def _finish(out: Path, jobs, spec: dict, tensorboard: bool, keep_parts: bool = False) -> dict:
    """Merge the chunks into the map (if not yet), then the summary, figures, TensorBoard."""
    if not (out / MAP_FILE).is_file():
        files = []
        for k in range(len(_chunks(spec))):
            found = [j / PARTS / f"chunk_{k:06d}.parquet" for j in jobs]
            found = [f for f in found if f.is_file()]
            if not found:
                raise ValueError(
                    f"chunk {k} of the map is missing (not in {', '.join(map(str, jobs))})"
                )
            files.append(found[0])

        def merge(tmp):
            with pq.ParquetWriter(tmp, pq.read_schema(files[0])) as writer:
                for f in files:
                    writer.write_table(pq.read_table(f))

        write_atomic(out / MAP_FILE, merge)
        if not keep_parts:
            shutil.rmtree(out / PARTS)
    summary = workspace_summary(out / MAP_FILE)
    (out / "summary.txt").write_text(format_summary(summary, spec) + "\n")
    figures = workspace_figures(out / MAP_FILE, spec)
    (out / "figures").mkdir(exist_ok=True)
    pngs = {name: out / "figures" / f"{name}.png" for name in figures}
    for name, fig in figures.items():
        fig.savefig(pngs[name], dpi=90)
    if tensorboard:
        _tensorboard(out / "tensorboard", summary, pngs)
    return summary


def workspace_summary(path) -> dict:
    """Fractions and sensitivity percentiles of a map file, reading a few columns at a time.

    Returns:
        ``{"points", "igsp_converged", "feasible", "stable", "valid" (fractions of all points),
        "cold_start" (of the valid ones), "unique" (of the valid ones enumerated: no other valid
        equilibrium), "enumerated", and "<column>_p<q>" percentiles over the valid points}``
        with sensitivities in mm/mm or deg/mm and deviations in mm or deg.
    """
    flags = pq.read_table(path, columns=["igsp_converged", "feasible", "stable", "cold_start"])
    f = {k: flags[k].to_numpy() for k in flags.column_names}
    valid = f["feasible"] & f["stable"]
    n = len(valid)
    nv = max(int(valid.sum()), 1)
    other = pq.read_table(path, columns=["other_equilibria"])["other_equilibria"].to_numpy()
    enumerated = other >= 0
    out = {"points": n} | {k: float(f[k].mean()) for k in ("igsp_converged", "feasible", "stable")}
    out |= {"valid": float(valid.mean()), "cold_start": float((f["cold_start"] & valid).sum() / nv)}
    out |= {"enumerated": int(enumerated.sum())}
    out["unique"] = float((other[enumerated] == 0).mean()) if enumerated.any() else math.nan
    for col in ("pos_sens", "ang_sens", "pos_std", "ang_std"):
        for which in ("lengths", "sensors"):
            name = f"{col}_{which}"
            v = pq.read_table(path, columns=[name])[name].to_numpy()[valid]
            v = v * 1e3 if col == "pos_std" else v  # m -> mm; m/m is mm/mm
            for q in PERCENTILES:
                out[f"{name}_p{q}"] = float(np.percentile(v, q)) if v.size else math.nan
    return out


def format_summary(summary: dict, spec: dict) -> str:
    """The summary as the lines of ``summary.txt``."""
    b = spec["bounds"]
    box = ", ".join(f"{k} [{b[k][0]:.3g}, {b[k][1]:.3g}]" for k in BOUND_KEYS)
    lines = [
        f"workspace of {spec['robot']}: {summary['points']} Sobol points (seed {spec['seed']}) in {box} [m, rad]",
        f"every sensor: {', '.join(spec['sensors']) or '-'} (mu {spec['mu']:g})",
        f"IGSP converged {summary['igsp_converged']:.2%}  feasible {summary['feasible']:.2%}"
        f"  stable {summary['stable']:.2%}  feasible and stable (valid) {summary['valid']:.2%}",
        f"cold-start LM returns the equilibrium: {summary['cold_start']:.2%} of the valid points",
        "unique (no other valid equilibrium, enumerate_equilibria): "
        + (
            f"{summary['unique']:.2%} of {summary['enumerated']} valid points"
            if summary["enumerated"]
            else "not enumerated (workspace.equilibria_points=0)"
        ),
        "over the valid points (p5 / p50 / p95)        lengths alone         every sensor",
    ]
    for col, unit in (
        ("pos_sens", "mm/mm"),
        ("ang_sens", "deg/mm"),
        ("pos_std", "mm"),
        ("ang_std", "deg"),
    ):
        cells = [
            " / ".join(f"{summary[f'{col}_{w}_p{q}']:.3g}" for q in PERCENTILES)
            for w in ("lengths", "sensors")
        ]
        lines.append(f"  {col} [{unit}]".ljust(46) + cells[0].ljust(22) + cells[1])
    return "\n".join(lines)


def _first_rows(path, columns, limit: int) -> pd.DataFrame:
    parts, count = [], 0
    for batch in pq.ParquetFile(path).iter_batches(batch_size=min(limit, 65536), columns=columns):
        parts.append(batch.to_pandas())
        count += batch.num_rows
        if count >= limit:
            break
    return pd.concat(parts, ignore_index=True).iloc[:limit]


def workspace_figures(path, spec: dict) -> dict:
    """The map's figures from its first :data:`FIGURE_POINTS` points, per height slice:
    ``regions`` (feasible / stable), ``sensitivity`` (position deviation, lengths alone vs every
    sensor, mm, medians on hexagons) and ``basin`` (does the cold start find the equilibrium)."""
    from matplotlib.colors import LogNorm

    cols = ["x", "y", "z", "feasible", "stable", "cold_start", "pos_std_lengths", "pos_std_sensors"]
    df = _first_rows(path, cols, FIGURE_POINTS)
    z0, z1 = spec["bounds"]["z"]
    edges = np.linspace(z0, z1, SLICES + 1)
    slices = [df[(df.z >= lo) & (df.z <= hi)] for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    titles = [f"z in [{lo:.2f}, {hi:.2f}] m" for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    x0, x1 = spec["bounds"]["x"]
    y0, y1 = spec["bounds"]["y"]
    figs = {}
    fig, ax = _figure(SLICES, 1, width=4.0, height=3.6)
    kinds = [
        ("neither", "lightgrey"),
        ("stable only", "tab:orange"),
        ("feasible only", "tab:blue"),
        ("feasible and stable", "tab:green"),
    ]
    for a, s, title in zip(ax[0], slices, titles, strict=True):
        code = s.feasible.to_numpy() * 2 + s.stable.to_numpy()
        for c, (label, color) in enumerate(kinds):
            sel = code == c
            a.scatter(s.x[sel], s.y[sel], s=2, c=color, label=label, linewidths=0)
        a.set(title=title, xlabel="x [m]", ylabel="y [m]", xlim=(x0, x1), ylim=(y0, y1))
    ax[0, 0].legend(fontsize="x-small", markerscale=4)
    figs["regions"] = fig
    valid = [s[s.feasible & s.stable] for s in slices]
    both = pd.concat([v[["pos_std_lengths", "pos_std_sensors"]] for v in valid]) * 1e3
    pos = both[both > 0].stack()
    norm = LogNorm(float(pos.min()), float(pos.max())) if len(pos) else None
    fig, ax = _figure(SLICES, 2, width=4.0, height=3.6)
    for row, (col, name) in enumerate(
        (("pos_std_lengths", "lengths alone"), ("pos_std_sensors", "every sensor"))
    ):
        for a, v, title in zip(ax[row], valid, titles, strict=True):
            if len(v):
                hb = a.hexbin(
                    v.x,
                    v.y,
                    C=v[col] * 1e3,
                    reduce_C_function=np.median,
                    gridsize=18,
                    norm=norm,
                    extent=(x0, x1, y0, y1),
                    cmap="viridis",
                )
                fig.colorbar(hb, ax=a, label="position std [mm]")
            a.set(
                title=f"{name}, {title}",
                xlabel="x [m]",
                ylabel="y [m]",
                xlim=(x0, x1),
                ylim=(y0, y1),
            )
    fig.subplots_adjust(wspace=0.45, hspace=0.35)
    figs["sensitivity"] = fig
    fig, ax = _figure(SLICES, 1, width=4.0, height=3.6)
    for a, v, title in zip(ax[0], valid, titles, strict=True):
        for ok, (label, color) in (
            (True, ("found", "tab:green")),
            (False, ("not found", "tab:red")),
        ):
            sel = v.cold_start == ok
            a.scatter(v.x[sel], v.y[sel], s=2, c=color, label=label, linewidths=0)
        a.set(
            title=f"cold start, {title}",
            xlabel="x [m]",
            ylabel="y [m]",
            xlim=(x0, x1),
            ylim=(y0, y1),
        )
    ax[0, 0].legend(fontsize="x-small", markerscale=4)
    figs["basin"] = fig
    return figs


def _tensorboard(directory: Path, summary: dict, pngs: dict) -> None:
    """The summary's numbers as scalars and the figures' PNG files (drawn once) as images."""
    from matplotlib.image import imread
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(directory))
    try:
        for key, value in summary.items():
            if isinstance(value, float) and math.isfinite(value):
                writer.add_scalar(f"workspace/{key}", value, 0)
        for name, path in pngs.items():
            rgb = imread(path)[..., :3]  # (H, W, 3) in [0, 1]
            writer.add_image(f"workspace/{name}", rgb, 0, dataformats="HWC")
    finally:
        writer.close()
