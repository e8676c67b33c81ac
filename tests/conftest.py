"""Shared fixtures and helpers: robots built from the real configs, the one config helper, the
tolerance table, dtype / device parameters and the callback-order harness of the path loop."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from cdpr_fk.cli import merge_variants
from cdpr_fk.core import Callback, WaypointRecord
from cdpr_fk.model import FKObjective
from cdpr_fk.solvers import set_kernel_policy

# One intra-op thread per test process: the problems here are small, where more threads only add
# synchronisation, and an idle thread pool of this process must not compete with the scripts the
# tests start (make test runs one process per core with pytest-xdist).
torch.set_num_threads(1)
# The compiled kernels (cdpr_fk.solvers.kernels) are off in the suite and in the scripts it
# starts: every test runs the eager loop, the reference, except tests/solvers/test_kernels.py, which builds
# its kernels in a temporary directory and checks them against it.
os.environ["CDPR_FK_KERNELS"] = "off"
set_kernel_policy("off")

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"


def jacrev_reference(robot, pose, tensions, lengths, wrench=None) -> torch.Tensor:
    """Autograd's Jacobian (``torch.func.jacrev``, vmapped over the batch) of
    ``FKObjective(robot).residuals`` with respect to ``y = (s, t)``: ``(B, n, 6 + m)``, the reference the
    analytic Jacobians are checked against."""

    def rho(y, lh, w):
        return FKObjective(robot).residuals(y[:6], y[6:], lh, w)

    y = torch.cat([pose, tensions], -1)
    if wrench is not None:
        return torch.func.vmap(torch.func.jacrev(rho))(y, lengths, wrench)
    return torch.func.vmap(torch.func.jacrev(lambda yy, lh: rho(yy, lh, None)))(y, lengths)


def run_script(script, *args, cwd, timeout: float = 240) -> subprocess.CompletedProcess:
    """``python <script> <args>`` in a fresh process at ``cwd`` with the repository on the path
    (and without ``HYDRA_FULL_ERROR``, so errors come out as users see them)."""
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    env["PYTHONPATH"] = str(ROOT)
    return subprocess.run(
        [sys.executable, str(script), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


ROBOT_CONFIGS = sorted(p.stem for p in (CONF / "robot").glob("*.yaml"))

# Tolerances per dtype (kornia style): one table for the whole suite. "close": values that
# should agree to roundoff (analytic vs autograd, batched vs one by one); "solve": what the LM
# reaches on a well-posed problem [m, rad]; "tension": the same for tensions [N].
TOL = {
    torch.float64: dict(atol=1e-12, rtol=1e-12, solve=1e-9, tension=1e-7),
    torch.float32: dict(atol=1e-4, rtol=1e-4, solve=2e-5, tension=1e-2),
}
DTYPES = [torch.float64, torch.float32]
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def close(dtype: torch.dtype) -> dict:
    """``atol`` / ``rtol`` of :data:`TOL` for ``torch.testing.assert_close``."""
    return {"atol": TOL[dtype]["atol"], "rtol": TOL[dtype]["rtol"]}


def assert_close(actual, expected, *, atol=None, rtol=None, dtype=None, **kwargs) -> None:
    """``torch.testing.assert_close`` with the tolerance (:data:`TOL`) of ``dtype``, by default
    ``actual``'s dtype, unless ``atol`` / ``rtol`` are given: the one comparison of the suite
    (deliberate exact or looser ones pass them explicitly; a result computed in float32 and
    cast to float64 for the comparison passes ``dtype=torch.float32``)."""
    if dtype is None:
        dtype = actual.dtype if torch.is_tensor(actual) else torch.float64
    default = TOL.get(dtype, TOL[torch.float64])
    torch.testing.assert_close(
        actual,
        expected,
        atol=default["atol"] if atol is None else atol,
        rtol=default["rtol"] if rtol is None else rtol,
        **kwargs,
    )


@pytest.fixture(params=DTYPES, ids=lambda d: str(d).removeprefix("torch."))
def dtype(request) -> torch.dtype:
    """Each floating dtype the model supports (float64, the default, and float32)."""
    return request.param


@pytest.fixture(params=DEVICES)
def device(request) -> str:
    """Each device here (the CPU; CUDA when present)."""
    return request.param


def compose_config(*overrides: str, config_name: str = "track", conf_dir=CONF, hydra_cfg=False):
    """The one config helper: compose ``conf/<config_name>.yaml`` with ``overrides``."""
    with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
        cfg = compose(config_name, overrides=list(overrides), return_hydra_config=hydra_cfg)
    return merge_variants(cfg)  # as the scripts do: solver variants merged onto their base


def load_robot(name: str, *overrides: str):
    """Compose ``conf/track.yaml`` with ``robot=name`` and instantiate the robot."""
    return instantiate(compose_config(f"robot={name}", *overrides).robot)


@pytest.fixture
def policy():
    """Set the kernel policy for one test (``policy("auto")``; restored after it, the
    process's loaded kernels forgotten)."""
    from cdpr_fk.solvers import get_kernel_policy, kernels

    previous = get_kernel_policy()
    yield set_kernel_policy
    set_kernel_policy(previous)
    kernels._loaded.clear()


@pytest.fixture
def cache(monkeypatch, tmp_path):
    """An empty kernel cache of this test's own (``$CDPR_FK_KERNEL_CACHE``)."""
    from cdpr_fk.solvers import kernels

    monkeypatch.setenv("CDPR_FK_KERNEL_CACHE", str(tmp_path))
    kernels._loaded.clear()
    return tmp_path


@pytest.fixture(scope="session")
def craft4():
    return load_robot("craft4")


@pytest.fixture(scope="session")
def craft4_paper():
    """craft4 as the paper describes it: r = 0.198 m (eq. 5 on its anchor square)."""
    return load_robot("craft4_paper")


@pytest.fixture(scope="session")
def craft8():
    return load_robot("craft8_measured")


@pytest.fixture
def gen():
    return torch.Generator().manual_seed(1234)


class Recorder(Callback):
    """Records every loop hook call as a tuple, in order (shared by the solver tests)."""

    def __init__(self):
        self.events = []

    def on_fit_start(self, loop, solver, num_waypoints):
        self.events.append(("fit_start", solver, num_waypoints))

    def on_waypoint_start(self, loop, solver, index):
        self.events.append(("waypoint_start", index))

    def on_step_end(self, loop, solver, index, step, loss):
        self.events.append(("step", index, step, loss))

    def on_waypoint_end(self, loop, record):
        self.events.append(("waypoint_end", record.index, record))

    def on_fit_end(self, loop, result):
        self.events.append(("fit_end", result))


def assert_callback_order(events, path, solver: str, warmup_index: int | None = None) -> None:
    """The shared harness: the path loop's hooks fired in order for every waypoint.

    ``fit_start(solver, N)``, then per waypoint ``k`` ``waypoint_start(k)``, its steps (index
    ``k``, or ``warmup_index`` at waypoint 0 when the solver reports a warm-up), numbered from
    1 (the warm-up may start at 0) with the losses of ``path.extra["loss_history"][k]``, then
    ``waypoint_end(k, record)`` agreeing with ``path``; ``fit_end(path)`` last.
    """
    n = len(path)
    assert events[0] == ("fit_start", solver, n)
    assert events[-1][0] == "fit_end" and events[-1][1] is path
    pos = 1
    for k in range(n):
        assert events[pos] == ("waypoint_start", k)
        pos += 1
        steps = []
        while events[pos][0] == "step":
            steps.append(events[pos])
            pos += 1
        index = warmup_index if (k == 0 and warmup_index is not None) else k
        assert all(s[1] == index for s in steps)
        first = steps[0][2] if steps else 1
        assert first in (0, 1)
        assert [s[2] for s in steps] == list(range(first, first + len(steps)))
        assert [s[3] for s in steps] == path.extra["loss_history"][k]
        end = events[pos]
        assert end[:2] == ("waypoint_end", k) and isinstance(end[2], WaypointRecord)
        record = end[2]
        assert record.solver == solver and record.iterations == int(path.result.iterations[k])
        assert record.loss == float(path.result.loss[k])
        assert record.converged == bool(path.result.converged[k])
        assert record.time_s == float(path.time_s[k])
        pos += 1
    assert pos == len(events) - 1
