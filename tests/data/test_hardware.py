"""Hardware recordings: marker registration, loader validation, simulator, tracking a recording."""

from __future__ import annotations

import math

import pandas as pd
import pytest
import torch
from conftest import TOL, assert_close, compose_config, load_robot
from hydra.utils import instantiate

from cdpr_fk import LevenbergMarquardt, PathTracker
from cdpr_fk.analysis.hardware import frame_size, hardware_errors, hardware_summary
from cdpr_fk.data import DatasetError, load_recording, register_markers, simulate_recording
from cdpr_fk.model import rotation_matrix

D = torch.float64


@pytest.fixture(scope="module")
def robot():
    return load_robot("craft4_measured")


def track(robot, *args, **kwargs):
    """A recording tracked by the one path loop with the LM."""
    return PathTracker(LevenbergMarquardt(robot)).track(*args, **kwargs)


def _random_poses(gen, n):
    pos = torch.rand(n, 3, generator=gen, dtype=torch.float64) * 2.0
    ang = (torch.rand(n, 3, generator=gen, dtype=torch.float64) - 0.5) * 2.0
    return torch.cat([pos, ang], -1)


def _markers_of(robot, poses):
    return poses[:, None, :3] + robot.markers @ rotation_matrix(poses[:, 3:]).transpose(-1, -2)


# ----------------------------------------------------------------------- registration
def test_markers_to_pose_exact(robot, gen):
    poses = _random_poses(gen, 64)
    est, res = register_markers(robot.markers, _markers_of(robot, poses))
    assert_close(est, poses)
    assert float(res.max()) < TOL[D]["atol"]


def test_markers_to_pose_within_noise(robot, gen):
    poses = _random_poses(gen, 200)
    sigma = 20e-6
    q = _markers_of(robot, poses) + sigma * torch.randn(
        200, 3, 3, generator=gen, dtype=torch.float64
    )
    est, res = register_markers(robot.markers, q)
    # position: noise / sqrt(K) per axis; 6 sigma is safe for 200 x 3 draws
    assert float((est[:, :3] - poses[:, :3]).abs().max()) < 6 * sigma
    # orientation: noise over the marker baseline (~0.1 m)
    assert float((est[:, 3:] - poses[:, 3:]).abs().max()) < 6 * sigma / 0.05
    assert 0.2 * sigma < float(res.mean()) < 2 * sigma


def test_markers_reflection_and_degenerate():
    # a mirrored (non-coplanar) marker set would fit exactly with det R = -1: Kabsch must
    # return a proper rotation, hence a visible fit residual
    body = torch.tensor([[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1], [0, 0, 0]], dtype=torch.float64)
    est, res = register_markers(body, (body * torch.tensor([-1.0, 1.0, 1.0]))[None])
    assert torch.isfinite(est).all() and float(res[0]) > 1e-2
    assert float(torch.linalg.det(rotation_matrix(est[:, 3:]))[0]) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="collinear"):
        register_markers([[0, 0, 0], [1, 0, 0], [2, 0, 0]], torch.zeros(3, 3))


# ----------------------------------------------------------------------- loader
def _table(robot, n=4, **extra):
    gen = torch.Generator().manual_seed(7)
    sim = simulate_recording(
        robot, None, num_poses=n, seed=1, tension_noise=0.0, tracker_noise=(0, 0)
    )
    table = sim.table.copy()
    for k, v in extra.items():
        table[k] = v
    return table, sim, gen


def _csv(tmp_path, table, name="rec.csv"):
    path = tmp_path / name
    table.to_csv(path, index=False)
    return path


def test_load_csv_and_parquet(robot, tmp_path):
    table, sim, _ = _table(robot)
    rec = load_recording(_csv(tmp_path, table), robot)
    assert len(rec) == 4 and rec.pose_source == "markers" and rec.wrenches is None
    assert_close(rec.poses, sim.poses)
    torch.testing.assert_close(
        rec.lengths, sim.true_robot.unstrained_lengths(sim.poses, sim.tensions)
    )
    torch.testing.assert_close(rec.init_pose, rec.poses[0])
    torch.testing.assert_close(rec.init_tensions, rec.tensions[0])
    assert rec.time.tolist() == [0.0, 1.0, 2.0, 3.0]
    pq = tmp_path / "rec.parquet"
    table.to_parquet(pq, index=False)
    rec_pq = load_recording(pq, robot)
    torch.testing.assert_close(rec_pq.lengths, rec.lengths, atol=0, rtol=0)
    torch.testing.assert_close(rec_pq.poses, rec.poses, atol=0, rtol=0)


def test_pose_columns_win_and_wrench(robot, tmp_path):
    table, sim, _ = _table(robot)
    for j, c in enumerate(["x", "y", "z", "phi", "theta", "psi"]):
        table[c] = sim.poses[:, j].numpy() + 0.01
    for c, v in zip(
        ["f_x", "f_y", "f_z", "tau_x", "tau_y", "tau_z"], [0, 0, -73.7, 0, 0, 0], strict=True
    ):
        table[c] = v
    rec = load_recording(_csv(tmp_path, table), robot, init_pose=[1.8, 2.1, 1.0, 0, 0, 0])
    assert rec.pose_source == "pose"
    torch.testing.assert_close(rec.poses, sim.poses + 0.01)
    assert rec.marker_residual is not None and float(rec.marker_residual.max()) < TOL[D]["atol"]
    assert rec.wrenches.shape == (4, 6) and float(rec.wrenches[0, 2]) == -73.7
    assert rec.init_pose.tolist() == [1.8, 2.1, 1.0, 0, 0, 0]


def _edit(table, fn):
    t = table.astype(object).copy()
    fn(t)
    return t


CASES = {
    "missing column": (lambda t: t.drop(columns=["l_2"]), r"missing column\(s\) \['l_2'\]"),
    "more cables": (lambda t: t.assign(l_5=1.0), r"more cables than the robot"),
    "no lengths": (
        lambda t: t.drop(columns=["l_1", "l_2", "l_3", "l_4"]),
        r"missing column\(s\) \['l_1'",
    ),
    "gap in numbering": (
        lambda t: t.rename(columns={"l_2": "l_7"}),
        r"missing column\(s\) \['l_2', 'l_5'",
    ),
    "non-numeric": (
        lambda t: _edit(t, lambda u: u.__setitem__("l_3", ["1.0", "1.1", "abc", "1.2"])),
        r"data row 3 .*column 'l_3': non-numeric value 'abc'",
    ),
    "empty cell": (
        lambda t: _edit(t, lambda u: u.__setitem__("t_2", [1.0, "", 2.0, 3.0])),
        r"data row 2 .*column 't_2': empty cell",
    ),
    "nan": (
        lambda t: _edit(t, lambda u: u.__setitem__("marker_1_x", [1.0, 2.0, 3.0, "nan"])),
        r"data row 4 .*column 'marker_1_x': NaN",
    ),
    "non-positive": (
        lambda t: _edit(t, lambda u: u.__setitem__("l_4", [1.0, 1.0, 1.0, -0.5])),
        r"data row 4 .*column 'l_4': non-positive length -0.5",
    ),
    "millimetres": (
        lambda t: t.assign(**{f"l_{i}": t[f"l_{i}"] * 1000 for i in range(1, 5)}),
        r"looks like millimetres",
    ),
    "partial wrench": (
        lambda t: t.assign(f_x=0.0, f_y=0.0),
        r"wrench columns are incomplete.*'f_z'",
    ),
    "partial pose": (lambda t: t.assign(x=1.0), r"pose columns are incomplete"),
    "incomplete marker": (
        lambda t: t.drop(columns=["marker_2_z"]),
        r"marker 2 is incomplete.*'marker_2_z'",
    ),
    "marker count": (
        lambda t: t.drop(columns=["marker_3_x", "marker_3_y", "marker_3_z"]),
        r"K >= 3",
    ),
    "tension count": (lambda t: t.drop(columns=["t_4"]), r"3 tension columns"),
    "fewer cables": (lambda t: t.drop(columns=["l_4"]), r"fewer cables than the robot.*m = 4"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_dataset_errors(robot, tmp_path, case):
    table, _, _ = _table(robot)
    edit, match = CASES[case]
    path = _csv(tmp_path, edit(table))
    with pytest.raises(DatasetError, match=match) as err:
        load_recording(path, robot)
    assert str(path) in str(err.value)  # the message names the file


def test_dataset_errors_files(robot, tmp_path):
    with pytest.raises(DatasetError, match="no such file"):
        load_recording(tmp_path / "missing.csv", robot)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(DatasetError, match="empty"):
        load_recording(empty, robot)
    header = tmp_path / "header.csv"
    header.write_text("l_1,l_2,l_3,l_4\n")
    with pytest.raises(DatasetError, match="no data rows"):
        load_recording(header, robot)
    dup = tmp_path / "dup.csv"
    dup.write_text("l_1,l_2,l_3,l_4,l_2\n1,1,1,1,1\n")
    with pytest.raises(DatasetError, match=r"duplicate column 'l_2' \(columns 2 and 5"):
        load_recording(dup, robot)
    ragged = tmp_path / "ragged.csv"
    ragged.write_text("l_1,l_2,l_3,l_4\n1,1,1,1\n1,1,1\n")
    with pytest.raises(DatasetError, match="data row 2 .*3 cells"):
        load_recording(ragged, robot)
    with pytest.raises(DatasetError, match="unsupported format"):
        load_recording(_csv(tmp_path, pd.DataFrame({"l_1": [1.0]}), "rec.txt"), robot)
    table, _, _ = _table(robot)
    no_markers = load_robot("craft4_measured", "robot.markers=null")
    with pytest.raises(DatasetError, match="no 'markers:'"):
        load_recording(_csv(tmp_path, table), no_markers)


# ----------------------------------------------------------------------- simulator + tracking
def test_noise_free_recording_tracked_to_1e_9(tmp_path):
    # the true cables have a drum-to-exit length H (eq. 23); the solver's robot models it
    robot = load_robot("craft4_measured", "robot.cable.drum_length=1.5")
    sim = simulate_recording(
        robot,
        tmp_path / "rec.csv",
        drum_length=1.5,
        tracker_noise=(0, 0),
        tension_noise=0.0,
        seed=2,
    )
    rec = load_recording(sim.path, robot)
    res = track(
        robot, rec.lengths, rec.wrenches, init_pose=rec.init_pose, init_tensions=rec.init_tensions
    )
    assert bool(res.result.converged.all())
    assert float((res.result.pose[:, :3] - sim.poses[:, :3]).abs().max()) <= TOL[D]["solve"]
    assert float((res.result.pose[:, :3] - rec.poses[:, :3]).abs().max()) <= TOL[D]["solve"]
    # without eq. 23 in the model the same recording is off by millimetres
    plain = load_robot("craft4_measured")
    off = track(plain, rec.lengths, None, init_pose=rec.init_pose)
    assert float((off.result.pose[:, :3] - sim.poses[:, :3]).abs().max()) > 1e-4


def test_default_noise_within_millimetres(tmp_path):
    robot = load_robot("craft4_measured")
    sim = simulate_recording(
        robot, tmp_path / "rec.csv", calibration_error=0.003, encoder_resolution=1e-5, seed=4
    )
    rec = load_recording(sim.path, robot)
    ratio = rec.lengths / 1e-5
    assert float((ratio - ratio.round()).abs().max()) < 1e-6  # encoder quantization
    assert 0.1 < float((rec.tensions - sim.tensions).std()) < 5.0  # load cell noise 2 N
    res = track(robot, rec.lengths, None, init_pose=rec.init_pose)
    assert bool(res.result.converged.all())
    err = hardware_errors(robot, res.result.pose, res.result.tensions, rec.lengths, rec.poses)
    summary = hardware_summary(err)
    assert err["position_error_xyz_m"].shape == (10, 3) and err["length_error_m"].shape == (10, 4)
    assert max(summary[f"position_error_max_m_{a}"] for a in "xyz") < 0.01
    assert (
        1e-5 < float(torch.linalg.vector_norm(err["position_error_xyz_m"], dim=-1).mean()) < 0.005
    )
    assert summary["position_error_rel_max_pct"] < 0.3
    assert summary["orientation_error_max_deg_z"] < 3.0


def test_simulator_config_composes(tmp_path):
    cfg = compose_config(
        f"output={tmp_path / 'r.parquet'}",
        "robot=craft8_measured",
        "simulate.num_poses=3",
        config_name="simulate_hardware",
    )
    robot = instantiate(cfg.robot)
    sim = instantiate(cfg.simulate)(robot, output=cfg.output)
    rec = load_recording(sim.path, robot)
    assert len(rec) == 3 and rec.lengths.shape == (3, 8) and rec.pose_source == "markers"
    # the same seed gives the same recording
    again = instantiate(cfg.simulate)(robot, output=None)
    pd.testing.assert_frame_equal(again.table, sim.table)


def test_frame_size_and_angle_wrap(craft4):
    torch.testing.assert_close(
        frame_size(craft4), torch.tensor([4.24, 3.67, 2.76], dtype=torch.float64)
    )
    pose = torch.tensor([[0.0, 0.0, 1.0, 0.0, 0.0, math.pi - 0.01]], dtype=torch.float64)
    true = torch.tensor([[0.0, 0.0, 1.0, 0.0, 0.0, -math.pi + 0.01]], dtype=torch.float64)
    err = hardware_errors(
        craft4, pose, torch.ones(1, 4), craft4.unstrained_lengths(pose, torch.ones(1, 4)), true
    )
    torch.testing.assert_close(
        err["orientation_error_xyz_deg"][0, 2],
        torch.tensor(-0.02 * 180 / math.pi, dtype=torch.float64),
    )
    assert float(err["length_error_m"].abs().max()) == 0.0
