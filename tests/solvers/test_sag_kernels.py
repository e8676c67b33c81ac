"""The compiled LM kernel of sagging robots (SaggingCable) against the eager loop, its reference.

The structure key names the cable law, so a sagging robot's kernel is never a straight robot's;
the robot's numbers, cable densities, ``g`` and ``mu`` are inputs (another sagging robot of the
same structure runs the same file). The fast tests bind numbers and run the traced block
eagerly and check the policies with a stand-in build process; the slow ones build skycam4's
kernel (with a wrench, by the real background builder) and compare answers along its spiral.
"""

from __future__ import annotations

import logging
import subprocess
import sys

import pytest
import torch
from conftest import ROOT, load_robot

from cdpr_fk import FKObjective, LevenbergMarquardt, PathTracker
from cdpr_fk.model import SaggingCable, least_squares_tensions
from cdpr_fk.model.sag_igsp import sag_inverse_kinematics, straight_twin
from cdpr_fk.model.structure import robot_numbers, robot_spec
from cdpr_fk.solvers import kernel_builder, kernels, set_kernel_policy
from cdpr_fk.solvers.kernels import _Block, kernel_for, stiffness_kernel_for

sys.path.insert(0, str(ROOT / "scripts"))
from cdpr_bench.sag_suite import sag_path  # noqa: E402 - the benchmark's path (scripts/)

D = torch.float64
POSE = torch.tensor([[4.0, -3.0, 15.0, 0.01, -0.02, 0.05]], dtype=D)


@pytest.fixture(scope="module")
def skycam4():
    return load_robot("skycam4")


def _other(robot):
    """The same structure, other numbers: points, mass, centre of mass, cables, drums, ``g``."""
    cable = SaggingCable(40e9, 0.009, [0.05, 0.07, 0.08, 0.06], drum_length=[0.0, 4.0, 8.0, 2.0])
    return robot.replace(
        exit_points=robot.exit_points * 0.9 + 0.5,
        anchor_points=robot.anchor_points * 1.2,
        mass=31.0,
        com=[0.02, -0.01, -0.1],
        cable=cable,
        gravity=9.7,
    )


def _state(robot, wrench: bool, seed=3):
    """A first LM state near a static pose of ``robot``: ``(y, lhat, lam, nu, it0[, w])``."""
    gen = torch.Generator().manual_seed(seed)
    ik = sag_inverse_kinematics(robot, POSE)
    assert bool(ik.converged.all())
    noise = torch.cat([0.05 * torch.randn(1, 6, generator=gen, dtype=D), ik.forces * 0.02], -1)
    y = torch.cat([ik.poses, ik.forces], -1) + noise
    w = robot.gravity_wrench(ik.poses) if wrench else None
    lam, nu = torch.tensor([1e-3], dtype=D), torch.tensor([2.0], dtype=D)
    return [y, ik.lengths, lam, nu, torch.zeros(1, dtype=torch.int64), *(() if w is None else (w,))]


def test_the_structure_key_names_the_cable_law(skycam4, cache, caplog):
    assert robot_spec(skycam4)[2] == "sagging"
    name = kernel_for(LevenbergMarquardt(skycam4), True).plan.name
    straight = kernel_for(LevenbergMarquardt(straight_twin(skycam4)), True).plan.name
    assert name != straight  # the same geometry and E A, massless: the straight model's kernel
    other = LevenbergMarquardt(FKObjective(_other(skycam4), 20.0), tol=1e-12)
    plan = kernel_for(other, True).plan
    assert plan.name == name  # numbers, densities, drums, g and mu are inputs
    assert plan.example[0].shape == (1, 6 + 2 * 4) and "table" not in plan.numbers
    torch.testing.assert_close(plan.numbers["density"], other.robot.cable._bound()[2])
    assert float(plan.numbers["gravity"]) == 9.7 and float(plan.numbers["mu"]) == 20.0
    assert kernel_for(LevenbergMarquardt(skycam4), False).plan.name != name  # no wrench
    numbers = robot_numbers(skycam4, True)
    assert set(numbers) == {
        "exit_points",
        *("anchor_points", "com", "weight", "r", "compliance", "drum", "density", "gravity"),
    }
    # no kernel for what has no sag code in a kernel: eager, as before
    with caplog.at_level(logging.INFO, logger="cdpr_fk.solvers.kernels"):
        assert kernel_for(LevenbergMarquardt(skycam4), True, ("load_cells",)) is None
        assert stiffness_kernel_for(skycam4, True) is None
    assert "no kernel for a sagging robot with sensor blocks ['load_cells']" in caplog.text
    assert "no kernel for a SaggingCable here" in caplog.text
    assert not list(cache.iterdir())


@pytest.mark.parametrize("wrench", [True, False])
def test_the_traced_sag_block_with_another_robots_numbers_is_that_robots_block(skycam4, wrench):
    plan = kernel_for(LevenbergMarquardt(skycam4), wrench).plan
    robot = _other(skycam4)
    other = LevenbergMarquardt(FKObjective(robot, 20.0), tol=1e-12)
    numbers = kernel_for(other, wrench).plan.numbers
    state = _state(robot, wrench)
    got = _Block(plan)(*state, *numbers.values())
    y, lhat, lam, nu, it0 = state[:5]
    want = other._block(y, lhat, state[5] if wrench else None, lam, nu, it0, plan.steps)
    assert len(got) == plan.outputs == 7
    assert float(want[1]) < float(other._begin(y, lhat, state[5] if wrench else None, {})[2])
    for a, b in zip(got, want[:7], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-14, atol=0)


class _FakeChild:
    """Stands in for the background build's process: records how it was started."""

    calls: list = []

    def __init__(self, args, **kwargs):
        self.args, self.kwargs, self.pid = args, kwargs, 0
        _FakeChild.calls.append(self)

    def wait(self, timeout=None):
        return 0

    def poll(self):
        return None


def test_a_missing_sag_kernel_solves_eagerly_at_once_and_builds_in_the_background(
    skycam4, cache, policy, monkeypatch
):
    monkeypatch.setattr(kernels, "compile_package", lambda *a: pytest.fail("built in-process"))
    monkeypatch.setattr(subprocess, "Popen", _FakeChild)
    monkeypatch.setattr(kernels, "_children", [])
    _FakeChild.calls = []
    policy("auto")
    y, lhat, *_, w = _state(skycam4, True)
    lm, eager = LevenbergMarquardt(skycam4), LevenbergMarquardt(skycam4, compile=False)
    res = lm.solve(lhat, w, init_pose=y[:, :6])
    want = eager.solve(lhat, w, init_pose=y[:, :6])
    assert bool(res.converged.all()) and res.status_names == want.status_names
    # the eager loop both times; LAPACK's results vary at roundoff with memory alignment
    torch.testing.assert_close(res.pose, want.pose, rtol=0, atol=1e-11)
    torch.testing.assert_close(res.cable_forces, want.cable_forces, rtol=1e-12, atol=1e-9)
    lm.solve(lhat, w, init_pose=y[:, :6])  # the same process: no second build
    assert len(_FakeChild.calls) == 1
    plan = kernel_for(lm, True).plan
    job = torch.load(_FakeChild.calls[0].args[3], weights_only=False)
    assert job["name"] == plan.name and job["kind"] == "lm"
    assert kernel_builder.job_ref(job).plan.name == plan.name  # the builder rebuilds this plan
    assert lm.kernel_states()[plan.what].startswith("building in the background (pid")


def test_cached_and_off_policies_build_no_sag_kernel(skycam4, cache, policy, monkeypatch):
    monkeypatch.setattr(kernels, "compile_package", lambda *a: pytest.fail("built in-process"))
    monkeypatch.setattr(subprocess, "Popen", lambda *a, **k: pytest.fail("a build started"))
    y, lhat, *_, w = _state(skycam4, True)
    for mode in ("cached", "off"):
        policy(mode)
        lm = LevenbergMarquardt(skycam4)
        assert bool(lm.solve(lhat, w, init_pose=y[:, :6]).converged.all())
        assert lm.kernel(True) is None
    assert not list(cache.iterdir())


# ---------------------------------------------------------------------------- a built kernel
@pytest.fixture(scope="module")
def sag_kernel(tmp_path_factory, skycam4):
    """skycam4's LM kernel (with a wrench) in a cache of its own, by the real background
    builder; then the policy "cached"."""
    path = tmp_path_factory.mktemp("sag_kernels")
    old_policy = set_kernel_policy("auto")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("CDPR_FK_KERNEL_CACHE", str(path))
        kernels._loaded.clear()
        try:
            before = len(kernels.wait_for_builds(timeout=900))  # other tests' builds first
            assert LevenbergMarquardt(skycam4).kernel(True) is None  # missing: its build starts
            codes = kernels.wait_for_builds(timeout=900)[before:]  # this build's alone
            set_kernel_policy("cached")
            yield {"path": path, "codes": codes}
        finally:
            set_kernel_policy(old_policy)
            kernels._loaded.clear()


slow = pytest.mark.slow


@slow
def test_the_background_build_wrote_the_sag_kernel(sag_kernel, skycam4):
    assert sag_kernel["codes"] == [0]
    files = sorted(p.suffix for p in sag_kernel["path"].iterdir() if not p.name.startswith("."))
    assert files == [".log", ".pt2", ".sha256"]
    assert LevenbergMarquardt(skycam4).kernel(True) is not None
    straight = LevenbergMarquardt(straight_twin(skycam4))
    assert straight.kernel(True) is None  # not the straight robot's: not on disk


@slow
def test_sag_path_tracking_in_the_kernel_equals_the_eager_loop(sag_kernel):
    robot, data, _ = sag_path("skycam4", 30)
    lm, eager = LevenbergMarquardt(robot), LevenbergMarquardt(robot, compile=False)
    out = {}
    for key, solver in (("kernel", lm), ("eager", eager)):
        tracker = PathTracker(solver, progress=False)
        out[key] = tracker.track(data.lengths, data.wrenches, data.poses[0]).result
    assert list(lm.kernel_states().values()) == ["used"]
    k, e = out["kernel"], out["eager"]
    assert k.status.tolist() == e.status.tolist() and bool(k.converged.all())
    assert (k.iterations - e.iterations).abs().max() <= 1  # a test at its threshold
    torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-10)  # 100 m: roundoff
    torch.testing.assert_close(k.cable_forces, e.cable_forces, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(k.exit_tensions, e.exit_tensions, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(k.pose, data.poses, rtol=0, atol=1e-9)


@slow
def test_a_sag_kernel_with_another_robots_numbers_equals_the_eager_loop(sag_kernel, skycam4):
    robot = _other(skycam4)
    objective = FKObjective(robot, 20.0)
    lm, eager = LevenbergMarquardt(objective), LevenbergMarquardt(objective, compile=False)
    assert lm.kernel(True).path == LevenbergMarquardt(skycam4).kernel(True).path
    for seed in range(3):
        y, lhat, *_, w = _state(robot, True, seed)
        t0 = least_squares_tensions(robot, y[:, :6], w)
        k = lm.solve(lhat[0], w[0], init_pose=y[0, :6], init_tensions=t0[0])
        e = eager.solve(lhat[0], w[0], init_pose=y[0, :6], init_tensions=t0[0])
        assert k.status_names == e.status_names and bool(k.converged)
        assert abs(int(k.iterations) - int(e.iterations)) <= 1
        torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-10)
        torch.testing.assert_close(k.cable_forces, e.cable_forces, rtol=1e-9, atol=1e-9)
