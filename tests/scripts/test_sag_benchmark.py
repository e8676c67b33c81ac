"""The benchmark's sag part: its numpy baseline solves the torch model's equations; a tiny run."""

from __future__ import annotations

import sys

import pytest
import torch
from conftest import ROOT, load_robot

from cdpr_fk import LevenbergMarquardt
from cdpr_fk.model import SaggingCable
from cdpr_fk.model.sag_igsp import sag_inverse_kinematics, straight_twin

sys.path.insert(0, str(ROOT / "scripts"))
from cdpr_bench import run_benchmark, to_markdown
from cdpr_bench.sag_baseline import NumpySagResidual, check_sag_against_model
from cdpr_bench.sag_suite import sag_path
from cdpr_bench.suites import BASELINE_AGREEMENT


@pytest.mark.parametrize("name", ["skycam4", "expo2015"])
def test_sag_baseline_matches_the_torch_model(name, gen):
    robot, data, forces = sag_path(name, 4)
    s = data.poses + 0.02 * torch.randn(data.poses.shape, generator=gen, dtype=torch.float64)
    f = forces * (1.0 + 0.05 * torch.randn(forces.shape, generator=gen, dtype=torch.float64))
    gap = check_sag_against_model(robot, s, f, data.lengths, data.wrenches, mu=7.0)
    assert gap <= BASELINE_AGREEMENT
    assert check_sag_against_model(robot, data.poses, forces, data.lengths, data.wrenches) < 1e-12


def test_sag_baseline_refuses_what_it_does_not_model():
    robot = load_robot("skycam4")
    with pytest.raises(ValueError, match="the sag baseline needs a SaggingCable"):
        NumpySagResidual(straight_twin(robot))
    drum = robot.replace(cable=SaggingCable(1e9, 0.01, 0.05, drum_length=2.0))
    with pytest.raises(ValueError, match="covers drum_length 0 and linear_density > 0 only"):
        NumpySagResidual(drum)


def test_sag_part_tiny_run():
    robot, data, _ = sag_path("skycam4", 3)
    sag = dict(robots=["skycam4"], num_waypoints=3, repeats=1, batch_sizes=[2], batch_repeats=1)
    rows = run_benchmark(
        robot,
        data,
        lambda rob, **kw: LevenbergMarquardt(rob, **kw),
        tol=1e-10,
        parts=["sag"],
        sag={**sag, "scipy_batch": 2},
    )
    got = {(r.solver, r.batch): r for r in rows if r.part == "sag"}
    want = {("lm (track loop)", 1), ("lm eager (track loop)", 1), ("scipy-lm", 1)}
    assert set(got) == want | {("scipy-lm", 2), ("lm", 2)}
    for r in got.values():
        assert r.converged_frac == 1.0 and r.max_pos_err_m < 1e-8 and r.median_us > 0
    assert got[("scipy-lm", 1)].ratio_vs_scipy_lm == 1.0
    assert got[("lm (track loop)", 1)].ratio_vs_scipy_lm > 0
    assert got[("lm eager (track loop)", 1)].ratio_vs_scipy_lm > 0
    assert got[("lm (track loop)", 1)].note.endswith("eager loop (kernel: policy 'off')")
    assert got[("lm", 2)].ratio_vs_scipy_lm > 0
    assert "## 8. Sagging cables" in to_markdown(rows)


def test_sag_path_is_track_py_s(gen):
    robot, data, forces = sag_path("skycam4", 5)
    ik = sag_inverse_kinematics(robot, data.poses)
    torch.testing.assert_close(forces, ik.forces, rtol=1e-12, atol=1e-9)
    assert float(data.poses[:, 2].min()) == pytest.approx(10.0)
    assert float(data.poses[:, 2].max()) == pytest.approx(25.0)
