"""The fused batch LM (one compiled call per iteration): its model against the reference
evaluation, its iteration against the batch-last path's, its driver's answers against the
batch-last path's, the fallback without a kernel, and (slow) the compiled kernel itself."""

from __future__ import annotations

import pytest
import torch
from conftest import assert_close
from test_lm_batched import feasible_problems, random_points, robot_variant

from cdpr_fk import LevenbergMarquardt, Status
from cdpr_fk.model import FKObjective
from cdpr_fk.model.evaluation import EvaluationTables, evaluate, evaluate_rows
from cdpr_fk.solvers import StoppingRule, kernels, lm_batched, lm_fused, set_kernel_policy

D = torch.float64
ROUNDOFF = 1e-13  # relative to the largest entry: the same model, its operations reordered


def dense(jac_rows):
    """A Jacobian of :func:`evaluate_rows` as ``(B, k, n)`` (its ``None`` entries 0)."""
    like = next(e for e in jac_rows[0] if e is not None)
    rows = [torch.stack([torch.zeros_like(like) if e is None else e for e in r]) for r in jac_rows]
    return torch.stack(rows).permute(2, 0, 1)


@pytest.mark.parametrize("kind", ["elastic", "com", "rigid"])
@pytest.mark.parametrize("gravity", [False, True])
def test_row_evaluation_is_the_reference_to_roundoff(craft4, gen, kind, gravity):
    robot = robot_variant(craft4, kind)
    pose, t, lengths, wrench = random_points(robot, 129, gen)
    wrench = None if gravity else wrench
    rho, jac = evaluate(robot, pose, t, lengths, wrench, mu=37.0)
    y = torch.cat([pose, t], -1).T.unbind(0)
    w = None if wrench is None else wrench.T.contiguous()
    tab = EvaluationTables.of(robot)
    rho_f, jac_f = evaluate_rows(robot, y, lengths.T.unbind(0), w, 37.0, tab)
    assert len(rho_f) == 10 and len(jac_f) == 10 and len(jac_f[0]) == 10
    assert_close(torch.stack(rho_f).T, rho, rtol=0, atol=ROUNDOFF * float(rho.abs().max()))
    assert_close(dense(jac_f), jac, rtol=0, atol=ROUNDOFF * float(jac.abs().max()))


def start_state(lm, lengths, wrench, guess, tens):
    """A working set of the batch-last path at its start, and the fused kernel's fresh state."""
    lm._active = lm.objective_for(())
    n = len(lengths)
    out = lm_batched._Answers(lengths, n, 10)
    work = lm_batched._admit(lm, (lengths, wrench, guess, tens), slice(0, n), True, out)
    y = work["y"]
    zero = torch.zeros_like
    fresh = torch.ones(y.shape[1], dtype=torch.bool)
    state = [y, zero(work["jtj"]), zero(y), zero(work["loss"]), work["lam"], work["nu"]]
    return work, [*state, work["its"], fresh, work["lhat"], work["wrench"]]


@pytest.mark.parametrize("kind", ["elastic", "rigid"])
@pytest.mark.parametrize("gravity", [False, True])
def test_fused_step_is_the_batch_last_iteration(craft4, gen, kind, gravity):
    robot = robot_variant(craft4, kind)
    _, lengths, wrench, guess, tens = feasible_problems(robot, 200, gen)
    lm = LevenbergMarquardt(FKObjective(robot, 37.0))
    work, state = start_state(lm, lengths, None if gravity else wrench, guess, tens)
    fresh = lm_fused.fused_step(lm, *state)  # the start: evaluation and tests only
    for k, i in (("y", 0), ("jtj", 1), ("grad", 2), ("loss", 3), ("its", 6)):
        scale = float(work[k].abs().max()) if k != "its" else 1.0
        assert_close(fresh[i], work[k], rtol=0, atol=ROUNDOFF * scale)
    assert fresh[7].tolist() == [0] * work["y"].shape[1]
    state = [*fresh[:7], torch.zeros_like(state[7]), *state[8:]]
    step = lm_fused.fused_step(lm, *state)
    status = lm_batched._iterate(lm, work)
    assert step[7].tolist() == status.tolist() and step[6].tolist() == work["its"].tolist()
    assert_close(step[4], work["lam"], rtol=1e-9, atol=0)  # the gain ratio of roundoff
    assert_close(step[3], work["loss"], rtol=1e-9, atol=1e-22)
    # the first step from a +-3 cm guess: the 10 x 10 solve's roundoff, amplified
    assert_close(step[0], work["y"], rtol=0, atol=1e-8)


class EagerKernel:
    """The fused step run eagerly, in place of a compiled kernel of ``slots`` slots (the
    driver's tests); ``calls`` counts the calls by size."""

    calls: dict = {}

    def __init__(self, lm, slots: int) -> None:
        self.lm, self.slots = lm, slots

    def __call__(self, state):
        assert all(x.shape[-1] == self.slots for x in state)
        EagerKernel.calls[self.slots] = EagerKernel.calls.get(self.slots, 0) + 1
        return list(lm_fused.fused_step(self.lm, *state))


def eager_kernels(small: bool):
    """A stand-in for :func:`lm_fused.fused_kernel`: the large kernel and, with ``small``, the
    small one."""

    def fused_kernel(lm, wrench, threads=1, slots=None):
        slots = lm_fused.SLOTS if slots is None else slots
        return EagerKernel(lm, slots) if small or slots == lm_fused.SLOTS else None

    return fused_kernel


@pytest.mark.parametrize("small", [True, False])
@pytest.mark.parametrize("kind", ["elastic", "rigid"])
def test_fused_driver_answers_are_the_batch_last_paths(craft4, gen, monkeypatch, kind, small):
    robot = robot_variant(craft4, kind)
    _, lengths, wrench, guess, tens = feasible_problems(robot, 300, gen)
    guess[7] = guess[7] + torch.tensor([0.5, -0.4, 0.3, 0.4, 0.0, 0.5], dtype=D)  # a slow one
    lm = LevenbergMarquardt(robot)
    ref = lm.solve(lengths, wrench, guess, tens)  # no kernel (policy off): batch-last eager
    monkeypatch.setattr(lm_fused, "SLOTS", 64)
    monkeypatch.setattr(lm_fused, "TAIL_SLOTS", 16)
    monkeypatch.setattr(lm_batched, "TAIL", 8)
    monkeypatch.setattr(lm_fused, "fused_kernel", eager_kernels(small))
    EagerKernel.calls = {}
    res = lm.solve(lengths, wrench, guess, tens)
    assert EagerKernel.calls[64] >= 300 // 64 and (16 in EagerKernel.calls) == small
    check_answers(res, ref)


def check_answers(res, ref):
    """``res`` are the batch-last path's answers ``ref`` to roundoff, with the same statuses."""
    assert res.status.tolist() == ref.status.tolist()
    assert bool(res.converged.all()), res.status_names
    assert int((res.iterations - ref.iterations).abs().max()) <= 1  # a test at its threshold
    assert_close(res.pose, ref.pose, rtol=0, atol=1e-12)
    assert_close(res.tensions, ref.tensions, rtol=0, atol=1e-8)


def test_fused_driver_cold_starts_and_unreachable_rows(craft4, gen, monkeypatch):
    robot = robot_variant(craft4, "rigid")
    _, lengths, _, _, _ = feasible_problems(robot, 200, gen)
    lengths[5] = 0.5  # no pose of a rigid robot reaches these
    lm = LevenbergMarquardt(robot)
    ref = lm.solve(lengths)
    monkeypatch.setattr(lm_fused, "SLOTS", 64)
    monkeypatch.setattr(lm_fused, "TAIL_SLOTS", 16)
    monkeypatch.setattr(lm_fused, "fused_kernel", eager_kernels(True))
    res = lm.solve(lengths)
    assert int(res.status[5]) == int(ref.status[5]) == Status.UNREACHABLE
    assert res.converged.tolist() == ref.converged.tolist()
    ok = ref.converged
    assert_close(res.pose[ok], ref.pose[ok], rtol=0, atol=1e-9)


def test_small_batches_run_the_small_kernel_alone(craft4, gen, monkeypatch):
    _, lengths, wrench, guess, tens = feasible_problems(craft4, 300, gen)
    lm = LevenbergMarquardt(craft4)
    ref = lm.solve(lengths, wrench, guess, tens)
    monkeypatch.setattr(lm_fused, "SLOTS", 1024)  # 300 problems: too few for it
    monkeypatch.setattr(lm_fused, "TAIL_SLOTS", 32)
    monkeypatch.setattr(lm_fused, "fused_kernel", eager_kernels(True))
    EagerKernel.calls = {}
    res = lm.solve(lengths, wrench, guess, tens)
    assert list(EagerKernel.calls) == [32]  # to the end, no eager tail
    check_answers(res, ref)


@pytest.mark.parametrize("policy", ["off", "cached"])
def test_no_fused_kernel_without_one_on_disk(craft4, tmp_path, monkeypatch, policy):
    monkeypatch.setenv("CDPR_FK_KERNEL_CACHE", str(tmp_path))
    set_kernel_policy(policy)
    try:
        lm = LevenbergMarquardt(craft4)
        assert lm_fused.fused_kernel(lm, False) is None
        ref = lm_fused.fused_kernel_for(lm, False)
        assert ref.state() in ("missing", "used") and not ref.path.exists()
    finally:
        set_kernel_policy("off")
    assert lm_fused.fused_kernel(LevenbergMarquardt(craft4, compile=False), False) is None
    assert list(tmp_path.iterdir()) == []  # nothing built, no background build started


@pytest.mark.slow
def test_compiled_fused_kernel_answers_are_the_batch_last_paths(craft4, gen, tmp_path, monkeypatch):
    # builds the kernel (minutes): the compiled graph against the batch-last eager path
    monkeypatch.setenv("CDPR_FK_KERNEL_CACHE", str(tmp_path))
    monkeypatch.setattr(lm_fused, "SLOTS", 128)
    monkeypatch.setattr(lm_batched, "TAIL", 8)
    _, lengths, wrench, guess, tens = feasible_problems(craft4, 300, gen)
    lm = LevenbergMarquardt(craft4)
    ref = lm.solve(lengths, wrench, guess, tens)
    assert kernels.build_kernel(lm_fused.fused_kernel_for(lm, True)) is not None
    set_kernel_policy("cached")  # the large kernel only: the last problems on the eager step
    try:
        assert lm_fused.fused_kernel(lm, True) is not None
        assert lm_fused.fused_kernel(lm, True, slots=lm_fused.TAIL_SLOTS) is None
        res = lm.solve(lengths, wrench, guess, tens)
    finally:
        set_kernel_policy("off")
    assert res.status.tolist() == ref.status.tolist()
    assert_close(res.pose, ref.pose, rtol=0, atol=1e-12)
    assert_close(res.tensions, ref.tensions, rtol=0, atol=1e-8)


def test_fused_driver_time_limit_flags_every_unfinished_problem(craft4, gen, monkeypatch):
    _, lengths, wrench, guess, tens = feasible_problems(craft4, 300, gen)
    monkeypatch.setattr(lm_fused, "SLOTS", 64)
    monkeypatch.setattr(lm_fused, "fused_kernel", eager_kernels(True))
    lm = LevenbergMarquardt(craft4, stopping=StoppingRule(time_limit_s=1e-9))
    res = lm.solve(lengths, wrench, guess, tens)
    assert set(res.status.tolist()) == {int(Status.TIME_LIMIT)}
    late = res.iterations == 0  # never started, or stopped at their start's evaluation
    assert int(late.sum()) >= 300 - 64
    assert_close(res.pose[64:], guess[64:], rtol=0, atol=0)


def test_a_kernel_call_runs_on_its_threads_and_restores_the_callers():
    # the kernel's OpenMP loop takes torch's thread count: set for the call, restored after
    seen = []

    class Loader:
        def boxed_run(self, inputs):
            seen.append((torch.get_num_threads(), len(inputs)))
            return inputs

    before = torch.get_num_threads()
    other = 2 if before != 2 else 1
    run = lm_fused.KernelRunner(Loader(), [torch.ones(1)], 8, threads=other)
    out = run([torch.zeros(2), torch.zeros(3)])
    assert seen == [(other, 3)] and len(out) == 3 and run.slots == 8
    assert torch.get_num_threads() == before


def test_the_element_wise_decision_is_the_stopping_rules_table(gen):
    # the fused step's StoppingRule.decide against initial / check (the table lookup)
    rule = StoppingRule()
    n = 4000
    scale = torch.tensor([rule.residual_tol, rule.unreachable_loss, 1.0], dtype=torch.float64)
    loss = scale[torch.randint(0, 3, (n,), generator=gen)] * 2.0 ** torch.randint(
        -2, 3, (n,), generator=gen
    )
    grad = rule.gradient_tol * 2.0 ** torch.randint(-2, 3, (n,), generator=gen).double()
    flag = [torch.rand(n, generator=gen) < 0.3 for _ in range(4)]
    assert (
        rule.decide(loss, grad, flag[0], None, None, None).tolist()
        == rule.initial(loss, grad, flag[0]).tolist()
    )
    got = rule.decide(loss, grad, None, *flag[1:])
    want = rule.check(loss, grad, *flag[1:])
    assert got.tolist() == want.tolist()
    assert len(set(want.tolist())) >= 5  # the precedence exercised, not one status
