"""The compiled kernels (LM, UFKNN) against the eager code, their reference.

A kernel is specialised on the structure (cables, routing, cable law, wrench or not, sensor
blocks, damping class, network width) and takes every number as an input: the tests build six
kernels — one fixed-exit elastic LM (with a wrench, by the real background builder) and its
stiffness, one swivel-pulley rigid LM (without) for lengths alone and one with every sensor,
UFKNN's SGD and Gauss–Newton steps — in two module fixtures on two xdist workers,
and check every other robot, ``mu`` and setting against the eager loop with those same files.
The rest runs eagerly (the small-matrix forms the kernels compile, the numbers' binding, the
policies, the background build's start with a stand-in process).
"""

from __future__ import annotations

import contextlib
import functools
import gc
import hashlib
import json
import logging
import os
import shutil
import subprocess
import sys
import zipfile

import pytest
import torch
import yaml
from conftest import ROOT, Recorder, assert_close, compose_config, load_robot, run_script
from hydra.utils import instantiate

from cdpr_fk import UFKNN, FKObjective, LevenbergMarquardt, PathTracker, UFKNNSolver
from cdpr_fk.analysis import physical_flags, validity
from cdpr_fk.analysis.validity import _stiffness
from cdpr_fk.calibration import calibrate, robot_yaml
from cdpr_fk.data import fixed_tension_ground_truth, load_recording, simulate_recording, spiral
from cdpr_fk.experiment import kernel_note
from cdpr_fk.model import least_squares_tensions, linalg, sensor_blocks
from cdpr_fk.model.evaluation import evaluate as robot_evaluate
from cdpr_fk.model.stiffness import stiffness_matrix
from cdpr_fk.model.structure import objective_from_numbers, robot_numbers, robot_spec
from cdpr_fk.solvers import (
    FactorDamping,
    GaussNewton,
    StoppingRule,
    kernel_builder,
    kernels,
    set_kernel_policy,
)
from cdpr_fk.solvers.damping import NielsenDamping
from cdpr_fk.solvers.kernels import _Block, cache_dir, kernel_for
from cdpr_fk.solvers.ufknn import optim as optim_module
from cdpr_fk.solvers.ufknn import solver as solver_module
from cdpr_fk.solvers.ufknn.module import UFKNNModule

D = torch.float64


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


# ---------------------------------------------------------------------------- structure, numbers
def _other(robot):
    """``robot`` with other numbers (points, mass, centre of mass, sensor deviations; pulley
    radii): the same structure, as another design or a calibrated robot would be."""
    gen = torch.Generator().manual_seed(11)
    changes = {
        "exit_points": robot.exit_points
        + 0.03 * torch.randn(robot.exit_points.shape, generator=gen, dtype=D),
        "anchor_points": robot.anchor_points * 1.05,
        "mass": robot.mass * 1.4,
        "com": [0.01, -0.015, -0.03],
        "sensors": {"lengths": 3e-3, "swivels": 0.01, "load_cells": 20.0},
    }
    if robot.pulleys is not None:
        specs = [
            None if s is None else {**s, "radius": s["radius"] * 1.2} for s in robot.pulleys.specs
        ]
        changes["pulleys"] = specs
    return robot.replace(**changes)


@pytest.mark.parametrize("name", ["craft4_paper", "irma4u"])
@pytest.mark.parametrize("gravity", [False, True])
def test_an_objective_from_another_robots_numbers_evaluates_as_that_robot(name, gravity, compiling):
    robot = load_robot(name)
    other = _other(robot)
    assert robot_spec(other) == robot_spec(robot)
    numbers = {**robot_numbers(other, gravity), "mu": torch.tensor(7.0, dtype=D)}
    clone = objective_from_numbers(FKObjective(robot), numbers, gravity)
    gen = torch.Generator().manual_seed(5)
    pose = torch.tensor([0.05, -0.02, 0.8, 0.05, -0.04, 0.1], dtype=D) + 0.02 * torch.randn(
        3, 6, generator=gen, dtype=D
    )
    tensions = 20 + 10 * torch.rand(3, robot.num_cables, generator=gen, dtype=D)
    lengths = other.cable_lengths(pose) + 1e-3
    wrench = None if gravity else torch.randn(3, 6, generator=gen, dtype=D)
    want = robot_evaluate(other, pose, tensions, lengths, wrench, mu=7.0)
    got = clone.residuals_and_jacobian(pose, tensions, lengths, wrench)
    for a, b in zip(got, want, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-13)


def test_one_kernel_per_structure_not_per_number(craft4_paper, cache):
    name = kernel_for(LevenbergMarquardt(craft4_paper), False).plan.name
    irma = load_robot("irma4u")
    same = [
        LevenbergMarquardt(_other(craft4_paper)),  # another design, mass, centre of mass
        LevenbergMarquardt(FKObjective(craft4_paper, 10.0)),
        LevenbergMarquardt(craft4_paper, tol=1e-12, max_iters=7),
        LevenbergMarquardt(craft4_paper, stopping=StoppingRule(residual_tol=1e-3)),
        LevenbergMarquardt(craft4_paper, damping=NielsenDamping(initial=1e-6)),
    ]
    assert {kernel_for(lm, False).plan.name for lm in same} == {name}
    others = [
        kernel_for(LevenbergMarquardt(craft4_paper), True),  # a wrench: other code
        kernel_for(LevenbergMarquardt(craft4_paper.replace(cable=irma.cable)), False),  # rigid
        kernel_for(LevenbergMarquardt(craft4_paper, damping=FactorDamping()), False),
        kernel_for(LevenbergMarquardt(irma), False),  # swivel pulleys
        kernel_for(LevenbergMarquardt(load_robot("craft8_measured")), False),  # 8 cables
    ]
    assert len({name, *(ref.plan.name for ref in others)}) == 6
    # the damping's factors and mu are inputs too
    factor = kernel_for(LevenbergMarquardt(craft4_paper, damping=FactorDamping(up=3.0)), False)
    assert factor.plan.name == others[2].plan.name
    assert float(factor.plan.numbers["damping.up"]) == 3.0
    assert float(kernel_for(same[1], False).plan.numbers["mu"]) == 10.0


def _lm_state(robot, gen, wrench: bool):
    pose = torch.tensor([[0.02, -0.01, 0.9, 0.02, -0.03, 0.05]], dtype=D)
    lhat = robot.cable_lengths(pose + 0.01 * torch.randn(1, 6, generator=gen, dtype=D))
    w = torch.tensor([[0.5, -0.3, -robot.weight, 0.02, 0.01, 0.0]], dtype=D) if wrench else None
    y = torch.cat([pose, least_squares_tensions(robot, pose, w)], -1)
    lam, nu = torch.tensor([1e-3], dtype=D), torch.tensor([2.0], dtype=D)
    return [y, lhat, lam, nu, torch.zeros(1, dtype=torch.int64), *(() if w is None else (w,))]


@pytest.mark.parametrize("name, wrench", [("craft4_paper", True), ("irma4u", False)])
def test_the_traced_block_with_another_solvers_numbers_is_that_solvers_block(name, wrench):
    robot = load_robot(name)
    plan = kernel_for(LevenbergMarquardt(robot), wrench).plan
    other = LevenbergMarquardt(
        FKObjective(_other(robot), 20.0), tol=1e-12, damping=NielsenDamping()
    )
    numbers = kernel_for(other, wrench).plan.numbers
    state = _lm_state(robot, torch.Generator().manual_seed(2), wrench)
    got = _Block(plan)(*state, *numbers.values())
    y, lhat, lam, nu, it0 = state[:5]
    want = other._block(y, lhat, state[5] if wrench else None, lam, nu, it0, plan.steps)
    assert len(got) == plan.outputs == 7  # the kernel hands back no normal matrix
    for a, b in zip(got, want[:7], strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


SENSORS = ("swivels", "inclinometer", "yaw", "load_cells")


def test_one_sensor_kernel_per_set_of_sensor_blocks():
    irma = load_robot("irma4u")
    lm = LevenbergMarquardt(irma)
    name = kernel_for(lm, False, SENSORS).plan.name
    same = [
        kernel_for(lm, False, SENSORS[::-1]),  # the blocks' order is the objective's
        kernel_for(
            LevenbergMarquardt(FKObjective(_other(irma), 3.0)), False, SENSORS
        ),  # deviations
    ]
    assert {ref.plan.name for ref in same} == {name}
    others = [
        kernel_for(lm, False),
        kernel_for(lm, False, ("swivels",)),
        kernel_for(lm, False, ("swivels", "load_cells")),
        kernel_for(lm, True, SENSORS),
    ]
    assert len({name, *(ref.plan.name for ref in others)}) == 5
    numbers = same[1].plan.numbers  # the deviations are inputs, in the robot's units
    assert float(numbers["sensor_std.lengths"]) == 3e-3
    assert float(numbers["sensor_std.swivels"]) == 0.01
    assert float(numbers["sensor_std.load_cells"]) == 20.0
    assert "sensor_std.swivels" not in kernel_for(lm, False).plan.numbers
    assert "sensors" in kernel_for(lm, False, SENSORS).plan.job()
    assert "sensors swivels, inclinometer, yaw, load_cells" in same[0].plan.what


def _readings(robot, pose, tensions, gen, names=SENSORS):
    """Sensor readings of ``robot`` at ``pose`` (1, 6) / ``tensions``, with some noise."""
    out = {}
    for block in sensor_blocks(names):
        value = block.predict(robot, pose, tensions, False)[0]
        out[block.name] = value + 0.01 * torch.randn(value.shape, generator=gen, dtype=D)
    return out


@pytest.mark.parametrize("sensors", [SENSORS, ("swivels", "load_cells")])
def test_the_traced_sensor_block_with_another_solvers_numbers_is_that_solvers_block(sensors):
    robot = load_robot("irma4u")
    plan = kernel_for(LevenbergMarquardt(robot), False, sensors).plan
    other = LevenbergMarquardt(FKObjective(_other(robot), 20.0), tol=1e-12)
    numbers = kernel_for(other, False, sensors).plan.numbers
    gen = torch.Generator().manual_seed(4)
    state = _lm_state(robot, gen, False)
    meas = _readings(other.robot, state[0][:, :6], state[0][:, 6:], gen, sensors)
    order = [b.name for b in other.objective_for(sensors)[0].extra_blocks]
    got = _Block(plan)(*state, *(meas[k] for k in order), *numbers.values())
    y, lhat, lam, nu, it0 = state
    other._active = other.objective_for(sensors)
    want = other._block(y, lhat, None, lam, nu, it0, plan.steps, meas)
    for a, b in zip(got, want[:7], strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


@pytest.mark.parametrize("name, wrench", [("craft4_paper", True), ("irma4u", False)])
def test_the_traced_stiffness_with_another_robots_numbers_is_that_robots(name, wrench, compiling):
    robot = load_robot(name)
    other = _other(robot)
    plan = kernels.stiffness_kernel_for(robot, wrench).plan
    numbers = kernels.stiffness_kernel_for(other, wrench).plan.numbers
    pose = torch.tensor([[0.02, -0.03, 0.9, 0.02, -0.01, 0.05]], dtype=D)
    w = torch.tensor([[0.3, -0.2, -other.weight, 0.01, 0.0, 0.0]], dtype=D) if wrench else None
    t = least_squares_tensions(other, pose, w)
    lengths = other.unstrained_lengths(pose, t)
    state = [pose, t, lengths, *(() if w is None else (w,))]
    got = _Block(plan)(*state, *numbers.values())
    want = stiffness_matrix(other, pose, t, lengths, w)
    for a, b in zip(got[:2], want[:2], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-9)
    if want[2] is not None:  # rigid cables: the taut cables' length gradients too
        assert_close(got[2], want[2])


def test_the_stiffness_kernel_cache_lets_a_robot_go(craft4_paper, cache, policy):
    policy("cached")
    robot = craft4_paper.replace(mass=3.3)
    pose = torch.tensor([0.02, -0.03, 0.9, 0.02, -0.01, 0.05], dtype=D)
    t = least_squares_tensions(robot, pose, None)
    physical_flags(robot, pose, t, robot.unstrained_lengths(pose, t))  # no kernel: eager
    assert robot in validity._STIFFNESS_KERNELS
    before = len(validity._STIFFNESS_KERNELS)
    del robot
    gc.collect()
    assert len(validity._STIFFNESS_KERNELS) == before - 1  # the plan holds no reference to it


# ---------------------------------------------------------------------------- policies
def _lengths(robot):
    return robot.cable_lengths(torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype=D))


class _FakeChild:
    """Stands in for the background build's process: records how it was started."""

    calls: list = []

    def __init__(self, args, **kwargs):
        self.args, self.kwargs, self.pid = args, kwargs, os.getpid()
        _FakeChild.calls.append(self)

    def wait(self, timeout=None):
        return 0

    def poll(self):
        return None  # still running


def test_a_missing_kernel_solves_eagerly_at_once_and_builds_in_the_background(
    craft4_paper, cache, policy, monkeypatch, caplog
):
    monkeypatch.setattr(kernels, "compile_package", lambda *a: pytest.fail("built in-process"))
    monkeypatch.setattr(subprocess, "Popen", _FakeChild)
    monkeypatch.setattr(kernels, "_children", [])  # the stand-in is waited for by nobody
    _FakeChild.calls = []
    policy("auto")
    lm, eager = LevenbergMarquardt(craft4_paper), LevenbergMarquardt(craft4_paper, compile=False)
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.solvers.kernels"):
        res = lm.solve(_lengths(craft4_paper))
        again = lm.solve(_lengths(craft4_paper))  # the same process: no second build
    want = eager.solve(_lengths(craft4_paper))
    assert bool(res.converged) and res.status_names == want.status_names
    torch.testing.assert_close(res.pose, want.pose, rtol=0, atol=1e-14)
    torch.testing.assert_close(again.pose, want.pose, rtol=0, atol=1e-14)
    assert len(_FakeChild.calls) == 1
    child = _FakeChild.calls[0]
    assert child.args[1] == "-c" and "cdpr_fk.solvers.kernel_builder" in child.args[2]
    assert "os.nice(19)" in child.args[2] and "LOCK_EX" in child.args[2]
    assert child.kwargs["start_new_session"] and child.kwargs["env"]["CDPR_FK_KERNELS"] == "build"
    name = kernel_for(lm, False).plan.name
    job = torch.load(child.args[3], weights_only=False)
    assert job["name"] == name and job["kind"] == "lm" and job["mu"] == lm.mu
    assert (cache / f"{name}.building").is_file()
    assert "solving eagerly; building in the background (pid" in caplog.text
    what = kernel_for(lm, False).plan.what
    assert lm.kernel_states()[what].startswith("building in the background (pid")
    assert "Compiled kernels: not all were on disk" in kernel_note(lm.kernel_states())
    assert kernel_note({what: "used"}) == ""
    # another process asking while the build starts (its marker young) starts none
    kernels._loaded.clear()
    kernels._spawned.clear()
    LevenbergMarquardt(craft4_paper).solve(_lengths(craft4_paper))
    assert len(_FakeChild.calls) == 1
    # a marker nobody holds, older than a minute, is a build that died: built again
    kernels._loaded.clear()
    kernels._spawned.clear()
    marker = cache / f"{name}.building"
    os.utime(marker, (marker.stat().st_atime - 120, marker.stat().st_mtime - 120))
    LevenbergMarquardt(craft4_paper).solve(_lengths(craft4_paper))
    assert len(_FakeChild.calls) == 2


def test_a_background_build_that_fails_leaves_its_reason(craft4_paper, cache, policy):
    lm = LevenbergMarquardt(craft4_paper)
    plan = kernel_for(lm, False).plan
    job = cache / f"{plan.name}.job"
    torch.save({**plan.job(), "name": "lm_" + "0" * 32}, job)  # a job of other code
    (cache / f"{plan.name}.building").touch()
    assert kernel_builder.main([str(job)]) == 1
    assert "no longer matches this code" in (cache / f"{plan.name}.failed").read_text()
    assert not job.exists() and not (cache / f"{plan.name}.building").exists()
    policy("auto")  # later solves see the failure and start no build
    assert lm.kernel(False) is None and "failed before" in lm.kernel_states()[plan.what]


def test_cached_and_off_policies_build_nothing(craft4_paper, cache, policy, monkeypatch, caplog):
    monkeypatch.setattr(kernels, "compile_package", lambda *a: pytest.fail("built in-process"))
    monkeypatch.setattr(subprocess, "Popen", lambda *a, **k: pytest.fail("a build started"))
    with pytest.raises(ValueError, match="kernel policy must be one of"):
        set_kernel_policy("sometimes")
    assert cache_dir() == cache
    for mode in ("cached", "off"):
        policy(mode)
        lm = LevenbergMarquardt(craft4_paper)
        with caplog.at_level(logging.INFO, logger="cdpr_fk.solvers.kernels"):
            assert bool(lm.solve(_lengths(craft4_paper)).converged)
        assert lm.kernel(False) is None
    assert "missing (policy 'cached'" in caplog.text and not list(cache.iterdir())


def test_failed_build_falls_back_to_the_eager_loop(craft4_paper, cache, monkeypatch, caplog):
    calls = []

    def broken(*args, **kwargs):
        calls.append(1)
        raise RuntimeError("no compiler here")

    monkeypatch.setattr(torch.export, "export", broken)
    lm = LevenbergMarquardt(craft4_paper)
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.solvers.kernels"):
        assert lm.kernel(False, build=True) is None
    assert "could not compile the LM kernel for lm (robot craft4_paper)" in caplog.text
    assert "(RuntimeError: no compiler here): solving eagerly" in caplog.text
    name = kernel_for(lm, False).plan.name
    assert [p.name for p in cache.iterdir()] == [f"{name}.failed"]  # no half-written kernel
    kernels._loaded.clear()  # as a new process: the marker keeps it from trying again
    assert LevenbergMarquardt(craft4_paper).kernel(False, build=True) is None and len(calls) == 1


def _record_digest(path, content=None):
    """Record the SHA-256 of ``content`` (default: the file's) for the kernel file ``path``, as
    a build does."""
    content = path.read_bytes() if content is None else content
    kernels._digest_path(path).write_text(f"{hashlib.sha256(content).hexdigest()}  {path.name}\n")


def test_a_broken_kernel_file_is_set_aside(craft4_paper, cache, policy, caplog):
    policy("cached")
    lm = LevenbergMarquardt(craft4_paper)
    path = cache / f"{kernel_for(lm, False).plan.name}.pt2"
    path.write_bytes(b"PK\x03\x04 not a kernel")
    _record_digest(path)  # intact as built: it does not load
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.solvers.kernels"):
        assert lm.kernel(False) is None
    assert f"at {path} does not load (Failed to initialize zip archive" in caplog.text
    assert f"moved aside to {path.stem}.broken; solving eagerly" in caplog.text
    assert not path.exists() and path.with_suffix(".broken").is_file()
    caplog.clear()
    kernels._loaded.clear()
    path.mkdir()  # a folder where the file should be
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.solvers.kernels"):
        assert lm.kernel(False) is None
    assert f"at {path} is not a file; moved aside to {path.stem}.broken" in caplog.text
    assert not path.exists() and path.with_suffix(".broken").is_dir()


def test_a_kernel_file_without_its_recorded_digest_is_not_loaded(
    craft4_paper, cache, policy, caplog
):
    policy("cached")
    lm = LevenbergMarquardt(craft4_paper)
    path = cache / f"{kernel_for(lm, False).plan.name}.pt2"
    for record in (None, "not a digest\n", f"{'0' * 64}  another.pt2\n"):
        path.write_bytes(b"PK\x05\x06" + bytes(18))  # an empty zip: loading it is not tried
        if record is not None:
            kernels._digest_path(path).write_text(record)
        kernels._loaded.clear()
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="cdpr_fk.solvers.kernels"):
            assert lm.kernel(False) is None
        assert (
            f"at {path} is unverified (no SHA-256 of it recorded in {path.stem}.sha256);"
            f" moved aside to {path.stem}.unverified; solving eagerly"
        ) in caplog.text
        assert not path.exists() and path.with_suffix(".unverified").is_file()
    assert bool(lm.solve(_lengths(craft4_paper)).converged)


def test_a_solver_part_a_kernel_does_not_know_solves_eagerly(craft4_paper, cache, policy):
    class MyDamping(NielsenDamping):
        pass

    policy("build")
    lm = LevenbergMarquardt(craft4_paper, damping=MyDamping())
    assert lm.kernel(False) is None and not list(cache.iterdir())
    assert bool(lm.solve(_lengths(craft4_paper)).converged)


def test_batches_use_the_eager_loop(craft4_paper, cache, policy, monkeypatch):
    monkeypatch.setattr(kernels, "compile_package", lambda *a: pytest.fail("nothing is built"))
    policy("build")
    lm = LevenbergMarquardt(craft4_paper)
    cpu = torch.device("cpu")
    assert lm._kernel(5, cpu, False, {}, True) is None
    assert lm._kernel(5, cpu, False, {"inclinometer": torch.zeros(5, 2)}, True) is None
    assert LevenbergMarquardt(craft4_paper, compile=False)._kernel(1, cpu, False, {}, True) is None


# ---------------------------------------------------------------------------- built LM kernels
def _built(group: str):
    """The marks of a test that uses built kernels: ``slow`` (make test-all) and its xdist group
    (the tests of one fixture's kernels on one worker)."""

    def mark(test):
        return pytest.mark.slow(pytest.mark.xdist_group(group)(test))

    return mark


pytestmark_lm = _built("kernels_lm")
pytestmark_ufknn = _built("kernels_ufknn")


@pytest.fixture(scope="module")
def spiral_gt(craft4_paper):
    return fixed_tension_ground_truth(craft4_paper, spiral())


@contextlib.contextmanager
def _kernel_cache(path, policy: str):
    """The kernel cache ``path`` and ``policy`` for a module's fixture; restored after it."""
    old_env, old_policy = os.environ.get("CDPR_FK_KERNEL_CACHE"), set_kernel_policy(policy)
    os.environ["CDPR_FK_KERNEL_CACHE"] = str(path)
    kernels._loaded.clear()
    try:
        yield
    finally:
        set_kernel_policy(old_policy)
        kernels._loaded.clear()
        if old_env is None:
            del os.environ["CDPR_FK_KERNEL_CACHE"]
        else:
            os.environ["CDPR_FK_KERNEL_CACHE"] = old_env


@pytest.fixture(scope="module")
def lm_kernels(tmp_path_factory, craft4_paper):
    """A cache holding the LM kernels of this module, then the "cached" policy: craft4's
    (fixed exit points, elastic, with a wrench) and its stiffness by the real background
    builder, irma4u's (swivel pulleys, rigid, gravity; lengths alone and with every sensor)
    in-process at the same time."""
    path = tmp_path_factory.mktemp("lm_kernels")
    with _kernel_cache(path, "auto"):
        before = len(kernels.wait_for_builds(timeout=900))  # other tests' builds first
        LevenbergMarquardt(craft4_paper).kernel(True)  # missing: its background build starts
        kernels.stiffness_kernel_for(craft4_paper, True).get()  # the second, queued after it
        (child, _, _), *_ = kernels._children
        irma4u = LevenbergMarquardt(load_robot("irma4u"))
        built = irma4u.kernel(False, build=True)
        with_sensors = irma4u.kernel(False, build=True, sensors=SENSORS)
        codes = kernels.wait_for_builds(timeout=600)[before:]  # these builds' alone
        set_kernel_policy("cached")
        yield {
            "path": path,
            "codes": codes,
            "irma4u": built,
            "sensors": with_sensors,
            "pid": child.pid,
        }


def _solvers(robot, mu=None, **kw):
    """The default (kernel) and the eager LM of ``robot``'s objective (weight ``mu``)."""
    objective = FKObjective(robot) if mu is None else FKObjective(robot, mu)
    return LevenbergMarquardt(objective, **kw), LevenbergMarquardt(objective, compile=False, **kw)


@pytestmark_lm
def test_the_background_build_wrote_its_kernel_and_left_nothing(lm_kernels, craft4_paper):
    assert lm_kernels["codes"] == [0, 0] and lm_kernels["irma4u"] is not None
    assert lm_kernels["sensors"] is not None
    folder = lm_kernels["path"]
    files = sorted(p.suffix for p in folder.iterdir() if not p.name.startswith("."))
    assert files == [".log", *[".pt2"] * 4, *[".sha256"] * 4]  # no job, marker or partial file
    for path in folder.glob("*.pt2"):  # each with the SHA-256 its build recorded
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        assert kernels._digest_path(path).read_text() == f"{digest}  {path.name}\n"
    assert "built lm_" in (lm_kernels["path"] / "build.log").read_text()
    with pytest.raises(ProcessLookupError):  # the builder is gone (and reaped)
        os.kill(lm_kernels["pid"], 0)
    assert LevenbergMarquardt(craft4_paper).kernel(True) is not None


@pytestmark_lm
def test_path_tracking_in_the_kernel_equals_the_eager_loop(lm_kernels, craft4_paper, spiral_gt):
    lm, eager = _solvers(craft4_paper)
    gt = spiral_gt
    steps, results = {}, {}
    for name, solver in (("kernel", lm), ("eager", eager)):
        rec = Recorder()
        tracker = PathTracker(solver, callbacks=[rec])
        results[name] = tracker.track(gt.lengths, gt.wrenches, gt.poses[0], gt.tensions[0]).result
        steps[name] = [e[1:] for e in rec.events if e[0] == "step"]
    assert lm.kernel(True, look=False) is not None  # found when the path started
    k, e = results["kernel"], results["eager"]
    assert k.status.tolist() == e.status.tolist() and bool(k.converged.all())
    assert k.iterations.tolist() == e.iterations.tolist()
    torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-12)
    torch.testing.assert_close(k.tensions, e.tensions, rtol=0, atol=1e-9)
    assert [s[:2] for s in steps["kernel"]] == [s[:2] for s in steps["eager"]]
    for (_, _, a), (_, _, b) in zip(steps["kernel"], steps["eager"], strict=True):
        assert a == pytest.approx(b, rel=1e-4, abs=1e-24)  # late steps: at roundoff


@pytestmark_lm
def test_single_solves_and_statuses_in_the_kernel(lm_kernels, craft4_paper, spiral_gt):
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
    assert lm.kernel(True, look=False) is not None
    assert list(lm.kernel_states()) == [kernel_for(lm, True).plan.what]  # that kernel only


@pytestmark_lm
@pytest.mark.parametrize("name, wrench", [("craft4_paper", True), ("irma4u", False)])
def test_a_kernel_with_another_robots_numbers_equals_the_eager_loop(lm_kernels, name, wrench):
    robot = load_robot(name)
    other = _other(robot)
    kw = {"mu": 20.0, "tol": 1e-12, "max_iters": 60}
    lm, eager = _solvers(other, **kw)
    assert lm.kernel(wrench) is not None
    assert lm.kernel(wrench).path == LevenbergMarquardt(robot).kernel(wrench).path
    if not wrench:  # and a centre of mass at P: the eager loop's other code, the same kernel
        at_p = other.replace(com=[0.0, 0.0, 0.0])
        assert LevenbergMarquardt(at_p).kernel(False).path == lm.kernel(False).path
        lm, eager = _solvers(at_p, **kw)
        other = at_p
    gen = torch.Generator().manual_seed(9)
    pose = torch.tensor([0.03, -0.02, 0.9, 0.03, -0.02, 0.04], dtype=D)
    for _ in range(4):
        truth = pose + torch.tensor([0.05, 0.05, 0.05, 0.05, 0.05, 0.05], dtype=D) * torch.randn(
            6, generator=gen, dtype=D
        )
        lengths = other.cable_lengths(truth)
        w = torch.tensor([0.3, -0.2, -other.weight, 0.01, 0.02, 0.0], dtype=D) if wrench else None
        start = truth + 0.01
        k, e = lm.solve(lengths, w, init_pose=start), eager.solve(lengths, w, init_pose=start)
        assert k.status_names == e.status_names
        assert int(k.iterations) == int(e.iterations)
        # (irma4u's lengths-only FK is badly conditioned in yaw: roundoff grows to ~1e-10 rad)
        torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-9)
        torch.testing.assert_close(k.tensions, e.tensions, rtol=1e-8, atol=1e-8)


@pytestmark_lm
def test_multi_sensor_tracking_in_the_kernel_equals_the_eager_loop(lm_kernels, tmp_path):
    robot = _other(load_robot("irma4u"))  # another robot's numbers and sensor deviations
    path = tmp_path / "sim.csv"
    simulate_recording(robot, path, num_poses=5, ground_truth="pose", sensors=list(SENSORS), seed=8)
    data = load_recording(path, robot)
    lm, eager = _solvers(robot)
    results = {}
    for name, solver in (("kernel", lm), ("eager", eager)):
        tracker = PathTracker(solver, progress=False)
        results[name] = tracker.track(
            data.lengths, None, data.poses[0] + 0.01, data.tensions[0], sensors=data.sensors
        ).result
    assert lm.kernel(False, look=False, sensors=SENSORS).path == lm_kernels["sensors"].path
    assert set(lm.kernel_states().values()) == {"used"}
    k, e = results["kernel"], results["eager"]
    assert bool(k.converged.all()) and k.status.tolist() == e.status.tolist()
    # a stationary point of an over-determined fit: the stopping tests decide at roundoff, so
    # the iteration counts may differ by a step or two; the answers agree
    torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-8)
    torch.testing.assert_close(k.tensions, e.tensions, rtol=1e-7, atol=1e-6)
    torch.testing.assert_close(k.pose, data.poses, rtol=0, atol=0.02)  # and near the truth


@pytestmark_lm
def test_iteration_cap_unreachable_and_time_limit_in_the_kernel(lm_kernels):
    robot = load_robot("irma4u")  # rigid cables: unreachable lengths decided up front
    lm, eager = _solvers(robot, max_iters=3)  # the cap at the third call
    home = torch.tensor([0.0, 0.0, 0.9, 0.0, 0.0, 0.0], dtype=D)
    for solver in (lm, eager):
        res = solver.solve(torch.full((4,), 0.05, dtype=D), init_pose=home)
        assert res.status_names == ["UNREACHABLE"] and int(res.iterations) == 0
    far = home + torch.tensor([0.3, -0.3, 0.2, 0.3, -0.3, 0.4], dtype=D)
    lengths = robot.cable_lengths(home)
    k, e = lm.solve(lengths, init_pose=far), eager.solve(lengths, init_pose=far)
    assert k.status_names == e.status_names == ["MAX_ITERATIONS"]
    assert int(k.iterations) == int(e.iterations) == 3
    torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-10)
    assert lm.kernel(False, look=False) is not None
    # the time limit is checked between kernel calls: the same kernel
    timed = LevenbergMarquardt(robot, max_iters=5, stopping=StoppingRule(time_limit_s=1e-9))
    assert timed.kernel(False).path == lm.kernel(False).path
    res = timed.solve(lengths, init_pose=far)
    assert res.status_names == ["TIME_LIMIT"] and int(res.iterations) == kernels.STEPS


@pytestmark_lm
def test_a_calibrated_robot_reuses_its_parents_kernel(lm_kernels, tmp_path):
    robot = load_robot("irma4u")
    path = tmp_path / "static.csv"
    simulate_recording(robot, path, num_poses=8, ground_truth="pose", sensors=["swivels"], seed=3)
    raw = load_recording(path, robot)
    calibrated = calibrate(robot, raw, ["swivel_offsets"], sensors=["swivels"]).robot
    (tmp_path / "robot.yaml").write_text(robot_yaml(calibrated, "# calibrated"))
    again = instantiate(yaml.safe_load((tmp_path / "robot.yaml").read_text()))
    moved = again.replace(exit_points=again.exit_points + 1e-3)  # a geometry calibration
    parent = LevenbergMarquardt(robot).kernel(False)
    home = torch.tensor([0.02, -0.03, 0.9, 0.0, 0.0, 0.05], dtype=D)
    for child in (calibrated, again, moved):
        lm, eager = _solvers(child)
        assert lm.kernel(False) is not None and lm.kernel(False).path == parent.path
        lengths = child.cable_lengths(home)
        k, e = lm.solve(lengths, init_pose=home + 0.01), eager.solve(lengths, init_pose=home + 0.01)
        assert bool(k.converged) and k.status_names == e.status_names
        torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-10)


@pytestmark_lm
def test_the_stability_flag_of_one_answer_in_the_stiffness_kernel(lm_kernels, craft4_paper):
    for robot in (craft4_paper, _other(craft4_paper)):  # its own numbers, another robot's
        pose = torch.tensor([0.02, -0.03, 0.9, 0.02, -0.01, 0.05], dtype=D)
        w = torch.tensor([0.3, -0.2, -robot.weight, 0.01, 0.0, 0.0], dtype=D)
        t = least_squares_tensions(robot, pose, w)
        lengths = robot.unstrained_lengths(pose, t)
        ref = kernels.stiffness_kernel_for(robot, True)
        assert ref.get() is not None  # the file built in the background
        got = _stiffness(robot, pose, t, lengths, w)
        want = stiffness_matrix(robot, pose, t, lengths, w)
        for a, b in zip(got[:2], want[:2], strict=True):
            torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-8)  # N/m, entries ~1e3
        flags = physical_flags(robot, pose, t, lengths, w)
        set_kernel_policy("off")
        try:
            eager = physical_flags(robot, pose, t, lengths, w)
        finally:
            set_kernel_policy("cached")
        assert bool(flags.stable) == bool(eager.stable)
        torch.testing.assert_close(flags.min_eigenvalue, eager.min_eigenvalue, rtol=1e-10, atol=0)


@pytestmark_lm
def test_a_new_process_loads_the_kernel_from_disk(lm_kernels, craft4_paper, spiral_gt):
    lm = LevenbergMarquardt(craft4_paper)
    gt = spiral_gt
    want = lm.solve(gt.lengths[3], gt.wrenches[3], init_pose=gt.poses[2])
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
        "k = lm.kernel(True, look=False)\n"
        "print(json.dumps({'kernel': None if k is None else str(k.path),"
        " 'pose': res.pose.tolist()}))\n"
    )
    script = lm_kernels["path"] / "load.py"
    script.write_text(code)
    proc = run_script(script, cwd=lm_kernels["path"])
    script.unlink()
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["kernel"] == str(lm.kernel(True).path)
    assert "building" not in proc.stderr
    torch.testing.assert_close(torch.tensor(out["pose"], dtype=D), want.pose, rtol=0, atol=1e-12)


@pytestmark_lm
def test_a_built_kernel_whose_library_is_damaged_is_never_loaded(lm_kernels, tmp_path):
    """A real kernel file, its library's program headers overwritten inside an intact zip:
    loading it kills the process; a run moves it aside, names it and solves eagerly."""
    built = lm_kernels["irma4u"].path
    cache = tmp_path / "cache"
    cache.mkdir()
    damaged = cache / built.name
    with zipfile.ZipFile(built) as zin, zipfile.ZipFile(damaged, "w") as zout:
        for info in zin.infolist():
            data = bytearray(zin.read(info))
            if info.filename.endswith(".so"):
                data[64:128] = b"\xab" * 64
            zout.writestr(info, bytes(data))
    shutil.copy(kernels._digest_path(built), kernels._digest_path(damaged))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "CDPR_FK_KERNEL_CACHE": str(cache)}
    load = "import sys, torch; torch._C._aoti.AOTIModelPackageLoader(*sys.argv[1:], False, 1, -1)"
    crash = subprocess.run(
        [sys.executable, "-c", load, str(damaged), "model"], capture_output=True, timeout=120
    )
    assert crash.returncode < 0  # a signal kills the process that loads it (SIGSEGV: rc 139)
    code = (
        f"import sys; sys.path.insert(0, {str(ROOT / 'tests')!r})\n"
        "import json, torch\n"
        "from conftest import load_robot\n"
        "from cdpr_fk import LevenbergMarquardt\n"
        "from cdpr_fk.solvers import set_kernel_policy\n"
        "set_kernel_policy('cached')\n"
        "robot = load_robot('irma4u')\n"
        "home = torch.tensor([0.0, 0.0, 0.9, 0.0, 0.0, 0.0], dtype=torch.float64)\n"
        "res = LevenbergMarquardt(robot).solve(robot.cable_lengths(home))\n"
        "print(json.dumps(res.pose.tolist()))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=240
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"at {damaged} is damaged (its SHA-256 is " in proc.stderr
    assert f"moved aside to {damaged.stem}.damaged; solving eagerly" in proc.stderr
    assert not damaged.exists() and damaged.with_suffix(".damaged").is_file()
    robot = load_robot("irma4u")
    home = torch.tensor([0.0, 0.0, 0.9, 0.0, 0.0, 0.0], dtype=D)
    want = LevenbergMarquardt(robot, compile=False).solve(robot.cable_lengths(home))
    got = torch.tensor(json.loads(proc.stdout.strip().splitlines()[-1]), dtype=D)
    torch.testing.assert_close(got, want.pose, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------- UFKNN's kernels
def _ufknn(robot, mu=None, **kw):
    cfg = compose_config("experiment=paper", *(() if mu is None else (f"mu={mu}",)))
    return instantiate(cfg.solvers.ufknn, objective=instantiate(cfg.objective, robot=robot), **kw)


def _track(solver, gt, n):
    rec = Recorder()
    path = PathTracker(solver, progress=False, callbacks=[rec]).track(
        gt.lengths[:n], gt.wrenches[:n], gt.poses[0], gt.tensions[0]
    )
    return path.result, [e[1:] for e in rec.events if e[0] == "step"]


_GN = {"optimizer": functools.partial(GaussNewton, damping=1e-6)}


@pytest.fixture(scope="module")
def ufknn_kernels(tmp_path_factory, craft4_paper):
    """A cache holding UFKNN's SGD and Gauss–Newton kernels of craft4 (160 hidden, a wrench),
    built in-process ahead of the tests, then the "cached" policy."""
    path = tmp_path_factory.mktemp("ufknn_kernels")
    with _kernel_cache(path, "cached"):
        gt = fixed_tension_ground_truth(craft4_paper, spiral())
        built = [
            _ufknn(craft4_paper, **kw).build_kernel(gt.lengths[:2], gt.wrenches[:2])[1]
            for kw in ({}, _GN)
        ]
        yield {"path": path, "built": built}


@pytestmark_ufknn
def test_ufknn_sgd_in_the_kernel_equals_the_eager_loop(ufknn_kernels, craft4_paper, spiral_gt):
    assert all(k is not None for k in ufknn_kernels["built"])
    fast, eager = _ufknn(craft4_paper), _ufknn(craft4_paper, compile=False)
    (k, k_steps), (e, e_steps) = _track(fast, spiral_gt, 6), _track(eager, spiral_gt, 6)
    assert fast._kernels and all(v.get(look=False) is not None for v in fast._kernels.values())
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


@pytestmark_ufknn
def test_ufknn_kernels_with_another_mu_robot_and_rate(ufknn_kernels, craft4_paper, spiral_gt):
    other = _other(craft4_paper)
    gt = fixed_tension_ground_truth(other, spiral())
    rate = functools.partial(torch.optim.SGD, lr=2e-4)
    for kw in ({"mu": 20.0, "optimizer": rate}, {**_GN, "mu": 20.0, "threshold": 1e-10}):
        fast, eager = _ufknn(other, **kw), _ufknn(other, compile=False, **kw)
        (k, _), (e, _) = _track(fast, gt, 4), _track(eager, gt, 4)
        refs = list(fast._kernels.values())
        assert len(refs) == 1 and refs[0].get(look=False) is not None  # the file built above
        assert refs[0].path in {x.path for x in ufknn_kernels["built"]}
        assert k.iterations.tolist() == e.iterations.tolist()
        torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-10)


@pytestmark_ufknn
def test_ufknn_sgd_kernel_stops_at_its_cap(ufknn_kernels, craft4_paper, spiral_gt):
    kw = {"warmup": "algorithm1", "warmup_max_steps": 21, "max_steps": 13}
    fast, eager = _ufknn(craft4_paper, **kw), _ufknn(craft4_paper, compile=False, **kw)
    (k, _), (e, _) = _track(fast, spiral_gt, 3), _track(eager, spiral_gt, 3)
    assert fast._kernels  # the same kernel as above (cap and threshold are inputs)
    assert k.iterations.tolist() == e.iterations.tolist()
    assert int(k.iterations[0]) == 21 and k.status_names[0] == "MAX_ITERATIONS"
    torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-10)


@pytestmark_ufknn
def test_ufknn_gauss_newton_in_the_kernel_equals_the_eager_loop(
    ufknn_kernels, craft4_paper, spiral_gt
):
    for threshold in (0.0015, 1e-12):  # the paper's; roundoff (several steps per waypoint)
        kw = {**_GN, "threshold": threshold}
        fast, eager = _ufknn(craft4_paper, **kw), _ufknn(craft4_paper, compile=False, **kw)
        (k, k_steps), (e, e_steps) = _track(fast, spiral_gt, 8), _track(eager, spiral_gt, 8)
        assert any(key[0] == "gn" and v.get(look=False) for key, v in fast._kernels.items())
        assert k.iterations.tolist() == e.iterations.tolist() and bool(k.converged.all())
        torch.testing.assert_close(k.pose, e.pose, rtol=0, atol=1e-10)
        assert [s[:2] for s in k_steps] == [s[:2] for s in e_steps]
        if threshold < 1e-6:
            assert int(k.iterations[1:].max()) >= 2


def test_the_ufknn_kernel_only_for_plain_sgd(craft4_paper, spiral_gt, cache, policy, monkeypatch):
    monkeypatch.setattr(kernels, "compile_package", lambda *a: pytest.fail("nothing is built"))
    policy("build")
    adam = _ufknn(craft4_paper, optimizer=functools.partial(torch.optim.Adam, lr=1e-3))
    _track(adam, spiral_gt, 2)
    assert not adam._kernels
    frozen = _ufknn(craft4_paper, max_steps=3)
    policy("off")
    frozen.start_path(spiral_gt.lengths[:2], spiral_gt.wrenches[:2], None, None)
    frozen.module.net.B.requires_grad_(False)
    assert frozen.module.sgd_rates(frozen._optimizer) is None
    with pytest.raises(ValueError, match="compile must be 'auto' or False"):
        UFKNNSolver(craft4_paper, compile="always")


def test_the_ufknn_traced_blocks_with_another_mu_are_that_modules_blocks(craft4_paper):
    other = _other(craft4_paper)
    net = UFKNN(craft4_paper, 12, mu=50.0)
    mine = UFKNNModule(FKObjective(craft4_paper, 50.0), net)
    theirs = UFKNNModule(FKObjective(other, 20.0), net)
    for kind in ("sgd", "gn"):
        plan = (
            kernels.sgd_kernel_for(mine, True)
            if kind == "sgd"
            else kernels.gn_kernel_for(mine, True, 2)
        ).plan
        numbers = (
            kernels.sgd_kernel_for(theirs, True)
            if kind == "sgd"
            else kernels.gn_kernel_for(theirs, True, 2)
        ).plan.numbers
        state = [x.clone() for x in plan.example]
        state[7] = other.cable_lengths(torch.tensor([0.0, 0.0, 0.9, 0.0, 0.0, 0.0], dtype=D))
        got = _Block(plan)(*state, *numbers.values())
        packed = plan.pack(*state)
        if kind == "sgd":
            want = theirs.sgd_block(*packed, plan.steps)
        else:
            want = theirs.gn_block(*packed, plan.steps, 2)
        for a, b in zip(got, want, strict=True):
            torch.testing.assert_close(a, b, rtol=0, atol=0)


class _EagerKernel:
    """A kernel stand-in: the block itself, run eagerly, that hands back its first step once."""

    def __init__(self, module, tries):
        self.module, self.tries, self.steps, self.calls = module, tries, kernels.GN_STEPS, 0

    def get(self, look=True, build=None):
        return self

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
    craft4_paper, spiral_gt, policy, monkeypatch
):
    policy("cached")
    fakes = []

    def fake(module, wrench, tries):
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

    monkeypatch.setattr(optim_module, "spd_solve", failing_second_step)
    v, y, loss, lam_out, nu_out, n, stuck, history = module.gn_block(*args, 3, 2)
    assert int(n) == 1 and bool(stuck)
    one = module.gn_block(*args, 1, 2)  # the state after step 1 alone
    torch.testing.assert_close(v, one[0], rtol=0, atol=0)
    torch.testing.assert_close(lam_out, one[3], rtol=0, atol=0)  # the damping before step 2
    torch.testing.assert_close(nu_out, one[4], rtol=0, atol=0)
    assert float(loss) == float(one[2]) and float(history[1]) == float(one[2])


def test_a_users_own_residual_block_solves_eagerly(craft4_paper, cache, policy):
    from cdpr_fk.model.sensors import Inclinometer

    class MyInclinometer(Inclinometer):  # a user's block: its code is unknown to a kernel
        pass

    policy("build")
    objective = FKObjective(craft4_paper, extra_blocks=[MyInclinometer()])
    assert kernel_for(LevenbergMarquardt(objective), False) is None
    assert kernel_for(LevenbergMarquardt(craft4_paper), False, ("inclinometer",)) is not None
