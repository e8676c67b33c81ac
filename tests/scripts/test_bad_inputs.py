"""The bad-input catalogue (issue 8): every case raises the exact error naming the culprit, or
returns a flagged (not converged / not valid) result — never a silent wrong answer.

Sections: robot description, configs (YAML, Hydra), solver inputs, physically impossible
inputs (flagged results), hardware recordings, sensor inputs (units and physical ranges of a
recording's sensor columns and of a robot's ``sensor_offsets``).
"""

from __future__ import annotations

import logging
import math
import re
import shutil
from pathlib import Path

import pandas as pd
import pytest
import torch
import yaml
from conftest import CONF, TOL, assert_close, compose_config, load_robot
from hydra.errors import ConfigCompositionException, InstantiationException
from hydra.utils import instantiate
from omegaconf import OmegaConf

from cdpr_fk import (
    CableRobot,
    ElasticCable,
    LevenbergMarquardt,
    PathTracker,
    RigidCable,
    Status,
    UFKNNTracker,
    flag_result,
)
from cdpr_fk.analysis.validity import physical_flags
from cdpr_fk.data import fixed_tension_ground_truth, line, spiral
from cdpr_fk.data.hardware import DatasetError, load_recording
from cdpr_fk.model import checks, least_squares_tensions

D = torch.float64
LEVEL = torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype=D)
EXITS = [[2.12, -1.835, 2.76], [2.12, 1.835, 2.76], [-2.12, 1.835, 2.76], [-2.12, -1.835, 2.76]]
ANCHORS = [[0.14, -0.14, 0.1], [0.14, 0.14, 0.1], [-0.14, 0.14, 0.1], [-0.14, -0.14, 0.1]]


def raises_exactly(exc_type, match):
    """``pytest.raises`` that also rejects subclasses (the catalogue asserts the exact type)."""

    class _Ctx:
        def __enter__(self):
            self._cm = pytest.raises(exc_type, match=match)
            self.info = self._cm.__enter__()
            return self.info

        def __exit__(self, *exc):
            out = self._cm.__exit__(*exc)
            assert type(self.info.value) is exc_type, type(self.info.value)
            return out

    return _Ctx()


@pytest.fixture(scope="module")
def robot():
    return instantiate(OmegaConf.load(CONF / "robot" / "craft4.yaml"))


@pytest.fixture(scope="module")
def rigid(robot):
    return CableRobot(robot.exit_points, robot.anchor_points, robot.mass, RigidCable())


@pytest.fixture(scope="module")
def irma4u():
    return load_robot("irma4u")


@pytest.fixture(scope="module")
def level(robot):
    t = least_squares_tensions(robot, LEVEL)
    return t, robot.unstrained_lengths(LEVEL, t)


# ---------------------------------------------------------------- robot description
ROBOT_CASES = {
    "coincident anchors": (
        dict(anchor_points=[ANCHORS[0], ANCHORS[1], ANCHORS[1], ANCHORS[3]]),
        r"anchor_points: points 1 and 2 coincide",
    ),
    "coincident exit points": (
        dict(exit_points=[EXITS[0], EXITS[0], EXITS[2], EXITS[3]]),
        r"exit_points: points 0 and 1 coincide",
    ),
    "negative mass": (dict(mass=-7.5), r"mass must be a finite number > 0 \[kg\], got -7.5"),
    "zero mass": (dict(mass=0.0), r"mass must be a finite number > 0"),
    "nan mass": (dict(mass=float("nan")), r"mass must be a finite number > 0 \[kg\], got nan"),
    "two cables": (
        dict(exit_points=EXITS[:2], anchor_points=ANCHORS[:2]),
        r"exit_points: a suspended robot needs m >= 3 cables, got 2",
    ),
    "anchor count": (
        dict(anchor_points=ANCHORS[:3]),
        r"anchor_points has shape \(3, 3\) but exit_points has \(4, 3\)",
    ),
    "2-d exit points": (
        dict(exit_points=[e[:2] for e in EXITS]),
        r"exit_points must have shape \(m, 3\), got \(4, 2\)",
    ),
    "non-finite anchor": (
        dict(anchor_points=[ANCHORS[0], [0.1, float("inf"), 0.0], ANCHORS[2], ANCHORS[3]]),
        r"anchor_points must be finite, row 1",
    ),
    "inverted tension bounds": (
        dict(tension_bounds=(86.0, 1.0)),
        r"tension_bounds must satisfy 0 <= t_min < t_max, got \(86.0, 1.0\)",
    ),
    "negative gravity": (dict(gravity=-9.81), r"gravity must be a finite number > 0"),
    "com of two numbers": (dict(com=[0.0, 0.1]), r"com must be 3 finite numbers"),
    "per-cable stiffness count": (
        dict(cable=ElasticCable([45e9, 45e9, 45e9], 0.7e-3)),
        r"youngs_modulus has 3 values but the robot has 4 cables",
    ),
    "not a cable model": (dict(cable="steel"), r"cable must be a CableModel"),
}


@pytest.mark.parametrize("case", sorted(ROBOT_CASES))
def test_bad_robot_description_names_the_argument(case):
    changes, match = ROBOT_CASES[case]
    kwargs = dict(exit_points=EXITS, anchor_points=ANCHORS, mass=7.515, cable=RigidCable())
    kwargs.update(changes)
    with raises_exactly(ValueError, match):
        CableRobot(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(youngs_modulus=0.0, diameter=0.7e-3), r"youngs_modulus must be > 0, got 0.0"),
        (dict(youngs_modulus=45e9, diameter=0.0), r"diameter must be > 0, got 0.0"),
        (dict(youngs_modulus=-1.0, diameter=0.7e-3), r"youngs_modulus must be > 0"),
        (dict(youngs_modulus=45e9, diameter=0.7e-3, drum_length=-0.1), r"drum_length must be >= 0"),
        (
            dict(youngs_modulus=float("nan"), diameter=0.7e-3),
            r"youngs_modulus must be finite, got nan",
        ),
    ],
    ids=["zero stiffness", "zero diameter", "negative stiffness", "negative drum", "nan stiffness"],
)
def test_bad_cable_parameters_name_the_parameter(kwargs, match):
    with raises_exactly(ValueError, match):
        ElasticCable(**kwargs)


# ---------------------------------------------------------------- configs
@pytest.fixture
def conf_copy(tmp_path):
    dst = tmp_path / "conf"
    shutil.copytree(CONF, dst)
    return dst


def test_malformed_yaml_robot_names_the_file_and_line(conf_copy):
    broken = conf_copy / "robot" / "broken.yaml"
    broken.write_text("_target_: cdpr_fk.CableRobot\nexit_points: [[0, 0, 3], [1, 0\nmass: 2\n")
    with raises_exactly(yaml.parser.ParserError, r"expected ',' or '\]'") as err:
        compose_config("robot=broken", conf_dir=conf_copy)
    assert "broken.yaml" in str(err.value) and "line 2" in str(err.value)


def test_yaml_robot_with_a_short_row_names_the_field(conf_copy):
    (conf_copy / "robot" / "short.yaml").write_text(
        "_target_: cdpr_fk.CableRobot\n"
        "exit_points: [[0, 0, 3], [1, 0, 3], [0, 1]]\n"
        "anchor_points: [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]\n"
        "mass: 2.0\n"
    )
    cfg = compose_config("robot=short", conf_dir=conf_copy)
    with raises_exactly(InstantiationException, r"exit_points must be an \(m, 3\) array"):
        instantiate(cfg.robot)


def test_yaml_robot_with_a_misspelt_key_names_the_key(conf_copy):
    text = (conf_copy / "robot" / "craft4.yaml").read_text().replace("mass:", "mas:")
    (conf_copy / "robot" / "typo.yaml").write_text(text)
    cfg = compose_config("robot=typo", conf_dir=conf_copy)
    with raises_exactly(InstantiationException, r"unexpected keyword argument 'mas'"):
        instantiate(cfg.robot)


@pytest.mark.parametrize("key", ["robot.foo", "lm.mu_typo", "ufknn.hiden", "sed"])
def test_unknown_config_key_is_a_composition_error_naming_it(key):
    with raises_exactly(ConfigCompositionException, rf"Could not override '{key}'"):
        compose_config(f"{key}=1")


def test_appended_unknown_robot_key_fails_at_instantiation_naming_it():
    cfg = compose_config("+robot.foo=1")
    with raises_exactly(InstantiationException, r"unexpected keyword argument 'foo'"):
        instantiate(cfg.robot)


def test_zero_stiffness_from_the_command_line_names_the_parameter():
    cfg = compose_config("robot.cable.youngs_modulus=0")
    with raises_exactly(InstantiationException, r"youngs_modulus must be > 0"):
        instantiate(cfg.robot)


# ---------------------------------------------------------------- solver inputs
@pytest.mark.parametrize(
    "value, match",
    [
        (float("nan"), r"lengths must be finite, found nan at \[2\]"),
        (float("inf"), r"lengths must be finite, found inf at \[2\]"),
        (-1.0, r"lengths must be > 0 \[m\], found -1.0 at \[2\]"),
        (0.0, r"lengths must be > 0 \[m\], found 0.0 at \[2\]"),
    ],
    ids=["nan", "inf", "negative", "zero"],
)
def test_lm_rejects_bad_lengths_naming_the_cable(robot, level, value, match):
    lengths = level[1].clone()
    lengths[2] = value
    with raises_exactly(ValueError, match):
        LevenbergMarquardt(robot).solve(lengths)
    path = level[1].expand(5, 4).clone()
    path[3, 1] = value
    with raises_exactly(ValueError, r"lengths must be .* at \[3, 1\]"):
        PathTracker(LevenbergMarquardt(robot)).track(path)


def test_lm_rejects_the_wrong_cable_count_and_shapes(robot, level):
    lengths = level[1]
    lm = LevenbergMarquardt(robot)
    with raises_exactly(ValueError, r"lengths must have shape \(\.\.\., 4\) \(4 cables"):
        lm.solve(lengths[:3])
    with raises_exactly(ValueError, r"lengths must have shape \(\.\.\., 4\)"):
        lm.solve(torch.ones(8, dtype=D))
    with raises_exactly(ValueError, r"wrench must have shape \(\.\.\., 6\)"):
        lm.solve(lengths, torch.zeros(3, dtype=D))
    with raises_exactly(ValueError, r"wrench must be finite, found nan"):
        lm.solve(lengths, torch.tensor([0, 0, float("nan"), 0, 0, 0], dtype=D))
    with raises_exactly(ValueError, r"init_pose must have shape \(\.\.\., 6\)"):
        lm.solve(lengths, init_pose=torch.zeros(5, dtype=D))
    with raises_exactly(ValueError, r"init_tensions has batch shape \(3,\)"):
        lm.solve(lengths.expand(2, 4), init_tensions=torch.ones(3, 4, dtype=D))


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda x: x.__setitem__((1, 0), float("nan")), r"lengths must be finite and > 0"),
        (lambda x: x.__setitem__((1, 0), -2.0), r"lengths must be finite and > 0"),
    ],
    ids=["nan", "negative"],
)
def test_ufknn_rejects_bad_lengths(robot, level, edit, match):
    path = level[1].expand(3, 4).clone()
    edit(path)
    with raises_exactly(ValueError, match):
        UFKNNTracker(robot, hidden=8, max_steps=5, warmup_max_steps=5).track(path)
    with raises_exactly(ValueError, r"lengths must have shape \(N, 4\), got \(3, 3\)"):
        UFKNNTracker(robot, hidden=8).track(level[1].expand(3, 4)[:, :3])


def test_physical_flags_reject_the_wrong_cable_count(robot, level):
    t, lengths = level
    with raises_exactly(ValueError, r"tensions must have shape \(\.\.\., 4\) for this 4-cable"):
        physical_flags(robot, LEVEL, torch.ones(3, dtype=D), lengths)


# ---------------------------------------------------------------- impossible inputs: flagged
def test_lengths_beyond_reach_rigid_is_not_converged(rigid):
    # cable 1 is 1 m long but its exit point is >= 2.6 m from any point its anchor can reach
    lengths = torch.tensor([1.0, 3.0, 3.0, 3.0], dtype=D)
    res = flag_result(rigid, LevenbergMarquardt(rigid, max_iters=300).solve(lengths), lengths)
    assert not bool(res.converged)
    assert Status(int(res.status)) in (Status.UNREACHABLE, Status.STALLED, Status.MAX_ITERATIONS)
    assert float(res.loss) > 1e-2
    assert not bool(res.stable)  # not an equilibrium, so not a stable one


def test_lengths_beyond_reach_elastic_is_flagged_over_tension(robot):
    """Hooke's law fits any strain: 0.5 m cables stretched to 2.6 m (420 %) need ~73 kN."""
    lengths = torch.full((4,), 0.5, dtype=D)
    res = flag_result(robot, LevenbergMarquardt(robot, max_iters=300).solve(lengths), lengths)
    assert bool(res.over_tension) and not bool(res.slack)
    assert float(res.tensions.min()) > 86.0 * 100


def test_infeasible_wrench_needs_pushing_cables_and_is_flagged(robot, level):
    """An upward force: W t = w_e is solved, but only with negative tensions."""
    _, lengths = level
    up = torch.tensor([0.0, 0.0, 50.0, 0.0, 0.0, 0.0], dtype=D)
    res = flag_result(
        robot, LevenbergMarquardt(robot).solve(lengths, up, init_pose=LEVEL), lengths, up
    )
    assert bool(res.converged)  # the equations have a solution ...
    assert float(res.tensions.max()) < 0  # ... that no cable can realise
    assert bool(res.slack) and not bool(res.stable)


def test_sideways_wrench_beyond_what_cables_can_balance_is_flagged(robot, level):
    _, lengths = level
    push = torch.tensor([300.0, 0.0, -70.0, 0.0, 0.0, 0.0], dtype=D)
    res = LevenbergMarquardt(robot).solve(lengths, push, init_pose=LEVEL)
    res = flag_result(robot, res, lengths, push)
    assert bool(res.slack) and bool(res.over_tension) and not bool(res.stable)


def test_non_finite_answer_rows_are_flagged_not_trusted(robot, level):
    t, lengths = level
    pose = torch.stack([LEVEL, LEVEL * float("nan")])
    flags = physical_flags(robot, pose, t, lengths)
    assert flags.stable.tolist() == [True, False]
    assert flags.slack.tolist() == [False, False] and math.isnan(float(flags.min_eigenvalue[1]))


# ---------------------------------------------------------------- hardware recordings
GOOD = "l_1,l_2,l_3,l_4\n2.5,2.5,2.5,2.5\n2.6,2.6,2.6,2.6\n2.7,2.7,2.7,2.7\n"
DATASET_CASES = {
    "missing column": ("l_1,l_3,l_4\n2.5,2.5,2.5\n", r"missing column\(s\) \['l_2'\]"),
    "duplicate column": (
        "l_1,l_2,l_3,l_4,l_3\n2.5,2.5,2.5,2.5,2.5\n",
        r"duplicate column 'l_3' \(columns 3 and 5",
    ),
    "non-numeric cell": (
        GOOD.replace("2.6,2.6,2.6,2.6", "2.6,2.6,two,2.6"),
        r"data row 2 .*column 'l_3': non-numeric value 'two'",
    ),
    "nan cell": (
        GOOD.replace("2.7,2.7,2.7,2.7", "2.7,nan,2.7,2.7"),
        r"data row 3 .*column 'l_2': NaN",
    ),
    "empty cell": (
        GOOD.replace("2.5,2.5,2.5,2.5", "2.5,2.5,,2.5"),
        r"data row 1 .*column 'l_3': empty cell",
    ),
    "non-positive length": (
        GOOD.replace("2.6,2.6,2.6,2.6", "2.6,2.6,2.6,-0.1"),
        r"data row 2 .*column 'l_4': non-positive length -0.1",
    ),
    "more cables": ("l_1,l_2,l_3,l_4,l_5\n1,1,1,1,1\n", r"5 length columns .* more cables .*m = 4"),
    "fewer cables": ("l_1,l_2,l_3\n1,1,1\n", r"3 length columns .* fewer cables .*m = 4"),
    "empty file": ("", r"the file is empty"),
    "header only": ("l_1,l_2,l_3,l_4\n", r"no data rows"),
    "millimetres": (
        "l_1,l_2,l_3,l_4\n2500,2500,2500,2500\n2600,2600,2600,2600\n",
        r"median length 2500 looks like millimetres",
    ),
}


@pytest.mark.parametrize("case", sorted(DATASET_CASES))
def test_bad_recording_names_file_row_and_column(robot, tmp_path, case):
    text, match = DATASET_CASES[case]
    path = tmp_path / "recording.csv"
    path.write_text(text)
    with raises_exactly(DatasetError, match) as err:
        load_recording(path, robot)
    assert str(path) in str(err.value)


def test_good_recording_loads(robot, tmp_path):
    path = tmp_path / "recording.csv"
    path.write_text(GOOD)
    rec = load_recording(path, robot)
    assert rec.lengths.shape == (3, 4) and rec.wrenches is None


# ------------------------------------ sensor inputs: units and physical ranges (IRMA4U's real file)
IRMA4U_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "reference" / "irma4u"
needs_irma4u_data = pytest.mark.skipif(
    not IRMA4U_DATA.is_dir(),
    reason=f"the real IRMA4U recordings are not here ({IRMA4U_DATA} is absent)",
)
SWIVEL_COLUMNS = ["swivel_1", "swivel_2", "swivel_3", "swivel_4"]
LOAD_CELLS = ["t_1", "t_2", "t_3", "t_4"]
ROW = "data row {} (1-based, the first row after the header)"


def _scaled(table, columns, factor, row=None):
    t = table.copy()
    if row is None:
        t[columns] = t[columns] * factor
    else:
        t.loc[row - 1, columns] = t.loc[row - 1, columns] * factor
    return t


SENSOR_UNIT_CASES = {
    "swivels in degrees": (
        lambda t: _scaled(t, SWIVEL_COLUMNS, 180 / math.pi),
        "column 'swivel_1': median |value| 54.5656 is beyond a swivel angle (one turn, |angle| <="
        " 2 pi) in radians: looks like degrees, factor 57.3 (so do ['swivel_2', 'swivel_3',"
        " 'swivel_4']); the angles must be in radians (multiply by pi/180)",
    ),
    "one swivel reading in degrees": (
        lambda t: _scaled(t, ["swivel_2"], 180 / math.pi, row=3),
        f"{ROW.format(3)}, column 'swivel_2': -72.84429175854612 is beyond a swivel angle (one"
        " turn, |angle| <= 2 pi) in radians (-1.271 if it is in degrees): not a reading of this"
        " angle; 1 such row(s) in the column",
    ),
    "inclinometer in degrees": (
        lambda t: _scaled(t, ["incl_roll", "incl_pitch"], 180 / math.pi),
        "column 'incl_roll': median |value| 6.04988 is beyond a roll angle (|roll| <= pi) in"
        " radians: looks like degrees, factor 57.3; the angles must be in radians (multiply by"
        " pi/180)",
    ),
    "one pitch reading in degrees": (
        lambda t: _scaled(t, ["incl_pitch"], 180 / math.pi, row=5),
        f"{ROW.format(5)}, column 'incl_pitch': -7.679120000014498 is beyond a pitch angle"
        " (|pitch| <= pi/2) in radians (-0.134 if it is in degrees): not a reading of this angle;"
        " 1 such row(s) in the column",
    ),
    "load cells in kilograms-force": (
        lambda t: _scaled(t, LOAD_CELLS, 1 / 9.81),
        "columns t_1..t_4: the load cells sum to a median 0.185 x the platform weight m g ="
        " 127.5 N; the cables hold that force, so their tensions sum to at least it: looks like"
        " kilograms-force, factor 9.81 (multiply by 9.81)",
    ),
    "a pushing load cell": (
        lambda t: t.assign(t_3=[t.t_3[0], -50.0, *t.t_3[2:]]),
        f"{ROW.format(2)}, column 't_3': load cell reading -50.0 N: a cable cannot push (a"
        " reading below -45 N, the larger of 3 x the load cells' deviation sensors.load_cells ="
        " 15 N and 0.05 x t_max = 400 N, is beyond their error and drift)",
    ),
    "an absurd load cell": (
        lambda t: t.assign(t_3=[t.t_3[0], 1e6, *t.t_3[2:]]),
        f"{ROW.format(2)}, column 't_3': load cell reading 1000000.0 N: more than 10 x the winch"
        " limit t_max = 400 N, beyond what a cable sized for it can carry",
    ),
}


@needs_irma4u_data
@pytest.mark.parametrize("case", sorted(SENSOR_UNIT_CASES))
def test_sensor_columns_in_another_unit_or_beyond_their_range(irma4u, tmp_path, case):
    """Before: every case loaded and tracked 'converged', 66-333 mm (degrees), 968 mm (1e6 N)
    off; now the loader names the file, the row or column, the value and the unit."""
    edit, message = SENSOR_UNIT_CASES[case]
    path = tmp_path / "static.csv"
    edit(pd.read_csv(IRMA4U_DATA / "static_8_final.csv")).to_csv(path, index=False)
    with raises_exactly(DatasetError, f"^{re.escape(f'{path}: {message}')}$"):
        load_recording(path, irma4u)


@needs_irma4u_data
def test_sensor_readings_in_range_load_as_they_are(irma4u, tmp_path):
    """A slack cable's load cell reading 0 N is a reading; a yaw in degrees that stays below
    one turn (IRMA4U's yaw is zeroed at home: |yaw| < 3.3 deg) cannot be told by its range and
    loads as written: the per-sample sensor fit shows it."""
    table = pd.read_csv(IRMA4U_DATA / "static_8_final.csv")
    table.loc[1, "t_3"] = 0.0
    table["incl_yaw"] = table["incl_yaw"] * 180 / math.pi
    path = tmp_path / "static.csv"
    table.to_csv(path, index=False)
    rec = load_recording(path, irma4u)
    assert float(rec.sensors["load_cells"][1, 2]) == 0.0
    torch.testing.assert_close(
        rec.sensors["yaw"][:, 0], torch.tensor(table["incl_yaw"].to_numpy()), atol=0, rtol=0
    )


OFFSET_CASES = {
    "a string": (
        {"lengths": "1234"},
        "sensor_offsets.lengths must be a list of 4 numbers [m], got the string '1234'",
    ),
    "booleans": (
        {"lengths": [True, False, False, False]},
        "sensor_offsets.lengths: entry 1 is True, not a number [m] (sensor_offsets.lengths ="
        " [True, False, False, False])",
    ),
    "a text entry": (
        {"swivels": [0.01, "0.02", 0.0, 0.0]},
        "sensor_offsets.swivels: entry 2 is '0.02', not a number [rad] (sensor_offsets.swivels"
        " = [0.01, '0.02', 0.0, 0.0])",
    ),
    "gain -1": (
        {"load_cell_gains": [0.0, -1, 0.0, 0.0]},
        "sensor_offsets.load_cell_gains: cable 2 has gain -1.0, |gain| >= 0.5: the tension"
        " (1 + gain) x reading would be zero or negative (a gain is a small scale correction,"
        " dimensionless: 0.02 is +2 %, not 2)",
    ),
    "gain in percent": (
        {"load_cell_gains": [0.0, 0.0, 2, 0.0]},
        "sensor_offsets.load_cell_gains: cable 3 has gain 2.0, |gain| >= 0.5: the tension"
        " (1 + gain) x reading would be 3 x the reading (a gain is a small scale correction,"
        " dimensionless: 0.02 is +2 %, not 2)",
    ),
    "offsets as a mapping": (
        {"lengths": {0: 0.002, 1: -0.001, 2: 0.0, 3: 0.001}},
        "sensor_offsets.lengths must be a list of 4 numbers [m], got a mapping {0: 0.002, 1:"
        " -0.001, 2: 0.0, 3: 0.001}",
    ),
    "swivel offset beyond half a turn": (
        {"swivels": [0.0, 0.0, 0.0, -3.5]},
        "sensor_offsets.swivels: cable 4 has offset -3.5 rad, beyond half a turn (|offset| <="
        " pi): the offsets are in radians (degrees x pi/180)",
    ),
    "inclinometer offset in degrees": (
        {"inclinometer": [0.2, 0.6]},
        "sensor_offsets.inclinometer: the pitch offset 0.6 rad (34.38 deg) is beyond 30 deg"
        " (pi/6), a mounting tilt the additive offset cannot model: the offsets are in radians"
        " (degrees x pi/180)",
    ),
}


@pytest.mark.parametrize("case", sorted(OFFSET_CASES))
def test_bad_sensor_offsets_name_the_key_and_the_value(irma4u, case):
    """Before: '1234' was read as (1, 2, 3, 4) m, [true, ...] as 1 m, a gain of -1 and any angle
    were accepted."""
    offsets, message = OFFSET_CASES[case]
    with raises_exactly(ValueError, f"^{re.escape(message)}$"):
        irma4u.replace(sensor_offsets=offsets)


def test_bad_sensor_offsets_from_the_command_line():
    for override, message in (
        ("+robot.sensor_offsets.lengths='1234'", "got the string '1234'"),
        ("+robot.sensor_offsets.lengths=[true,false,false,false]", "entry 1 is True"),
    ):
        cfg = compose_config("robot=irma4u", override)
        with raises_exactly(InstantiationException, re.escape(message)):
            instantiate(cfg.robot)


def test_swivel_offsets_above_30_degrees_are_accepted_with_one_warning(irma4u, caplog, monkeypatch):
    """A swivel zero may be anywhere (the offset is exact for a swivel), so 0.63 rad is kept;
    but 36 deg is most likely degrees typed as radians: one warning names the cable. Degrees
    typed as radians below 30 deg (-0.09, 0.36, -0.52) pass any range: the sensor fit shows
    them."""
    offsets = {"swivels": [0.63, -0.09, 0.36, -0.52]}
    monkeypatch.setattr(checks, "_warned", set())  # once per process: start afresh
    with caplog.at_level(logging.WARNING, logger="cdpr_fk.model.checks"):
        robot = irma4u.replace(sensor_offsets=offsets)
        robot.replace(name="again")
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warnings == [
        "sensor_offsets.swivels: cable(s) [1] have offsets [0.63] rad ([36.1] deg), above 30 deg:"
        " the offsets are in radians (degrees x pi/180); a real encoder zero this far off is"
        " better set by the pulley's reference directions i, j"
    ]
    assert robot.sensor_offsets["swivels"] == (0.63, -0.09, 0.36, -0.52)


# ---------------------------------------------------------------- tracking past a bad waypoint
def test_lm_tracking_keeps_going_past_a_corrupted_waypoint(rigid):
    """Waypoint 3's lengths are impossible: it is kept and flagged, and waypoint 4 restarts
    from the last converged waypoint (2), exactly as a fresh warm-started solve from there."""
    poses = line([-0.3, -0.2, 1.0], [0.3, 0.2, 1.2], num_waypoints=7)
    gt = fixed_tension_ground_truth(rigid, poses)
    lengths = gt.lengths.clone()
    lengths[3] = torch.tensor([1.0, 3.0, 3.0, 3.0], dtype=D)  # cable 1 cannot reach
    lm = LevenbergMarquardt(rigid, max_iters=300)
    path = PathTracker(lm).track(
        lengths, gt.wrenches, init_pose=gt.poses[0], init_tensions=gt.tensions[0]
    )
    assert path.result.stable is None  # raw: the flags are a post-step
    res = flag_result(rigid, path.result, lengths, gt.wrenches)
    assert len(path) == 7 and res.pose.shape == (7, 6)
    assert res.converged.tolist() == [True, True, True, False, True, True, True]
    assert not Status(int(res.status[3])).converged and not bool(res.stable[3])
    good = torch.tensor([0, 1, 2, 4, 5, 6])
    err = torch.linalg.vector_norm(res.pose[good, :3] - gt.poses[good, :3], dim=-1)
    assert float(err.max()) < TOL[D]["solve"]
    assert bool(res.stable[good].all()) and not bool(res.slack[good].any())
    fresh = lm.solve(
        lengths[4], gt.wrenches[4], init_pose=res.pose[2], init_tensions=res.tensions[2]
    )
    assert_close(res.pose[4], fresh.pose)
    assert int(res.iterations[4]) == int(fresh.iterations)
    assert bool(torch.isfinite(path.time_s).all())


# ---------------------------------------------------------------- paths and constructors
@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: spiral(z_start=float("nan")), "z_start must be finite"),
        (lambda: spiral(turns=float("inf")), "turns must be finite"),
        (lambda: spiral(centre=(0.0, float("nan"))), r"centre must be 2 finite coordinates"),
        (lambda: line([0, 0, 1], [0, float("inf"), 1]), "end must be finite"),
    ],
)
def test_bad_path_arguments_are_named(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_bad_fixed_tensions_and_poses_are_named(craft4):
    with pytest.raises(ValueError, match=r"tensions must be finite \[N\]"):
        fixed_tension_ground_truth(craft4, spiral(3), [float("nan"), 1.0, 1.0, 1.0])
    poses = spiral(3)
    poses[1, 2] = float("nan")
    with pytest.raises(ValueError, match="poses must be finite, waypoint 1"):
        fixed_tension_ground_truth(craft4, poses)


def test_boolean_mass_and_non_integer_hidden_are_refused(craft4):
    with pytest.raises(ValueError, match="mass must be a finite number > 0"):
        CableRobot(craft4.exit_points, craft4.anchor_points, True, RigidCable())
    with pytest.raises(ValueError, match="hidden must be an integer, got 1.7"):
        UFKNNTracker(craft4, hidden=1.7)
    with pytest.raises(ValueError, match="hidden must be >= 1"):
        UFKNNTracker(craft4, hidden=0)
