"""The solvers' intra-op threads (cdpr_fk.solvers.threads) and the benchmark's load process.

Nothing here is timed: the rule, the restoring of the caller's setting, the equality of results
under every policy, the /proc readings on fake files, and that the load process always stops.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import pytest
import torch
from conftest import ROOT, close

from cdpr_fk import LevenbergMarquardt
from cdpr_fk.data import fixed_tension_ground_truth, spiral
from cdpr_fk.solvers import UFKNNSolver, get_thread_policy, set_thread_policy, thread_policy
from cdpr_fk.solvers.threads import (
    BUSY_FRACTION,
    ROWS_PER_THREAD,
    CpuMonitor,
    choose_threads,
    free_cores,
    last_choice,
    solver_threads,
)

sys.path.insert(0, str(ROOT / "scripts"))
import cdpr_bench.load as bench_load  # noqa: E402
import cdpr_bench.runner as bench_runner  # noqa: E402
from cdpr_bench.load import BUSY_LOOP, busy_process  # noqa: E402
from cdpr_bench.suites import random_feasible_problems  # noqa: E402

BIG = 2 * ROWS_PER_THREAD  # the smallest batch that may get a second thread


@pytest.fixture
def two_threads():
    """The caller runs torch with 2 intra-op threads (conftest sets 1), restored afterwards."""
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    yield 2
    torch.set_num_threads(before)


# ---------------------------------------------------------------------- the rule
@pytest.mark.parametrize(
    "batch, cap, free, policy, expected",
    [
        (1, 8, None, "auto", 1),  # B = 1: one thread, whatever the cores
        (1, 8, 8, "auto", 1),
        (BIG - 1, 8, 8, "auto", 1),  # small batches: one thread
        (BIG, 8, None, "auto", 2),  # ROWS_PER_THREAD rows per thread
        (100 * ROWS_PER_THREAD, 8, None, "auto", 8),  # the caller's setting is the cap
        (100 * ROWS_PER_THREAD, 8, 3, "auto", 3),  # at most the free cores
        (100 * ROWS_PER_THREAD, 8, 0, "auto", 1),  # every core busy: still one
        (100 * ROWS_PER_THREAD, 1, None, "auto", 1),
        (1, 8, 0, "off", 8),  # off: the caller's setting
        (1, 8, 0, 3, 3),  # an integer: that many
    ],
)
def test_choose_threads(batch, cap, free, policy, expected):
    assert choose_threads(batch, cap, free, policy) == expected


def test_policy_functions():
    assert get_thread_policy() == "auto"  # the default
    assert set_thread_policy("off") == "auto"
    try:
        assert get_thread_policy() == "off"
        assert set_thread_policy(2) == "off" and get_thread_policy() == 2
    finally:
        set_thread_policy("auto")
    with pytest.raises(RuntimeError, match="inside"), thread_policy(1):
        assert get_thread_policy() == 1
        raise RuntimeError("inside")
    assert get_thread_policy() == "auto"
    for bad in ("fast", 0, -1, 1.5, True, None):
        with pytest.raises(ValueError, match="thread policy must be"):
            set_thread_policy(bad)
    assert get_thread_policy() == "auto"


# ---------------------------------------------------------------------- the context manager
def test_solver_threads_sets_and_restores(two_threads):
    with solver_threads(1) as k:
        assert k == 1 == torch.get_num_threads()
    assert torch.get_num_threads() == 2
    choice = last_choice()
    assert (choice.batch, choice.threads, choice.caller_threads) == (1, 1, 2)
    assert choice.free_cores is None  # not measured: the answer is one thread anyway


def test_solver_threads_restores_after_an_exception(two_threads):
    with pytest.raises(ZeroDivisionError), solver_threads(1):
        assert torch.get_num_threads() == 1
        torch.set_num_threads(3)  # even a change inside the block is undone
        _ = 1 / 0
    assert torch.get_num_threads() == 2


def test_nested_and_non_cpu_blocks_keep_the_count(two_threads):
    with solver_threads(1):
        with solver_threads(10 * BIG) as inner:
            assert inner == 1 == torch.get_num_threads()
        assert torch.get_num_threads() == 1
    with solver_threads(1, torch.device("meta")) as k:
        assert k == 2 == torch.get_num_threads()
    with thread_policy("off"), solver_threads(1) as k:
        assert k == 2 == torch.get_num_threads()
    with thread_policy(1), solver_threads(10 * BIG) as k:
        assert k == 1 == torch.get_num_threads()
    assert torch.get_num_threads() == 2


def test_large_batches_measure_the_free_cores(two_threads, monkeypatch):
    free = free_cores()  # this machine's: a number of cores, or None off Linux
    assert free is None or 0 <= free <= (os.cpu_count() or 1)
    threads_module = sys.modules["cdpr_fk.solvers.threads"]
    for measured, expected in ((1, 1), (2, 2), (0, 1)):  # one busy core: one thread, never 0
        monkeypatch.setattr(threads_module, "free_cores", lambda m=measured: m)
        with solver_threads(10 * BIG) as k:
            assert k == expected
        choice = last_choice()
        assert choice.batch == 10 * BIG and choice.threads == k and choice.policy == "auto"
        assert choice.free_cores == measured
        assert torch.get_num_threads() == 2


# ---------------------------------------------------------------------- the solvers
def _waypoint_path(robot, n=3):
    gt = fixed_tension_ground_truth(robot, spiral(n))
    return gt, (gt.lengths, gt.wrenches, gt.poses[0], gt.tensions[0])


def test_lm_runs_one_thread_at_b1_and_keeps_the_callers(craft4, two_threads):
    gt, path = _waypoint_path(craft4)
    lm = LevenbergMarquardt(craft4)
    seen = []
    lm.start_path(*path)
    res = lm.solve_waypoint(1, lambda it, loss: seen.append(torch.get_num_threads()))
    assert bool(res.converged) and seen and set(seen) == {1}
    assert torch.get_num_threads() == 2
    lm.solve(gt.lengths[1], gt.wrenches[1], init_pose=gt.poses[0])
    assert last_choice().threads == 1 and torch.get_num_threads() == 2


def test_lm_restores_the_callers_threads_after_an_exception(craft4, two_threads):
    _, path = _waypoint_path(craft4)
    lm = LevenbergMarquardt(craft4)
    lm.start_path(*path)

    def fail(iteration, loss):
        raise KeyboardInterrupt  # e.g. a user's Ctrl-C inside a callback

    with pytest.raises(KeyboardInterrupt):
        lm.solve_waypoint(1, fail)
    assert torch.get_num_threads() == 2


def test_ufknn_waypoints_run_one_thread(craft4, two_threads):
    _, path = _waypoint_path(craft4)
    solver = UFKNNSolver(craft4, hidden=8, max_steps=3, warmup_max_steps=3, threshold=0.0)
    seen = []
    solver.start_path(*path)
    solver.solve_waypoint(0, lambda step, loss, index: seen.append(torch.get_num_threads()))
    assert seen and set(seen) == {1}
    assert torch.get_num_threads() == 2


@pytest.mark.parametrize("batch", [1, BIG])
def test_results_are_the_same_under_every_policy(craft4, two_threads, gen, batch):
    probs = random_feasible_problems(craft4, batch, gen)
    args = (probs.truth.lengths, probs.truth.wrenches)
    kw = dict(init_pose=probs.init_pose, init_tensions=probs.init_tensions)
    lm = LevenbergMarquardt(craft4)
    results = {}
    for policy in ("auto", "off", 1, 2):
        with thread_policy(policy):
            results[policy] = lm.solve(*args, **kw)
            assert torch.get_num_threads() == 2
    ref = results["off"]  # what the solver did before the thread rule: torch's 2 threads
    assert bool(ref.converged.all())
    for res in results.values():
        torch.testing.assert_close(res.pose, ref.pose, **close(torch.float64))
        torch.testing.assert_close(res.tensions, ref.tensions, atol=1e-9, rtol=1e-12)
        assert torch.equal(res.converged, ref.converged)
        assert float((res.iterations - ref.iterations).abs().max()) <= 1


# ---------------------------------------------------------------------- the /proc readings
def _fake_proc(tmp_path, cpu_ticks, running, task_states):
    stat = tmp_path / "stat"
    lines = ["cpu  1 2 3 4 5 6 7 8 0 0"]  # the total line is not read
    for cpu, busy in enumerate(cpu_ticks):
        # user nice system idle iowait irq softirq steal: busy split over the busy fields
        lines.append(f"cpu{cpu} {busy - 3} 1 1 {10**6} 50 0 1 0 0 0")
    lines += [f"procs_running {running}", "procs_blocked 0"]
    stat.write_text("\n".join(lines) + "\n")
    tasks = tmp_path / "task"
    for tid, state in enumerate(task_states):
        (tasks / str(tid)).mkdir(parents=True, exist_ok=True)
        (tasks / str(tid) / "stat").write_text(f"{tid} (py thon (x)) {state} 1 2 3\n")
    return str(stat), str(tasks)


class _Clock:
    def __init__(self):
        self.wall, self.cpu = 100.0, 10.0


def test_cpu_monitor_first_reading_counts_running_tasks(tmp_path):
    stat, tasks = _fake_proc(tmp_path, [1000, 2000], running=3, task_states="RSR")
    clock = _Clock()
    mon = CpuMonitor(stat, tasks, clock=lambda: clock.wall, cpu_time=lambda: clock.cpu, cpus={0, 1})
    assert mon.busy_cores() == 1.0 and mon.source == "now"  # 3 running, 2 of them ours
    assert mon.free_cores() == 1  # within min_window_s: the same reading


def test_cpu_monitor_window_subtracts_this_process(tmp_path):
    clock = _Clock()
    stat, tasks = _fake_proc(tmp_path, [1000, 2000], running=1, task_states="R")
    mon = CpuMonitor(stat, tasks, clock=lambda: clock.wall, cpu_time=lambda: clock.cpu, cpus={0, 1})
    assert mon.busy_cores() == 0.0 and mon.source == "now"
    per_s = 1.0 / mon.ticks_per_s  # seconds per tick
    # one second later: 1.5 s of busy CPU time on the two CPUs, 0.5 s of it this process's
    clock.wall += 1.0
    clock.cpu += 0.5
    _fake_proc(tmp_path, [1000 + round(0.5 / per_s), 2000 + round(1.0 / per_s)], 9, "R")
    assert mon.busy_cores() == pytest.approx(1.0) and mon.source == "window"
    assert mon.free_cores() == 1
    # a reading within min_window_s keeps the value and lets the window grow
    clock.wall += mon.min_window_s / 2
    _fake_proc(tmp_path, [10**6, 10**6], 9, "R")
    assert mon.busy_cores() == pytest.approx(1.0)
    # after max_age_s without a reading: the running tasks now (9, one of them ours)
    clock.wall += mon.max_age_s + 1.0
    assert mon.busy_cores() == 8.0 and mon.source == "now" and mon.free_cores() == 0


def test_cpu_monitor_reads_only_the_usable_cpus(tmp_path):
    clock = _Clock()
    stat, tasks = _fake_proc(tmp_path, [1000, 2000], running=1, task_states="R")
    mon = CpuMonitor(stat, tasks, clock=lambda: clock.wall, cpu_time=lambda: clock.cpu, cpus={0})
    mon.busy_cores()
    clock.wall += 1.0
    _fake_proc(tmp_path, [1000, 2000 + 10 * mon.ticks_per_s], 1, "R")  # cpu1: not ours
    assert mon.busy_cores() == 0.0 and mon.free_cores() == 1
    # a core that others use less than BUSY_FRACTION of still counts as free
    clock.wall += 1.0
    _fake_proc(tmp_path, [1000 + math.floor(0.9 * BUSY_FRACTION * mon.ticks_per_s), 0], 1, "R")
    assert 0.0 < mon.busy_cores() < BUSY_FRACTION and mon.free_cores() == 1


def test_cpu_monitor_without_proc(tmp_path):
    mon = CpuMonitor(str(tmp_path / "missing"), str(tmp_path / "none"), cpus={0, 1})
    assert mon.busy_cores() is None and mon.free_cores() is None


# ---------------------------------------------------------------------- the benchmark's load
def test_busy_process_rejects_a_bad_bound():
    with pytest.raises(ValueError, match="max_s must be > 0"):
        with busy_process(0):
            pass


@pytest.mark.slow
def test_busy_process_runs_and_is_killed():
    with busy_process(120) as load:
        assert load.proc.poll() is None and load.returncode is None
        assert "running" in load.describe()
    assert load.proc.poll() is not None and load.returncode == load.proc.returncode
    assert load.ran_s > 0 and "stopped" in load.describe()


@pytest.mark.slow
def test_busy_process_is_killed_on_errors():
    with pytest.raises(RuntimeError, match="benchmark failed"), busy_process(120) as load:
        raise RuntimeError("benchmark failed")
    assert load.proc.poll() is not None


@pytest.mark.slow
def test_busy_loop_ends_itself():
    proc = subprocess.run(
        [sys.executable, "-c", BUSY_LOOP, "0.05"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0 and proc.stdout == "busy\n"


@pytest.fixture
def started(monkeypatch):
    """Every busy process the benchmark starts (other subprocesses pass unrecorded)."""
    procs, popen = [], subprocess.Popen

    def record(cmd, *args, **kwargs):
        proc = popen(cmd, *args, **kwargs)
        procs.extend([proc] if BUSY_LOOP in cmd else [])
        return proc

    monkeypatch.setattr(bench_load.subprocess, "Popen", record)
    return procs


def _tiny(craft4, **kwargs):
    path = fixed_tension_ground_truth(craft4, spiral(3))
    return bench_runner.run_benchmark(
        craft4,
        path,
        lambda rob, **o: LevenbergMarquardt(rob, **o),
        tol=1e-10,
        parts=["latency", "batched"],
        latency={"repeats": 1, "scipy_methods": ["lm"]},
        batched={"batch_sizes": [1, 4], "repeats": 1, "scipy_batch_sizes": []},
        **kwargs,
    )


@pytest.mark.slow
def test_run_benchmark_under_load_side_by_side(craft4, started):
    rows = _tiny(craft4, load=True, load_max_s=120)
    assert len(started) == 2 and all(p.poll() is not None for p in started)  # one per part
    timed = [r for r in rows if r.part != "system"]
    assert [r.condition for r in timed] == ["quiet", "load"] * (len(timed) // 2)
    for quiet, load in zip(timed[::2], timed[1::2], strict=True):
        assert (quiet.part, quiet.solver, quiet.batch) == (load.part, load.solver, load.batch)
        assert quiet.vs_quiet is None and load.vs_quiet == load.median_us / quiet.median_us
    facts = {r.case: r.note for r in rows if r.part == "system"}
    assert "stopped" in facts["load_process_latency"] and facts["thread_policy"] == "auto"
    assert {(r.solver, r.batch) for r in timed if r.part == "batched"} == {("lm", 1), ("lm", 4)}


@pytest.mark.slow
def test_run_benchmark_stops_the_load_process_on_errors(craft4, started, monkeypatch):
    part = bench_runner._part

    def fail_under_load(run, name, b1_threads, condition, facts):
        if condition == "load":
            raise RuntimeError("a part failed under load")
        return part(run, name, b1_threads, condition, facts)

    monkeypatch.setattr(bench_runner, "_part", fail_under_load)
    with pytest.raises(RuntimeError, match="failed under load"):
        _tiny(craft4, load=True, load_max_s=120)
    assert len(started) == 1 and started[0].poll() is not None


def test_run_benchmark_without_load_starts_nothing(craft4, started):
    rows = _tiny(craft4)
    assert started == [] and {r.condition for r in rows if r.part != "system"} == {"quiet"}
