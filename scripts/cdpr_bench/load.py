"""The benchmark's load: one other process keeping one core busy (a Python loop), bounded in time.

:func:`busy_process` starts it, waits until it loops, and kills it when the block ends, also on
errors and interrupts. The loop ends itself after ``max_s`` seconds, or as soon as its parent is
gone, so not even a killed benchmark leaves it running.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass

BUSY_LOOP = """\
import os, sys, time
end, parent = time.monotonic() + float(sys.argv[1]), os.getppid()
print("busy", flush=True)
while time.monotonic() < end and os.getppid() == parent:
    for _ in range(100_000):
        pass
"""


@dataclass
class LoadProcess:
    """The busy process of a :func:`busy_process` block: its ``Popen``, start time and (after
    the block) how long it ran [s] and its exit code (negative: the signal that stopped it)."""

    proc: subprocess.Popen
    started: float
    ran_s: float | None = None
    returncode: int | None = None

    @property
    def pid(self) -> int:
        return self.proc.pid

    def describe(self) -> str:
        """One line for the benchmark's system rows."""
        state = "running" if self.returncode is None else f"stopped, exit code {self.returncode}"
        ran = "" if self.ran_s is None else f", {self.ran_s:.1f} s"
        return f"one busy Python loop on one core (pid {self.pid}{ran}; {state})"


@contextlib.contextmanager
def busy_process(max_s: float = 1800.0) -> Iterator[LoadProcess]:
    """The block with one busy process (at most ``max_s`` [s]), killed when the block ends."""
    if not max_s > 0:
        raise ValueError(f"max_s must be > 0 [s], got {max_s!r}")
    cmd = [sys.executable, "-c", BUSY_LOOP, repr(float(max_s))]
    proc = subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL
    )
    load = LoadProcess(proc, time.perf_counter())
    try:
        if proc.stdout.readline().strip() != b"busy":  # it loops from here on
            raise RuntimeError(f"the load process did not start (exit code {proc.poll()})")
        yield load
    finally:
        if proc.poll() is None:
            proc.kill()
        load.returncode = proc.wait(timeout=60)
        load.ran_s = time.perf_counter() - load.started
        with contextlib.suppress(OSError):
            proc.stdout.close()
