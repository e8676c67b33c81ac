"""The benchmark's table: one row type, a CSV writer and a markdown renderer."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

SECTIONS = {
    "latency": "1. Per-waypoint latency, B = 1, warm-started along the spiral",
    "batched": "2. Batched throughput, independent random feasible problems",
    "ufknn": "3. UFKNN path tracking",
    "cuda": "5. Batched throughput on the GPU",
    "real_robot": "6. A swivel-pulley robot with sensors: multi-sensor FK and self-calibration",
    "first_call": "7. The default solver's first call in a fresh process",
    "sag": "8. Sagging cables (elastic catenary): B = 1 along a spiral, batched; scipy on the same equations",
    "system": "4. Run, machine and libraries",
}


@dataclass
class BenchRow:
    """One measurement (unused fields ``None``): times [µs] per waypoint or call, errors [m, deg].

    ``iters_*``: LM iterations, scipy ``njev`` or UFKNN steps; ``ratio_vs_scipy_lm``: median of
    ``time / time(scipy lm)`` per waypoint; ``warmup_*``: UFKNN's first waypoint [s, steps];
    ``condition``: ``"quiet"`` (no load process of the benchmark) or ``"load"`` (one busy process
    beside it); ``vs_quiet``: a load row's ``median_us`` ÷ its quiet twin's.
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
    p99_us: float | None = None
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
    condition: str = ""
    vs_quiet: float | None = None


COLUMNS = [f.name for f in fields(BenchRow)]

# Per markdown section: (field, header, format).
_SOLVER, _NOTE = ("solver", "solver", "s"), ("note", "note", "s")
_CONV, _POS = ("converged_frac", "converged", ".3f"), ("max_pos_err_m", "max pos err m", ".1e")
_ORIENT, _LOSS = ("max_orient_err_deg", "max orient err °", ".1e"), ("max_loss", "max L̂", ".1e")
_RUN, _VS = ("condition", "run", "s"), ("vs_quiet", "÷ quiet", ".2f")
_BATCHED = [
    _SOLVER,
    _RUN,
    ("batch", "B", "d"),
    ("median_us", "time per call µs", ".0f"),
    _VS,
    ("solves_per_s", "solves/s", ".3g"),
    ("iters_max", "iters (max)", ".0f"),
    ("converged_frac", "converged", ".4f"),
    _POS,
    _ORIENT,
    _NOTE,
]
_COLS = {
    "latency": [
        _SOLVER,
        _RUN,
        ("n", "waypoints", "d"),
        ("median_us", "median µs", ".0f"),
        _VS,
        ("p90_us", "p90 µs", ".0f"),
        ("p99_us", "p99 µs", ".0f"),
        ("max_us", "max µs", ".0f"),
        ("iters_median", "iters (median)", ".0f"),
        ("iters_max", "iters (max)", ".0f"),
        ("ratio_vs_scipy_lm", "÷ scipy lm", ".2f"),
        _CONV,
        _POS,
        _LOSS,
        _NOTE,
    ],
    "batched": _BATCHED,
    "ufknn": [
        _SOLVER,
        ("case", "stop at", "s"),
        ("warmup_s", "warm-up s", ".3f"),
        ("warmup_steps", "warm-up steps", "d"),
        ("median_us", "median µs", ".0f"),
        ("p90_us", "p90 µs", ".0f"),
        ("iters_median", "steps (median)", ".0f"),
        ("iters_max", "steps (max)", ".0f"),
        _CONV,
        _POS,
        _ORIENT,
        _LOSS,
        _NOTE,
    ],
    "cuda": [("dtype", "dtype", "s"), *_BATCHED],
    "first_call": [_SOLVER, ("median_us", "first solve µs", ".0f"), _CONV, _NOTE],
    "sag": [
        ("case", "case", "s"),
        _SOLVER,
        ("median_us", "median µs per problem", ".0f"),
        ("p90_us", "p90 µs", ".0f"),
        ("iters_median", "iters (median)", ".0f"),
        ("iters_max", "iters (max)", ".0f"),
        ("ratio_vs_scipy_lm", "÷ scipy lm", ".3g"),
        ("solves_per_s", "solves/s", ".3g"),
        _CONV,
        _POS,
        _ORIENT,
        _NOTE,
    ],
    "real_robot": [
        ("case", "case", "s"),
        _SOLVER,
        ("n", "waypoints", "d"),
        ("batch", "samples", "d"),
        ("median_us", "median µs", ".0f"),
        ("p90_us", "p90 µs", ".0f"),
        ("iters_median", "iters (median)", ".0f"),
        _CONV,
        _POS,
        _ORIENT,
        _NOTE,
    ],
}


def _fmt(value, spec: str) -> str:
    if value is None or value == "" or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if spec == "s":
        return str(value).replace("|", "/")
    return str(int(value)) if spec == "d" else format(float(value), spec)


def write_csv(rows: Sequence[BenchRow], path) -> Path:
    """``rows`` as CSV with header :data:`COLUMNS` (``None`` as empty) at ``path``."""
    with Path(path).open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows({k: "" if v is None else v for k, v in asdict(r).items()} for r in rows)
    return Path(path)


def to_markdown(rows: Sequence[BenchRow], title: str = "cdpr_fk benchmark") -> str:
    """The rows as markdown: one table per part, the run and machine facts as a list."""
    out = [f"# {title}", ""]
    for part, heading in SECTIONS.items():
        sel = [r for r in rows if r.part == part]
        if not sel:
            continue
        out += [f"## {heading}", ""]
        if part == "system":
            out += [*(f"- **{r.case}**: {r.note}" for r in sel), ""]
            continue
        cols = _COLS[part]
        out.append("| " + " | ".join(h for _, h, _ in cols) + " |")
        out.append("|" + "|".join("---" for _ in cols) + "|")
        out += ["| " + " | ".join(_fmt(getattr(r, k), f) for k, _, f in cols) + " |" for r in sel]
        out.append("")
    return "\n".join(out)


def write_report(rows: Sequence[BenchRow], out_dir, stem: str = "benchmark") -> tuple[Path, Path]:
    """``<stem>.csv`` and ``<stem>.md`` in ``out_dir`` (created); returns both paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    md_path = out_dir / f"{stem}.md"
    md_path.write_text(to_markdown(rows), encoding="utf-8")
    return write_csv(rows, out_dir / f"{stem}.csv"), md_path
