"""enumerate_equilibria on a robot with sagging cables: the known equilibrium found and flagged."""

from __future__ import annotations

import torch

from cdpr_fk.analysis import enumerate_equilibria
from cdpr_fk.model import CableRobot, SaggingCable
from cdpr_fk.model.sag_igsp import sag_inverse_kinematics

FIELD = [[30, 20, 20], [-30, 20, 20], [-30, -20, 20], [30, -20, 20.0]]
CAMERA = [[0.3, 0.3, 0.1], [-0.3, 0.3, 0.1], [-0.3, -0.3, 0.1], [0.3, -0.3, 0.1]]


def test_the_known_sagging_equilibrium_is_found_valid_and_first():
    cable = SaggingCable(axial_stiffness=2e5, linear_density=0.1)
    robot = CableRobot(FIELD, CAMERA, 25.0, cable, tension_bounds=(1, 5000))
    ik = sag_inverse_kinematics(robot, torch.tensor([[4.0, -2.0, 10.0, 0.0, 0.0, 0.1]]))
    assert ik.converged.all()
    eq = enumerate_equilibria(robot, ik.lengths[0], num_starts=16, seed=0)
    assert len(eq) >= 2 and eq.num_converged >= len(eq)
    best = eq.result[:1]
    assert bool(eq.valid[0]) and eq.min_eigenvalue[0] > 0
    assert float((best.pose - ik.poses).abs().max()) <= 1e-8
    m = robot.num_cables
    torch.testing.assert_close(best.cable_forces[..., 0], ik.forces[:, :m], rtol=1e-8, atol=1e-6)
    torch.testing.assert_close(best.exit_tensions, ik.exit_tensions, rtol=1e-8, atol=1e-6)
    # the others (upside down, other branches) are not valid equilibria
    assert not bool(eq.valid[1:].any())
