"""Multi-start enumeration of the equilibria at given lengths (issue 8)."""

from __future__ import annotations

import math

import pytest
import torch
from conftest import CONF, TOL, assert_close
from hydra.utils import instantiate
from omegaconf import OmegaConf

from cdpr_fk import CableRobot, RigidCable
from cdpr_fk.analysis.equilibria import enumerate_equilibria
from cdpr_fk.analysis.validity import physical_flags
from cdpr_fk.model import FKObjective, canonical_angles, least_squares_tensions, orientation_error
from cdpr_fk.model.rotation import rotation_matrix

D = torch.float64
LEVEL = torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype=D)


@pytest.fixture(scope="module")
def robot():
    return instantiate(OmegaConf.load(CONF / "robot" / "craft4.yaml"))


@pytest.fixture(scope="module")
def level(robot):
    """craft4 hanging level at the frame centre: an exact gravity equilibrium, and its search."""
    t = least_squares_tensions(robot, LEVEL)
    lengths = robot.unstrained_lengths(LEVEL, t)
    assert float(FKObjective(robot).residuals(LEVEL, t, lengths).abs().max()) < TOL[D]["atol"]
    return lengths, enumerate_equilibria(robot, lengths, num_starts=32, seed=0)


def test_the_true_hanging_pose_is_found_first_and_is_the_only_valid_one(robot, level):
    lengths, eq = level
    assert len(eq) >= 3  # upright, upside down, crossed-cable branches ...
    first = eq.result[0]
    assert float(torch.linalg.vector_norm(first.pose[:3] - LEVEL[:3])) < TOL[D]["solve"]
    assert float(orientation_error(first.pose[3:], LEVEL[3:])) < TOL[D]["solve"]
    assert eq.valid.tolist() == [True] + [False] * (len(eq) - 1)
    # the inverted branch exists and is flagged unstable with positive tensions
    upside_down = (eq.result.pose[:, 3].abs() - math.pi).abs() < 1e-6
    assert bool(upside_down.any())
    assert not bool(eq.result.stable[upside_down].any())


def test_every_row_is_an_equilibrium_with_its_own_flags(robot, level):
    lengths, eq = level
    r = eq.result
    rho = FKObjective(robot).residuals(r.pose, r.tensions, lengths)
    assert float(rho.abs().max()) < TOL[D]["atol"]
    assert bool(r.converged.all())
    flags = physical_flags(robot, r.pose, r.tensions, lengths)
    assert r.stable.tolist() == flags.stable.tolist()
    assert r.slack.tolist() == flags.slack.tolist()
    assert r.over_tension.tolist() == flags.over_tension.tolist()
    assert_close(eq.min_eigenvalue, flags.min_eigenvalue)


def test_rows_are_distinct_poses_and_hits_count_the_converged_starts(robot, level):
    _, eq = level
    p = eq.result.pose
    for i in range(len(eq)):
        for j in range(i):
            dp = float(torch.linalg.vector_norm(p[i, :3] - p[j, :3]))
            da = float(orientation_error(p[i, 3:], p[j, 3:]))
            assert dp > 1e-6 or da > 1e-6
    assert int(eq.hits.sum()) == eq.num_converged <= eq.num_starts == 32
    assert bool((eq.hits >= 1).all())


def test_order_is_valid_then_stable_then_the_rest_lowest_first(level):
    _, eq = level
    r = eq.result
    group = torch.where(eq.valid, 0, torch.where(r.stable, 1, 2))
    assert torch.equal(group, torch.sort(group).values)
    for g in group.unique():
        h = eq.height[group == g]
        assert bool((h[1:] >= h[:-1]).all())


def test_same_seed_same_answer_and_a_given_wrench_is_used(robot, level):
    lengths, _ = level
    a = enumerate_equilibria(robot, lengths, num_starts=6, seed=3)
    b = enumerate_equilibria(robot, lengths, num_starts=6, seed=3)
    assert torch.equal(a.hits, b.hits)  # the same starts reach the same equilibria
    assert_close(a.result.pose, b.result.pose)
    # fixed-tension ground truth (§6): the wrench those tensions balance at a tilted pose
    pose = torch.tensor([0.3, -0.2, 1.1, 0.05, -0.08, 0.1], dtype=D)
    t = torch.tensor([30.0, 25.0, 35.0, 28.0], dtype=D)
    wrench = robot.dehomogenize(robot.wrench_matrix(pose) @ t)
    eq = enumerate_equilibria(robot, robot.unstrained_lengths(pose, t), wrench, num_starts=12)
    d = torch.linalg.vector_norm(eq.result.pose[:, :3] - pose[:3], dim=-1)
    hit = (d < TOL[D]["solve"]).nonzero().flatten()
    assert len(hit) == 1
    torch.testing.assert_close(eq.result.tensions[hit[0]], t, atol=1e-8, rtol=0)


def test_lengths_no_pose_can_reach_give_nothing_rigid_and_over_tension_elastic(robot):
    short = torch.full((4,), 0.5, dtype=D)  # the exit points are 2.6 m from any anchor
    rigid = CableRobot(robot.exit_points, robot.anchor_points, robot.mass, RigidCable())
    eq = enumerate_equilibria(rigid, short, num_starts=4)
    assert len(eq) == 0 and eq.num_converged == 0 and eq.result.pose.shape == (0, 6)
    # Hooke's law has an answer at any strain: 400 % stretched cables, flagged
    eq = enumerate_equilibria(robot, short, num_starts=4)
    assert len(eq) >= 1 and bool(eq.result.over_tension.all()) and not bool(eq.valid.any())


def test_bad_arguments_name_the_culprit(robot, level):
    lengths, _ = level
    with pytest.raises(ValueError, match=r"lengths must have shape \(4,\)"):
        enumerate_equilibria(robot, lengths.expand(2, 4))
    bad = lengths.clone()
    bad[1] = float("nan")
    with pytest.raises(ValueError, match="lengths must be finite and > 0"):
        enumerate_equilibria(robot, bad)
    with pytest.raises(ValueError, match="num_starts"):
        enumerate_equilibria(robot, lengths, num_starts=0)
    with pytest.raises(ValueError, match="wrench must be 6 finite numbers"):
        enumerate_equilibria(robot, lengths, torch.zeros(5, dtype=D))


def test_canonical_angles_are_the_same_rotation_in_range():
    gen = torch.Generator().manual_seed(5)
    angles = 10 * (2 * torch.rand(200, 3, generator=gen, dtype=D) - 1)
    c = canonical_angles(angles)
    torch.testing.assert_close(rotation_matrix(c), rotation_matrix(angles), atol=1e-13, rtol=0)
    assert bool((c[:, 1].abs() <= math.pi / 2 + 1e-15).all())
    assert bool((c[:, [0, 2]].abs() <= math.pi + 1e-15).all())
    # a swapped convention would not be the identity on in-range angles
    inside = torch.tensor([0.3, -0.4, 1.2], dtype=D)
    torch.testing.assert_close(canonical_angles(inside), inside, atol=1e-15, rtol=0)
