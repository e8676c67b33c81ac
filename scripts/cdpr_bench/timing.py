"""Wall clocks, percentiles in microseconds, torch threads and the facts of the machine."""

from __future__ import annotations

import contextlib
import math
import os
import platform
import resource
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from importlib import metadata
from pathlib import Path

import torch


def latency_summary(times_s: Sequence[float]) -> dict[str, float]:
    """``median_us``, ``p90_us``, ``p99_us``, ``max_us`` [µs] of wall times in seconds (NaN when
    empty)."""
    if len(times_s) == 0:
        return {"median_us": math.nan, "p90_us": math.nan, "p99_us": math.nan, "max_us": math.nan}
    us = torch.tensor([t * 1e6 for t in times_s], dtype=torch.float64)
    q = torch.quantile(us, torch.tensor([0.5, 0.9, 0.99], dtype=torch.float64))
    return {
        "median_us": float(q[0]),
        "p90_us": float(q[1]),
        "p99_us": float(q[2]),
        "max_us": float(us.max()),
    }


def timed(fn: Callable, device=None) -> tuple[float, object]:
    """Wall time [s] of one call of ``fn`` and its result, CUDA synchronised around it."""
    sync = device is not None and torch.device(device).type == "cuda"
    if sync:
        torch.cuda.synchronize(device)
    start = time.perf_counter()
    out = fn()
    if sync:
        torch.cuda.synchronize(device)
    return time.perf_counter() - start, out


def best_of(fn: Callable, repeats: int, device=None) -> tuple[float, object]:
    """Shortest wall time [s] of ``repeats`` calls of ``fn`` and the last result."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    runs = [timed(fn, device) for _ in range(repeats)]
    return min(t for t, _ in runs), runs[-1][1]


@contextlib.contextmanager
def torch_threads(num: int | None) -> Iterator[int]:
    """The block with ``torch.set_num_threads(num)`` (``None``: unchanged), restored after."""
    before = torch.get_num_threads()
    if num is not None:
        if int(num) < 1:
            raise ValueError(f"threads must be >= 1, got {num}")
        torch.set_num_threads(int(num))
    try:
        yield torch.get_num_threads()
    finally:
        torch.set_num_threads(before)


def load_average() -> str:
    """The 1-minute load average of the machine, as text."""
    with contextlib.suppress(OSError):
        return f"{os.getloadavg()[0]:.2f}"
    return "unknown"


def _cpu_model() -> str:
    with contextlib.suppress(OSError), open("/proc/cpuinfo", encoding="utf-8") as fh:
        for line in fh:
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine() or "unknown"


def _version(dist: str) -> str:
    with contextlib.suppress(metadata.PackageNotFoundError):
        return metadata.version(dist)
    return "not installed"


def machine_info() -> dict[str, str]:
    """Peak RSS so far [MiB], machine, threads, load and library versions, as strings."""
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB (bytes on macOS)
    return {
        "peak_rss_mib": f"{peak / (1024.0 * 1024.0 if sys.platform == 'darwin' else 1024.0):.0f}",
        "cpu": _cpu_model(),
        "logical_cores": str(os.cpu_count()),
        "usable_cores": str(usable),
        "torch_threads": str(torch.get_num_threads()),
        "torch_interop_threads": str(torch.get_num_interop_threads()),
        "load_avg_1m_at_end": load_average(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        **{lib: _version(lib) for lib in ("numpy", "scipy", "cdpr_fk")},
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else "not available",
    }


def _rss_mib() -> float | None:
    """This process's resident memory now [MiB] (Linux ``/proc/self/statm``), or ``None``."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    return None


class _Sampler:
    start_mib: float | None = None
    peak_mib: float | None = None


@contextlib.contextmanager
def rss_sampler(interval_s: float = 0.01) -> Iterator[_Sampler]:
    """The resident memory [MiB] at the start of the block and its largest value inside it
    (``peak_mib``, sampled every ``interval_s`` by a thread; ``None`` where ``/proc`` does not
    tell)."""
    out, stop = _Sampler(), threading.Event()
    out.start_mib = out.peak_mib = _rss_mib()

    def sample():
        while not stop.wait(interval_s):
            now = _rss_mib()
            if now is not None and out.peak_mib is not None:
                out.peak_mib = max(out.peak_mib, now)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        yield out
    finally:
        stop.set()
        thread.join()
        now = _rss_mib()
        if now is not None and out.peak_mib is not None:
            out.peak_mib = max(out.peak_mib, now)
