"""The compiled kernels (LM, UFKNN) against the eager code, their reference.

The kernels are built once per test session in a temporary cache (about a minute each); the
small-matrix forms they compile (cdpr_fk.model.linalg) are checked eagerly against LAPACK.
"""

from __future__ import annotations

import functools
import json
import logging
import os

import pytest
import torch
from conftest import ROOT, Recorder, compose_config, load_robot, run_script
from hydra.utils import instantiate

from cdpr_fk import LevenbergMarquardt, PathTracker, RigidCable, UFKNNSolver
from cdpr_fk.data import fixed_tension_ground_truth, spiral
from cdpr_fk.model import linalg
from cdpr_fk.model.evaluation import evaluate as robot_evaluate
from cdpr_fk.solvers import GaussNewton, StoppingRule, kernels, set_kernel_policy
from cdpr_fk.solvers.kernels import cache_dir, kernel_for, kernel_key
from cdpr_fk.solvers.ufknn import module as module_module
from cdpr_fk.solvers.ufknn import solver as solver_module

D = torch.float64
pytestmark = pytest.mark.xdist_group("kernels")  # one worker builds the session's kernels


@pytest.fixture
def compiling(monkeypatch):
    """Run the compiled forms of cdpr_fk.model.linalg eagerly."""
    monkeypatch.setattr(torch.compiler, "is_compiling", lambda: True)


@pytest.mark.parametrize("n", [10, 14])
def test_spd_solve_compiled_form_matches_lapack(compiling, n):
    gen = torch.Generator().manual_seed(n)
    x = torch.randn(6, n, n + 3, generator=gen, dtype=D)
    a = x @ x.transpose(-1, -2) + 1e-3 * torch.eye(n, dtype=D)
    a[3] = -a[3]  # not positive definite
    a[4, 2, 2] = float("nan")  # not finite
    a[5] = torch.diag(torch.logspace(-8, 8, n, dtype=D))  # badly scaled, still SPD
    b = torch.randn(6, n, generator=gen, dtype=D)
    got, ok = linalg.spd_solve(a, b)
    chol, info = torch.linalg.cholesky_ex(a)
    assert ok.tolist() == (info == 0).tolist() == [True, True, True, False, False, True]
    want = torch.cholesky_solve(b[..., None], chol)[..., 0]
    torch.testing.assert_close(got[ok], want[ok], rtol=1e-10, atol=0)


def test_matmul_compiled_form_matches(compiling):
    gen = torch.Generator().manual_seed(0)
    a, b = (
        torch.randn(5, 4, 3, generator=gen, dtype=D),
        torch.randn(5, 3, 6, generator=gen, dtype=D),
    )
    v, w = torch.randn(4, generator=gen, dtype=D), torch.randn(3, generator=gen, dtype=D)
    torch.testing.assert_close(linalg.matmul(a, b), a @ b, rtol=1e-14, atol=1e-15)
    torch.testing.assert_close(linalg.matmul(v, a), v @ a, rtol=1e-14, atol=1e-15)
    torch.testing.assert_close(linalg.matmul(a, w), a @ w, rtol=1e-14, atol=1e-15)


# ---------------------------------------------------------------------------- policy and keys
def test_policy_and_key(craft4_paper, monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="kernel policy must be one of"):
        set_kernel_policy("sometimes")
    monkeypatch.setenv("CDPR_FK_KERNEL_CACHE", str(tmp_path))
    assert cache_dir() == tmp_path
    lm = LevenbergMarquardt(craft4_paper)
    same = LevenbergMarquardt(craft4_paper.replace(mass=craft4_paper.mass))
    assert kernel_key(lm, False) == kernel_key(same, False)
    others = [
        kernel_key(lm, True),
        kernel_key(LevenbergMarquardt(craft4_paper.replace(mass=7.6)), False),
        kernel_key(LevenbergMarquardt(craft4_paper, mu=10.0), False),
        kernel_key(LevenbergMarquardt(craft4_paper, tol=1e-12), False),
    ]
    assert len({kernel_key(lm, False), *others}) == 5
    with pytest.raises(ValueError, match="compile must be 'auto', True or False"):
        LevenbergMarquardt(craft4_paper, compile="yes")


def test_cached_policy_without_kernel_solves_eagerly(craft4_paper, monkeypatch, tmp_path, caplog):
    monkeypatch.setenv("CDPR_FK_KERNEL_CACHE", str(tmp_path))
    monkeypatch.setattr(kernels, "compile_package", lambda *a: pytest.fail("nothing is built"))
    previous = set_kernel_policy("cached")
    try:
        lm = LevenbergMarquardt(craft4_paper, tol=1e-11)  # a key no other test builds
        lengths = craft4_paper.cable_lengths(torch.tensor([0.0, 0.0, 1.0, 0, 0, 0], dtype=D))
        with caplog.at_level(logging.INFO, logger="cdpr_fk.solvers.kernels"):
            res = lm.solve(lengths)
        assert "no compiled LM kernel" in caplog.text and bool(res.converged)
        assert lm._kernels == {(False, "cached"): None}
    finally:
        set_kernel_policy(previous)


def test_failed_build_falls_back_to_the_eager_loop(craft4_paper, monkeypatch, tmp_path, caplog):
    monkeypatch.setenv("CDPR_FK_KERNEL_CACHE", str(tmp_path))
    calls = []

    def broken(*args, **kwargs):
        calls.append(1)
        raise RuntimeError("no compiler here")

    monkeypatch.setattr(torch.export, "export", broken)
    lm = LevenbergMarquardt(craft4_paper, tol=1e-11, max_iters=999)
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.solvers.kernels"):
        assert kernel_for(lm, False, build=True) is None
    assert "could not compile the LM kernel for lm (robot craft4_paper)" in caplog.text
    assert "(RuntimeError: no compiler here): solving eagerly" in caplog.text
    failed = [p.name for p in tmp_path.iterdir()]
    assert failed == [f"lm_{kernel_key(lm, False)}.failed"]  # no half-written kernel
    kernels._loaded.clear()  # as a new process: the marker keeps it from trying again
    assert kernel_for(lm, False, build=True) is None and len(calls) == 1


def test_a_broken_kernel_file_is_set_aside(craft4_paper, monkeypatch, tmp_path, caplog):
    monkeypatch.setenv("CDPR_FK_KERNEL_CACHE", str(tmp_path))
    lm = LevenbergMarquardt(craft4_paper, tol=1e-11, max_iters=998)
    path = tmp_path / f"lm_{kernel_key(lm, False)}.pt2"
    path.write_bytes(b"PK\x03\x04 not a kernel")
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.solvers.kernels"):
        assert kernel_for(lm, False, build=False) is None
    assert "does not load" in caplog.text and not path.exists()
    assert path.with_suffix(".broken").is_file()


def test_a_solver_that_cannot_be_fingerprinted_solves_eagerly(craft4_paper, monkeypatch, tmp_path):
    monkeypatch.setenv("CDPR_FK_KERNEL_CACHE", str(tmp_path))
    lm = LevenbergMarquardt(craft4_paper, tol=1e-11, max_iters=997)
    lm.damping.initial = object()  # nothing the fingerprint knows
    assert kernel_for(lm, False, build=True) is None and not list(tmp_path.iterdir())


# ---------------------------------------------------------------------------- built kernels
@pytest.fixture(scope="module")
def kernel_env(tmp_path_factory):
    """The cache of this module's kernels and the "build" policy while it runs."""
    path = tmp_path_factory.mktemp("kernels")
    old_env, old_policy = os.environ.get("CDPR_FK_KERNEL_CACHE"), set_kernel_policy("build")
    os.environ["CDPR_FK_KERNEL_CACHE"] = str(path)
    yield path
    set_kernel_policy(old_policy)
    if old_env is None:
        del os.environ["CDPR_FK_KERNEL_CACHE"]
    else:
        os.environ["CDPR_FK_KERNEL_CACHE"] = old_env


@pytest.fixture(scope="module")
def spiral_gt(craft4_paper):
    return fixed_tension_ground_truth(craft4_paper, spiral())


def _solvers(robot, **kw):
    return LevenbergMarquardt(robot, **kw), LevenbergMarquardt(robot, compile=False, **kw)


def test_path_tracking_in_the_kernel_equals_the_eager_loop(kernel_env, craft4_paper, spiral_gt):
    lm, eager = _solvers(craft4_paper)
    gt = spiral_gt
    steps, results = {}, {}
    for name, solver in (("kernel", lm), ("eager", eager)):
        rec = Recorder()
        tracker = PathTracker(solver, callbacks=[rec])
        results[name] = tracker.track(gt.lengths, gt.wrenches, gt.poses[0], gt.tensions[0]).result
        steps[name] = [e[1:] for e in rec.events if e[0] == "step"]
    assert lm._kernels[(True, "build")] is not None  # the path's wrench: the kernel ran
    k, e = results["kernel"], results["eager"]
    assert k.status.tolist() == e.status.tolist() and bool(k.converged.all())
    assert k.iterations.tolist() == e.iterations.tolist()
    torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-12)
    torch.testing.assert_close(k.tensions, e.tensions, rtol=0, atol=1e-9)
    assert [s[:2] for s in steps["kernel"]] == [s[:2] for s in steps["eager"]]
    for (_, _, a), (_, _, b) in zip(steps["kernel"], steps["eager"], strict=True):
        assert a == pytest.approx(b, rel=1e-4, abs=1e-24)  # late steps: at roundoff


def test_single_solves_and_statuses_in_the_kernel(kernel_env, craft4_paper, spiral_gt):
    lm, eager = _solvers(craft4_paper)
    gt = spiral_gt
    gen = torch.Generator().manual_seed(7)
    n = 12
    lengths = gt.lengths[:n]
    init = gt.poses[:n] + 0.02 * torch.randn(n, 6, generator=gen, dtype=D)
    for kw in ({"init_pose": init}, {}):  # warm and cold starts
        e = eager.solve(lengths, gt.wrenches[:n], **kw)  # a batch: the eager loop
        for i in range(n):
            one = {k: v[i] for k, v in kw.items()}
            k = lm.solve(lengths[i], gt.wrenches[i], **one)  # one problem: the kernel
            assert k.status_names == e[i].status_names and bool(k.converged)
            assert abs(int(k.iterations) - int(e.iterations[i])) <= 1
            torch.testing.assert_close(k.pose, e.pose[i], rtol=0, atol=1e-10)
    assert lm._kernels[(True, "build")] is not None
    assert lm._kernels.keys() == {(True, "build")}  # batches never asked for one


def test_iteration_cap_and_time_limit_in_the_kernel(
    kernel_env, craft4_paper, spiral_gt, monkeypatch
):
    rigid = craft4_paper.replace(cable=RigidCable())  # lengths no pose reaches: decided up front
    lm, eager = _solvers(rigid, max_iters=5)  # the cap inside the second call of four steps
    gt = spiral_gt
    short = torch.full((4,), 0.05, dtype=D)
    for solver in (lm, eager):
        res = solver.solve(short, init_pose=gt.poses[0])
        assert res.status_names == ["UNREACHABLE"] and int(res.iterations) == 0
    far = gt.poses[:4] + torch.tensor([0.2, -0.2, 0.1, 0.2, -0.2, 0.3], dtype=D)
    for i in range(3):
        k = lm.solve(gt.lengths[i], init_pose=far[i])
        e = eager.solve(gt.lengths[i], init_pose=far[i])
        assert k.status_names == e.status_names == ["MAX_ITERATIONS"]
        assert int(k.iterations) == int(e.iterations) == 5
        torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-10)
    assert lm._kernels[(False, "build")] is not None
    # the time limit is checked between kernel calls: the same kernel
    timed = LevenbergMarquardt(rigid, max_iters=5, stopping=StoppingRule(time_limit_s=1e-9))
    assert kernel_key(timed, False) == kernel_key(lm, False)
    res = timed.solve(gt.lengths[0], init_pose=far[0])
    # checked after each call: the first call's four steps are taken (the eager loop stops at 1)
    assert res.status_names == ["TIME_LIMIT"] and int(res.iterations) == kernels.STEPS


def test_a_new_process_loads_the_kernel_from_disk(kernel_env, craft4_paper, spiral_gt):
    lm = LevenbergMarquardt(craft4_paper)
    gt = spiral_gt
    want = lm.solve(gt.lengths[3], gt.wrenches[3], init_pose=gt.poses[2])
    assert lm._kernels[(True, "build")] is not None
    code = (
        f"import sys; sys.path.insert(0, {str(ROOT / 'tests')!r})\n"
        "import json, torch\n"
        "from conftest import load_robot\n"
        "from cdpr_fk import LevenbergMarquardt\n"
        "from cdpr_fk.solvers import set_kernel_policy\n"
        "from cdpr_fk.data import fixed_tension_ground_truth, spiral\n"
        "set_kernel_policy('cached')\n"
        "robot = load_robot('craft4_paper')\n"
        "gt = fixed_tension_ground_truth(robot, spiral())\n"
        "lm = LevenbergMarquardt(robot)\n"
        "res = lm.solve(gt.lengths[3], gt.wrenches[3], init_pose=gt.poses[2])\n"
        "k = lm._kernels[(True, 'cached')]\n"
        "print(json.dumps({'kernel': None if k is None else str(k.path),"
        " 'pose': res.pose.tolist()}))\n"
    )
    script = kernel_env / "load.py"
    script.write_text(code)
    proc = run_script(script, cwd=kernel_env)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["kernel"] == str(lm._kernels[(True, "build")].path)
    assert "building" not in proc.stderr
    # (the new process computes the spiral with its own thread count: roundoff apart)
    torch.testing.assert_close(torch.tensor(out["pose"], dtype=D), want.pose, rtol=0, atol=1e-12)


def test_batches_and_sensor_solves_use_the_eager_loop(kernel_env, craft4_paper, monkeypatch):
    monkeypatch.setattr(kernels, "compile_package", lambda *a: pytest.fail("nothing is built"))
    lm = LevenbergMarquardt(craft4_paper, tol=1e-11)
    assert lm._kernel(1, torch.device("cpu"), False, {"inclinometer": torch.zeros(1, 2)}) is None
    assert lm._kernel(5, torch.device("cpu"), False, {}) is None
    eager = LevenbergMarquardt(craft4_paper, compile=False)
    assert eager._kernel(1, torch.device("cpu"), False, {}) is None


@pytest.mark.parametrize("name", ["craft4_paper", "craft8_measured"])
@pytest.mark.parametrize("with_wrench", [False, True])
def test_the_compiled_form_of_the_evaluation_matches_the_eager_one(name, with_wrench, monkeypatch):
    robot = load_robot(name)
    robot = robot.replace(com=[0.01, -0.02, 0.05])  # the gravity-torque columns too
    gen = torch.Generator().manual_seed(3)
    m = robot.num_cables
    pose = torch.tensor([0.1, -0.05, 1.0, 0.1, -0.2, 0.3], dtype=D) + 0.05 * torch.randn(
        5, 6, generator=gen, dtype=D
    )
    tensions = 20 + 10 * torch.rand(5, m, generator=gen, dtype=D)
    lengths = robot.cable_lengths(pose) + 1e-3
    wrench = torch.randn(5, 6, generator=gen, dtype=D) if with_wrench else None
    want = robot_evaluate(robot, pose, tensions, lengths, wrench)
    monkeypatch.setattr(torch.compiler, "is_compiling", lambda: True)
    got = robot_evaluate(robot, pose, tensions, lengths, wrench)
    for a, b in zip(got, want, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-13)


# ---------------------------------------------------------------------------- UFKNN's SGD kernel
def _ufknn(robot, **kw):
    cfg = compose_config("experiment=paper")
    return instantiate(cfg.solvers.ufknn, robot=robot, **kw)


def _track(solver, gt, n):
    rec = Recorder()
    path = PathTracker(solver, progress=False, callbacks=[rec]).track(
        gt.lengths[:n], gt.wrenches[:n], gt.poses[0], gt.tensions[0]
    )
    return path.result, [e[1:] for e in rec.events if e[0] == "step"]


def test_ufknn_sgd_in_the_kernel_equals_the_eager_loop(kernel_env, craft4_paper, spiral_gt):
    fast, eager = _ufknn(craft4_paper), _ufknn(craft4_paper, compile=False)
    (k, k_steps), (e, e_steps) = _track(fast, spiral_gt, 6), _track(eager, spiral_gt, 6)
    assert fast._kernels and all(v is not None for v in fast._kernels.values())
    assert not eager._kernels
    assert k.iterations.tolist() == e.iterations.tolist() and min(k.iterations[1:]) > 100
    assert k.status_names == e.status_names and bool(k.converged.all())
    torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-10)
    torch.testing.assert_close(k.tensions, e.tensions, rtol=0, atol=1e-7)
    assert [s[:2] for s in k_steps] == [s[:2] for s in e_steps]
    for (_, _, a), (_, _, b) in zip(k_steps, e_steps, strict=True):
        assert a == pytest.approx(b, rel=1e-9)
    for p, q in zip(fast.module.net.parameters(), eager.module.net.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=1e-10)
        assert p.grad is None


def test_ufknn_sgd_kernel_stops_at_its_cap(kernel_env, craft4_paper, spiral_gt):
    kw = {"warmup": "algorithm1", "warmup_max_steps": 21, "max_steps": 13}
    fast, eager = _ufknn(craft4_paper, **kw), _ufknn(craft4_paper, compile=False, **kw)
    (k, _), (e, _) = _track(fast, spiral_gt, 3), _track(eager, spiral_gt, 3)
    assert fast._kernels  # the same kernel as above (cap and threshold are inputs)
    assert k.iterations.tolist() == e.iterations.tolist()
    assert int(k.iterations[0]) == 21 and k.status_names[0] == "MAX_ITERATIONS"
    torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-10)


def test_the_ufknn_kernel_only_for_plain_sgd(craft4_paper, spiral_gt, monkeypatch):
    monkeypatch.setattr(kernels, "compile_package", lambda *a: pytest.fail("nothing is built"))
    previous = set_kernel_policy("build")
    try:
        adam = _ufknn(craft4_paper, optimizer=functools.partial(torch.optim.Adam, lr=1e-3))
        _track(adam, spiral_gt, 2)
        assert not adam._kernels
        frozen = _ufknn(craft4_paper, max_steps=3)
        frozen.start_path(spiral_gt.lengths[:2], spiral_gt.wrenches[:2], None, None)
        frozen.module.net.B.requires_grad_(False)
        assert frozen.module.sgd_rates(frozen._optimizer) is None
        with pytest.raises(ValueError, match="compile must be 'auto' or False"):
            UFKNNSolver(craft4_paper, compile="always")
    finally:
        set_kernel_policy(previous)


def test_ufknn_gauss_newton_in_the_kernel_equals_the_eager_loop(
    kernel_env, craft4_paper, spiral_gt
):
    for threshold in (0.0015, 1e-12):  # the paper's; roundoff (several steps per waypoint)
        kw = {"optimizer": functools.partial(GaussNewton, damping=1e-6), "threshold": threshold}
        fast, eager = _ufknn(craft4_paper, **kw), _ufknn(craft4_paper, compile=False, **kw)
        (k, k_steps), (e, e_steps) = _track(fast, spiral_gt, 8), _track(eager, spiral_gt, 8)
        assert any(key[0] == "gn" and v is not None for key, v in fast._kernels.items())
        assert k.iterations.tolist() == e.iterations.tolist() and bool(k.converged.all())
        torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-10)
        assert [s[:2] for s in k_steps] == [s[:2] for s in e_steps]
        if threshold < 1e-6:
            assert int(k.iterations[1:].max()) >= 2


class _EagerKernel:
    """A kernel stand-in: the block itself, run eagerly, that hands back its first step once."""

    def __init__(self, module, tries):
        self.module, self.tries, self.steps, self.calls = module, tries, kernels.GN_STEPS, 0

    def __call__(self, w, b, v, s_in, s_out, offset, x, lengths, lam, nu, thr, left, *wr):
        self.calls += 1
        out = list(
            self.module.gn_block(
                (w, b, v),
                (s_in, s_out, offset),
                x,
                lengths,
                lam,
                nu,
                thr,
                left,
                wr[0] if wr else None,
                self.steps,
                self.tries,
            )
        )
        if self.calls == 2:  # as if no trial of the kernel's were accepted at this step
            out[0], out[3], out[4] = v.clone(), lam.clone(), nu.clone()
            out[5], out[6] = torch.zeros_like(out[5]), torch.ones_like(out[6])
        return out


def test_a_step_the_gn_kernel_hands_back_is_taken_by_the_optimizer(
    craft4_paper, spiral_gt, monkeypatch
):
    previous = set_kernel_policy("build")
    try:
        fakes = []

        def fake(module, wrench, tries, build=None):
            fakes.append(_EagerKernel(module, tries))
            return fakes[-1]

        monkeypatch.setattr(solver_module, "gn_kernel_for", fake)
        kw = {"optimizer": functools.partial(GaussNewton), "threshold": 1e-12}
        fast, eager = _ufknn(craft4_paper, **kw), _ufknn(craft4_paper, compile=False, **kw)
        (k, k_steps), (e, e_steps) = _track(fast, spiral_gt, 4), _track(eager, spiral_gt, 4)
        assert fakes and fakes[0].calls > 2
        assert k.iterations.tolist() == e.iterations.tolist()
        assert [s[:2] for s in k_steps] == [s[:2] for s in e_steps]
        torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-12)
    finally:
        set_kernel_policy(previous)


@torch.no_grad()
def test_the_gn_block_hands_back_a_step_no_trial_accepts(craft4_paper, spiral_gt, monkeypatch):
    gt = spiral_gt
    solver = UFKNNSolver(craft4_paper, optimizer=functools.partial(GaussNewton), compile=False)
    solver.start_path(gt.lengths[:2], gt.wrenches[:2], gt.poses[0] + 0.05, gt.tensions[0])
    module, net = solver.module, solver.module.net
    x = solver._path[0][0]
    lam, nu = torch.full((1,), 1e-6, dtype=D), torch.full((1,), 2.0, dtype=D)
    thr, left = torch.tensor([1e-12], dtype=D), torch.tensor([5])
    args = (
        (net.W, net.B, net.V),
        net.scales(),
        x,
        gt.lengths[0],
        lam,
        nu,
        thr,
        left,
        gt.wrenches[0],
    )
    taken = module.gn_block(*args, 3, 2)
    assert int(taken[5]) == 3 and not bool(taken[6])  # every step accepted at its first trial
    real = linalg.spd_solve
    calls = []

    def failing_second_step(a, b):  # fails for both trials of step 2 (every trial is computed)
        calls.append(1)
        x_, ok = real(a, b)
        return x_, ok & (len(calls) not in (3, 4))

    monkeypatch.setattr(module_module, "spd_solve", failing_second_step)
    v, y, loss, lam_out, nu_out, n, stuck, history = module.gn_block(*args, 3, 2)
    assert int(n) == 1 and bool(stuck)
    one = module.gn_block(*args, 1, 2)  # the state after step 1 alone
    torch.testing.assert_close(v, one[0], rtol=0, atol=0)
    torch.testing.assert_close(lam_out, one[3], rtol=0, atol=0)  # the damping before step 2
    torch.testing.assert_close(nu_out, one[4], rtol=0, atol=0)
    assert float(loss) == float(one[2]) and float(history[1]) == float(one[2])
