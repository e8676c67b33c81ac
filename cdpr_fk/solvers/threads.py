"""Intra-op threads of a solve: one for small batches, the free cores for large ones.

torch runs a CPU op with ``torch.get_num_threads()`` OpenMP threads (by default one per core),
and each op with a parallel region waits for all of them at its end. The FK problems are small:
at ``B = 1`` a second thread only adds that wait, and when another process keeps a core busy,
the thread on that core is descheduled for whole time slices, and every op waits for it: a
small solve then takes many times longer than on one thread.

The solvers (:meth:`LevenbergMarquardt.solve <cdpr_fk.solvers.LevenbergMarquardt.solve>`, its
waypoints, :meth:`UFKNNSolver.solve_waypoint <cdpr_fk.solvers.UFKNNSolver.solve_waypoint>`) run
inside :func:`solver_threads`, which sets ``torch.set_num_threads`` for the duration of the solve
and restores the caller's setting afterwards, also on exceptions. The count follows the policy of
this module, :func:`set_thread_policy` (process-wide; :func:`thread_policy` for a block):

``"auto"`` (the default)
    ``B < 2 * ROWS_PER_THREAD`` rows: one thread. Larger batches:
    ``min(caller's torch threads, B // ROWS_PER_THREAD, free cores)``, at least one, where the
    free cores are the cores this process may run on (``os.sched_getaffinity``) less those that
    other processes keep busy (:class:`CpuMonitor`: a core counts as busy from
    ``BUSY_FRACTION`` of it on). So a busy core costs at most its share, never the slowdown
    above, and the caller's ``torch.set_num_threads`` stays the upper bound.
``"off"``
    the caller's setting for every solve (torch's own behaviour).
an integer ``k >= 1``
    ``k`` threads for every CPU solve.

Solves on other devices are left alone, and a solve inside another (nested
:func:`solver_threads`) keeps the outer count. torch's thread count is the calling thread's
(OpenMP's per-thread setting), so solves in several Python threads do not interfere. The C++
kernels of a graph compiled by ``torch.compile`` (``compile=True``) keep the thread count they
were compiled with (inductor writes it into them).
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import time
from collections.abc import Callable, Iterator
from typing import NamedTuple

import torch

__all__ = [
    "BUSY_FRACTION",
    "ROWS_PER_THREAD",
    "CpuMonitor",
    "ThreadChoice",
    "choose_threads",
    "free_cores",
    "get_thread_policy",
    "last_choice",
    "set_thread_policy",
    "solver_threads",
    "thread_policy",
]

ROWS_PER_THREAD = 512  # rows per intra-op thread; below 2x this a second thread does not pay
BUSY_FRACTION = 0.25  # a core that others use more than this fraction of counts as busy
_POLICIES = ("auto", "off")
_BUSY_FIELDS = (0, 1, 2, 5, 6, 7)  # /proc/stat: user nice system [idle iowait] irq softirq steal


def _check_policy(policy) -> str | int:
    if policy in _POLICIES:
        return policy
    if isinstance(policy, int) and not isinstance(policy, bool) and policy >= 1:
        return int(policy)
    raise ValueError(f"thread policy must be 'auto', 'off' or an integer >= 1, got {policy!r}")


_policy: str | int = "auto"


def set_thread_policy(policy: str | int = "auto") -> str | int:
    """Set how many intra-op threads the solvers use (see the module docstring); returns the
    previous policy. ``"auto"``: one thread for small batches, the free cores for large ones;
    ``"off"``: the caller's ``torch.get_num_threads()``; an integer ``k >= 1``: ``k``."""
    global _policy
    previous, _policy = _policy, _check_policy(policy)
    return previous


def get_thread_policy() -> str | int:
    """The current policy of :func:`set_thread_policy`."""
    return _policy


@contextlib.contextmanager
def thread_policy(policy: str | int) -> Iterator[str | int]:
    """:func:`set_thread_policy` for a block, the previous policy restored after it."""
    previous = set_thread_policy(policy)
    try:
        yield policy
    finally:
        set_thread_policy(previous)


def choose_threads(batch: int, cap: int, free: int | None = None, policy=None) -> int:
    """Threads for a CPU solve of ``batch`` rows under ``policy`` (default: the current one).

    ``cap``: the caller's ``torch.get_num_threads()``; ``free``: free cores (``None``: unknown,
    no limit). A pure function: :func:`solver_threads` measures ``free`` when it matters.
    """
    policy = _policy if policy is None else _check_policy(policy)
    if policy == "off":
        return int(cap)
    if policy != "auto":
        return policy
    if batch < 2 * ROWS_PER_THREAD or cap <= 1:
        return 1
    k = min(int(cap), batch // ROWS_PER_THREAD)
    return max(1, k if free is None else min(k, int(free)))


def _usable_cpus() -> set[int] | None:
    with contextlib.suppress(AttributeError, OSError):
        return set(os.sched_getaffinity(0))
    return None


class CpuMonitor:
    """Cores of this process's CPU set that other processes keep busy, read from ``/proc``.

    Over a recent window (a previous reading between ``min_window_s`` and ``max_age_s`` old):
    the busy time of the usable CPUs (``/proc/stat`` per CPU: user, nice, system, irq, softirq,
    steal) less this process's own CPU time, per second of wall time. Without a recent reading:
    the tasks running now (``procs_running``) less this process's running threads (where
    ``/proc`` shows a whole host, as in some containers, that first reading errs towards busy).
    A reading less than ``min_window_s`` after the last one returns the last value, the window
    growing. ``None`` where ``/proc/stat`` is missing (not Linux).
    """

    def __init__(
        self,
        stat_path: str = "/proc/stat",
        task_dir: str = "/proc/self/task",
        min_window_s: float = 0.1,
        max_age_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
        cpu_time: Callable[[], float] = time.process_time,
        cpus: set[int] | None = None,
    ) -> None:
        self.stat_path, self.task_dir = stat_path, task_dir
        self.min_window_s, self.max_age_s = float(min_window_s), float(max_age_s)
        self.clock, self.cpu_time = clock, cpu_time
        self.cpus = _usable_cpus() if cpus is None else set(cpus)
        self.source = ""  # "window" or "now": how the last value was measured
        self._lock = threading.Lock()
        self._base: tuple[float, float, float] | None = None  # (wall, busy, own) [s]
        self._busy: float | None = None
        self.ticks_per_s = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100

    def _read_stat(self) -> tuple[float, int] | None:
        """``(busy seconds of the usable CPUs since boot, tasks running now)``."""
        try:
            with open(self.stat_path, encoding="ascii") as fh:
                lines = fh.read().splitlines()
        except OSError:
            return None
        ticks, running = 0, 0
        for line in lines:
            name, *values = line.split()
            if name.startswith("cpu") and name[3:].isdigit():
                if self.cpus is None or int(name[3:]) in self.cpus:
                    ticks += sum(int(values[i]) for i in _BUSY_FIELDS if i < len(values))
            elif name == "procs_running":
                running = int(values[0])
        return ticks / self.ticks_per_s, running

    def _own_running(self) -> int:
        """This process's threads in state R (running or runnable), the caller among them."""
        count = 0
        with contextlib.suppress(OSError):
            for tid in os.listdir(self.task_dir):
                with contextlib.suppress(OSError), open(f"{self.task_dir}/{tid}/stat", "rb") as f:
                    text = f.read()
                    count += text[text.rfind(b")") + 2 : text.rfind(b")") + 3] == b"R"
        return max(count, 1)

    def busy_cores(self) -> float | None:
        """Cores' worth of CPU time that other processes use now (see the class docstring)."""
        with self._lock:
            wall = self.clock()
            if self._base is not None and wall - self._base[0] < self.min_window_s:
                return self._busy
            stat = self._read_stat()
            if stat is None:
                return None
            own, (busy, running) = self.cpu_time(), stat
            age = math.inf if self._base is None else wall - self._base[0]
            if age <= self.max_age_s:
                others = (busy - self._base[1] - (own - self._base[2])) / age
                self._busy, self.source = max(0.0, others), "window"
            else:
                self._busy, self.source = float(max(0, running - self._own_running())), "now"
            self._base = (wall, busy, own)
            return self._busy

    def free_cores(self) -> int | None:
        """Usable cores less the busy ones (a core busy from ``BUSY_FRACTION`` of it on)."""
        busy = self.busy_cores()
        if busy is None:
            return None
        usable = len(self.cpus) if self.cpus else (os.cpu_count() or 1)
        return max(0, usable - max(0, math.ceil(busy - BUSY_FRACTION)))


_MONITOR = CpuMonitor()


def free_cores() -> int | None:
    """Free cores of this process now (:class:`CpuMonitor`); ``None`` where unknown."""
    return _MONITOR.free_cores()


class ThreadChoice(NamedTuple):
    """One decision of :func:`solver_threads`: rows, threads, the caller's threads, free cores
    (``None``: not measured) and the policy."""

    batch: int
    threads: int
    caller_threads: int
    free_cores: int | None
    policy: str | int


_last: ThreadChoice | None = None
_local = threading.local()


def last_choice() -> ThreadChoice | None:
    """The last decision of :func:`solver_threads` in this process (``None`` before any)."""
    return _last


@contextlib.contextmanager
def solver_threads(batch: int, device=None) -> Iterator[int]:
    """The block with the policy's thread count for a solve of ``batch`` rows on ``device``.

    Sets ``torch.set_num_threads`` and restores the caller's count afterwards, also on
    exceptions; yields the count. No change on a non-CPU ``device`` or inside another
    :func:`solver_threads` block.
    """
    global _last
    before = torch.get_num_threads()
    if getattr(_local, "active", False) or torch.device(device or "cpu").type != "cpu":
        yield before
        return
    policy, free = _policy, None
    threads = choose_threads(batch, before, policy=policy)
    if policy == "auto" and threads > 1:
        free = free_cores()
        threads = choose_threads(batch, before, free, policy)
    _last = ThreadChoice(int(batch), threads, before, free, policy)
    _local.active = True
    try:
        if threads != before:
            torch.set_num_threads(threads)
        yield threads
    finally:
        _local.active = False
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)
