"""Cable compliance 1 / (E0 A0) as a calibration parameter (one per cable or one for all): its
exact derivative, a simulated stiffness recovered within its deviation, what the data cannot
decide, a stiffer-than-rigid estimate refused, and the calibrated cable law written to the
robot's YAML (axial_stiffness for a rigid robot, a new Young's modulus for one with a
diameter)."""

from __future__ import annotations

import pytest
import torch
from conftest import load_robot
from hydra.utils import instantiate
from omegaconf import OmegaConf

from cdpr_fk import ElasticCable, RigidCable
from cdpr_fk.calibration import (
    ParameterLayout,
    calibrate,
    calibration_summary,
    robot_verdict,
    robot_yaml,
)
from cdpr_fk.data import load_recording, simulate_recording
from cdpr_fk.model import FKObjective, sensor_blocks

D = torch.float64
STIFFNESS = torch.tensor([90e3, 80e3, 100e3, 95e3], dtype=D)  # E0 A0 [N] of the true cables
SENSORS = ["swivels", "inclinometer", "load_cells"]


@pytest.fixture(scope="module")
def irma4u():
    return load_robot("irma4u")


def _simulate(robot, path, stiffness):
    true = robot.replace(cable=ElasticCable(axial_stiffness=stiffness))
    simulate_recording(
        true,
        path,
        num_poses=12,
        ground_truth="pose",
        sensors=SENSORS,
        region=0.5,
        z_range=(0.6, 1.2),
        seed=4,
    )
    return load_recording(path, robot)  # read for the rigid robot: raw readings


@pytest.fixture(scope="module")
def elastic(irma4u, tmp_path_factory):
    """12 static poses of irma4u whose cables stretch (E0 A0 80-100 kN per cable, and 90 kN
    for all), with the simulator's default noise, read for the rigid irma4u."""
    out = tmp_path_factory.mktemp("elastic")
    per_cable = _simulate(irma4u, out / "per_cable.csv", STIFFNESS)
    common = _simulate(irma4u, out / "common.csv", 90e3)
    return per_cable, common


def test_the_compliance_columns_match_finite_differences(irma4u, elastic):
    data = elastic[0][:3]
    objective = FKObjective(irma4u).with_blocks(sensor_blocks(SENSORS))
    y = torch.cat([data.poses, data.tensions], -1)
    for group, p in (("cable_compliance", 4), ("common_cable_compliance", 1)):
        layout = ParameterLayout.build(irma4u, [group], SENSORS)
        theta = torch.full((p,), 1e-5, dtype=D)
        at = layout.objective_at(objective, theta)
        columns = layout.jacobian(at, theta, data.sensors, y)

        def rho(th, layout=layout):
            robot_objective = layout.objective_at(objective, th)
            return robot_objective.residuals(y[:, :6], y[:, 6:], data.lengths, **data.sensors)

        h = 1e-8
        for j in range(p):
            step = torch.zeros(p, dtype=D)
            step[j] = h
            fd = (rho(theta + step) - rho(theta - step)) / (2 * h)
            torch.testing.assert_close(columns[..., j], fd, atol=1e-6, rtol=1e-6)


@pytest.mark.parametrize("group", ["cable_compliance", "common_cable_compliance"])
def test_a_simulated_stiffness_is_recovered_within_its_deviation(irma4u, elastic, group):
    data = elastic[0] if group == "cable_compliance" else elastic[1]
    truth = 1.0 / (STIFFNESS if group == "cable_compliance" else torch.tensor([90e3], dtype=D))
    res = calibrate(irma4u, data, ["swivel_offsets", group])
    assert res.converged
    k, std = res.theta[res.layout.slices[group]], res.std[res.layout.slices[group]]
    z = (k - truth).abs() / std
    assert float(z.max()) <= 3.0, (k.tolist(), std.tolist())
    share = 0.35 if group == "cable_compliance" else 0.1  # per cable: about 25 %, all: 7 %
    assert float(std.max()) <= share * float(truth.min())
    assert all(m.kind == "observable" for m in res.modes)
    assert not robot_verdict(res).refused
    # the calibrated cable law: E0 A0 = 1 / k, written and read back
    cable = res.robot.cable_spec
    assert type(cable) is ElasticCable and cable.diameter is None
    torch.testing.assert_close(res.robot.cable.stiffness(), (1.0 / k).expand(4), rtol=1e-12, atol=0)
    again = instantiate(OmegaConf.create(robot_yaml(res.robot)))
    torch.testing.assert_close(again.cable.stiffness(), res.robot.cable.stiffness(), rtol=0, atol=0)
    line = next(s for s in calibration_summary(res).splitlines() if f"{group}[1]" in s)
    ea = float(res.robot.cable.stiffness()[0]) / 1e3
    assert f" mm/(kN m)  -> robot.yaml cable: E0 A0 = {ea:.5g} kN" in line


def test_a_robot_with_a_diameter_keeps_it(irma4u, elastic):
    soft = irma4u.replace(cable=ElasticCable(45e9, 1.5e-3, 0.2))  # E0 A0 = 79.5 kN, H = 0.2 m
    res = calibrate(soft, elastic[1], ["common_cable_compliance"])
    cable = res.robot.cable_spec
    assert float(cable.diameter) == 1.5e-3 and float(cable.drum_length[0]) == 0.2
    ea = res.robot.cable.stiffness()
    k0 = 1.0 / (45e9 * torch.pi * 1.5e-3**2 / 4)
    torch.testing.assert_close(ea, (1.0 / (k0 + res.theta)).expand(4), rtol=1e-12, atol=0)
    torch.testing.assert_close(cable.youngs_modulus * cable.cross_section, ea, rtol=1e-12, atol=0)


def test_what_the_data_cannot_decide_of_the_compliance(irma4u, elastic):
    with pytest.raises(
        ValueError, match=r"^calibrate: the data cannot determine .*common_cable_compliance"
    ):
        calibrate(irma4u, elastic[1], ["common_cable_compliance"], sensors=[])
    with pytest.raises(ValueError, match=r"^calibrate: cable_compliance \(one per cable\) and"):
        calibrate(irma4u, elastic[1], ["cable_compliance", "common_cable_compliance"])


def test_a_stiffer_than_rigid_estimate_is_refused(irma4u, elastic):
    """Cables that read *longer* under load than an inextensible cable would: a negative
    compliance, no cable law."""
    data = elastic[1]
    rigid = data.replace(lengths=data.lengths + 2.0 / 90e3 * data.tensions * data.lengths)
    with pytest.raises(ValueError) as err:
        calibrate(irma4u, rigid, ["common_cable_compliance"])
    message = str(err.value)
    assert message.startswith(
        "calibrate: common_cable_compliance comes out <= 0 for cable(s) [1, 2, 3, 4] (-1."
    )
    assert message.endswith(
        " 1/N: stiffer than an inextensible cable): the data show no elasticity there; leave"
        " common_cable_compliance out"
    )
    assert isinstance(irma4u.cable, RigidCable)  # the robot given is untouched


def test_an_elastic_cable_by_its_axial_stiffness():
    by_stiffness = ElasticCable(axial_stiffness=[17.3e3, 20e3, 17.3e3], drum_length=0.5)
    by_modulus = ElasticCable(4 * 17.3e3 / (torch.pi * 0.7e-3**2), 0.7e-3, 0.5).bind(3, D, "cpu")
    bound = by_stiffness.bind(3, D, "cpu")
    le, t = torch.full((3,), 2.0, dtype=D), torch.full((3,), 100.0, dtype=D)
    torch.testing.assert_close(bound.unstrained(le, t)[0], by_modulus.unstrained(le, t)[0])
    assert by_stiffness.cross_section is None and "axial_stiffness=[17300.0" in repr(bound)
    for kwargs in ({"youngs_modulus": 45e9, "axial_stiffness": 1e4}, {"youngs_modulus": 45e9}):
        with pytest.raises(ValueError, match="^ElasticCable needs youngs_modulus and diameter,"):
            ElasticCable(**kwargs)
    with pytest.raises(ValueError, match=r"^axial_stiffness must be > 0, got \[0.0\]"):
        ElasticCable(axial_stiffness=[0.0])
