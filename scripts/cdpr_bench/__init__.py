"""The benchmark harness of ``scripts/benchmark.py``, beside the script so no solver imports it.

:mod:`~cdpr_bench.scipy_baseline` re-states the objective in numpy, as a scipy user would; it is
checked against the torch model before every run.
"""

from .load import busy_process
from .runner import LOAD_PARTS, OPTIONS, PARTS, run_benchmark
from .table import COLUMNS, BenchRow, to_markdown, write_csv, write_report

__all__ = ["COLUMNS", "OPTIONS", "PARTS", "BenchRow", "run_benchmark", "to_markdown"]
__all__ += ["LOAD_PARTS", "busy_process", "write_csv", "write_report"]
