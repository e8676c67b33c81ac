"""Benchmark harness (``scripts/benchmark.py``): timing, machine facts, the table, the parts.

It lives beside the script, outside the package, so no solver can import it.
:mod:`cdpr_bench.scipy_baseline` re-states the residual in numpy only to time what a scipy user would write; it is checked
against the torch model before every benchmark run.
"""

from .runner import PARTS, run_benchmark
from .system import machine_info, peak_rss_mib
from .table import COLUMNS, BenchRow, to_markdown, write_csv, write_report

__all__ = [
    "PARTS",
    "COLUMNS",
    "BenchRow",
    "machine_info",
    "peak_rss_mib",
    "run_benchmark",
    "to_markdown",
    "write_csv",
    "write_report",
]
