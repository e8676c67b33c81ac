"""The IGSP's fused Newton: its linear algebra against torch's, its step and driver (run
eagerly, and once compiled) against the eager Newton of the model, and when it applies."""

from __future__ import annotations

import pytest
import torch
from conftest import assert_close, load_robot

from cdpr_fk import CableRobot, RigidCable
from cdpr_fk.analysis.workspace import default_bounds, sample_points
from cdpr_fk.model import inverse_geometrico_static
from cdpr_fk.model.linalg import lu_solve_rows
from cdpr_fk.solvers import FusedNewton, igsp_fused, kernel_builder, set_kernel_policy

D = torch.float64


class EagerKernel:
    """The fused kernel's graph run eagerly (its plan's bind and pack, no compile)."""

    def __init__(self, robot, wrench: bool) -> None:
        plan = igsp_fused.igsp_kernel_for(robot, wrench).plan
        self.step = plan.bind(plan.numbers)
        self.pack = plan.pack
        self.calls = 0

    def __call__(self, state):
        self.calls += 1
        return self.step(*self.pack(*state), 1)


class EagerSpy:
    """``newton_iterations`` in the fused driver, counting the rows handed to it and the step
    budgets they had left."""

    def __init__(self, monkeypatch) -> None:
        self.rows, self.budgets = 0, []
        eager = igsp_fused.newton_iterations

        def spy(ctx, angles, t, threshold, max_iters):
            self.rows += angles.shape[0]
            self.budgets.append(max_iters)
            return eager(ctx, angles, t, threshold, max_iters)

        monkeypatch.setattr(igsp_fused, "newton_iterations", spy)


def _points(robot, n: int):
    pts = sample_points(default_bounds(robot), 0, n)
    return pts[:, :3], pts[:, 3]


def _tripod(craft4):
    """Three of craft4's cables (m = 3: the yaw is solved too)."""
    return CableRobot(craft4.exit_points[:3], craft4.anchor_points[:3], craft4.mass, RigidCable())


def _solve(robot, p, psi, newton, wrench=None):
    return inverse_geometrico_static(robot, p, psi, wrench=wrench, restart=False, newton=newton)


def _assert_same(robot, fused, eager, iterations_same: float):
    assert fused.converged.tolist() == eager.converged.tolist()
    both = fused.converged & eager.converged
    assert int(both.sum()) > 0
    assert_close(fused.poses[both], eager.poses[both], rtol=0, atol=1e-9)
    assert_close(fused.tensions[both], eager.tensions[both], rtol=0, atol=1e-7)
    assert float(fused.residual[both].max()) <= 1e-12 * robot.weight  # the IGSP's threshold
    same = (fused.iterations == eager.iterations).double().mean()
    assert float(same) >= iterations_same


def test_lu_solve_rows_is_torchs_solve(gen):
    a = torch.rand(6, 6, 300, generator=gen, dtype=D) - 0.5
    a[0, 0, :100] = 0.0  # a zero leading entry: only pivoting solves these
    a[:, :, 200:] = a[:, :, 200:] * torch.tensor([1e-8, 1, 1, 1, 1, 1e8], dtype=D)[:, None, None]
    b = torch.rand(6, 300, generator=gen, dtype=D)
    x, ok = lu_solve_rows([list(r.unbind(0)) for r in a.unbind(0)], list(b.unbind(0)))
    ref = torch.linalg.solve(a.permute(2, 0, 1), b.T)
    assert bool(ok.all())
    scale = ref.abs().amax(-1, keepdim=True)
    assert_close(torch.stack(x, -1) / scale, ref / scale, rtol=0, atol=1e-9)
    single = a.clone()
    single[5] = single[4]  # two equal rows: singular
    _, ok = lu_solve_rows([list(r.unbind(0)) for r in single.unbind(0)], list(b.unbind(0)))
    assert not bool(ok.any())


@pytest.mark.parametrize("case", ["craft4", "craft4_wrench", "craft8_measured", "tripod"])
def test_fused_driver_is_the_eager_newton(craft4, monkeypatch, case):
    # a working set of 64 slots for 600 rows: refills, then shrinks; the step run eagerly
    monkeypatch.setattr(igsp_fused, "SLOTS", 64)
    robot = {"craft4": craft4, "craft4_wrench": craft4, "tripod": _tripod(craft4)}.get(case)
    robot = load_robot(case) if robot is None else robot
    wrench = torch.tensor([1.0, -2.0, -70.0, 0.3, -0.2, 0.1], dtype=D) if "wrench" in case else None
    p, psi = _points(robot, 600)
    if case == "tripod":  # near the centre, where three cables hold it
        p = p * torch.tensor([0.3, 0.3, 1.0], dtype=D)
    kernel = EagerKernel(robot, wrench is not None)
    monkeypatch.setattr(FusedNewton, "kernel", lambda self, robot, wrench, batch: kernel)
    spy = EagerSpy(monkeypatch)
    fused = _solve(robot, p, psi, FusedNewton(), wrench)
    assert spy.rows == 0  # the kernel did all the work: no row went on eagerly
    assert kernel.calls > 600 // 64 + 10  # refills, then the slowest rows' calls
    eager = _solve(robot, p, psi, None, wrench)
    _assert_same(robot, fused, eager, 0.95)


def test_rows_with_a_singular_newton_matrix_go_on_eagerly(craft4, monkeypatch):
    # from the third call on, every other slot's Newton matrix is "singular": those rows go on
    # eagerly with the steps they have left (some taken in the kernel already)
    monkeypatch.setattr(igsp_fused, "SLOTS", 64)
    min_norm, calls = igsp_fused._min_norm, []

    def flaky(a, f):
        x, ok = min_norm(a, f)
        calls.append(1)
        return x, ok & ((torch.arange(ok.numel()) % 2 == 0) | (len(calls) < 3))

    monkeypatch.setattr(igsp_fused, "_min_norm", flaky)
    kernel = EagerKernel(craft4, False)
    monkeypatch.setattr(FusedNewton, "kernel", lambda self, robot, wrench, batch: kernel)
    spy = EagerSpy(monkeypatch)
    p, psi = _points(craft4, 300)
    fused = _solve(craft4, p, psi, FusedNewton())
    assert spy.rows > 30 and min(spy.budgets) < 50 - 1  # rows handed on after some steps
    eager = _solve(craft4, p, psi, None)
    _assert_same(craft4, fused, eager, 0.95)


def test_the_background_build_rebuilds_this_kernel(craft4):
    for wrench in (False, True):
        plan = igsp_fused.igsp_kernel_for(craft4, wrench).plan
        job = {**plan.job(), "name": plan.name}
        assert job["kind"] == "igsp_fused" and job["wrench"] is wrench
        assert kernel_builder.job_ref(job).plan.name == plan.name


def test_no_kernel_is_looked_for_when_off_or_for_a_small_batch(craft4, monkeypatch):
    looked = []
    monkeypatch.setattr(igsp_fused, "_kernel", lambda *args: looked.append(args))
    set_kernel_policy("auto")
    try:
        assert FusedNewton().kernel(craft4, False, igsp_fused.MIN_BATCH - 1) is None
        assert looked == []  # too small a batch: the eager Newton, nothing looked for
        FusedNewton().kernel(craft4, False, igsp_fused.MIN_BATCH)
        assert len(looked) == 1  # from MIN_BATCH on, the kernel is looked for
        set_kernel_policy("off")
        assert FusedNewton(build=True).kernel(craft4, False, 10_000) is None
        assert len(looked) == 1  # off: not even looked for
    finally:
        set_kernel_policy("off")


def test_no_kernel_without_one_on_disk(craft4, cache):
    set_kernel_policy("cached")
    try:
        assert FusedNewton().kernel(craft4, False, 10_000) is None
    finally:
        set_kernel_policy("off")
    assert list(cache.iterdir()) == []  # nothing built, no background build started


def test_where_no_kernel_applies():
    assert igsp_fused.igsp_kernel_for(load_robot("irma4u"), False) is None  # swivel pulleys
    assert igsp_fused.igsp_kernel_for(load_robot("craft4_sag"), False) is None


@pytest.mark.slow
def test_compiled_fused_kernel_is_the_eager_newton(craft4, cache, monkeypatch):
    # builds the kernel (about a minute with one trial a call): the compiled graph, its
    # dynamic working-set size (64 slots, then fewer) against the eager Newton
    monkeypatch.setattr(igsp_fused, "TRIALS", 1)
    monkeypatch.setattr(igsp_fused, "SLOTS", 64)
    p, psi = _points(craft4, 300)
    set_kernel_policy("cached")  # (the suite's policy is "off": no kernel at all)
    try:
        assert FusedNewton(threads=1, build=True).kernel(craft4, False, 300) is not None
        fused = _solve(craft4, p, psi, FusedNewton(threads=1))
    finally:
        set_kernel_policy("off")
    _assert_same(craft4, fused, _solve(craft4, p, psi, None), 0.95)
    assert len(list(cache.glob("igspfused_*.pt2"))) == 1
