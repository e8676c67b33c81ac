"""The data layer of a multi-sensor FK: sensor columns of a recording, their selection and
errors, reference poses and angle conventions, the simulator's sensor columns, the real IRMA4U
recordings."""

from __future__ import annotations

import logging
import math
import re
from pathlib import Path

import pandas as pd
import pytest
import torch
from conftest import TOL, assert_close, compose_config, load_robot
from hydra.utils import instantiate

from cdpr_fk import LevenbergMarquardt
from cdpr_fk.data import DatasetError, PathData, load_recording, simulate_recording
from cdpr_fk.model import convert_angles, sensor_blocks
from cdpr_fk.model.sensors import corrected_readings, raw_readings

D = torch.float64
ALL = ["swivels", "inclinometer", "yaw", "load_cells"]
SWIVELS = ["swivel_1", "swivel_2", "swivel_3", "swivel_4"]
IRMA4U_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "reference" / "irma4u"
needs_irma4u_data = pytest.mark.skipif(
    not IRMA4U_DATA.is_dir(),
    reason=f"the real IRMA4U recordings are not here ({IRMA4U_DATA} is absent)",
)


@pytest.fixture(scope="module")
def irma4u():
    return load_robot("irma4u")


@pytest.fixture(scope="module")
def craft4m():
    return load_robot("craft4_measured")


@pytest.fixture(scope="module")
def noise_free(irma4u):
    """A noise-free simulated recording of irma4u with every sensor and the exact pose."""
    return simulate_recording(
        irma4u,
        None,
        num_poses=4,
        ground_truth="pose",
        sensors=ALL,
        tension_noise=0.0,
        swivel_noise=0.0,
        inclinometer_noise=0.0,
        yaw_noise=0.0,
        seed=5,
    )


def _csv(tmp_path, table, name="rec.csv"):
    path = tmp_path / name
    table.to_csv(path, index=False)
    return path


def _with(table, **values):
    """A copy of ``table`` (object dtype, so that cells may be text) with columns set."""
    t = table.astype(object).copy()
    for k, v in values.items():
        t[k] = v
    return t


def _model(robot, poses, tensions):
    """The sensor models' readings at ``poses`` / ``tensions``, by sensor name."""
    return {b.name: b.predict(robot, poses, tensions, False)[0] for b in sensor_blocks(ALL)}


# ----------------------------------------------------------------------- reading the columns
def test_every_sensor_column_is_read(irma4u, noise_free, tmp_path):
    table = noise_free.table
    rec = load_recording(_csv(tmp_path, table), irma4u)
    assert list(rec.sensors) == ALL
    shapes = {k: tuple(v.shape) for k, v in rec.sensors.items()}
    assert shapes == {
        "swivels": (4, 4),
        "inclinometer": (4, 2),
        "yaw": (4, 1),
        "load_cells": (4, 4),
    }
    columns = {
        "swivels": SWIVELS,
        "inclinometer": ["incl_roll", "incl_pitch"],
        "yaw": ["incl_yaw"],
        "load_cells": ["t_1", "t_2", "t_3", "t_4"],
    }
    for name, cols in columns.items():
        expected = torch.tensor(table[cols].to_numpy(dtype=float), dtype=D)
        torch.testing.assert_close(rec.sensors[name], expected, atol=0, rtol=0)
    torch.testing.assert_close(rec.tensions, rec.sensors["load_cells"], atol=0, rtol=0)
    assert rec.reference_poses is None and rec.samples is None
    assert_close(rec.poses, noise_free.poses)


def test_selection_picks_the_sensors_and_skips_the_others(irma4u, noise_free, tmp_path):
    # an unread sensor column is not parsed: its bad cell is no error
    table = _with(noise_free.table, swivel_2=["1.0", "abc", "1.0", "1.0"])
    rec = load_recording(_csv(tmp_path, table), irma4u, sensors=["inclinometer", "yaw"])
    assert list(rec.sensors) == ["inclinometer", "yaw"]
    # the load cells still fill the tensions when they are not a sensor of the objective
    assert_close(rec.tensions, noise_free.sensors["load_cells"])
    none = load_recording(_csv(tmp_path, table), irma4u, sensors=[])
    assert none.sensors is None and none.tensions is not None
    # the order of the list does not matter: PathData.sensors follows SENSORS
    picked = load_recording(_csv(tmp_path, noise_free.table), irma4u, sensors=["yaw", "swivels"])
    assert list(picked.sensors) == ["swivels", "yaw"]


def test_automatic_selection_takes_only_what_is_present(irma4u, noise_free, tmp_path):
    table = noise_free.table.drop(columns=["incl_roll", "incl_pitch", "incl_yaw"])
    rec = load_recording(_csv(tmp_path, table), irma4u)
    assert list(rec.sensors) == ["swivels", "load_cells"]
    bare = table.drop(columns=SWIVELS + ["t_1", "t_2", "t_3", "t_4"])
    assert load_recording(_csv(tmp_path, bare), irma4u).sensors is None


def test_swivel_columns_for_a_robot_without_pulleys_are_ignored_with_one_warning(
    craft4m, tmp_path, caplog
):
    sim = simulate_recording(craft4m, None, num_poses=3, ground_truth="pose", seed=1)
    assert "swivel_1" not in sim.table  # the simulator writes no swivels for it
    table = sim.table.assign(**{c: 0.5 for c in SWIVELS})
    path = _csv(tmp_path, table)
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.data.hardware"):
        rec = load_recording(path, craft4m)
    assert list(rec.sensors) == ["inclinometer", "load_cells"]
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warnings == [
        f"{path}: craft4_measured has no swivel pulleys: ignoring column(s) {SWIVELS}"
    ]


def test_unknown_columns_are_reported_once_with_their_list(irma4u, noise_free, tmp_path, caplog):
    table = noise_free.table.assign(humidity=0.4, temperature=21.0)
    path = _csv(tmp_path, table)
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.data.hardware"):
        rec = load_recording(path, irma4u)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warnings == [f"{path}: ignoring unknown column(s) ['humidity', 'temperature']"]
    assert list(rec.sensors) == ALL


def test_sample_column_and_slicing(irma4u, noise_free, tmp_path):
    table = noise_free.table.assign(sample=[10, 20, 30, 40])
    rec = load_recording(_csv(tmp_path, table), irma4u)
    assert rec.samples.dtype == torch.int64 and rec.samples.tolist() == [10, 20, 30, 40]
    part = rec[1:3]
    assert part.samples.tolist() == [20, 30]
    for name, value in rec.sensors.items():
        torch.testing.assert_close(part.sensors[name], value[1:3], atol=0, rtol=0)
    picked = rec[torch.tensor([3, 0])]
    assert picked.samples.tolist() == [40, 10] and picked.sensors["yaw"].shape == (2, 1)


# ----------------------------------------------------------------------- poses, conventions
def _xyz(poses):
    return torch.cat([poses[:, :3], convert_angles(poses[:, 3:], "zyx", "xyz")], -1)


def test_pose_columns_in_the_xyz_convention(irma4u, tmp_path):
    sim = simulate_recording(
        irma4u, None, num_poses=4, ground_truth="pose", pose_convention="xyz", yaw_range=0.3
    )
    assert {"a", "b", "c"} <= set(sim.table) and "phi" not in sim.table
    path = _csv(tmp_path, sim.table)
    rec = load_recording(path, irma4u)
    assert_close(rec.poses, sim.poses)
    assert load_recording(path, irma4u, pose_convention="xyz").poses.equal(rec.poses)
    # a file that names xyz angles phi, theta, psi: read as such only when told
    renamed = sim.table.rename(columns={"a": "phi", "b": "theta", "c": "psi"})
    path = _csv(tmp_path, renamed, "renamed.csv")
    told = load_recording(path, irma4u, pose_convention="xyz")
    assert_close(told.poses, sim.poses)
    raw = load_recording(path, irma4u)
    expected = torch.tensor(sim.table[["x", "y", "z", "a", "b", "c"]].to_numpy(), dtype=D)
    torch.testing.assert_close(raw.poses, expected, atol=0, rtol=0)


def test_reference_poses_are_converted_and_are_not_ground_truth(irma4u, noise_free, tmp_path):
    ref = _xyz(noise_free.poses + 0.01)
    table = noise_free.table.drop(columns=["x", "y", "z", "phi", "theta", "psi"])
    for j, c in enumerate(["x_ref", "y_ref", "z_ref", "a_ref", "b_ref", "c_ref"]):
        table[c] = ref[:, j].numpy()
    rec = load_recording(_csv(tmp_path, table), irma4u)
    assert rec.poses is None and rec.init_pose is None and rec.pose_source is None
    assert_close(rec.reference_poses, noise_free.poses + 0.01)
    ours = table.rename(columns={"a_ref": "phi_ref", "b_ref": "theta_ref", "c_ref": "psi_ref"})
    raw = load_recording(_csv(tmp_path, ours, "ours.csv"), irma4u)
    torch.testing.assert_close(raw.reference_poses, ref, atol=0, rtol=0)


# ----------------------------------------------------------------------- errors
def _pulley_specs(robot):
    return list(robot.pulleys.specs)


FILE_ERRORS = {
    "missing swivel": (
        lambda t: t.drop(columns=["swivel_3"]),
        {},
        "sensor 'swivels' needs column(s) ['swivel_1', 'swivel_2', 'swivel_3', 'swivel_4']: "
        "missing column(s) ['swivel_3']",
    ),
    "swivel of no cable": (
        lambda t: t.assign(swivel_5=0.1),
        {},
        "column(s) ['swivel_5'] name no cable (the robot has m = 4)",
    ),
    "half an inclinometer": (
        lambda t: t.drop(columns=["incl_pitch"]),
        {},
        "inclinometer columns are incomplete: have ['incl_roll'], missing column(s) ['incl_pitch']",
    ),
    "sensor asked for, absent": (
        lambda t: t.drop(columns=["incl_yaw"]),
        {"sensors": ["yaw", "load_cells"]},
        "sensor 'yaw' needs column(s) ['incl_yaw']: missing column(s) ['incl_yaw']",
    ),
    "load cells asked for, absent": (
        lambda t: t.drop(columns=["t_1", "t_2", "t_3", "t_4"]),
        {"sensors": ["load_cells"]},
        "sensor 'load_cells' needs column(s) ['t_1', 't_2', 't_3', 't_4']: missing column(s) "
        "['t_1', 't_2', 't_3', 't_4']",
    ),
    "non-numeric swivel": (
        lambda t: _with(t, swivel_2=["1.0", "abc", "1.0", "1.0"]),
        {},
        "data row 2 (1-based, the first row after the header), column 'swivel_2': "
        "non-numeric value 'abc'",
    ),
    "infinite pitch": (
        lambda t: _with(t, incl_pitch=[0.0, 0.0, "inf", 0.0]),
        {},
        "data row 3 (1-based, the first row after the header), column 'incl_pitch': "
        "infinite value 'inf'",
    ),
    "nan yaw": (
        lambda t: _with(t, incl_yaw=[0.0, 0.0, 0.0, "nan"]),
        {},
        "data row 4 (1-based, the first row after the header), column 'incl_yaw': NaN 'nan'",
    ),
    "empty load cell": (
        lambda t: _with(t, t_3=[1.0, "", 2.0, 3.0]),
        {"sensors": ["swivels"]},
        "data row 2 (1-based, the first row after the header), column 't_3': empty cell (NaN)",
    ),
    "non-integer sample": (
        lambda t: t.assign(sample=[1.0, 2.0, 2.5, 4.0]),
        {},
        "data row 3 (1-based, the first row after the header), column 'sample': "
        "non-integer index 2.5",
    ),
    "both conventions": (
        lambda t: t.assign(a=0.0),
        {},
        "pose angle columns of both conventions: ['phi', 'theta', 'psi'] (R = Rz Ry Rx) and "
        "['a'] (R = Rx Ry Rz); keep one set",
    ),
    "abc told zyx": (
        lambda t: t.rename(columns={"phi": "a", "theta": "b", "psi": "c"}),
        {"pose_convention": "zyx"},
        "columns ['a', 'b', 'c'] are angles of R = Rx(a) Ry(b) Rz(c) but pose_convention='zyx';"
        " leave pose_convention null to read them by their names",
    ),
    "partial reference": (
        lambda t: t.assign(x_ref=0.0, y_ref=0.0),
        {},
        "reference pose columns are incomplete: have ['x_ref', 'y_ref'], missing column(s) "
        "['z_ref', 'phi_ref', 'theta_ref', 'psi_ref']",
    ),
}


# ----------------------------------------------------------- units and physical ranges
def _const(table, columns, value, row=None):
    """``table`` with ``columns`` set to ``value`` (in every row, or in data row ``row``)."""
    t = table.copy()
    for c in columns:
        if row is None:
            t[c] = value
        else:
            t.loc[row - 1, c] = value
    return t


LOAD_CELLS = ["t_1", "t_2", "t_3", "t_4"]
ROW = "data row {} (1-based, the first row after the header)"
RANGE_ERRORS = {
    "a swivel column in degrees": (
        lambda t: _const(t, ["swivel_3"], -75.0),
        {},
        "column 'swivel_3': median |value| 75 is beyond a swivel angle (one turn, |angle| <= 2"
        " pi) in radians: looks like degrees, factor 57.3; the angles must be in radians"
        " (multiply by pi/180)",
    ),
    "one swivel reading beyond a turn": (
        lambda t: _const(t, ["swivel_4"], 6.3, row=2),
        {},
        f"{ROW.format(2)}, column 'swivel_4': 6.3 is beyond a swivel angle (one turn, |angle| <="
        " 2 pi) in radians (0.11 if it is in degrees): not a reading of this angle; 1 such"
        " row(s) in the column",
    ),
    "a roll reading beyond pi": (
        lambda t: _const(t, ["incl_roll"], 4.0, row=2),
        {},
        f"{ROW.format(2)}, column 'incl_roll': 4.0 is beyond a roll angle (|roll| <= pi) in"
        " radians (0.06981 if it is in degrees): not a reading of this angle; 1 such row(s) in"
        " the column",
    ),
    "a pitch column in degrees": (
        lambda t: _const(t, ["incl_pitch"], 2.0),
        {},
        "column 'incl_pitch': median |value| 2 is beyond a pitch angle (|pitch| <= pi/2) in"
        " radians: looks like degrees, factor 57.3; the angles must be in radians (multiply by"
        " pi/180)",
    ),
    "a yaw column in degrees": (
        lambda t: _const(t, ["incl_yaw"], 12.0),
        {},
        "column 'incl_yaw': median |value| 12 is beyond a heading (one turn, |yaw| <= 2 pi) in"
        " radians: looks like degrees, factor 57.3; the angles must be in radians (multiply by"
        " pi/180)",
    ),
    "load cells in kilograms-force": (
        lambda t: _const(t, LOAD_CELLS, 2.0),
        {},
        "columns t_1..t_4: the load cells sum to a median 0.0628 x the platform weight m g ="
        " 127.5 N; the cables hold that force, so their tensions sum to at least it: looks like"
        " kilograms-force, factor 9.81 (multiply by 9.81)",
    ),
    "a roll reported as one turn": (
        lambda t: t.assign(incl_roll=t["incl_roll"] % (2 * math.pi)),
        {},
        "column 'incl_roll': median 6.23219 is beyond a roll angle (|roll| <= pi) but every value is"
        " within [0, 2 pi]: a roll reported as one turn; write it in [-pi, pi] (subtract 2 pi"
        " from the values above pi)",
    ),
    "load cells far below the weight": (
        lambda t: _const(t, LOAD_CELLS, 0.5),
        {},
        "columns t_1..t_4: the load cells sum to a median 0.0157 x the platform weight m g ="
        " 127.5 N; the cables hold that force, so their tensions sum to at least it: the load"
        " cells must be in newtons",
    ),
    "a pushing load cell": (
        lambda t: _const(t, ["t_2"], -46.0, row=4),
        {},
        f"{ROW.format(4)}, column 't_2': load cell reading -46.0 N: a cable cannot push (a"
        " reading below -45 N, the larger of 3 x the load cells' deviation sensors.load_cells ="
        " 15 N and 0.05 x t_max = 400 N, is beyond their error and drift)",
    ),
    "an absurd load cell": (
        lambda t: _const(t, ["t_1"], 4001.0, row=1),
        {},
        f"{ROW.format(1)}, column 't_1': load cell reading 4001.0 N: more than 10 x the winch"
        " limit t_max = 400 N, beyond what a cable sized for it can carry",
    ),
}


@pytest.mark.parametrize("case", sorted(RANGE_ERRORS))
def test_sensor_columns_are_judged_against_their_range_and_the_weight(
    irma4u, noise_free, tmp_path, case
):
    edit, kwargs, message = RANGE_ERRORS[case]
    path = _csv(tmp_path, edit(noise_free.table))
    with pytest.raises(DatasetError, match=f"^{re.escape(f'{path}: {message}')}$"):
        load_recording(path, irma4u, **kwargs)


def test_readings_at_the_edges_of_their_range_load(irma4u, noise_free, tmp_path):
    """Encoders in [0, 2 pi), roll and pitch at their limits written with 12 digits, a slack
    cable's 0 N and a small negative load-cell drift are readings."""
    table = noise_free.table.copy()
    table["swivel_2"] = table["swivel_2"] % (2 * math.pi)  # an encoder reporting [0, 2 pi)
    table.loc[0, "incl_roll"] = 3.14159265359  # > math.pi by 2e-13
    table.loc[1, "incl_pitch"] = -1.5707963268
    table.loc[2, "t_4"] = 0.0
    table.loc[3, "t_1"] = -44.0
    rec = load_recording(_csv(tmp_path, table), irma4u)
    assert float(rec.sensors["inclinometer"][0, 0]) == 3.14159265359
    assert float(rec.sensors["load_cells"][3, 0]) == -44.0
    assert float(rec.sensors["swivels"][:, 1].min()) >= 0.0


def test_load_cells_outside_the_objective_are_only_warned_about(
    irma4u, noise_free, tmp_path, caplog
):
    """Load cells in kilograms-force, or pushing, when they are not a sensor read: they give only
    the first guess and the report's "answer - load cells", so a warning says it, naming them."""
    table = _const(noise_free.table, LOAD_CELLS, 2.0)
    table.loc[1, "t_3"] = -60.0
    path = _csv(tmp_path, table)
    with caplog.at_level("WARNING", logger="cdpr_fk.data.hardware"):
        rec = load_recording(path, irma4u, sensors=["swivels"])
    assert rec.tensions is not None and "load_cells" not in rec.sensors
    tail = " (the load cells are not one of the sensors read: a warning)"
    assert (
        f"{path}: columns t_1..t_4: the load cells sum to a median 0.0628 x the platform weight"
        " m g = 127.5 N; the cables hold that force, so their tensions sum to at least it: looks"
        " like kilograms-force, factor 9.81 (multiply by 9.81)" + tail
    ) in caplog.messages
    assert any(
        m.startswith(f"{path}: {ROW.format(2)}, column 't_3': load cell reading -60.0 N")
        and m.endswith(tail)
        for m in caplog.messages
    )
    with pytest.raises(
        DatasetError, match="column .t_3.: load cell reading -60.0 N: a cable cannot push"
    ):
        load_recording(path, irma4u)  # with the load cells in the objective: refused


def test_load_cells_are_judged_against_the_wrench_columns(irma4u, noise_free, tmp_path):
    """With wrench columns the load cells must hold the wrench's force (gravity included)."""
    force = 20 * irma4u.weight
    table = noise_free.table.assign(f_x=0.0, f_y=0.0, f_z=-force, tau_x=0.0, tau_y=0.0, tau_z=0.0)
    path = _csv(tmp_path, table)
    ratio = float((torch.tensor(table[LOAD_CELLS].to_numpy()).sum(-1) / force).median())
    assert 0.05 < ratio < 0.5
    message = (
        f"{path}: columns t_1..t_4: the load cells sum to a median {ratio:.3g} x the force of the"
        " wrench columns f_x, f_y, f_z; the cables hold that force, so their tensions sum to at"
        " least it: looks like kilograms-force, factor 9.81 (multiply by 9.81)"
    )
    with pytest.raises(DatasetError, match=f"^{re.escape(message)}$"):
        load_recording(path, irma4u)
    held = table.assign(f_z=-irma4u.weight)  # the platform's own weight: the cells hold it
    assert load_recording(_csv(tmp_path, held), irma4u).wrenches.shape == (4, 6)


def test_offsets_that_make_a_length_non_positive_are_named(irma4u, noise_free, tmp_path):
    robot = irma4u.replace(sensor_offsets={"lengths": [0.0, 0.0, -2.5, 0.0]})
    path = _csv(tmp_path, noise_free.table)
    first = float(noise_free.table["l_3"][0])
    assert first < 2.5
    message = (
        f"{path}: {ROW.format(1)}, column 'l_3': length {first!r} m plus the robot's"
        " sensor_offsets.lengths of cable 3, -2.5 m, is not positive (the offsets are in metres)"
    )
    with pytest.raises(DatasetError, match=f"^{re.escape(message)}$"):
        load_recording(path, robot)


@pytest.mark.parametrize("case", sorted(FILE_ERRORS))
def test_recording_errors_name_file_row_and_column(irma4u, noise_free, tmp_path, case):
    edit, kwargs, message = FILE_ERRORS[case]
    path = _csv(tmp_path, edit(noise_free.table))
    with pytest.raises(DatasetError, match=f"^{re.escape(f'{path}: {message}')}$"):
        load_recording(path, irma4u, **kwargs)


def test_swivel_column_of_a_fixed_exit_cable_is_refused(irma4u, noise_free, tmp_path):
    specs = _pulley_specs(irma4u)
    robot = irma4u.replace(pulleys=[specs[0], None, specs[2], specs[3]])
    path = _csv(tmp_path, noise_free.table)
    message = (
        f"{path}: column(s) ['swivel_2'] are for cable(s) without a swivel pulley (fixed exit); "
        "the robot's pulley cables have ['swivel_1', 'swivel_3', 'swivel_4']"
    )
    with pytest.raises(DatasetError, match=f"^{re.escape(message)}$"):
        load_recording(path, robot)
    rec = load_recording(_csv(tmp_path, noise_free.table.drop(columns=["swivel_2"])), robot)
    assert rec.sensors["swivels"].shape == (4, 3)


def test_swivels_asked_for_on_a_robot_without_pulleys(craft4m, tmp_path):
    sim = simulate_recording(craft4m, None, num_poses=2, ground_truth="pose", seed=1)
    path = _csv(tmp_path, sim.table)
    message = (
        f"{path}: sensor 'swivels' is asked for but craft4_measured has no swivel pulleys "
        "(pulleys: null)"
    )
    with pytest.raises(DatasetError, match=f"^{re.escape(message)}$"):
        load_recording(path, craft4m, sensors=["swivels"])


ARGUMENT_ERRORS = {
    "unknown sensor": (
        {"sensors": ["swivels", "gps"]},
        "sensors: unknown sensor(s) ['gps'] (known: ['swivels', 'inclinometer', 'yaw', "
        "'load_cells'])",
    ),
    "sensor twice": (
        {"sensors": ["yaw", "yaw"]},
        "sensors: sensor(s) ['yaw'] named more than once",
    ),
    "a string": (
        {"sensors": "swivels"},
        "sensors must be null or a list of sensor names, got 'swivels'",
    ),
    "pose convention": (
        {"pose_convention": "ZYX"},
        "pose_convention must be null or one of ['zyx', 'xyz'], got 'ZYX'",
    ),
}


@pytest.mark.parametrize("case", sorted(ARGUMENT_ERRORS))
def test_bad_arguments(irma4u, noise_free, tmp_path, case):
    kwargs, message = ARGUMENT_ERRORS[case]
    path = _csv(tmp_path, noise_free.table)
    with pytest.raises(DatasetError, match=f"^{re.escape(message)}$"):
        load_recording(path, irma4u, **kwargs)


# ----------------------------------------------------------------------- PathData.sensors
PATHDATA_ERRORS = {
    "unknown": (
        {"gps": torch.zeros(3, 2)},
        "PathData.sensors: unknown sensor 'gps' (known: ['swivels', 'inclinometer', 'yaw', "
        "'load_cells'])",
    ),
    "rows": (
        {"swivels": torch.zeros(2, 4)},
        "PathData.sensors['swivels'] must have shape (3, P) for 3 waypoints, got (2, 4)",
    ),
    "width": (
        {"inclinometer": torch.zeros(3, 3)},
        "PathData.sensors['inclinometer'] must have shape (3, 2) for 3 waypoints, got (3, 3)",
    ),
    "load cells": (
        {"load_cells": torch.zeros(3, 5)},
        "PathData.sensors['load_cells'] must have shape (3, 4) for 3 waypoints, got (3, 5)",
    ),
    "one dimension": (
        {"yaw": torch.zeros(3)},
        "PathData.sensors['yaw'] must have shape (3, 1) for 3 waypoints, got (3,)",
    ),
    "non-finite": (
        {"yaw": torch.tensor([[0.0], [float("nan")], [0.0]])},
        "PathData.sensors['yaw']: non-finite value nan at row 1 (0-based), column 0",
    ),
    "not a mapping": (
        [torch.zeros(3, 1)],
        "PathData.sensors must be a mapping sensor name -> (N, k) tensor, got list",
    ),
}


@pytest.mark.parametrize("case", sorted(PATHDATA_ERRORS))
def test_pathdata_sensors_are_validated(case):
    sensors, message = PATHDATA_ERRORS[case]
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        PathData(lengths=torch.ones(3, 4), sensors=sensors)


def test_pathdata_new_fields_are_checked():
    with pytest.raises(ValueError, match=re.escape("PathData.reference_poses must have shape")):
        PathData(lengths=torch.ones(3, 4), reference_poses=torch.zeros(3, 3))
    message = "PathData.samples must be integer indices, got a floating dtype"
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        PathData(lengths=torch.ones(3, 4), samples=torch.zeros(3))
    data = PathData(lengths=torch.ones(3, 4), sensors={"yaw": [[0.1], [0.2], [0.3]]})
    assert isinstance(data.sensors["yaw"], torch.Tensor)
    assert data.replace(source="x").sensors["yaw"].shape == (3, 1)


# ----------------------------------------------------------------------- simulator round trip
def test_simulated_sensors_round_trip_to_the_model(irma4u, tmp_path):
    kwargs = dict(num_poses=20, ground_truth="pose", sensors=ALL, yaw_range=0.4, seed=11)
    exact = simulate_recording(
        irma4u,
        tmp_path / "exact.csv",
        tension_noise=0.0,
        swivel_noise=0.0,
        inclinometer_noise=0.0,
        yaw_noise=0.0,
        **kwargs,
    )
    expected_columns = {"swivel_1", "incl_roll", "incl_pitch", "incl_yaw", "t_4"}
    assert expected_columns <= set(exact.table)
    rec = load_recording(exact.path, irma4u)
    shapes = {k: tuple(v.shape) for k, v in rec.sensors.items()}
    assert shapes == {
        "swivels": (20, 4),
        "inclinometer": (20, 2),
        "yaw": (20, 1),
        "load_cells": (20, 4),
    }
    model = _model(exact.true_robot, exact.poses, exact.tensions)
    for name in ALL:
        torch.testing.assert_close(rec.sensors[name], model[name], atol=1e-12, rtol=0)
        torch.testing.assert_close(exact.sensors[name], model[name], atol=0, rtol=0)
    # the swivels are the robot's swivel angles, the inclinometer reads (phi, theta), the yaw psi
    swivels = irma4u.swivel_angles(exact.poses)[:, irma4u.pulleys.index]
    torch.testing.assert_close(rec.sensors["swivels"], swivels, atol=1e-12, rtol=0)
    assert_close(rec.sensors["inclinometer"], exact.poses[:, 3:5])
    assert_close(rec.sensors["yaw"], exact.poses[:, 5:])

    # with noise: the same poses, readings off by the noise levels, seeded
    noisy = simulate_recording(irma4u, tmp_path / "noisy.csv", tension_noise=1.0, **kwargs)
    torch.testing.assert_close(noisy.poses, exact.poses, atol=0, rtol=0)
    got = load_recording(noisy.path, irma4u).sensors
    sigma = math.radians(0.02)
    for name, std in (("swivels", sigma), ("inclinometer", sigma), ("yaw", sigma)):
        spread = float((got[name] - model[name]).std())
        assert 0.5 * std < spread < 1.5 * std, (name, spread)
    assert 0.5 < float((got["load_cells"] - model["load_cells"]).std()) < 1.5
    again = simulate_recording(irma4u, None, tension_noise=1.0, **kwargs)
    pd.testing.assert_frame_equal(again.table, noisy.table)


OFFSETS = {
    "lengths": [1.5e-3, -2e-3, 0.7e-3, 2.5e-3],
    "swivels": [0.01, -0.004, 0.008, -0.009],
    "inclinometer": [0.005, -0.003],
    "load_cell_gains": [0.04, -0.03, 0.02, 0.05],
}


def test_raw_readings_invert_the_correction(irma4u):
    robot = irma4u.replace(sensor_offsets=OFFSETS)
    gen = torch.Generator().manual_seed(4)
    lengths = 1 + torch.rand(5, 4, generator=gen, dtype=D)
    sensors = {
        "swivels": torch.rand(5, 4, generator=gen, dtype=D),
        "inclinometer": torch.rand(5, 2, generator=gen, dtype=D) - 0.5,
        "yaw": torch.rand(5, 1, generator=gen, dtype=D),
        "load_cells": 100 * torch.rand(5, 4, generator=gen, dtype=D),
    }
    raw_l, raw_s = raw_readings(robot, lengths, sensors)
    torch.testing.assert_close(raw_l, lengths - torch.tensor(OFFSETS["lengths"], dtype=D))
    gains = 1 + torch.tensor(OFFSETS["load_cell_gains"], dtype=D)
    torch.testing.assert_close(raw_s["load_cells"], sensors["load_cells"] / gains)
    assert raw_s["yaw"] is sensors["yaw"]  # the yaw has no offset
    back_l, back_s = corrected_readings(robot, raw_l, raw_s)
    torch.testing.assert_close(back_l, lengths, atol=1e-15, rtol=0)
    for name, value in sensors.items():
        torch.testing.assert_close(back_s[name], value, atol=1e-13, rtol=0)
    # without offsets the readings pass through
    assert raw_readings(irma4u, lengths, sensors)[1] is sensors


def test_simulation_of_a_calibrated_robot_writes_raw_readings_and_round_trips(irma4u, tmp_path):
    """The simulator writes what the instruments of a robot with sensor_offsets read (model
    value less the offset, tension / (1 + gain)); the loader corrects them back, so the robot
    finds its own simulated poses exactly. Before: the columns were the model values, and the
    loader's correction moved the answers by the offsets (2.5-4.8 mm here)."""
    robot = irma4u.replace(sensor_offsets=OFFSETS)
    kwargs = dict(num_poses=5, ground_truth="pose", sensors=ALL, seed=3)
    noise = dict(tension_noise=0.0, swivel_noise=0.0, inclinometer_noise=0.0, yaw_noise=0.0)
    sim = simulate_recording(robot, tmp_path / "sim.csv", **kwargs, **noise)
    model = _model(sim.true_robot, sim.poses, sim.tensions)
    lengths = sim.true_robot.unstrained_lengths(sim.poses, sim.tensions)
    table = sim.table
    columns = {
        "swivels": SWIVELS,
        "inclinometer": ["incl_roll", "incl_pitch"],
        "yaw": ["incl_yaw"],
        "load_cells": LOAD_CELLS,
    }
    raw = {k: torch.tensor(table[c].to_numpy(), dtype=D) for k, c in columns.items()}
    raw_lengths = torch.tensor(table[["l_1", "l_2", "l_3", "l_4"]].to_numpy(), dtype=D)
    off = {k: torch.tensor(v, dtype=D) for k, v in OFFSETS.items()}
    exact = dict(atol=1e-15, rtol=0)
    torch.testing.assert_close(lengths - raw_lengths, off["lengths"].expand(5, 4), **exact)
    torch.testing.assert_close(model["swivels"] - raw["swivels"], off["swivels"].expand(5, 4))
    torch.testing.assert_close(
        model["inclinometer"] - raw["inclinometer"], off["inclinometer"].expand(5, 2), **exact
    )
    torch.testing.assert_close(raw["yaw"], model["yaw"], atol=0, rtol=0)
    torch.testing.assert_close(
        model["load_cells"] / raw["load_cells"], (1 + off["load_cell_gains"]).expand(5, 4)
    )
    for name in ALL:  # SimulatedRecording.sensors are the model's values
        torch.testing.assert_close(sim.sensors[name], model[name], atol=0, rtol=0)

    rec = load_recording(sim.path, robot)
    torch.testing.assert_close(rec.lengths, lengths, atol=1e-15, rtol=0)
    torch.testing.assert_close(rec.tensions, sim.tensions, atol=1e-12, rtol=0)
    for name in ALL:
        torch.testing.assert_close(rec.sensors[name], model[name], atol=1e-12, rtol=0)
    res = LevenbergMarquardt(robot).solve(rec.lengths, sensors=rec.sensors)
    assert bool(res.converged.all())
    error = torch.linalg.vector_norm(res.pose[:, :3] - sim.poses[:, :3], dim=-1)
    assert float(error.max()) < TOL[D]["solve"], error
    torch.testing.assert_close(res.pose, sim.poses, atol=TOL[D]["solve"], rtol=0)
    # the robot without its calibration reads the raw columns: off by the offsets
    plain = load_recording(sim.path, irma4u)
    torch.testing.assert_close(plain.lengths, raw_lengths, atol=0, rtol=0)


def test_simulator_sensor_options(craft4m, irma4u):
    default = simulate_recording(irma4u, None, num_poses=2, ground_truth="pose", seed=1)
    assert set(SWIVELS + ["incl_roll", "incl_pitch"]) <= set(default.table)
    assert "incl_yaw" not in default.table and list(default.sensors) == [
        "load_cells",
        "swivels",
        "inclinometer",
    ]
    only = simulate_recording(irma4u, None, num_poses=2, ground_truth="pose", sensors=["yaw"])
    assert not {"t_1", "swivel_1", "incl_roll"} & set(only.table) and "incl_yaw" in only.table
    cases = [
        (
            craft4m,
            {"sensors": ["swivels"]},
            "sensors: 'swivels' needs a robot with swivel pulleys; craft4_measured has none",
        ),
        (irma4u, {"sensors": ["gps"]}, "unknown sensor(s) ['gps'] (known: "),
        (irma4u, {"sensors": "yaw"}, "sensors must be null or a list of sensor names, got 'yaw'"),
        (irma4u, {"swivel_noise": -1.0}, "swivel_noise must be >= 0, got -1.0"),
        (irma4u, {"inclinometer_noise": math.inf}, "inclinometer_noise must be >= 0, got inf"),
        (irma4u, {"tension_noise": -2.0}, "tension_noise must be >= 0, got -2.0"),
        (irma4u, {"pose_convention": "abc"}, "pose_convention must be one of ['zyx', 'xyz']"),
    ]
    for robot, kwargs, message in cases:
        with pytest.raises(ValueError, match=re.escape(message)):
            simulate_recording(robot, None, num_poses=2, ground_truth="pose", **kwargs)


def test_simulate_and_dataset_configs_for_a_pulley_robot(tmp_path):
    cfg = compose_config(
        f"output={tmp_path / 'r.csv'}",
        "robot=irma4u",
        "simulate.ground_truth=pose",
        "simulate.num_poses=3",
        "simulate.sensors=[swivels,inclinometer,yaw,load_cells]",
        config_name="simulate_hardware",
    )
    robot = instantiate(cfg.robot)
    sim = instantiate(cfg.simulate)(robot, output=cfg.output)
    assert cfg.simulate.swivel_noise == math.radians(0.02)
    data_cfg = compose_config(
        "robot=irma4u",
        "dataset=hardware",
        f"dataset.path={sim.path}",
        "dataset.sensors=[swivels,inclinometer]",
    )
    assert data_cfg.dataset.pose_convention is None
    rec = instantiate(data_cfg.dataset, robot=robot)
    assert list(rec.sensors) == ["swivels", "inclinometer"] and len(rec) == 3


# ----------------------------------------------------------------------- the real recordings
@needs_irma4u_data
def test_real_recording_loads_with_every_sensor(irma4u, caplog):
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.data.hardware"):
        rec = load_recording(IRMA4U_DATA / "recording_8_final.csv", irma4u)
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []
    assert len(rec) == 1280 and rec.poses is None and rec.reference_poses is None
    shapes = {k: tuple(v.shape) for k, v in rec.sensors.items()}
    assert shapes == {
        "swivels": (1280, 4),
        "inclinometer": (1280, 2),
        "yaw": (1280, 1),
        "load_cells": (1280, 4),
    }
    torch.testing.assert_close(rec.tensions, rec.sensors["load_cells"], atol=0, rtol=0)
    assert float(rec.time[0]) == pytest.approx(257.854, abs=1e-9)


@needs_irma4u_data
def test_real_static_poses_and_their_reference(irma4u):
    path = IRMA4U_DATA / "static_8_final.csv"
    rec = load_recording(path, irma4u)
    table = pd.read_csv(path)
    assert len(rec) == 8 and rec.poses is None and rec.init_pose is None
    assert rec.samples.tolist() == table["sample"].tolist()
    assert list(rec.sensors) == ALL and rec.sensors["swivels"].shape == (8, 4)
    ref = torch.tensor(table[["x_ref", "y_ref", "z_ref", "a_ref", "b_ref", "c_ref"]].to_numpy())
    expected = torch.cat([ref[:, :3], convert_angles(ref[:, 3:], "xyz", "zyx")], -1)
    assert_close(rec.reference_poses, expected)
    # the model's swivel angles at the authors' estimate are within a degree of the encoders
    swivels = irma4u.swivel_angles(rec.reference_poses)
    assert float((swivels - rec.sensors["swivels"]).abs().max()) < math.radians(1.5)
    # rows of the recording: the same readings
    full = load_recording(IRMA4U_DATA / "recording_8_final.csv", irma4u)
    torch.testing.assert_close(
        full[rec.samples].sensors["swivels"], rec.sensors["swivels"], atol=0, rtol=0
    )


def test_slicing_keeps_the_fields_that_are_not_per_waypoint():
    # 4 waypoints of 4 cables: init_tensions (m,) has the length of a per-waypoint field
    data = PathData(lengths=torch.ones(4, 4), init_tensions=torch.arange(4.0))
    part = data[1:3]
    assert len(part) == 2 and part.init_tensions.tolist() == [0.0, 1.0, 2.0, 3.0]
