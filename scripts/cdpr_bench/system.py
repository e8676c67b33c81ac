"""What the benchmark records about the run: peak memory, machine, library versions, threads."""

from __future__ import annotations

import os
import platform
import resource
import sys
from importlib import metadata

import torch

__all__ = ["peak_rss_mib", "cpu_model", "machine_info"]


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far [MiB] (``getrusage``; KiB on Linux)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    scale = 1.0 / (1024.0 * 1024.0) if sys.platform == "darwin" else 1.0 / 1024.0
    return peak * scale


def cpu_model() -> str:
    """The CPU model name (``/proc/cpuinfo`` on Linux, ``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def machine_info() -> dict[str, str]:
    """Machine and library description of the run, as strings.

    Keys: ``cpu``, ``logical_cores``, ``usable_cores`` (CPU affinity), ``torch_threads``,
    ``torch_interop_threads``, ``load_avg_1m_at_end`` (other work on the machine now),
    ``platform``, ``python``, ``torch``, ``numpy``, ``scipy``, ``cdpr_fk``, ``cuda`` (device name
    or ``"not available"``).
    """
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 0
    try:
        load = f"{os.getloadavg()[0]:.2f}"
    except OSError:
        load = "unknown"
    cuda = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "not available"
    return {
        "cpu": cpu_model(),
        "logical_cores": str(os.cpu_count()),
        "usable_cores": str(usable),
        "torch_threads": str(torch.get_num_threads()),
        "torch_interop_threads": str(torch.get_num_interop_threads()),
        "load_avg_1m_at_end": load,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "cdpr_fk": _version("cdpr_fk"),
        "cuda": cuda,
    }
