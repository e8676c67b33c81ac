"""The hardware simulator and loader on a robot with sagging cables: simulate -> load -> FK."""

from __future__ import annotations

import pytest
import torch

from cdpr_fk import FKObjective, LevenbergMarquardt, PathTracker
from cdpr_fk.analysis.tables import cable_table, waypoint_table
from cdpr_fk.data import load_recording, perturbed_robot, simulate, simulate_recording
from cdpr_fk.model import CableRobot, SaggingCable
from cdpr_fk.model.sag_igsp import sag_inverse_kinematics

FIELD = [[60, 40, 40], [-60, 40, 40], [-60, -40, 40], [60, -40, 40.0]]
CAMERA = [[0.3, 0.3, 0.1], [-0.3, 0.3, 0.1], [-0.3, -0.3, 0.1], [0.3, -0.3, 0.1]]
QUIET = {
    "tracker_noise": (0.0, 0.0),
    "tension_noise": 0.0,
    "inclinometer_noise": 0.0,
    "yaw_noise": 0.0,
}


@pytest.fixture(scope="module")
def robot():
    """A field camera whose 70-100 m cables sag by metres (anchors above P: off the centre of
    the field it tilts)."""
    cable = SaggingCable(axial_stiffness=3e5, linear_density=0.1)
    return CableRobot(FIELD, CAMERA, 25.0, cable, tension_bounds=(1, 5000), name="cam")


def _simulate(robot, path, **kwargs):
    options = {"num_poses": 3, "region": 0.2, "z_range": (10.0, 15.0), "ground_truth": "pose"}
    sensors = ["inclinometer", "yaw", "load_cells"]
    return simulate_recording(robot, path, **{**options, "sensors": sensors, **QUIET, **kwargs})


def test_simulate_load_solve_recovers_the_poses(robot, tmp_path):
    sim = _simulate(robot, tmp_path / "rec.csv", yaw_range=0.2)
    assert sim.forces.shape == (3, 4, 2) and sim.tensions.shape == (3, 4)
    assert float(sim.poses[:, 3:5].abs().max()) > 1e-3  # roll and pitch solved by the sag IK
    # the equilibria are the sag IK's: its lengths at the simulated poses are the encoders'
    ik = sag_inverse_kinematics(robot, sim.poses)
    lengths = torch.tensor(sim.table[[f"l_{i}" for i in range(1, 5)]].to_numpy())
    torch.testing.assert_close(lengths, ik.lengths, rtol=0, atol=1e-9)
    # the load cells read the tension at the exit, above the platform end's by the weight
    cells = torch.tensor(sim.table[[f"t_{i}" for i in range(1, 5)]].to_numpy())
    torch.testing.assert_close(cells, ik.exit_tensions, rtol=0, atol=1e-9)
    assert bool((cells > sim.tensions).all())
    data = load_recording(tmp_path / "rec.csv", robot)
    assert sorted(data.sensors) == ["inclinometer", "load_cells", "yaw"]
    lm = LevenbergMarquardt(robot, compile=False)
    start = data.poses + torch.tensor([0.05, -0.05, 0.05, 0.01, -0.01, 0.01], dtype=torch.float64)
    for sensors in (None, data.sensors):
        res = lm.solve(data.lengths, init_pose=start, sensors=sensors)
        assert bool(res.converged.all()), res.status_names
        assert float((res.pose - sim.poses).abs().max()) <= 1e-9  # [m, rad]
        torch.testing.assert_close(res.exit_tensions, cells, rtol=0, atol=1e-7)


def test_a_drum_and_exit_point_error_in_the_true_robot(robot):
    sim = _simulate(robot, None, drum_length=3.0, calibration_error=0.05, positions=[[5, 2, 12.0]])
    true = sim.true_robot
    assert isinstance(true.cable, SaggingCable)
    assert float((true.cable.drum() - 3.0).abs().max()) == 0.0
    assert float((true.exit_points - robot.exit_points).abs().max()) > 1e-3
    lengths = torch.tensor(sim.table[[f"l_{i}" for i in range(1, 5)]].to_numpy())
    res = LevenbergMarquardt(true, compile=False).solve(lengths, init_pose=sim.poses)
    assert float((res.pose - sim.poses).abs().max()) <= 1e-9
    same = perturbed_robot(robot, 0.0, 3.0)
    assert float((same.cable.linear_density - robot.cable.linear_density).abs().max()) == 0.0


def test_what_the_sag_model_cannot_simulate_is_refused(robot):
    with pytest.raises(ValueError, match="sensors: 'swivels' needs a robot with swivel pulleys"):
        _simulate(robot, None, sensors=["swivels"])


def test_the_report_of_a_recording_reads_the_catenaries(robot, tmp_path):
    sim = _simulate(robot, tmp_path / "rec.csv", positions=[[5, 2, 12.0], [-4, 3, 11.0]])
    data = load_recording(tmp_path / "rec.csv", robot)
    path = PathTracker(LevenbergMarquardt(robot, compile=False)).track(
        data.lengths, data.wrenches, data.poses[0], sensors=data.sensors
    )
    objective = FKObjective(robot)
    rows = waypoint_table(objective, data, "lm", path)
    for column in ("rms_lengths_mm", "rms_load_cells_n", "rms_inclinometer_deg", "rms_yaw_deg"):
        assert float(rows[column].max()) <= 1e-6, column
    assert float(rows["load_cell_residual_max_n"].max()) <= 1e-6  # against the exit tension
    assert float(rows["position_error_m"].max()) <= 1e-9
    cables = cable_table(robot, data, "lm", path)
    assert float(cables["load_cell_residual_n"].abs().max()) <= 1e-6
    assert float(cables["length_error_m"].abs().max()) <= 1e-9  # the chord miss
    assert bool((path.result.exit_tensions > sim.tensions).all())


def test_sagging_equilibria_check_their_positions_as_the_igsp(robot):
    # (N, 6) poses for (N, 3) positions: the IGSP's error, not 2N wrong positions
    with pytest.raises(ValueError, match=r"positions must have shape \(N, 3\) \[m\], got \(2, 6\)"):
        simulate._static_equilibria(robot, torch.zeros(2, 6, dtype=torch.float64), 0.0)
    with pytest.raises(ValueError, match=r"yaw must be a float or have shape \(2,\), got \(3,\)"):
        simulate._static_equilibria(robot, torch.zeros(2, 3, dtype=torch.float64), [0.0] * 3)
