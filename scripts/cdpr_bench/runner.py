"""One benchmark run: every part in order, one list of rows (``scripts/benchmark.py`` calls it)."""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Sequence

import torch

from cdpr_fk.data.paths import GroundTruthPath
from cdpr_fk.model import CableRobot

from .suites import (
    batched_throughput,
    cuda_throughput,
    latency_b1,
    random_feasible_problems,
    scipy_throughput,
    system_rows,
    ufknn_tracking,
)
from .table import BenchRow
from .timing import torch_threads

__all__ = ["PARTS", "run_benchmark"]

log = logging.getLogger(__name__)

PARTS = ("latency", "batched", "ufknn", "cuda")


def run_benchmark(
    robot: CableRobot,
    path: GroundTruthPath,
    make_lm: Callable[..., object],
    make_ufknn: Callable[[str, float, int | None], object] | None = None,
    *,
    tol: float,
    mu: float = 50.0,
    seed: int = 0,
    parts: Sequence[str] = PARTS,
    lm_variants: dict[str, dict] | None = None,
    b1_threads: int | None = 1,
    latency: dict | None = None,
    problems: dict | None = None,
    batched: dict | None = None,
    ufknn: dict | None = None,
    cuda: dict | None = None,
) -> list[BenchRow]:
    """Run the benchmark's parts and return their rows, system facts (part 4) last.

    Args:
        robot: float64 CPU robot; path: the B = 1 tracking path (its ground truth).
        make_lm: ``(robot, **overrides) -> LevenbergMarquardt`` (called for the CPU robot and,
            in part 5, for the GPU robots).
        make_ufknn: ``(optimizer name, threshold, max_steps or None) -> tracker``; required
            for part ``ufknn``.
        tol: the LM step tolerance, also scipy's ``ftol = xtol = gtol``.
        mu: eq. 10 weight; seed: seed of the random problems of parts 2 and 5.
        parts: which of :data:`PARTS` to run.
        lm_variants: LM variants timed in part 1, ``{name: make_lm overrides}`` (default
            ``{"lm": {}}``); parts 2 and 5 use ``batched["lm_variant"]`` (default the first).
        b1_threads: torch threads for the ``B = 1`` parts (1 and 3); ``None`` leaves them.
        latency: keyword arguments of :func:`~cdpr_bench.suites.latency_b1` (``repeats``,
            ``scipy_methods``).
        problems: keyword arguments of :func:`~cdpr_bench.suites.random_feasible_problems`.
        batched: ``batch_sizes``, ``repeats``, ``scipy_batch_sizes``, ``lm_variant``.
        ufknn: ``optimizers``, ``thresholds``, ``max_steps`` (per threshold, ``None`` entries
            keep the tracker's cap).
        cuda: ``dtypes``, ``batch_sizes``, ``repeats``.

    Returns:
        All rows, ready for :func:`~cdpr_bench.table.write_report`.
    """
    unknown = set(parts) - set(PARTS)
    if unknown:
        raise ValueError(f"parts: unknown {sorted(unknown)}; choose from {list(PARTS)}")
    latency, problems = dict(latency or {}), dict(problems or {})
    batched, ufknn, cuda = dict(batched or {}), dict(ufknn or {}), dict(cuda or {})
    rows: list[BenchRow] = []
    part_times: dict[str, str] = {"load_avg_1m_at_start": _load_average()}
    variants = dict(lm_variants or {"lm": {}})
    if not variants:
        raise ValueError("lm_variants: give at least one variant")
    lms = {name: make_lm(robot, **dict(ov or {})) for name, ov in variants.items()}
    batch_name = batched.pop("lm_variant", None) or next(iter(variants))
    if batch_name not in variants:
        raise ValueError(f"batched.lm_variant {batch_name!r} is not one of {sorted(variants)}")
    batch_overrides = dict(variants[batch_name] or {})
    threads_note = f"torch threads {b1_threads}" if b1_threads is not None else ""

    need = max(
        [*batched.get("batch_sizes", [1]), *batched.get("scipy_batch_sizes", [])]
        if "batched" in parts
        else [1]
    )
    if "cuda" in parts:
        need = max(need, *cuda.get("batch_sizes", [1]))
    random_set = None
    if "batched" in parts or "cuda" in parts:
        gen = torch.Generator().manual_seed(int(seed))
        random_set = random_feasible_problems(robot, int(need), gen, **problems)

    for part in PARTS:
        if part not in parts:
            continue
        start = time.perf_counter()
        log.info("benchmark part %s", part)
        if part == "latency":
            with torch_threads(b1_threads):
                part_rows = latency_b1(robot, lms, path, tol, mu, **latency)
            for r in part_rows:
                r.note = "; ".join(x for x in (r.note, threads_note) if x)
            rows += part_rows
        elif part == "batched":
            probs, s0, t0 = random_set
            rows += batched_throughput(
                robot,
                lms[batch_name],
                probs,
                s0,
                t0,
                batched.get("batch_sizes", [1]),
                batched.get("repeats", 3),
                name=batch_name,
            )
            if batched.get("scipy_batch_sizes"):
                rows += scipy_throughput(
                    robot, probs, s0, t0, batched["scipy_batch_sizes"], tol, mu
                )
        elif part == "ufknn":
            if make_ufknn is None:
                raise ValueError("parts includes 'ufknn' but make_ufknn is None")
            with torch_threads(b1_threads):
                part_rows = ufknn_tracking(
                    make_ufknn,
                    ufknn.get("optimizers", ["adam"]),
                    ufknn.get("thresholds", [0.0015]),
                    robot,
                    path,
                    ufknn.get("max_steps"),
                )
            for r in part_rows:
                r.note = "; ".join(x for x in (r.note, threads_note) if x)
            rows += part_rows
        elif part == "cuda":
            probs, s0, t0 = random_set
            rows += cuda_throughput(
                lambda rob: make_lm(rob, **batch_overrides),
                robot,
                probs,
                s0,
                t0,
                cuda.get("batch_sizes", [1]),
                cuda.get("dtypes", ["float64", "float32"]),
                cuda.get("repeats", 3),
            )
        part_times[f"time_part_{part}_s"] = f"{time.perf_counter() - start:.1f}"
    return rows + system_rows(part_times)


def _load_average() -> str:
    try:
        return f"{os.getloadavg()[0]:.2f}"
    except OSError:
        return "unknown"
