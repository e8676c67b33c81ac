"""The one path loop with the UFKNN waypoint solver (warm-up, online adaptation, callbacks)
and the TensorBoard logger."""

from __future__ import annotations

import functools

import pytest
import torch
from conftest import Recorder, assert_callback_order, compose_config
from hydra.utils import instantiate

from cdpr_fk import LevenbergMarquardt, UFKNNSolver
from cdpr_fk.analysis import LoggedMetrics
from cdpr_fk.analysis.metrics import waypoint_metrics
from cdpr_fk.core import Status
from cdpr_fk.data import fixed_tension_ground_truth, spiral
from cdpr_fk.loops import Callback, PathTracker, TensorBoardLogger, UFKNNTracker, WaypointRecord
from cdpr_fk.solvers import GaussNewton

SGD = functools.partial(torch.optim.SGD, lr=1e-4)


@pytest.fixture(scope="module")
def robot(craft4_paper):
    return craft4_paper


@pytest.fixture(scope="module")
def path(robot):
    return fixed_tension_ground_truth(robot, spiral())[:5]


def _track(robot, path, callbacks=(), **kwargs):
    kwargs.setdefault("optimizer", SGD)
    tracker = UFKNNTracker(robot, **kwargs)
    res = tracker.track(path.lengths, path.wrenches, path.poses[0], path.tensions[0], callbacks)
    return tracker, res


def _steps_per_waypoint(events) -> list[list[tuple]]:
    """The ``step`` events between each ``waypoint_start`` and its ``waypoint_end``."""
    out = []
    for e in events:
        if e[0] == "waypoint_start":
            out.append([])
        elif e[0] == "step":
            out[-1].append(e)
    return out


def test_callbacks_fire_in_fixed_order(robot, path):
    rec = Recorder()
    _, res = _track(robot, path, [rec], threshold=0.0015, max_steps=300)
    ev = rec.events
    # the shared harness: fit_start / waypoint_start / steps (warm-up at index -1) /
    # waypoint_end / fit_end, with the step losses of loss_history and records agreeing with res
    assert_callback_order(ev, res, "ufknn", warmup_index=-1)
    records = [e[2] for e in ev if e[0] == "waypoint_end"]
    per_waypoint = _steps_per_waypoint(ev)
    assert len(records) == len(per_waypoint) == 5
    for k, (steps, record) in enumerate(zip(per_waypoint, records, strict=True)):
        first = 0 if k == 0 else 1  # the warm-up's closed-form fit is step 0
        assert [s[2] for s in steps] == list(range(first, first + len(steps)))
        if steps:
            assert steps[-1][3] == pytest.approx(record.loss, rel=1e-12)
        assert record.iterations == len(steps) - (1 if k == 0 else 0)
    assert res.result.iterations.tolist() == [r.iterations for r in records]


def test_stops_at_the_threshold(robot, path):
    _, res = _track(robot, path, threshold=1e9, max_steps=10)
    r = res.result
    assert r.iterations.tolist() == [0] * 5
    assert bool(r.converged.all()) and set(r.status.tolist()) == {int(Status.THRESHOLD)}
    _, res = _track(robot, path, threshold=0.0015, max_steps=5000)
    r = res.result
    assert float(r.loss.max()) <= 0.0015 and bool(r.converged.all())
    assert int(r.iterations[1:].min()) >= 1


def test_stops_at_the_cap_and_restarts_from_the_last_good_weights(robot, path):
    snapshots = []

    class Snap(Callback):
        def on_waypoint_start(self, loop, solver, index):
            snapshots.append([p.detach().clone() for p in tracker.module.net.parameters()])

    tracker = UFKNNTracker(robot, optimizer=SGD, threshold=1e-20, max_steps=3, warmup_max_steps=0)
    # warm-up with cap 0: the closed-form fit alone (L_hat ~ 1e-31 at the exact first pose);
    # then every waypoint hits the cap of 3 steps far above the threshold.
    res = tracker.track(path.lengths, path.wrenches, path.poses[0], path.tensions[0], [Snap()])
    r = res.result
    assert r.iterations[1:].tolist() == [3] * 4
    assert not bool(r.converged[1:].any())
    assert set(r.status[1:].tolist()) == {int(Status.MAX_ITERATIONS)}
    # each failed waypoint restores the weights saved after the last converged one
    assert bool(r.converged[0])
    good = snapshots[1]
    for snap in snapshots[2:]:
        for a, b in zip(snap, good, strict=True):
            assert torch.equal(a, b)
    assert not torch.equal(r.pose[1], r.pose[2])


def test_diverging_steps_are_flagged_not_finite_or_capped(robot, path):
    huge = functools.partial(torch.optim.SGD, lr=1e6)
    _, res = _track(robot, path, optimizer=huge, threshold=1e-12, max_steps=20)
    r = res.result
    assert not bool(r.converged[1:].any())
    bad = set(r.status[1:].tolist())
    assert bad <= {int(Status.NOT_FINITE), int(Status.MAX_ITERATIONS)}


def test_solver_validates_its_settings(robot):
    with pytest.raises(ValueError, match="threshold"):
        UFKNNSolver(robot, threshold=-1.0)
    with pytest.raises(ValueError, match="max_steps"):
        UFKNNSolver(robot, max_steps=1.5)


def test_progress_bar_is_off_when_not_a_tty(robot, path, capsys):
    _track(robot, path, optimizer=GaussNewton, threshold=1e-10)
    assert capsys.readouterr().err == ""


def test_path_result_fields(robot, path):
    _, res = _track(robot, path, optimizer=GaussNewton, threshold=1e-10)
    assert res.solver == "ufknn" and len(res) == 5
    assert res.time_s.shape == (5,) and float(res.time_s.min()) > 0
    assert res.warmup_time_s == float(res.time_s[0])
    assert res.warmup_steps == int(res.result.iterations[0])


# ---------------------------------------------------------------------------- TensorBoard
def _scalars(log_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(log_dir))
    ea.Reload()
    return ea


def _metrics(robot, path) -> LoggedMetrics:
    return LoggedMetrics(robot, path.lengths, path.wrenches, path.poses, path.tensions)


TAGS = [
    "time_ms",
    "iterations",
    "loss",
    "position_error_mm",
    "orientation_error_deg",
    "length_error_max_mm",
    "tension_error_max_n",
    "wrench_residual",
]


def test_tensorboard_event_file_holds_the_tags(robot, path, tmp_path):
    logger = TensorBoardLogger(
        tmp_path,
        metrics=_metrics(robot, path),
        hparams={"optimizer": "sgd", "lr": 1e-4, "cfg": [1, 2]},
    )
    _, res = _track(robot, path, [logger], threshold=0.0015, max_steps=300)
    logger.close()
    logger.close()  # idempotent
    ea = _scalars(tmp_path)
    tags = set(ea.Tags()["scalars"])
    assert "ufknn/warmup_loss" in tags
    for tag in TAGS:
        assert f"ufknn/{tag}" in tags
        assert [e.step for e in ea.Scalars(f"ufknn/{tag}")] == list(range(5))
    r = res.result
    met = waypoint_metrics(
        robot, r.pose, r.tensions, path.lengths, path.wrenches, path.poses, path.tensions
    )
    logged = torch.tensor([e.value for e in ea.Scalars("ufknn/position_error_mm")])
    torch.testing.assert_close(
        logged, (met["position_error_m"] * 1e3).float(), atol=1e-4, rtol=1e-5, check_dtype=False
    )
    iters = [e.value for e in ea.Scalars("ufknn/iterations")]
    assert iters == [float(v) for v in r.iterations.tolist()]
    assert "hparam/ufknn/mean_position_error_mm" in tags
    (mean_pos,) = [e.value for e in ea.Scalars("hparam/ufknn/mean_position_error_mm")]
    assert mean_pos == pytest.approx(float(met["position_error_m"][1:].mean()) * 1e3, rel=1e-5)
    assert "_hparams_/session_start_info" in ea.PluginTagToContent("hparams")


def test_tensorboard_without_ground_truth_logs_what_it_can(robot, path, tmp_path):
    metrics = LoggedMetrics(robot, path.lengths, path.wrenches)
    with TensorBoardLogger(tmp_path, metrics=metrics) as logger:
        logger.on_fit_start(None, "lm", 2)
        for k in range(2):
            logger.on_waypoint_end(
                None,
                WaypointRecord("lm", k, path.poses[k], path.tensions[k], 0.0, 3, True, 1, 1e-3),
            )
    tags = set(_scalars(tmp_path).Tags()["scalars"])
    assert {"lm/time_ms", "lm/iterations", "lm/loss", "lm/length_error_max_mm"} <= tags
    assert "lm/wrench_residual" in tags
    assert "lm/position_error_mm" not in tags and "lm/tension_error_max_n" not in tags
    assert not any(t.endswith("warmup_loss") for t in tags)


def test_tensorboard_add_figure(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    with TensorBoardLogger(tmp_path) as logger:
        logger.add_figure("figures/test", fig, step=0)
    assert "figures/test" in _scalars(tmp_path).Tags()["images"]


# ---------------------------------------------------------------------------- configs
@pytest.mark.parametrize("name", ["sgd", "adam", "lbfgs", "gauss_newton"])
def test_optimizer_configs_instantiate_and_track(robot, path, name):
    cfg = compose_config(f"ufknn/optimizer={name}", "ufknn.max_steps=3", "ufknn.hidden=20")
    solver = instantiate(cfg.ufknn, objective=instantiate(cfg.objective, robot=robot))
    assert isinstance(solver, UFKNNSolver)
    assert solver.hidden == 20 and solver.mu == cfg.mu and solver.seed == cfg.seed
    res = PathTracker(solver).track(
        path.lengths[:3], path.wrenches[:3], path.poses[0], path.tensions[0]
    )
    assert res.result.pose.shape == (3, 6)
    assert int(res.result.iterations[1:].max()) <= 3
    expected = {
        "sgd": torch.optim.SGD,
        "adam": torch.optim.Adam,
        "lbfgs": torch.optim.LBFGS,
        "gauss_newton": GaussNewton,
    }[name]
    assert solver.optimizer.func is expected


def test_lm_tracker_logs_through_the_same_logger(robot, path, tmp_path):
    with TensorBoardLogger(tmp_path, metrics=_metrics(robot, path)) as logger:
        PathTracker(LevenbergMarquardt(robot)).track(
            path.lengths, path.wrenches, path.poses[0], path.tensions[0], callbacks=[logger]
        )
        _track(robot, path, [logger], optimizer=GaussNewton, threshold=1e-10)
    ea = _scalars(tmp_path)
    tags = set(ea.Tags()["scalars"])
    for solver in ("lm", "ufknn"):
        for tag in TAGS:
            assert f"{solver}/{tag}" in tags
        assert f"hparam/{solver}/mean_position_error_mm" in tags
    assert max(e.value for e in ea.Scalars("lm/position_error_mm")) < 1e-3
