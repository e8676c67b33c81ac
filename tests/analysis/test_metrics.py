"""Accuracy measures against ground truth (paper §6.2)."""

from __future__ import annotations

import math

import torch
from conftest import TOL

from cdpr_fk.analysis import waypoint_metrics
from cdpr_fk.model import orientation_error

D = torch.float64


def test_orientation_error_is_the_relative_rotation_angle_down_to_roundoff(craft4):
    base = torch.tensor([0.1, 0.2, 1.0, 0.1, -0.2, 0.3], dtype=D)
    for angle in (1e-12, 1e-9, 1e-3, 0.5, 3.0):
        # rotate about the platform z axis: R' = R Rz(angle), relative angle exactly `angle`
        r = craft4.rotation(base)
        c, s = math.cos(angle), math.sin(angle)
        rz = torch.tensor([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=D)
        target = r @ rz
        # Euler angles of the target (Rz Ry Rx): theta = -asin(R20), phi = atan2(R21, R22), psi = atan2(R10, R00)
        theta = -torch.asin(target[2, 0])
        phi = torch.atan2(target[2, 1], target[2, 2])
        psi = torch.atan2(target[1, 0], target[0, 0])
        pose = torch.cat([base[:3], torch.stack([phi, theta, psi])])
        got = orientation_error(pose[3:], base[3:])
        # the precision is the property under test (down to 1e-12 rad): not a TOL entry
        assert abs(float(got) - angle) <= 1e-15 + 1e-9 * angle


def test_waypoint_metrics_by_hand(craft4):
    pose = torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype=D)
    t = torch.full((4,), 20.0, dtype=D)
    lengths = craft4.unstrained_lengths(pose, t) + torch.tensor([0.0, 0.002, -0.003, 0.0], dtype=D)
    wrench = craft4.dehomogenize(
        (craft4.wrench_matrix(pose) @ t) + torch.tensor([0, 0, 0.5, 0, 0, 0], dtype=D)
    )
    true_pose = pose + torch.tensor([0.003, -0.004, 0, 0, 0, 0], dtype=D)
    out = waypoint_metrics(
        craft4, pose, t, lengths, wrench, true_pose, t + torch.tensor([0, 0, 0.25, -0.1], dtype=D)
    )
    exact = 1e-15  # one rounding of the inputs: tighter than the TOL table's roundoff
    assert abs(float(out["length_error_max_m"]) - 0.003) < exact
    assert abs(float(out["wrench_residual"]) - 0.5) < TOL[D]["atol"]
    assert abs(float(out["position_error_m"]) - 0.005) < exact
    assert float(out["orientation_error_deg"]) == 0.0
    assert abs(float(out["tension_error_max_n"]) - 0.25) < exact
    # without ground truth only what can be computed
    assert set(waypoint_metrics(craft4, pose, t, lengths)) == {
        "length_error_max_m",
        "wrench_residual",
    }
