"""Property tests (hypothesis, issue 8): random suspended robots, random feasible poses.

For a random 3–8-cable suspended robot, a random pose and positive tensions, the lengths
``xi(s, t)`` and the wrench ``W(s) t`` (the paper's fixed-tension ground truth, §6; for m >= 6
also gravity alone with the least-squares tensions) are given to the LM started ≤ 5 cm / 5° away
from the truth. It must recover the pose to 1e-8 m (and 1e-8 rad), or say ``converged=False``;
it must never report ``converged=True`` with a loss above its tolerance. (Gravity alone: when
the truth is an unstable equilibrium, converging to a stable one of the same lengths is right.)

Hypothesis mixes literal constants of the loaded local modules (cdpr_fk's sources) into its
examples, so editing the package changes which examples run, ``derandomize`` or not.
"""

from __future__ import annotations

import math

import torch
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from cdpr_fk import (
    CableRobot,
    ElasticCable,
    LevenbergMarquardt,
    RigidCable,
    flag_result,
    physical_flags,
)
from cdpr_fk.model import FKObjective, inverse_geometrico_static, orientation_error

D = torch.float64
SETTINGS = settings(
    max_examples=30,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
# Gravity equilibria with all cables pulling are rare for random 4-8-cable geometries (IGSP
# often balances the weight only with a negative tension): that property filters a lot.
GRAVITY_SETTINGS = settings(
    SETTINGS, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much]
)
POSITION_TOL = 1e-8  # m
ANGLE_TOL = 1e-8  # rad
MAX_ITERS = 200
SIGMA_MIN = 1e-4  # smallest singular value of the FK Jacobian at the truth (see well_posed)


def unit(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def suspended_robots(draw, min_cables: int = 3, max_cables: int = 8, twist: float = 0.3):
    """Exit points around a frame of radius R at height H, anchors on a small platform.

    Cable i leaves the frame at angle a_i (evenly spaced, jittered by 30 % of the spacing) and
    holds the platform at angle a_i + (up to ``twist`` of the spacing).
    """
    m = draw(st.integers(min_cables, max_cables))
    radius = draw(unit(1.5, 3.0))
    height = draw(unit(2.5, 3.5))
    rho = draw(unit(0.1, 0.3))
    step = 2 * math.pi / m
    exits, anchors = [], []
    for i in range(m):
        a = i * step + draw(unit(-0.3, 0.3)) * step
        b = a + draw(unit(-twist, twist)) * step
        exits.append([radius * math.cos(a), radius * math.sin(a), height + draw(unit(-0.1, 0.1))])
        anchors.append([rho * math.cos(b), rho * math.sin(b), draw(unit(-0.1, 0.1))])
    mass = draw(unit(1.0, 20.0))
    if draw(st.booleans()):
        cable = ElasticCable(draw(unit(1e10, 1e11)), draw(unit(0.5e-3, 2e-3)))
    else:
        cable = RigidCable()
    return CableRobot(exits, anchors, mass, cable, tension_bounds=(0.0, 1e6))


@st.composite
def poses_and_starts(draw, robot: CableRobot, yaw: float = math.pi):
    """A pose in the workspace (|yaw| <= ``yaw``) and a start within 5 cm and 5° (per angle)."""
    xy_max = 0.3 * float(robot.exit_points[:, :2].norm(dim=-1).min())
    top = float(robot.exit_points[:, 2].min())
    pose = [
        draw(unit(-xy_max, xy_max)),
        draw(unit(-xy_max, xy_max)),
        draw(unit(0.3, top - 1.0)),
        draw(unit(-0.3, 0.3)),
        draw(unit(-0.3, 0.3)),
        draw(unit(-yaw, yaw)),
    ]
    direction = torch.tensor([draw(unit(-1.0, 1.0)) for _ in range(3)], dtype=D)
    assume(float(direction.norm()) > 1e-3)
    dp = direction / direction.norm() * draw(unit(0.0, 0.05))
    deg5 = math.radians(5.0)
    da = torch.tensor([draw(unit(-deg5, deg5)) for _ in range(3)], dtype=D)
    pose = torch.tensor(pose, dtype=D)
    return pose, pose + torch.cat([dp, da])


def well_posed(robot, pose, tensions, wrench) -> bool:
    """The truth is an isolated, well-conditioned root: sigma_min(J) >= SIGMA_MIN there.

    Near a singular configuration (a double root, e.g. a rotationally symmetric robot) a loss of
    1e-24 (|rho| = 1e-12) leaves the pose undetermined to ~|rho| / sigma_min: no solver can
    recover it from the lengths to 1e-8 m, and the property does not apply.
    """
    lengths = robot.unstrained_lengths(pose, tensions)
    jac = FKObjective(robot).jacobian(pose, tensions, lengths, wrench)
    return float(torch.linalg.svdvals(jac)[-1]) >= SIGMA_MIN


def check(lm: LevenbergMarquardt, robot, pose, tensions, wrench, start):
    lengths = robot.unstrained_lengths(pose, tensions)
    res = lm.solve(lengths, wrench, init_pose=start)
    if bool(res.converged):
        assert float(res.loss) <= lm.stopping.unreachable_loss, float(res.loss)
        dp = float(torch.linalg.vector_norm(res.pose[:3] - pose[:3]))
        da = float(orientation_error(res.pose[3:], pose[3:]))
        if wrench is None and not (dp <= POSITION_TOL and da <= ANGLE_TOL):
            # Gravity alone: the IGSP truth may be an unstable equilibrium (near a fold, where
            # it meets a stable one). The same lengths then have the stable one nearby, and
            # the LM converging there is right, not a wrong answer: allowed only in that case.
            truth = physical_flags(robot, pose, tensions, lengths)
            found = flag_result(robot, res, lengths)
            assert not bool(truth.stable) and bool(found.stable), (dp, da, res.status_names)
            return res
        if wrench is not None and not (dp <= POSITION_TOL and da <= ANGLE_TOL):
            # A fixed external wrench: the FK can have another exact root (13 equations in 13
            # unknowns for m = 7), and an LM run may land on it from a start a few degrees
            # off. That is a right answer only if it solves the problem: its lengths by the
            # inverse map and its equilibrium, recomputed independently, match to roundoff.
            back = robot.unstrained_lengths(res.pose, res.tensions)
            eq = robot.wrench_matrix(res.pose) @ res.tensions - robot.homogenize(wrench)
            assert float((back - lengths).abs().max()) <= 1e-9, (dp, da, res.status_names)
            assert float(eq.abs().max()) <= 1e-7 * robot.weight, (dp, da, res.status_names)
            return res
        assert dp <= POSITION_TOL and da <= ANGLE_TOL, (dp, da, res.status_names)
    else:
        # not converged is allowed, but then it must not claim a stable equilibrium
        assert not bool(flag_result(robot, res, lengths, wrench).stable)
    return res


@SETTINGS
@given(data=st.data())
def test_fixed_tension_ground_truth_is_recovered_or_reported_unconverged(data):
    robot = data.draw(suspended_robots())
    pose, start = data.draw(poses_and_starts(robot))
    m = robot.num_cables
    tensions = torch.tensor([data.draw(unit(5.0, 50.0)) for _ in range(m)], dtype=D)
    wrench = robot.dehomogenize(robot.wrench_matrix(pose) @ tensions)
    assume(well_posed(robot, pose, tensions, wrench))
    check(LevenbergMarquardt(robot, max_iters=MAX_ITERS), robot, pose, tensions, wrench, start)


@GRAVITY_SETTINGS
@given(data=st.data())
def test_gravity_equilibria_are_recovered_or_reported_unconverged(data):
    robot = data.draw(suspended_robots(twist=0.05))
    guess, start = data.draw(poses_and_starts(robot, yaw=0.3))
    delta = start - guess  # <= 5 cm, <= 5 degrees per angle
    igsp = inverse_geometrico_static(robot, guess[:3], yaw=float(guess[5]))
    assume(bool(igsp.converged.all()))
    pose, tensions = igsp.poses.reshape(6), igsp.tensions.reshape(-1)
    assume(bool((tensions > 0.5).all()) and float(pose[3:5].abs().max()) < 1.0)
    assume(well_posed(robot, pose, tensions, None))
    check(LevenbergMarquardt(robot, max_iters=MAX_ITERS), robot, pose, tensions, None, pose + delta)


def test_the_properties_are_not_vacuous_most_cases_converge():
    """``converged=False`` everywhere would satisfy the properties: check it is rare.

    Seeded random robots of every cable count 3..8 (fixed-tension truth, start 5 cm and 5
    degrees per angle away): at least 90 % converge, and each converged one recovered
    the pose (``check``).
    """
    converged = total = 0
    gen = torch.Generator().manual_seed(0)
    for m in range(3, 9):
        for _ in range(4):
            ang = torch.arange(m, dtype=D) * 2 * math.pi / m
            ang = ang + 0.3 * (2 * math.pi / m) * (2 * torch.rand(m, generator=gen, dtype=D) - 1)
            exits = torch.stack([2.5 * ang.cos(), 2.5 * ang.sin(), torch.full_like(ang, 3.0)], -1)
            rho = 0.1 + 0.2 * torch.rand(1, generator=gen, dtype=D)
            anchors = torch.stack(
                [
                    rho * ang.cos(),
                    rho * ang.sin(),
                    0.1 * (2 * torch.rand(m, generator=gen, dtype=D) - 1),
                ],
                -1,
            )
            robot = CableRobot(
                exits, anchors, 5.0, ElasticCable(45e9, 1e-3), tension_bounds=(0, 1e6)
            )
            pose = torch.zeros(6, dtype=D)
            pose[:3] = torch.tensor([0.0, 0.0, 1.5], dtype=D)
            pose += 0.3 * (2 * torch.rand(6, generator=gen, dtype=D) - 1)
            tensions = 5.0 + 45.0 * torch.rand(m, generator=gen, dtype=D)
            wrench = robot.dehomogenize(robot.wrench_matrix(pose) @ tensions)
            delta = torch.cat([torch.full((3,), 0.05 / math.sqrt(3)), torch.full((3,), 0.087)])
            lm = LevenbergMarquardt(robot, max_iters=MAX_ITERS)
            res = check(lm, robot, pose, tensions, wrench, pose + delta.to(D))
            converged += int(bool(res.converged))
            total += 1
    assert converged >= 0.9 * total, (converged, total)
