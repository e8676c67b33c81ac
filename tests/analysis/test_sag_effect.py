"""What sag changes: the straight-cable model against the sag model at the same lengths."""

from __future__ import annotations

import pytest
import torch

from cdpr_fk.analysis.sag_effect import sag_effect
from cdpr_fk.model import CableRobot, SaggingCable
from cdpr_fk.model.sag_igsp import sag_inverse_kinematics, straight_twin

F64 = torch.float64
FIELD = [[30, 20, 20], [-30, 20, 20], [-30, -20, 20], [30, -20, 20.0]]
CAMERA = [[0.3, 0.3, 0.1], [-0.3, 0.3, 0.1], [-0.3, -0.3, 0.1], [0.3, -0.3, 0.1]]
POSES = torch.tensor([[0.0, 0.0, 8.0, 0, 0, 0], [4.0, -2.0, 10.0, 0, 0, 0.1]], dtype=F64)


def _effect(density):
    cable = SaggingCable(axial_stiffness=2e5, linear_density=density)
    robot = CableRobot(FIELD, CAMERA, 25.0, cable, tension_bounds=(1, 5000), dtype=F64)
    ik = sag_inverse_kinematics(robot, POSES)
    assert ik.converged.all()
    return robot, ik, sag_effect(robot, ik.lengths, ik.poses)


def test_no_weight_no_difference():
    _, _, effect = _effect(0.0)
    assert effect.converged.all()
    assert float(effect.position_error.max()) <= 1e-9
    assert float(effect.orientation_error.max()) <= 1e-9
    assert float(effect.exit_tension_error.abs().max()) <= 1e-6
    assert float(effect.max_sag.max()) == 0.0 and float(effect.chord_shortening.abs().max()) < 1e-9


def test_the_difference_grows_with_the_density():
    rows = [_effect(d)[2].summary() for d in (0.02, 0.05, 0.1)]
    for key in ("position_mean_mm", "exit_tension_max_n", "max_sag_m", "weight_ratio_max"):
        values = [r[key] for r in rows]
        assert values[0] > 0 and values[0] < values[1] < values[2], (key, values)
    assert all(r["converged"] == 1.0 for r in rows)
    # the straight model is off by more than a millimetre at 0.1 kg/m over ~ 35 m
    assert rows[2]["position_max_mm"] > 1.0


def test_chord_shortening_is_the_catenary_estimate():
    robot, ik, effect = _effect(0.02)
    # L0 q^2 cos^2(theta) / 24 for a shallow catenary (q = w L0 / T small)
    straight = straight_twin(robot)
    u = -straight.cable_vectors(ik.poses)
    cos = torch.linalg.vector_norm(u[..., :2], dim=-1) / torch.linalg.vector_norm(u, dim=-1)
    estimate = ik.lengths * (effect.weight_ratio * cos) ** 2 / 24.0
    torch.testing.assert_close(effect.chord_shortening, estimate, rtol=0.05, atol=0.0)
    assert float(effect.weight_ratio.max()) < 0.1


def test_bad_inputs_are_refused():
    robot, ik, _ = _effect(0.02)
    with pytest.raises(ValueError, match="sag_effect needs a robot with a SaggingCable"):
        sag_effect(straight_twin(robot), ik.lengths, ik.poses)
    with pytest.raises(ValueError, match=r"lengths must have shape \(N, 4\), got \(4,\)"):
        sag_effect(robot, ik.lengths[0], ik.poses[0])
