"""Timing helpers of the benchmark: wall clocks, percentiles in microseconds."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterator, Sequence
from typing import TypeVar

import torch

__all__ = ["percentile", "latency_summary", "timed", "best_of", "torch_threads"]

T = TypeVar("T")


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q``-th percentile (0–100, linear interpolation) of ``values``; NaN when empty."""
    if len(values) == 0:
        return math.nan
    return float(torch.quantile(torch.as_tensor(list(values), dtype=torch.float64), q / 100.0))


def latency_summary(times_s: Sequence[float]) -> dict[str, float]:
    """``median_us``, ``p90_us``, ``max_us`` of wall times given in seconds."""
    us = [t * 1e6 for t in times_s]
    return {
        "median_us": percentile(us, 50.0),
        "p90_us": percentile(us, 90.0),
        "max_us": max(us) if us else math.nan,
    }


def _sync(device: torch.device | str | None) -> None:
    if device is not None and torch.device(device).type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn: Callable[[], T], device: torch.device | str | None = None) -> tuple[float, T]:
    """Wall time [s] of one call of ``fn`` and its result (CUDA is synchronised around it)."""
    _sync(device)
    start = time.perf_counter()
    out = fn()
    _sync(device)
    return time.perf_counter() - start, out


def best_of(
    fn: Callable[[], T], repeats: int, device: torch.device | str | None = None
) -> tuple[float, T]:
    """Shortest wall time [s] of ``repeats`` calls of ``fn`` (timeit's rule) and the last result."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    best, out = math.inf, None
    for _ in range(repeats):
        elapsed, out = timed(fn, device)
        best = min(best, elapsed)
    return best, out


@contextlib.contextmanager
def torch_threads(num: int | None) -> Iterator[int]:
    """Run the block with ``torch.set_num_threads(num)`` (``None``: unchanged), then restore.

    At ``B = 1`` the tensors are tiny and intra-op threads only add synchronisation; batched
    work wants all cores.
    """
    before = torch.get_num_threads()
    if num is not None:
        if int(num) < 1:
            raise ValueError(f"threads must be >= 1, got {num}")
        torch.set_num_threads(int(num))
    try:
        yield torch.get_num_threads()
    finally:
        torch.set_num_threads(before)
