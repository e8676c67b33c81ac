"""The benchmark's table: one row type, a CSV writer and a markdown renderer."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

__all__ = ["BenchRow", "COLUMNS", "PARTS", "write_csv", "to_markdown", "write_report"]

PARTS = {
    "latency": "1. Per-waypoint latency, B = 1, warm-started along the spiral",
    "batched": "2. Batched throughput, independent random feasible problems",
    "ufknn": "3. UFKNN path tracking",
    "cuda": "5. Batched throughput on the GPU",
    "system": "4. Run, machine and libraries",
}


@dataclass
class BenchRow:
    """One measurement. Unused fields stay ``None`` (empty in the CSV, ``–`` in markdown).

    Attributes:
        part: ``latency``, ``batched``, ``ufknn``, ``cuda`` or ``system``.
        case: what was measured (path, batch size, threshold, or a system key).
        solver: ``lm``, ``scipy-lm``, ``scipy-trf``, ``ufknn-adam``, ...
        device, dtype: where it ran.
        batch: problems per call ``B``; n: waypoints / problems the statistics are over.
        median_us, p90_us, max_us: wall time per waypoint (per call for ``batched``) [µs].
        iters_median, iters_max: iterations (LM, scipy ``njev``) or optimizer steps (UFKNN).
        ratio_vs_scipy_lm: median over waypoints of ``time / time(scipy lm)`` on the same
            waypoint.
        solves_per_s: problems solved per second.
        converged_frac: fraction of instances flagged converged.
        max_pos_err_m, max_orient_err_deg: worst error against ground truth.
        max_loss: worst ``L_hat`` (eq. 10) reached.
        warmup_s, warmup_steps: UFKNN warm-up (first waypoint) time and steps.
        note: free text (system values live here).
    """

    part: str
    case: str
    solver: str = ""
    device: str = ""
    dtype: str = ""
    batch: int | None = None
    n: int | None = None
    median_us: float | None = None
    p90_us: float | None = None
    max_us: float | None = None
    iters_median: float | None = None
    iters_max: float | None = None
    ratio_vs_scipy_lm: float | None = None
    solves_per_s: float | None = None
    converged_frac: float | None = None
    max_pos_err_m: float | None = None
    max_orient_err_deg: float | None = None
    max_loss: float | None = None
    warmup_s: float | None = None
    warmup_steps: int | None = None
    note: str = ""


COLUMNS = [f.name for f in fields(BenchRow)]

# Which columns each markdown section shows, with their headers and formats.
_SECTIONS = {
    "latency": [
        ("solver", "solver", "s"),
        ("n", "waypoints", "d"),
        ("median_us", "median µs", ".0f"),
        ("p90_us", "p90 µs", ".0f"),
        ("max_us", "max µs", ".0f"),
        ("iters_median", "iters (median)", ".0f"),
        ("iters_max", "iters (max)", ".0f"),
        ("ratio_vs_scipy_lm", "÷ scipy lm", ".2f"),
        ("converged_frac", "converged", ".3f"),
        ("max_pos_err_m", "max pos err m", ".1e"),
        ("max_loss", "max L̂", ".1e"),
        ("note", "note", "s"),
    ],
    "batched": [
        ("solver", "solver", "s"),
        ("batch", "B", "d"),
        ("median_us", "time per call µs", ".0f"),
        ("solves_per_s", "solves/s", ".3g"),
        ("iters_max", "iters (max)", ".0f"),
        ("converged_frac", "converged", ".4f"),
        ("max_pos_err_m", "max pos err m", ".1e"),
        ("max_orient_err_deg", "max orient err °", ".1e"),
        ("note", "note", "s"),
    ],
    "ufknn": [
        ("solver", "solver", "s"),
        ("case", "stop at", "s"),
        ("warmup_s", "warm-up s", ".3f"),
        ("warmup_steps", "warm-up steps", "d"),
        ("median_us", "median µs", ".0f"),
        ("p90_us", "p90 µs", ".0f"),
        ("iters_median", "steps (median)", ".0f"),
        ("iters_max", "steps (max)", ".0f"),
        ("converged_frac", "converged", ".3f"),
        ("max_pos_err_m", "max pos err m", ".1e"),
        ("max_orient_err_deg", "max orient err °", ".1e"),
        ("max_loss", "max L̂", ".1e"),
        ("note", "note", "s"),
    ],
}
_SECTIONS["cuda"] = [("dtype", "dtype", "s")] + _SECTIONS["batched"]


def _fmt(value, spec: str) -> str:
    if value is None or value == "":
        return "–"
    if isinstance(value, float) and math.isnan(value):
        return "–"
    if spec == "s":
        return str(value).replace("|", "/")
    if spec == "d":
        return str(int(value))
    return format(float(value), spec)


def write_csv(rows: Sequence[BenchRow], path: str | Path) -> Path:
    """Write ``rows`` to ``path`` as CSV with header :data:`COLUMNS`; returns the path."""
    path = Path(path)
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if v is None else v) for k, v in asdict(row).items()})
    return path


def to_markdown(rows: Sequence[BenchRow], title: str = "cdpr_fk benchmark") -> str:
    """The rows as markdown: one table per part, then the run/machine facts as a list."""
    out = [f"# {title}", ""]
    for part, heading in PARTS.items():
        sel = [r for r in rows if r.part == part]
        if not sel:
            continue
        out += [f"## {heading}", ""]
        if part == "system":
            out += [f"- **{r.case}**: {r.note}" for r in sel]
            out.append("")
            continue
        cols = _SECTIONS[part]
        out.append("| " + " | ".join(h for _, h, _ in cols) + " |")
        out.append("|" + "|".join("---" for _ in cols) + "|")
        for r in sel:
            out.append("| " + " | ".join(_fmt(getattr(r, k), f) for k, _, f in cols) + " |")
        out.append("")
    return "\n".join(out)


def write_report(
    rows: Sequence[BenchRow], out_dir: str | Path, stem: str = "benchmark"
) -> tuple[Path, Path]:
    """Write ``<stem>.csv`` and ``<stem>.md`` into ``out_dir``; returns both paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = write_csv(rows, out_dir / f"{stem}.csv")
    md_path = out_dir / f"{stem}.md"
    md_path.write_text(to_markdown(rows), encoding="utf-8")
    return csv_path, md_path
