"""The faithful reproduction of the paper's §6: Algorithm 1's warm-up, the paper-regime baseline."""

from __future__ import annotations

import functools

import pytest
import torch
from conftest import Recorder, compose_config
from hydra.utils import instantiate

from cdpr_fk import UFKNN, LevenbergMarquardt, PathTracker, Status
from cdpr_fk.data import fixed_tension_ground_truth, spiral
from cdpr_fk.experiment import run_tracking
from cdpr_fk.solvers import StoppingRule, UFKNNSolver

SGD = functools.partial(torch.optim.SGD, lr=1e-4)  # Table 1's alpha


@pytest.fixture(scope="module")
def robot():
    return instantiate(compose_config().robot)  # experiment=paper: craft4, r = 0.198 m


@pytest.fixture(scope="module")
def path(robot):
    return fixed_tension_ground_truth(robot, spiral(4))


def test_algorithm1_warmup_starts_from_the_random_weights_and_stops_at_the_threshold(robot, path):
    solver = UFKNNSolver(robot, SGD, warmup="algorithm1", seed=7, warmup_max_steps=100_000)
    fresh = UFKNN(robot, 160, mu=solver.mu, seed=7)
    rec = Recorder()
    tracker = PathTracker(solver)
    res = tracker.track(path.lengths, path.wrenches, path.poses[0], path.tensions[0], [rec])
    # the warm-up's first step is an SGD step (numbered 1), not a closed-form fit (step 0)
    warmup = [e for e in rec.events if e[0] == "step" and e[1] == -1]
    assert warmup[0][2] == 1 and len(warmup) == int(res.result.iterations[0]) > 10
    assert int(res.result.status[0]) == Status.THRESHOLD
    assert float(res.result.loss[0]) <= solver.threshold < warmup[0][3]
    # what the warm-up starts from: start_path builds the seeded random network, nothing fitted
    solver.start_path(path.lengths, path.wrenches, path.poses[0], path.tensions[0])
    for got, want in zip(solver.module.net.parameters(), fresh.parameters(), strict=True):
        torch.testing.assert_close(got, want, atol=0, rtol=0)


def test_the_closed_form_warmup_is_ours_and_reported_as_step_zero(robot, path):
    rec = Recorder()
    solver = UFKNNSolver(robot, SGD, warmup="closed_form")
    res = PathTracker(solver).track(
        path.lengths, path.wrenches, path.poses[0], path.tensions[0], [rec]
    )
    first = next(e for e in rec.events if e[0] == "step")
    assert first[1:3] == (-1, 0)  # the fit, before any L_hat step
    assert int(res.result.iterations[0]) == 0  # it alone reaches the threshold here
    with pytest.raises(ValueError, match=r"warmup must be one of \('closed_form', 'algorithm1'\)"):
        UFKNNSolver(robot, warmup="supervised")


def test_the_paper_regime_baseline_stops_at_its_objective_level(robot, path):
    level = 1e-3
    regime = LevenbergMarquardt(robot, stopping=StoppingRule(residual_tol=level), name="lm_paper")
    exact = LevenbergMarquardt(robot)
    a = PathTracker(regime).track(path.lengths, path.wrenches, path.poses[0], path.tensions[0])
    b = PathTracker(exact).track(path.lengths, path.wrenches, path.poses[0], path.tensions[0])
    assert a.solver == "lm_paper" and set(a.result.status_names) == {"RESIDUAL_TOLERANCE"}
    later = a.result.loss[1:]
    assert bool((later <= level).all()) and bool(
        (later > 1e-8).all()
    )  # stopped there, not at roundoff
    assert float(b.result.loss[1:].max()) < 1e-20
    assert int(a.result.iterations[1:].sum()) < int(b.result.iterations[1:].sum())


def test_a_solver_whose_name_differs_from_its_key_is_refused(robot, path, tmp_path):
    with pytest.raises(ValueError, match=r"solver 'lm_paper_regime' calls itself 'lm'"):
        run_tracking(robot, path, {"lm_paper_regime": LevenbergMarquardt(robot)}, tmp_path)
