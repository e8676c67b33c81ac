"""Swivel-pulley routing: analytic derivatives, the routed evaluation, sensors and IRMA4U data."""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import pytest
import torch
from conftest import TOL, assert_close, jacrev_reference, load_robot

import cdpr_fk
from cdpr_fk import ElasticCable, FKObjective, RigidCable
from cdpr_fk.model import convert_angles, inverse_geometrico_static, orientation_error
from cdpr_fk.model.evaluation import EvaluationTables, _evaluate_routed, evaluate
from cdpr_fk.model.pulleys import route_cables
from cdpr_fk.model.sensors import (
    SENSOR_DEFAULTS,
    Inclinometer,
    LoadCells,
    SwivelEncoders,
    Yaw,
    check_sensor_std,
    sensor_blocks,
)

D = torch.float64
REFERENCE = Path(__file__).resolve().parents[2].parent / "shared" / "reference" / "irma4u"
needs_reference = pytest.mark.skipif(
    not (REFERENCE / "targets_8.csv").is_file(),
    reason=f"IRMA4U reference data not found at {REFERENCE} (validation data, not in the repo)",
)
LAB3 = REFERENCE / "freemotion02" / "geometry_lab3.json"
needs_lab3 = pytest.mark.skipif(
    not LAB3.is_file(),
    reason=f"the IRMA4U FreeMotion02 geometry is not here ({LAB3} is absent)",
)
CONF_ROBOT = Path(__file__).resolve().parents[2] / "conf" / "robot"
JAC_ATOL = 1e-10  # analytic vs autograd Jacobian, relative to the largest entry (>= 1)
SENSOR_NAMES = ["swivels", "inclinometer", "yaw", "load_cells"]


@pytest.fixture(scope="module")
def irma():
    return load_robot("irma4u")


def _mixed(robot):
    """Cables 2 and 4 leave from fixed exit points (their pulley entry points)."""
    specs = robot.pulleys.specs
    return robot.replace(pulleys=[specs[0], None, specs[2], None])


def _elastic(robot):
    cable = ElasticCable(100e9, 2e-3, drum_length=[0.5, 0.8, 1.1, 1.4])
    return robot.replace(cable=cable, com=[0.01, -0.02, 0.173])


def _tilted(robot):
    """Swivel axes off the frame's axes, reference directions turned about them, 8 cm pulleys."""
    specs = []
    for axis, ref in (
        ((1.0, 0.3, 0.2), (0.1, 0.2, -1.0)),
        ((1.0, -0.2, 0.1), (0.0, -0.3, -1.0)),
        ((-1.0, 0.25, -0.15), (0.2, 0.0, -1.0)),
        ((-1.0, -0.1, 0.3), (-0.1, 0.1, -1.0)),
    ):
        k = torch.tensor(axis, dtype=D) / torch.linalg.vector_norm(torch.tensor(axis, dtype=D))
        i = torch.tensor(ref, dtype=D)
        i = i - (i @ k) * k
        i = i / torch.linalg.vector_norm(i)
        j = torch.linalg.cross(k, i, dim=-1)
        specs.append({"axis": k.tolist(), "i": i.tolist(), "j": j.tolist(), "radius": 0.08})
    return robot.replace(pulleys=specs, cable=ElasticCable(100e9, 2e-3, drum_length=0.7))


def _robots():
    irma = load_robot("irma4u")
    return {
        "rigid": irma,
        "elastic_h": _elastic(irma),
        "com_at_p": irma.replace(com=[0.0, 0.0, 0.0]),
        "mixed_rigid": _mixed(irma),
        "mixed_elastic": _mixed(_elastic(irma)),
        "tilted_elastic": _tilted(irma),
    }


ROBOTS = _robots()


def random_poses(gen, n):
    """Poses in IRMA4U's workspace: x, y in +-0.4 m, z in 0.5..1.2 m, angles in +-0.15 rad."""
    u = torch.rand(n, 6, generator=gen, dtype=D)
    lo = torch.tensor([-0.4, -0.4, 0.5, -0.15, -0.15, -0.15], dtype=D)
    hi = torch.tensor([0.4, 0.4, 1.2, 0.15, 0.15, 0.15], dtype=D)
    return lo + (hi - lo) * u


def random_tensions(gen, n, m=4):
    return 5.0 + 95.0 * torch.rand(n, m, generator=gen, dtype=D)


def scaled_error(got, ref):
    """``max |got - ref|`` over ``max(1, max |ref|)``."""
    got, ref = got.to(D), ref.to(D)
    return float((got - ref).abs().max()) / max(1.0, float(ref.abs().max()))


def raises_exactly(message: str):
    """``pytest.raises(ValueError)`` whose message is exactly ``message``."""
    return pytest.raises(ValueError, match=f"^{re.escape(message)}$")


def _columns(rows, names):
    return torch.tensor([[float(r[n]) for n in names] for r in rows], dtype=D)


@pytest.fixture(scope="module")
def targets():
    if not (REFERENCE / "targets_8.csv").is_file():
        pytest.skip(f"IRMA4U reference data not found at {REFERENCE}")
    with open(REFERENCE / "targets_8.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {
        "pose": _columns(rows, ["x", "y", "z", "phi", "theta", "psi"]),
        "abc": _columns(rows, ["a", "b", "c"]),
        "lengths": _columns(rows, [f"l_{i}" for i in range(1, 5)]),
        "swivel": _columns(rows, [f"swivel_{i}" for i in range(1, 5)]),
        "tangency": _columns(rows, [f"tangency_{i}" for i in range(1, 5)]),
        "tensions": _columns(rows, [f"t_{i}" for i in range(1, 5)]),
    }


# ---------------------------------------------------------------- analytic Jacobian
@pytest.mark.parametrize("batch", [1, 32])
@pytest.mark.parametrize("name", list(ROBOTS))
@pytest.mark.parametrize("with_wrench", [False, True])
def test_routed_jacobian_matches_jacrev(batch, name, with_wrench, gen):
    robot = ROBOTS[name]
    pose = random_poses(gen, batch)
    t = random_tensions(gen, batch)
    lhat = robot.unstrained_lengths(random_poses(gen, batch), t) + 0.01
    wrench = 10 * torch.randn(batch, 6, generator=gen, dtype=D) if with_wrench else None

    ref = jacrev_reference(robot, pose, t, lhat, wrench)
    res, jac = FKObjective(robot).residuals_and_jacobian(pose, t, lhat, wrench)
    assert jac.shape == (batch, 10, 10)
    assert torch.isfinite(jac).all()
    assert scaled_error(jac, ref) <= JAC_ATOL
    torch.testing.assert_close(
        res, FKObjective(robot).residuals(pose, t, lhat, wrench), atol=0, rtol=0
    )
    # evaluate() is what the robot's methods call; without lengths: the equilibrium rows only
    rho_e, jac_e = evaluate(robot, pose, t, None, wrench)
    torch.testing.assert_close(rho_e, res[:, 4:], atol=0, rtol=0)
    torch.testing.assert_close(jac_e, jac[:, 4:], atol=0, rtol=0)


def test_routed_evaluation_broadcasts_and_runs_unbatched(gen):
    robot = ROBOTS["mixed_elastic"]
    pose = random_poses(gen, 6).reshape(2, 3, 6)
    t = random_tensions(gen, 1)[0]  # (m,): the same tensions at every pose
    lhat = robot.unstrained_lengths(pose[0, 0], t)  # (m,)
    rho, jac = FKObjective(robot).residuals_and_jacobian(pose, t, lhat)
    assert rho.shape == (2, 3, 10) and jac.shape == (2, 3, 10, 10)
    flat = pose.reshape(6, 6)
    one = [FKObjective(robot).residuals_and_jacobian(p, t, lhat) for p in flat]
    assert one[0][0].shape == (10,) and one[0][1].shape == (10, 10)
    assert_close(rho.reshape(6, 10), torch.stack([r for r, _ in one]))
    assert_close(jac.reshape(6, 10, 10), torch.stack([j for _, j in one]))
    assert float(rho[0, 0, :4].abs().max()) <= 1e-15  # the lengths were taken at that pose


def test_routed_jacobian_in_each_dtype(dtype, gen):
    robot = ROBOTS["mixed_elastic"]
    pose64, t64 = random_poses(gen, 8), random_tensions(gen, 8)
    lhat64 = robot.unstrained_lengths(random_poses(gen, 8), t64) + 0.01
    res64, jac64 = FKObjective(robot).residuals_and_jacobian(pose64, t64, lhat64)
    low = robot.to(dtype=dtype)
    res, jac = FKObjective(low).residuals_and_jacobian(
        *(x.to(dtype) for x in (pose64, t64, lhat64))
    )
    assert res.dtype == dtype and jac.dtype == dtype
    assert_close(res.to(D), res64, dtype=dtype)
    assert_close(jac.to(D), jac64, dtype=dtype)


def test_elastic_cable_stretches_over_arc_straight_and_drum(gen):
    robot = ROBOTS["elastic_h"]
    pose, t = random_poses(gen, 16), random_tensions(gen, 16)
    length = robot.cable_lengths(pose)
    routing = robot.routing(pose)
    arc = 0.03 * (math.pi - routing.tangency)
    assert_close(length, arc + routing.straight.norm(dim=-1))
    la = robot.unstrained_lengths(pose, t)
    torch.testing.assert_close(la, robot.cable.unstrained(length, t), atol=0, rtol=0)
    ea = 100e9 * math.pi * 2e-3**2 / 4
    h = torch.tensor([0.5, 0.8, 1.1, 1.4], dtype=D)
    # eq. 23 on the whole length: l_e + ... = (l_a + H)(1 + t / EA) - H
    assert_close((la + h) * (1 + t / ea) - h, length)
    assert bool((la < length).all())


# ---------------------------------------------------------------- routed == fast path
def _no_pulley_robots():
    craft4 = load_robot("craft4")
    return {
        "craft4": craft4,
        "craft4_com": craft4.replace(
            com=[0.02, -0.01, -0.05], cable=ElasticCable(45e9, 0.7e-3, [0.3, 0.5, 0.7, 0.9])
        ),
    }


@pytest.mark.parametrize("name", ["craft4", "craft4_com"])
@pytest.mark.parametrize("with_wrench", [False, True])
def test_routed_evaluation_equals_the_fast_path(name, with_wrench, gen):
    robot = _no_pulley_robots()[name]
    assert robot.pulleys is None
    centre = torch.tensor([0.0, 0.0, 0.7, 0.0, 0.0, 0.0], dtype=D)
    pose = centre + torch.cat(
        [
            0.4 * torch.rand(32, 3, generator=gen, dtype=D) - 0.2,
            0.3 * torch.rand(32, 3, generator=gen, dtype=D) - 0.15,
        ],
        -1,
    )
    t = random_tensions(gen, 32)
    lhat = robot.unstrained_lengths(pose.flip(0), t) + 0.01
    w = 10 * torch.randn(32, 6, generator=gen, dtype=D) if with_wrench else None
    fast_rho, fast_jac = evaluate(robot, pose, t, lhat, w)
    tab = EvaluationTables.of(robot)
    rho, jac = _evaluate_routed(robot, pose, t, lhat, w, 50.0, True, tab)
    assert scaled_error(rho, fast_rho) <= 1e-12
    assert scaled_error(jac, fast_jac) <= 1e-12
    rho_eq, jac_eq = _evaluate_routed(robot, pose, t, None, w, 50.0, True, tab)
    fast_eq, fast_jeq = evaluate(robot, pose, t, None, w)
    assert scaled_error(rho_eq, fast_eq) <= 1e-12
    assert scaled_error(jac_eq, fast_jeq) <= 1e-12
    rho_only, none = _evaluate_routed(robot, pose, t, lhat, w, 50.0, False, tab)
    assert none is None
    torch.testing.assert_close(rho_only, rho, atol=0, rtol=0)


# ---------------------------------------------------------------- routing derivatives
@pytest.mark.parametrize("name", ["rigid", "mixed_rigid", "tilted_elastic"])
def test_routing_derivatives_match_jacrev(name, gen):
    robot = ROBOTS[name]
    anchors = robot.anchors_in_base(random_poses(gen, 16))  # (16, m, 3)
    a, p = robot.exit_points, robot.pulleys
    m, idx = robot.num_cables, p.index

    def length(x):
        return route_cables(x, a, p).length

    def direction(x):
        return route_cables(x, a, p).direction

    def swivel(x):
        return route_cables(x, a, p).swivel

    routing = route_cables(anchors, a, p, turn=True)
    eye = torch.eye(m, dtype=D)
    dl = torch.func.vmap(torch.func.jacrev(length))(anchors)  # (B, m, m, 3)
    assert scaled_error(dl, eye[None, :, :, None] * routing.direction[:, :, None, :]) <= 1e-12
    dt = torch.func.vmap(torch.func.jacrev(direction))(anchors)  # (B, m, 3, m, 3)
    expected = eye[None, :, None, :, None] * routing.turn[:, :, :, None, :]
    assert scaled_error(dt, expected) <= 1e-12
    ds = torch.func.vmap(torch.func.jacrev(swivel))(anchors)  # (B, P, m, 3)
    sel = eye[idx]  # (P, m): pulley k is cable idx[k]
    assert scaled_error(ds, sel[None, :, :, None] * routing.swivel_grad[:, :, None, :]) <= 1e-12
    # t stays a unit vector: t^T dt/dA = 0
    assert float((routing.direction[..., None, :] @ routing.turn).abs().max()) <= 1e-12
    assert not bool(routing.inside.any())


def test_routing_shapes_and_fixed_rows(gen):
    robot = ROBOTS["mixed_rigid"]
    pose = random_poses(gen, 6).reshape(2, 3, 6)
    routing = robot.routing(pose)
    assert routing.length.shape == (2, 3, 4) and routing.direction.shape == (2, 3, 4, 3)
    assert routing.swivel.shape == (2, 3, 2) and routing.tangency.shape == (2, 3, 2)
    assert routing.turn is None and routing.swivel_grad.shape == (2, 3, 2, 3)
    # fixed exit points: the straight cable of eq. 6-7 from a_i
    anchors = robot.anchors_in_base(pose)
    fixed = [1, 3]
    vec = anchors[..., fixed, :] - robot.exit_points[fixed]
    torch.testing.assert_close(routing.straight[..., fixed, :], vec, atol=0, rtol=0)
    assert_close(routing.length[..., fixed], vec.norm(dim=-1))
    exits = robot.cable_exit_points(pose)
    torch.testing.assert_close(exits[..., fixed, :], robot.exit_points[fixed].expand(2, 3, 2, 3))
    # swivel / tangency angles: NaN on the fixed cables, the pulleys' values on the others
    sw = robot.swivel_angles(pose)
    assert bool(sw[..., fixed].isnan().all()) and not bool(sw[..., [0, 2]].isnan().any())
    torch.testing.assert_close(sw[..., [0, 2]], routing.swivel, atol=0, rtol=0)
    # the exit point E lies on the pulley circle, tangent to the straight segment
    full = ROBOTS["rigid"]
    r_all = full.routing(pose)
    d = full.exit_points
    k = full.pulleys.axis
    centre_dir = anchors - d
    perp = centre_dir - (centre_dir * k).sum(-1, keepdim=True) * k
    centre = d + 0.03 * perp / perp.norm(dim=-1, keepdim=True)
    radial = r_all.exit - centre
    assert_close(radial.norm(dim=-1), torch.full_like(r_all.length, 0.03))
    torch.testing.assert_close(
        (radial * r_all.direction).sum(-1), torch.zeros_like(r_all.length), atol=1e-15, rtol=0
    )


# ---------------------------------------------------------------- sensor blocks
def _measurements(robot, pose, t, gen):
    """Sensor readings near the model's values (noisy, so that every residual is non-zero)."""
    b = pose.shape[0]
    rots = robot.rotation(pose)
    g = rots[..., 2, :]
    tilt = torch.stack(
        [torch.atan2(g[..., 1], g[..., 2]), torch.atan2(-g[..., 0], g[..., 1:].norm(dim=-1))], -1
    )
    meas = {
        "inclinometer": tilt + 0.01 * torch.randn(b, 2, generator=gen, dtype=D),
        "yaw": pose[:, 5:] + 0.01 * torch.randn(b, 1, generator=gen, dtype=D),
        "load_cells": t + 3.0 * torch.randn(b, 4, generator=gen, dtype=D),
    }
    if robot.pulleys is not None:
        sw = robot.swivel_angles(pose)[:, robot.pulleys.index]
        meas["swivels"] = sw + 0.01 * torch.randn(sw.shape, generator=gen, dtype=D)
    return meas


@pytest.mark.parametrize("name", ["rigid", "mixed_elastic", "tilted_elastic"])
def test_sensor_blocks_jacobian_matches_jacrev(name, gen):
    robot = ROBOTS[name]
    objective = FKObjective(robot, extra_blocks=sensor_blocks(SENSOR_NAMES))
    p = len(robot.pulleys.index)
    assert objective.block_names == ("lengths", "equilibrium", *SENSOR_NAMES)
    assert objective.num_residuals == 4 + 6 + p + 2 + 1 + 4
    pose, t = random_poses(gen, 12), random_tensions(gen, 12)
    lhat = robot.unstrained_lengths(random_poses(gen, 12), t)
    meas = _measurements(robot, pose, t, gen)

    def rho(y, lh, sw, inc, yaw, lc):
        kw = dict(swivels=sw, inclinometer=inc, yaw=yaw, load_cells=lc)
        return objective.residuals(y[:6], y[6:], lh, None, **kw)

    y = torch.cat([pose, t], -1)
    args = (meas["swivels"], meas["inclinometer"], meas["yaw"], meas["load_cells"])
    ref = torch.func.vmap(torch.func.jacrev(rho))(y, lhat, *args)
    res, jac = objective.residuals_and_jacobian(pose, t, lhat, **meas)
    assert jac.shape == (12, objective.num_residuals, 10)
    assert scaled_error(jac, ref) <= JAC_ATOL
    blocks = objective.split(res)
    core, _ = FKObjective(robot).residuals_and_jacobian(pose, t, lhat)
    torch.testing.assert_close(torch.cat([blocks["lengths"], blocks["equilibrium"]], -1), core)
    # each block is (sigma_l / r) (h - z) / sigma_s
    std, r = robot.sensor_std, robot.characteristic_length
    model = {
        "swivels": robot.swivel_angles(pose)[:, robot.pulleys.index],
        "inclinometer": pose[:, 3:5],
        "yaw": pose[:, 5:],
        "load_cells": t,
    }
    for block in objective.extra_blocks:
        weight = std["lengths"] / r / std[block.name]
        assert block.weight(robot) == weight
        expected = weight * (model[block.name] - meas[block.name])
        torch.testing.assert_close(blocks[block.name], expected, atol=1e-14, rtol=1e-12)


def test_sensor_blocks_vanish_at_the_model_values(irma, gen):
    pose, t = random_poses(gen, 5), random_tensions(gen, 5)
    measured = {
        "swivels": irma.swivel_angles(pose),
        "inclinometer": pose[:, 3:5],
        "yaw": pose[:, 5:],
        "load_cells": t,
    }
    for block in sensor_blocks(SENSOR_NAMES):
        rho, jac = block.evaluate(irma, pose, t, measured[block.name], jacobian=True)
        assert rho.shape == (5, block.size(irma)) and jac.shape == (5, block.size(irma), 10)
        assert float(rho.abs().max()) <= 1e-13
        rho_only, none = block.evaluate(irma, pose, t, measured[block.name], jacobian=False)
        assert none is None
        torch.testing.assert_close(rho_only, rho, atol=0, rtol=0)
    # the swivel residuals are wrapped: a reading 2 pi off is the same reading
    sw = SwivelEncoders()
    rho, _ = sw.evaluate(irma, pose, t, measured["swivels"] + 2 * math.pi, jacobian=False)
    assert float(rho.abs().max()) <= 1e-12


def test_inclinometer_and_yaw_read_the_zyx_angles(irma, gen):
    pose = random_poses(gen, 64)
    pose[:, 3:] = 1.2 * (2 * torch.rand(64, 3, generator=gen, dtype=D) - 1)
    t = random_tensions(gen, 64)
    tilt, _ = Inclinometer().predict(irma, pose, t, jacobian=False)
    torch.testing.assert_close(tilt, pose[:, 3:5], atol=4e-16, rtol=0)
    yaw, _ = Yaw().predict(irma, pose, t, jacobian=False)
    torch.testing.assert_close(yaw[:, 0], pose[:, 5], atol=4e-16, rtol=0)
    # for R = Rx(a) Ry(b) Rz(c) the inclinometer does not read (a, b)
    abc = convert_angles(pose[:, 3:], "zyx", "xyz")
    assert float((abc[:, :2] - tilt).abs().max()) > 1e-2


def test_swivel_encoders_need_pulleys(gen):
    craft4 = load_robot("craft4")
    message = "swivels: this robot has no swivel pulleys (pulleys: null)"
    with raises_exactly(message):
        SwivelEncoders().size(craft4)
    objective = FKObjective(craft4, extra_blocks=sensor_blocks(["swivels"]))
    pose = torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype=D)
    with raises_exactly(message):
        objective.residuals(pose, [20.0] * 4, [3.0] * 4, swivels=[0.0])
    with raises_exactly("swivel angles: this robot has no swivel pulleys (pulleys: null)"):
        craft4.swivel_angles(pose)
    with raises_exactly("tangency angles: this robot has no swivel pulleys (pulleys: null)"):
        craft4.tangency_angles(pose)
    # the other sensors work without pulleys
    blocks = sensor_blocks(["inclinometer", "yaw", "load_cells"])
    objective = FKObjective(craft4, extra_blocks=blocks)
    rho = objective.residuals(
        pose, [20.0] * 4, [3.0] * 4, inclinometer=[0, 0], yaw=[0], load_cells=[20.0] * 4
    )
    assert rho.shape == (4 + 6 + 2 + 1 + 4,)


def test_sensor_measurement_shapes_and_missing_measurement(irma):
    pose = torch.tensor([0.0, 0.0, 0.8, 0.0, 0.0, 0.0], dtype=D)
    objective = FKObjective(irma, extra_blocks=sensor_blocks(["swivels", "load_cells"]))
    with raises_exactly("residual block 'load_cells' needs its measurement load_cells="):
        objective.residuals(pose, [30.0] * 4, [1.5] * 4, swivels=[0.0] * 4)
    with raises_exactly("swivels measurements must have shape (..., 4), got (3,)"):
        objective.residuals(pose, [30.0] * 4, [1.5] * 4, swivels=[0.0] * 3, load_cells=[30.0] * 4)
    mixed = FKObjective(_mixed(irma), extra_blocks=[SwivelEncoders()])
    with raises_exactly("swivels measurements must have shape (..., 2), got (4,)"):
        mixed.residuals(pose, [30.0] * 4, [1.5] * 4, swivels=[0.0] * 4)


def test_sensor_blocks_order_and_names():
    blocks = sensor_blocks(["load_cells", "yaw", "swivels"])
    assert [type(b) for b in blocks] == [SwivelEncoders, Yaw, LoadCells]
    with raises_exactly(
        "unknown sensor(s) ['gps'] (known: ['swivels', 'inclinometer', 'yaw', 'load_cells'])"
    ):
        sensor_blocks(["yaw", "gps"])
    with raises_exactly("sensor(s) ['yaw'] named more than once"):
        sensor_blocks(["yaw", "yaw"])


def test_check_sensor_std_defaults_and_errors(irma):
    assert check_sensor_std(None) == SENSOR_DEFAULTS
    assert check_sensor_std({"yaw": 0.01}) == {**SENSOR_DEFAULTS, "yaw": 0.01}
    assert irma.sensor_std == {
        "lengths": 0.002,
        "swivels": 0.008727,
        "inclinometer": 0.005236,
        "yaw": 0.017453,
        "load_cells": 15.0,
    }
    known = "['lengths', 'swivels', 'inclinometer', 'yaw', 'load_cells']"
    with raises_exactly(f"sensors: unknown sensor 'gps' (known: {known})"):
        check_sensor_std({"gps": 1.0})
    with raises_exactly("sensors.yaw must be a finite standard deviation > 0 [rad], got 0.0"):
        check_sensor_std({"yaw": 0.0})
    with raises_exactly("sensors.load_cells must be a finite standard deviation > 0 [N], got -1"):
        check_sensor_std({"load_cells": -1})
    with raises_exactly("sensors.lengths must be a finite standard deviation > 0 [m], got True"):
        check_sensor_std({"lengths": True})
    with raises_exactly("sensors.swivels must be a finite standard deviation > 0 [rad], got nan"):
        check_sensor_std({"swivels": float("nan")})
    with raises_exactly("sensors.swivels must be a finite standard deviation > 0 [rad], got '0.1'"):
        check_sensor_std({"swivels": "0.1"})
    with raises_exactly("sensors must be a mapping sensor -> standard deviation, got [0.1]"):
        check_sensor_std([0.1])
    with raises_exactly("sensors.yaw must be a finite standard deviation > 0 [rad], got 0.0"):
        irma.replace(sensors={"yaw": 0.0})


# ---------------------------------------------------------------- IRMA4U as in the motion-capture run
@needs_lab3
def test_irma4u_lab3_config_is_the_freemotion_geometry(irma):
    geo = json.loads(LAB3.read_text())
    lab3 = load_robot("irma4u_lab3")
    assert lab3.name == "irma4u_lab3" and lab3.num_cables == 4
    for name in ("exit_points", "anchor_points", "com"):
        want = torch.tensor(geo[name], dtype=D)
        torch.testing.assert_close(getattr(lab3, name), want, atol=0, rtol=0)
    assert lab3.mass == geo["mass"] == 12.966
    assert [dict(p) for p in lab3.pulleys.specs] == [
        {
            k: [float(x) for x in p[k]] if k != "radius" else p[k]
            for k in ("axis", "i", "j", "radius")
        }
        for p in geo["pulleys"]
    ]
    assert lab3.pulleys.index.tolist() == [0, 1, 2, 3]
    assert isinstance(lab3.cable, RigidCable) and lab3.sensor_std == irma.sensor_std
    want = torch.tensor(geo["inertia_matrix"], dtype=D)
    torch.testing.assert_close(lab3.inertia, want, atol=0, rtol=0)
    # not the 2025 configuration: pulleys 2-3 mm further out, anchors 14 mm higher
    assert float((lab3.anchor_points[:, 2] - irma.anchor_points[:, 2]).max()) == pytest.approx(
        0.014
    )
    assert float((lab3.exit_points - irma.exit_points).abs().max()) == pytest.approx(0.003)


# ---------------------------------------------------------------- IRMA4U reference targets
@needs_reference
def test_irma4u_targets_lengths_swivels_tangencies(irma, targets):
    pose = targets["pose"]
    torch.testing.assert_close(irma.cable_lengths(pose), targets["lengths"], atol=1e-9, rtol=0)
    torch.testing.assert_close(irma.swivel_angles(pose), targets["swivel"], atol=1e-9, rtol=0)
    torch.testing.assert_close(irma.tangency_angles(pose), targets["tangency"], atol=1e-9, rtol=0)


@needs_reference
def test_irma4u_targets_angle_conventions(targets):
    zyx = convert_angles(targets["abc"], "xyz", "zyx")
    torch.testing.assert_close(zyx, targets["pose"][:, 3:], atol=1e-12, rtol=0)
    xyz = convert_angles(targets["pose"][:, 3:], "zyx", "xyz")
    torch.testing.assert_close(xyz, targets["abc"], atol=1e-12, rtol=0)
    torch.testing.assert_close(
        convert_angles(zyx, "zyx", "xyz"), targets["abc"], atol=1e-12, rtol=0
    )


@needs_reference
def test_irma4u_targets_are_equilibria(irma, targets):
    pose, t = targets["pose"], targets["tensions"]
    net = irma.dehomogenize(
        (irma.wrench_matrix(pose) @ t[..., None])[..., 0]
        - irma.homogenize(irma.gravity_wrench(pose))
    )
    # the file says "to about 4e-4 N m (the authors' solver tolerance)"; this model: ~4e-8 N m
    assert float(net[:, :3].abs().max()) <= 1e-9  # forces [N]
    assert float(net[:, 3:].abs().max()) <= 1e-6  # moments [N m]
    rho = FKObjective(irma).equilibrium(pose, t, jacobian=False)[0]
    assert float(rho.abs().max()) <= 1e-6 / irma.characteristic_length / irma.weight


# ---------------------------------------------------------------- bad pulley configs
SPEC = {"axis": [1.0, 0.0, 0.0], "i": [0.0, 0.0, -1.0], "j": [0.0, 1.0, 0.0], "radius": 0.03}
FIELDS = "['axis', 'i', 'j', 'radius']"


def _with(cable, **change):
    specs = [dict(SPEC) for _ in range(4)]
    specs[cable] = {**SPEC, **change}
    return specs


@pytest.mark.parametrize(
    "pulleys, message",
    [
        (
            _with(0, axis=[1.0, 0.1, 0.0]),
            "pulleys[0].axis (cable 1) must be a unit vector, got [1.0, 0.1, 0.0] (norm 1.00498756)",
        ),
        (
            _with(1, i=[0.0, 0.0, -2.0]),
            "pulleys[1].i (cable 2) must be a unit vector, got [0.0, 0.0, -2.0] (norm 2)",
        ),
        (
            _with(2, i=[0.6, 0.0, -0.8]),
            "pulleys[2].i (cable 3) must be orthogonal to axis, got i.axis = 0.6",
        ),
        (
            _with(3, j=[0.6, 0.8, 0.0]),
            "pulleys[3].j (cable 4) must be orthogonal to axis, got j.axis = 0.6",
        ),
        (
            _with(0, i=[0.0, 0.6, -0.8]),
            "pulleys[0].i (cable 1) must be orthogonal to j, got i.j = 0.6",
        ),
        (
            _with(1, radius=0.0),
            "pulleys[1].radius (cable 2) must be a finite number > 0 [m], got 0.0",
        ),
        (
            _with(1, radius=-0.03),
            "pulleys[1].radius (cable 2) must be a finite number > 0 [m], got -0.03",
        ),
        (
            _with(2, radius=True),
            "pulleys[2].radius (cable 3) must be a finite number > 0 [m], got True",
        ),
        (
            _with(2, radius="0.03"),
            "pulleys[2].radius (cable 3) must be a finite number > 0 [m], got '0.03'",
        ),
        (
            _with(3, radius=float("inf")),
            "pulleys[3].radius (cable 4) must be a finite number > 0 [m], got inf",
        ),
        (_with(0, axis="x"), "pulleys[0].axis (cable 1) must be 3 numbers, got the string 'x'"),
        (
            _with(0, axis=[1.0, 0.0]),
            "pulleys[0].axis (cable 1) must be 3 finite numbers, got [1.0, 0.0]",
        ),
        (_with(0, j=5), "pulleys[0].j (cable 1) must be 3 numbers, got 5"),
        (
            _with(1, axis=[float("nan"), 0.0, 0.0]),
            "pulleys[1].axis (cable 2) must be 3 finite numbers, got [nan, 0.0, 0.0]",
        ),
        ([SPEC] * 3, "pulleys must have one entry per cable (4), got 3"),
        ([SPEC] * 5, "pulleys must have one entry per cable (4), got 5"),
        (SPEC, f"pulleys must be a list of 4 entries, got {SPEC!r}"),
        ("pulley", "pulleys must be a list of 4 entries, got 'pulley'"),
        (
            _with(2, extra=1.0),
            f"pulleys[2] (cable 3): unknown field(s) ['extra'], missing [] (a swivel pulley has {FIELDS})",
        ),
        (
            [
                SPEC,
                SPEC,
                SPEC,
                {"axis": [1.0, 0.0, 0.0], "i": [0.0, 0.0, -1.0], "j": [0.0, 1.0, 0.0]},
            ],
            f"pulleys[3] (cable 4): unknown field(s) [], missing ['radius'] (a swivel pulley has {FIELDS})",
        ),
        (
            [
                SPEC,
                {"k": [1.0, 0.0, 0.0], "i": [0.0, 0.0, -1.0], "j": [0.0, 1.0, 0.0], "radius": 0.03},
                SPEC,
                None,
            ],
            f"pulleys[1] (cable 2): unknown field(s) ['k'], missing ['axis'] (a swivel pulley has {FIELDS})",
        ),
        (
            [SPEC, SPEC, SPEC, 5],
            f"pulleys[3] (cable 4) must be null (a fixed exit point) or a mapping with {FIELDS}, got 5",
        ),
        (
            [None, [1.0, 0.0, 0.0], None, None],
            f"pulleys[1] (cable 2) must be null (a fixed exit point) or a mapping with {FIELDS},"
            " got [1.0, 0.0, 0.0]",
        ),
    ],
)
def test_bad_pulley_configs_name_the_cable_and_field(irma, pulleys, message):
    with raises_exactly(message):
        irma.replace(pulleys=pulleys)


def test_all_null_pulleys_is_a_robot_without_pulleys(irma):
    plain = irma.replace(pulleys=[None] * 4)
    assert plain.pulleys is None
    assert "swivel pulleys" not in repr(plain)
    pose = torch.tensor([0.1, -0.1, 0.8, 0.02, -0.03, 0.01], dtype=D)
    vec = plain.anchors_in_base(pose) - plain.exit_points
    torch.testing.assert_close(plain.cable_lengths(pose), vec.norm(dim=-1), atol=0, rtol=0)


def _inside_poses():
    """Two poses: a harmless one, and one with cable 3's anchor inside its pulley circle."""
    d3 = torch.tensor([-1.066, 1.155, 1.839], dtype=D)
    b3 = torch.tensor([-0.075, 0.075, 0.266], dtype=D)
    # 5 mm along the swivel axis, 30 mm (= the radius) below D: 5 mm from the pulley centre
    anchor = d3 + torch.tensor([-0.005, 0.0, -0.03], dtype=D)
    inside = torch.cat([anchor - b3, torch.zeros(3, dtype=D)])
    return torch.stack([torch.tensor([0.0, 0.0, 0.8, 0.0, 0.0, 0.0], dtype=D), inside])


def test_anchor_inside_its_pulley_is_refused_by_the_geometry(irma):
    poses = _inside_poses()
    routing = route_cables(irma.anchors_in_base(poses), irma.exit_points, irma.pulleys)
    assert routing.inside.tolist() == [[False] * 4, [False, False, True, False]]
    for method in (irma.cable_lengths, irma.routing, irma.wrench_matrix, irma.swivel_angles):
        with pytest.raises(
            ValueError, match=r"^cable 3: at pose \[.*\] its anchor is inside its swivel pulley"
        ):
            method(poses)
    with pytest.raises(
        ValueError, match=r"cable 3: .* inside its swivel pulley .*radius 0.03 m\)$"
    ):
        irma.unstrained_lengths(poses[1], [30.0] * 4)
    irma.cable_lengths(poses[0])  # the harmless pose alone is fine


def test_anchor_inside_its_pulley_gives_nan_residuals_not_an_error(irma):
    poses = _inside_poses()
    t = torch.full((2, 4), 30.0, dtype=D)
    lhat = torch.full((2, 4), 1.5, dtype=D)
    rho, jac = evaluate(irma, poses, t, lhat)
    assert bool(torch.isfinite(rho[0]).all()) and bool(torch.isfinite(jac[0]).all())
    assert bool(rho[1].isnan().any())
    assert not bool(torch.isfinite(rho[1]).all()) and not bool(torch.isfinite(jac[1]).all())
    loss = FKObjective(irma).loss(poses, t, lhat)
    assert bool(torch.isfinite(loss[0])) and bool(loss[1].isnan())
    # the LM started there (tensions given: no wrench matrix needed) flags the row, no raise
    res = cdpr_fk.LevenbergMarquardt(irma).solve(lhat, init_pose=poses, init_tensions=t)
    assert res.status_names[1] == "NOT_FINITE" and not bool(res.converged[1])


# ---------------------------------------------------------------- replace, repr, dtype
def test_replace_keeps_pulleys_and_sensors(irma):
    for copy in (irma.replace(mass=13.5), irma.replace(cable=RigidCable()), irma.to(dtype=D)):
        assert copy.pulleys.specs == irma.pulleys.specs
        torch.testing.assert_close(copy.pulleys.axis, irma.pulleys.axis, atol=0, rtol=0)
        assert copy.pulleys.index.tolist() == [0, 1, 2, 3]
        assert copy.sensor_std == irma.sensor_std
    # sensors= replaces the whole mapping, like any constructor argument: missing keys default
    custom = irma.replace(sensors={"yaw": 0.05})
    assert custom.sensor_std == {**SENSOR_DEFAULTS, "yaw": 0.05}
    assert custom.replace(mass=13.5).sensor_std == custom.sensor_std
    mixed = _mixed(irma)
    assert mixed.pulleys.index.tolist() == [0, 2] and mixed.pulleys.fixed.tolist() == [1, 3]
    assert mixed.replace(mass=1.0).pulleys.specs == mixed.pulleys.specs
    assert mixed.pulleys.specs[1] is None and mixed.pulleys.specs[3] is None
    assert repr(irma) == (
        "CableRobot('irma4u', m=4, swivel pulleys=4, mass=12.992 kg, r=0.2864 m, cable=RigidCable())"
    )
    assert "swivel pulleys=2" in repr(mixed)
    assert "swivel pulleys" not in repr(load_robot("craft4"))
    assert irma.replace(pulleys=None).pulleys is None


def test_pulley_robot_in_each_dtype(irma, dtype, gen):
    low = irma.to(dtype=dtype)
    assert low.dtype == dtype
    assert low.pulleys.axis.dtype == dtype and low.pulleys.radius.dtype == dtype
    assert low.pulleys.specs == irma.pulleys.specs
    pose64 = random_poses(gen, 16)
    pose = pose64.to(dtype)
    for name in (
        "cable_lengths",
        "swivel_angles",
        "tangency_angles",
        "cable_exit_points",
        "wrench_matrix",
    ):
        got = getattr(low, name)(pose)
        assert got.dtype == dtype
        assert_close(got.to(D), getattr(irma, name)(pose64), dtype=dtype)


# ---------------------------------------------------------------- IK -> FK round trips
@pytest.mark.parametrize("elastic", [False, True])
def test_igsp_then_lm_round_trip_on_irma4u(irma, elastic):
    robot = _elastic(irma) if elastic else irma
    positions = torch.tensor(
        [[0.0, 0.0, 0.8], [0.3, -0.2, 0.6], [-0.3, 0.25, 1.0], [0.1, 0.35, 0.9], [0.4, 0.4, 1.0]],
        dtype=D,
    )
    # small yaws (the targets' are ~0.01 rad): on this robot a yaw 0.01-0.1 rad off them already
    # needs a pushing cable at some of these positions (IGSP converges, the flags say slack)
    yaw = torch.tensor([0.0, 0.005, -0.005, 0.0, 0.0], dtype=D)
    ig = inverse_geometrico_static(robot, positions, yaw=yaw)
    assert bool(ig.converged.all()), ig.message
    net = (robot.wrench_matrix(ig.poses) @ ig.tensions[..., None])[..., 0]
    gravity = robot.homogenize(robot.gravity_wrench(ig.poses))
    assert float((net - gravity).abs().max()) <= 1e-10 * robot.weight
    lengths = robot.unstrained_lengths(ig.poses, ig.tensions)
    offset = torch.tensor([2e-3, -2e-3, 1e-3, 5e-3, -5e-3, 5e-3], dtype=D)
    res = cdpr_fk.LevenbergMarquardt(robot).solve(lengths, init_pose=ig.poses + offset)
    assert bool(res.converged.all()), res.status_names
    tol = TOL[D]
    assert float((res.pose[:, :3] - ig.poses[:, :3]).abs().max()) <= tol["solve"]
    assert float(orientation_error(res.pose[:, 3:], ig.poses[:, 3:]).max()) <= tol["solve"]
    # rigid IRMA4U is badly conditioned in the tensions: 5e-7 N measured (1e-9 N elastic)
    assert float((res.tensions - ig.tensions).abs().max()) <= 1e-5
    flagged = cdpr_fk.flag_result(robot, res, lengths)
    assert flagged.stable.all() and not flagged.slack.any() and not flagged.over_tension.any()


@needs_reference
@pytest.mark.parametrize("start", ["warm", "cold"])
def test_lm_recovers_the_irma4u_targets_from_their_lengths(irma, targets, start):
    pose, t = targets["pose"], targets["tensions"]
    lengths = irma.unstrained_lengths(pose, t)
    torch.testing.assert_close(lengths, targets["lengths"], atol=1e-9, rtol=0)
    init = (
        pose + torch.tensor([2e-3, -2e-3, 2e-3, 5e-3, 5e-3, -5e-3], dtype=D)
        if start == "warm"
        else None
    )
    res = cdpr_fk.LevenbergMarquardt(irma).solve(lengths, init_pose=init)
    assert bool(res.converged.all()), res.status_names
    position_error = (res.pose[:, :3] - pose[:, :3]).norm(dim=-1)
    angle_error = orientation_error(res.pose[:, 3:], pose[:, 3:])
    assert float(position_error.max()) <= 1e-5  # 0.01 mm
    assert float(angle_error.max()) <= math.radians(1e-3)  # 0.001 deg
    # the targets balance to ~1e-7 N m, so their tensions are exact to ~1e-6 N
    assert float((res.tensions - t).abs().max()) <= 1e-4
    flags = cdpr_fk.physical_flags(irma, res.pose, res.tensions, lengths)
    assert flags.stable.all() and not flags.slack.any() and not flags.over_tension.any()
    flagged = cdpr_fk.flag_result(irma, res, lengths)
    assert flagged.stable.all() and not flagged.slack.any()
    # the targets themselves are stable, taut equilibria of the model
    at_target = cdpr_fk.physical_flags(irma, pose, t, lengths)
    assert at_target.valid.all() and at_target.taut.all()
