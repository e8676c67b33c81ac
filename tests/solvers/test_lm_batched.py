"""The LM's batch-last path for large batches: its model against the reference evaluation, its
linear algebra against torch's, its answers against the eager loop's, chunked against unchunked,
and when it applies."""

from __future__ import annotations

import math

import pytest
import torch
from conftest import assert_close, load_robot

from cdpr_fk import CableRobot, ElasticCable, LevenbergMarquardt, RigidCable, Status
from cdpr_fk.model import FKObjective, least_squares_tensions
from cdpr_fk.model.evaluation import evaluate, evaluate_batch_last
from cdpr_fk.model.linalg import (
    gram_batch_last,
    gram_rows,
    packed_lower,
    spd_solve_batch_last,
    spd_solve_rows,
)
from cdpr_fk.solvers import StoppingRule, lm_batched, thread_policy

D = torch.float64
ROUNDOFF = 1e-13  # relative to the largest entry: the same model, its operations reordered


def robot_variant(craft4, kind: str) -> CableRobot:
    """craft4 (elastic cables, centre of mass at P), with a centre of mass off P, or rigid."""
    if kind == "elastic":
        return craft4
    com = (0.01, -0.02, 0.03) if kind == "com" else None
    cable = RigidCable() if kind == "rigid" else ElasticCable(45e9, 0.7e-3)
    return CableRobot(craft4.exit_points, craft4.anchor_points, craft4.mass, cable, com=com)


def random_points(robot, n: int, gen):
    """Poses over the frame (angles up to 0.3 rad), tensions, lengths and wrenches at random."""
    box = torch.tensor([2.0, 1.6, 1.2], dtype=D)
    pos = torch.tensor([-1.0, -0.8, 0.6], dtype=D) + box * torch.rand(n, 3, generator=gen, dtype=D)
    ang = 0.3 * (2 * torch.rand(n, 3, generator=gen, dtype=D) - 1)
    t = 10.0 + 50.0 * torch.rand(n, robot.num_cables, generator=gen, dtype=D)
    lengths = 2.0 + torch.rand(n, robot.num_cables, generator=gen, dtype=D)
    wrench = 10.0 * torch.randn(n, 6, generator=gen, dtype=D)
    return torch.cat([pos, ang], -1), t, lengths, wrench


def feasible_problems(robot, n: int, gen):
    """Exactly solvable problems about the frame centre and first guesses +-3 cm, +-3 degrees."""
    pos = torch.tensor([0.0, 0.0, 1.2], dtype=D) + torch.tensor([0.8, 0.6, 0.5], dtype=D) * (
        2 * torch.rand(n, 3, generator=gen, dtype=D) - 1
    )
    pose = torch.cat([pos, 0.15 * (2 * torch.rand(n, 3, generator=gen, dtype=D) - 1)], -1)
    t = 10.0 + 30.0 * torch.rand(n, robot.num_cables, generator=gen, dtype=D)
    wrench = robot.dehomogenize((robot.wrench_matrix(pose) @ t[..., None])[..., 0])
    lengths = robot.unstrained_lengths(pose, t)
    scale = torch.tensor([0.03] * 3 + [math.radians(3.0)] * 3, dtype=D)
    guess = pose + scale * (2 * torch.rand(n, 6, generator=gen, dtype=D) - 1)
    return pose, lengths, wrench, guess, least_squares_tensions(robot, guess, wrench)


# ---------------------------------------------------------------------------- the model
@pytest.mark.parametrize("kind", ["elastic", "com", "rigid"])
@pytest.mark.parametrize("gravity", [False, True])
def test_batch_last_evaluation_is_the_reference_to_roundoff(craft4, gen, kind, gravity):
    robot = robot_variant(craft4, kind)
    pose, t, lengths, wrench = random_points(robot, 257, gen)
    wrench = None if gravity else wrench
    rho, jac = evaluate(robot, pose, t, lengths, wrench, mu=37.0)
    y = torch.cat([pose, t], -1).T.contiguous()
    w = None if wrench is None else wrench.T.contiguous()
    rho_bl, jac_bl = evaluate_batch_last(robot, y, lengths.T.contiguous(), w, mu=37.0)
    assert rho_bl.shape == (10, 257) and jac_bl.shape == (10, 10, 257)
    assert_close(rho_bl.T, rho, rtol=0, atol=ROUNDOFF * float(rho.abs().max()))
    assert_close(jac_bl.permute(2, 0, 1), jac, rtol=0, atol=ROUNDOFF * float(jac.abs().max()))


def test_swivel_pulleys_keep_the_eager_loop():
    robot = load_robot("irma4u")
    assert not lm_batched.applies(LevenbergMarquardt(robot), 1000, {}, None)
    with pytest.raises(ValueError, match="needs fixed exit points"):
        evaluate_batch_last(robot, torch.zeros(10, 3, dtype=D), torch.ones(4, 3, dtype=D))


# ---------------------------------------------------------------------------- linear algebra
def test_gram_and_cholesky_solve_against_torch(gen):
    n, batch = 10, 300
    jac = torch.randn(batch, 12, n, generator=gen, dtype=D)
    rho = torch.randn(batch, 12, generator=gen, dtype=D)
    packed, grad = gram_batch_last(jac.permute(1, 2, 0).contiguous(), rho.T.contiguous())
    rows, cols, columns = packed_lower(n, "cpu")
    jtj = jac.transpose(-1, -2) @ jac
    assert_close(packed.T, jtj[:, rows, cols], rtol=1e-14, atol=1e-12)
    assert_close(grad.T, (jac.transpose(-1, -2) @ rho[..., None])[..., 0], rtol=1e-14, atol=1e-12)
    assert [int(c[0]) for c in columns] == [j * (j + 3) // 2 for j in range(n)]  # diagonals
    x, ok = spd_solve_batch_last(packed, grad)
    assert bool(ok.all())
    assert_close(x.T, torch.linalg.solve(jtj, grad.T), rtol=1e-10, atol=1e-12)
    shift = torch.rand(n, batch, generator=gen, dtype=D)  # a damping on the diagonal
    before = packed.clone()
    x, ok = spd_solve_batch_last(packed, grad, shift=shift)
    damped = jtj + torch.diag_embed(shift.T)
    assert bool(ok.all()) and torch.equal(packed, before)  # the matrix itself is not changed
    assert_close(x.T, torch.linalg.solve(damped, grad.T), rtol=1e-10, atol=1e-12)


def test_cholesky_flags_matrices_that_are_not_positive_definite():
    a = torch.eye(3, dtype=D).repeat(4, 1, 1)
    a[1, 2, 2] = -1.0  # a negative pivot
    a[2, 1, 1] = 0.0  # a zero pivot
    a[3, 0, 0] = float("nan")
    rows, cols, _ = packed_lower(3, "cpu")
    _, ok = spd_solve_batch_last(a[:, rows, cols].T.contiguous(), torch.ones(3, 4, dtype=D))
    assert ok.tolist() == [True, False, False, False]


# ---------------------------------------------------------------------------- the solver
@pytest.mark.parametrize("kind", ["elastic", "rigid"])
def test_batch_last_answers_are_the_eager_loops(craft4, gen, kind):
    robot = robot_variant(craft4, kind)
    pose, lengths, wrench, guess, tens = feasible_problems(robot, 300, gen)
    fast = LevenbergMarquardt(robot)
    assert lm_batched.applies(fast, 300, {}, None)
    res = fast.solve(lengths, wrench, guess, tens)
    ref = LevenbergMarquardt(robot, compile=False).solve(lengths, wrench, guess, tens)
    assert res.status.tolist() == ref.status.tolist()
    assert bool(res.converged.all()), res.status_names
    assert int((res.iterations - ref.iterations).abs().max()) <= 1  # a test at its threshold
    assert_close(res.pose, ref.pose, rtol=0, atol=1e-11)
    assert_close(res.tensions, ref.tensions, rtol=0, atol=1e-8)
    assert_close(res.pose, pose, rtol=0, atol=1e-9)


def test_cold_starts_gravity_and_unreachable_rows_as_the_eager_loop(craft4, gen):
    robot = robot_variant(craft4, "rigid")
    _, lengths, _, _, _ = feasible_problems(robot, 300, gen)
    lengths[5] = 0.5  # no pose of a rigid robot reaches these
    fast = LevenbergMarquardt(robot).solve(lengths)
    ref = LevenbergMarquardt(robot, compile=False).solve(lengths)
    assert int(fast.status[5]) == int(ref.status[5]) == Status.UNREACHABLE
    # tens of iterations from the cold start: the last step may stop on the residual test in one
    # and on the step test in the other (both at roundoff), the same answers
    assert fast.converged.tolist() == ref.converged.tolist()
    assert int(fast.converged.sum()) >= 295
    ok = ref.converged
    assert_close(fast.pose[ok], ref.pose[ok], rtol=0, atol=1e-9)
    assert_close(fast.tensions[ok], ref.tensions[ok], rtol=0, atol=1e-6)


def test_chunked_equals_unchunked(craft4, gen, monkeypatch):
    pose, lengths, wrench, guess, tens = feasible_problems(craft4, 700, gen)
    guess[7] = guess[7] + torch.tensor([0.5, -0.4, 0.3, 0.4, 0.0, 0.5], dtype=D)  # a slow one
    lm = LevenbergMarquardt(craft4)
    whole = lm.solve(lengths, wrench, guess, tens)
    monkeypatch.setattr(lm_batched, "CHUNK", 128)  # at most 128 at once, refilled at 64
    monkeypatch.setattr(lm_batched, "TAIL", 8)
    chunked = lm.solve(lengths, wrench, guess, tens)
    assert chunked.status.tolist() == whole.status.tolist()
    assert chunked.iterations.tolist() == whole.iterations.tolist()
    assert int(whole.iterations[7]) > int(whole.iterations.median()) + 2
    assert_close(chunked.pose, whole.pose, rtol=0, atol=1e-12)
    assert_close(chunked.loss, whole.loss, rtol=0, atol=1e-20)


def test_time_limit_flags_every_unfinished_problem(craft4, gen, monkeypatch):
    _, lengths, wrench, guess, tens = feasible_problems(craft4, 300, gen)
    monkeypatch.setattr(lm_batched, "CHUNK", 64)
    lm = LevenbergMarquardt(craft4, stopping=StoppingRule(time_limit_s=1e-9))
    res = lm.solve(lengths, wrench, guess, tens)
    assert set(res.status.tolist()) == {int(Status.TIME_LIMIT)}
    assert not bool(res.converged.any())
    late = res.iterations == 0  # never started: returned at their first guess
    assert bool(late.any())
    assert_close(res.pose[late], guess[late], rtol=0, atol=0)


def test_when_the_batch_last_path_applies(craft4):
    lm = LevenbergMarquardt(craft4)
    assert lm_batched.applies(lm, lm_batched.MIN_BATCH, {}, None)
    assert not lm_batched.applies(lm, lm_batched.MIN_BATCH - 1, {}, None)  # small: eager/kernel
    assert not lm_batched.applies(lm, 1000, {"yaw": torch.zeros(1000, 1)}, None)  # sensors
    assert not lm_batched.applies(lm, 1000, {}, print)  # per-iteration callback
    assert not lm_batched.applies(LevenbergMarquardt(craft4, compile=False), 1000, {}, None)
    blocks = FKObjective(craft4).with_blocks([object.__new__(_Block)])
    assert not lm_batched.applies(LevenbergMarquardt(blocks), 1000, {}, None)


class _Block:
    name = "extra"


def test_two_threads_give_the_one_thread_answers(craft4, gen, monkeypatch):
    _, lengths, wrench, guess, tens = feasible_problems(craft4, 400, gen)
    monkeypatch.setattr(lm_batched, "CHUNK", 64)
    monkeypatch.setattr(lm_batched, "TAIL", 8)
    lm = LevenbergMarquardt(craft4)
    with thread_policy(1):
        one = lm.solve(lengths, wrench, guess, tens)
    torch.set_num_threads(3)
    try:
        with thread_policy(2):
            two = lm.solve(lengths, wrench, guess, tens)  # two parts of 200, each a thread
        assert torch.get_num_threads() == 3  # the caller's setting is back
    finally:
        torch.set_num_threads(1)
    assert two.status.tolist() == one.status.tolist()
    assert two.iterations.tolist() == one.iterations.tolist()
    assert_close(two.pose, one.pose, rtol=0, atol=1e-12)


def test_the_row_forms_of_the_linear_algebra_are_the_batch_last_ones(gen):
    # entry-by-entry J^T J, J^T rho and the damped Cholesky solve (the fused kernel's) to roundoff
    jac = torch.rand(14, 10, 300, generator=gen, dtype=D)
    rho = torch.rand(14, 300, generator=gen, dtype=D)
    shift = torch.rand(10, 300, generator=gen, dtype=D)
    a, g = gram_batch_last(jac, rho)
    a_rows, g_rows = gram_rows([list(r.unbind(0)) for r in jac.unbind(0)], rho.unbind(0))
    assert_close(torch.stack(a_rows), a, rtol=0, atol=1e-13 * float(a.abs().max()))
    assert_close(torch.stack(g_rows), g, rtol=0, atol=1e-13 * float(g.abs().max()))
    x, ok = spd_solve_batch_last(a, g, shift)
    x_rows, ok_rows = spd_solve_rows(a.unbind(0), g.unbind(0), shift.unbind(0))
    assert bool(ok.all()) and torch.equal(ok_rows, ok)
    assert_close(torch.stack(x_rows), x, rtol=0, atol=1e-12 * float(x.abs().max()))
