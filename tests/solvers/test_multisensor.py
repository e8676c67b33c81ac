"""Multi-sensor FK with the LM and UFKNN: the over-determined objective, its convergence
semantics, the round trip on a simulated pulley robot, and the validation on IRMA4U's real
static poses and recording (skipped when that data is absent)."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest
import torch
from conftest import assert_close, load_robot, run_script

from cdpr_fk import LevenbergMarquardt, enumerate_equilibria, flag_result
from cdpr_fk.core.results import Status
from cdpr_fk.data import load_recording, simulate_recording
from cdpr_fk.loops import PathTracker
from cdpr_fk.model import FKObjective, kinematics, orientation_error, sensor_blocks, sensor_fit
from cdpr_fk.model.evaluation import evaluate
from cdpr_fk.solvers import UFKNNSolver

D = torch.float64
ROOT = Path(__file__).resolve().parents[2]
IRMA4U_DATA = ROOT.parent / "shared" / "reference" / "irma4u"
needs_irma4u_data = pytest.mark.skipif(
    not IRMA4U_DATA.is_dir(),
    reason=f"the real IRMA4U measurements are not here ({IRMA4U_DATA} is absent)",
)
ALL = ("swivels", "inclinometer", "yaw", "load_cells")


@pytest.fixture(scope="module")
def irma4u():
    return load_robot("irma4u")


def _simulated(robot, path, **options):
    """A simulated recording of ``robot`` written to ``path`` and read back (a PathData)."""
    simulate_recording(robot, path, ground_truth="pose", **options)
    return load_recording(path, robot)


@pytest.fixture(scope="module")
def exact(irma4u, tmp_path_factory):
    """A noise-free simulated recording of irma4u with every sensor (exact lengths)."""
    return _simulated(
        irma4u,
        tmp_path_factory.mktemp("sim") / "exact.csv",
        num_poses=6,
        sensors=list(ALL),
        tension_noise=0.0,
        swivel_noise=0.0,
        inclinometer_noise=0.0,
        yaw_noise=0.0,
        seed=3,
    )


def _distances(pose, reference):
    dp = torch.linalg.vector_norm(pose[:, :3] - reference[:, :3], dim=-1)
    da = orientation_error(pose[:, 3:], reference[:, 3:]) * (180 / math.pi)
    return dp, da


# ---------------------------------------------------------------- simulated robot
def test_noise_free_sensors_round_trip_to_the_pose(irma4u, exact):
    data = exact
    lm = LevenbergMarquardt(irma4u)
    res = lm.solve(data.lengths, init_pose=data.poses + 0.01, sensors=data.sensors)
    assert res.converged.all(), res.status_names
    dp, da = _distances(res.pose, data.poses)
    assert float(dp.max()) <= 1e-9 and float(da.max()) <= 1e-7
    torch.testing.assert_close(res.tensions, data.tensions, atol=1e-6, rtol=0)
    fit = sensor_fit(irma4u, res.pose, res.tensions, data.lengths, data.sensors)
    assert set(fit) == {"lengths", "equilibrium", *ALL}
    assert max(float(chi2.max()) for _, chi2 in fit.values()) <= 1e-12


def test_inconsistent_sensors_converge_at_a_stationary_point_not_a_failure(irma4u, exact):
    """More residuals than unknowns: the minimum is not zero, and it is an answer."""
    data = exact
    sensors = dict(data.sensors)
    sensors["swivels"] = sensors["swivels"] + math.radians(0.5)  # a systematic offset
    lm = LevenbergMarquardt(irma4u)
    res = lm.solve(data.lengths, init_pose=data.poses, sensors=sensors)
    assert res.converged.all(), res.status_names
    assert set(res.status_names) <= {"STEP_TOLERANCE", "GRADIENT_TOLERANCE"}
    assert float(res.loss.min()) > 1e-6  # far from L_hat = 0
    # the same offset as lengths alone would call unreachable / a local minimum
    objective, stopping = lm.objective_for(ALL)
    assert stopping.unreachable_loss == math.inf
    assert objective.block_names == ("lengths", "equilibrium", *ALL)
    fit = sensor_fit(irma4u, res.pose, res.tensions, data.lengths, sensors)
    # the disagreeing sensor carries the largest chi^2
    medians = {k: float(chi2.median()) for k, (_, chi2) in fit.items()}
    assert max(medians, key=medians.get) == "swivels", medians


def test_missing_or_misshapen_readings_are_refused(irma4u, exact):
    data = exact
    lm = LevenbergMarquardt(irma4u)
    with pytest.raises(ValueError, match=r"swivels must have shape \(\.\.\., 4\)"):
        lm.solve(data.lengths, sensors={"swivels": data.sensors["swivels"][:, :3]})
    with pytest.raises(ValueError, match=r"unknown sensor\(s\) \['gyro'\]"):
        lm.solve(data.lengths, sensors={"gyro": data.sensors["yaw"]})


def test_ufknn_minimises_the_same_objective(irma4u, exact):
    data = exact
    solver = UFKNNSolver(irma4u, warmup="closed_form", max_steps=50, warmup_max_steps=50)
    solver.start_path(data.lengths, None, data.poses[0], data.tensions[0], sensors=data.sensors)
    objective = solver.module.objective
    assert objective.block_names == ("lengths", "equilibrium", *ALL)
    res = solver.solve_waypoint(0, lambda *a, **k: None)
    reference = FKObjective(irma4u, solver.mu, sensor_blocks(ALL)).loss(
        res.pose, res.tensions, data.lengths[0], **{k: v[0] for k, v in data.sensors.items()}
    )
    assert float(res.loss) == pytest.approx(float(reference), rel=1e-12, abs=1e-15)


def test_tracking_a_simulated_path_with_sensors_lm_and_ufknn(irma4u, tmp_path):
    line = [[0.1 + 0.01 * k, 0.05, 1.0] for k in range(8)]  # a path: 1 cm steps
    data = _simulated(irma4u, tmp_path / "noisy.csv", num_poses=8, positions=line, seed=11)
    for solver in (LevenbergMarquardt(irma4u), UFKNNSolver(irma4u, max_steps=400)):
        path = PathTracker(solver, progress=False).track(
            data.lengths, init_pose=data.poses[0], sensors=data.sensors
        )
        res = path.result
        assert res.converged.all(), (solver.name, res.status_names)
        dp, _ = _distances(res.pose, data.poses)
        limit = 0.01 if solver.name == "lm" else 0.05  # m: noisy sensors, UFKNN's threshold
        assert float(dp.max()) <= limit, (solver.name, dp.tolist())


# ---------------------------------------------------------------- IRMA4U, real measurements
@pytest.fixture(scope="module")
def static(irma4u):
    if not IRMA4U_DATA.is_dir():
        pytest.skip(f"the real IRMA4U measurements are not here ({IRMA4U_DATA} is absent)")
    return load_recording(IRMA4U_DATA / "static_8_final.csv", irma4u)


@needs_irma4u_data
def test_static_poses_with_every_sensor_are_near_the_authors_estimate(irma4u, static):
    lm = LevenbergMarquardt(irma4u)
    res = lm.solve(static.lengths, sensors=static.sensors)  # cold start
    assert res.converged.all(), res.status_names
    dp, da = _distances(res.pose, static.reference_poses)
    assert float(dp.median()) <= 0.012 and float(dp.max()) <= 0.030, dp.tolist()
    assert float(da.median()) <= 1.5 and float(da.max()) <= 6.0, da.tolist()
    assert float(res.tensions.min()) > 0.0
    flagged = flag_result(irma4u, res, static.lengths)
    assert not flagged.slack.any() and flagged.stable.all()


@needs_irma4u_data
def test_static_poses_from_lengths_alone_are_far_and_unphysical(irma4u, static):
    """The contrast the sensors make: lengths alone fit exactly, far from the estimate."""
    res = LevenbergMarquardt(irma4u).solve(static.lengths)
    assert res.converged.all()
    dp, da = _distances(res.pose, static.reference_poses)
    assert float(dp.median()) > 0.010 and float(da.median()) > 2.0
    assert float(res.tensions.min()) < 0.0  # a negative tension: not a physical answer


@needs_irma4u_data
def test_real_recording_with_the_default_sensors_every_sample_converges(irma4u):
    data = load_recording(IRMA4U_DATA / "recording_8_final.csv", irma4u)
    data = data[::4]  # 320 samples at 2.5 Hz (the suite's time; the README runs all 1 280)
    path = PathTracker(LevenbergMarquardt(irma4u), progress=False).track(
        data.lengths, sensors=data.sensors
    )
    res = flag_result(irma4u, path.result, data.lengths)
    assert res.converged.all(), pd.Series(res.status_names).value_counts().to_dict()
    assert not res.slack.any() and float(res.tensions.min()) > 0.0


@pytest.mark.slow
@needs_irma4u_data
def test_track_script_on_the_real_recording_lm_and_ufknn(tmp_path):
    rows = pd.read_csv(IRMA4U_DATA / "recording_8_final.csv").iloc[:12]
    recording = tmp_path / "recording.csv"
    rows.to_csv(recording, index=False)
    run_dir = tmp_path / "run"
    proc = run_script(
        ROOT / "scripts" / "track.py",
        "robot=irma4u",
        "dataset=hardware",
        f"dataset.path={recording}",
        "solvers=[lm,ufknn]",
        "tensorboard=false",
        f"hydra.run.dir={run_dir}",
        cwd=tmp_path,
        timeout=400,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    w = pd.read_csv(run_dir / "waypoints.csv")
    assert set(w["solver"]) == {"lm", "ufknn"}
    assert w["converged"].all(), w[["solver", "status"]].value_counts()
    for column in ("rms_swivels_deg", "rms_inclinometer_deg", "rms_load_cells_n", "chi2_lengths"):
        assert w[column].notna().all(), column
    lm = w[w["solver"] == "lm"]
    assert (lm[["t_1", "t_2", "t_3", "t_4"]] > 0).all().all()
    assert (run_dir / "figures" / "sensor_fit.png").is_file()
    assert (run_dir / "figures" / "pose_track.png").is_file()
    assert "swivels residual, RMS, median [deg]" in (run_dir / "summary.txt").read_text()


def test_sensor_fit_units(irma4u, exact):
    data = exact
    sensors = dict(data.sensors)
    sensors["load_cells"] = sensors["load_cells"] + 3.0
    fit = sensor_fit(irma4u, data.poses, data.tensions, data.lengths, sensors)
    residual, chi2 = fit["load_cells"]
    assert_close(residual, torch.full_like(residual, -3.0))
    expected = (3.0 / irma4u.sensor_std["load_cells"]) ** 2
    assert_close(chi2, torch.full_like(chi2, expected))
    assert Status.STEP_TOLERANCE.converged


@needs_irma4u_data
def test_equilibria_of_a_pulley_robot_find_the_target(irma4u):
    targets = pd.read_csv(IRMA4U_DATA / "targets_8.csv")
    pose = torch.tensor(targets[["x", "y", "z", "phi", "theta", "psi"]].to_numpy()[0])
    lengths = torch.tensor(targets[["l_1", "l_2", "l_3", "l_4"]].to_numpy()[0])
    found = enumerate_equilibria(irma4u, lengths)
    valid = found.result.pose[found.valid]
    assert valid.shape[0] == 1  # one physical equilibrium: the target
    torch.testing.assert_close(valid[0], pose, atol=1e-8, rtol=0)


def test_shared_geometry_never_returns_a_stale_graph(irma4u):
    """The pose geometry is shared only inside one objective evaluation: a pose evaluated
    without gradients and then with them gets its graph, and inference mode works."""

    pose = torch.tensor([0.1, 0.1, 0.9, 0.05, 0.05, 0.01], dtype=D)
    tensions = torch.full((4,), 90.0, dtype=D)
    lengths = irma4u.cable_lengths(pose)
    evaluate(irma4u, pose, tensions, lengths)
    pose.requires_grad_(True)
    rho, _ = evaluate(irma4u, pose, tensions, lengths)
    assert rho.requires_grad
    objective = FKObjective(irma4u, extra_blocks=sensor_blocks(["swivels", "inclinometer"]))
    meas = {"swivels": torch.zeros(4, dtype=D), "inclinometer": torch.zeros(2, dtype=D)}
    with torch.no_grad():
        objective.residuals(pose, tensions, lengths, **meas)
    loss = objective.loss(pose, tensions, lengths, **meas)
    (grad,) = torch.autograd.grad(loss, pose)
    _, jac = objective.residuals_and_jacobian(pose.detach(), tensions, lengths, **meas)
    rho = objective.residuals(pose.detach(), tensions, lengths, **meas)
    torch.testing.assert_close(grad, 2 * (rho @ jac)[:6], atol=1e-9, rtol=1e-9)
    with torch.inference_mode():
        frozen = torch.tensor([0.1, 0.1, 0.9, 0.05, 0.05, 0.01], dtype=D)
        assert objective.residuals(frozen, tensions, lengths, **meas).shape == (16,)
    assert kinematics._SCOPE.get() is None  # nothing kept after the evaluation


def test_ufknn_refuses_readings_of_another_length(irma4u, exact):
    data = exact
    solver = UFKNNSolver(irma4u)
    short = {"swivels": data.sensors["swivels"][:2]}
    with pytest.raises(ValueError, match=r"swivels readings must have one row per waypoint \(6\)"):
        solver.start_path(data.lengths, None, data.poses[0], data.tensions[0], sensors=short)
    with pytest.raises(ValueError, match=r"swivels measurements must have shape \(\.\.\., 4\)"):
        bad = {"swivels": data.sensors["swivels"][:, :3]}
        solver.start_path(data.lengths, None, data.poses[0], data.tensions[0], sensors=bad)
