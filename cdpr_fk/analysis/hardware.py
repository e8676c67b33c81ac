"""The paper's hardware measures (§7, Fig. 11): errors per axis and per cable, relative to the frame."""

from __future__ import annotations

import math

import torch

from ..model import CableRobot, wrap_angle
from ..model.sag_evaluation import sag_misfit

__all__ = ["frame_size", "hardware_errors", "hardware_summary"]


def frame_size(robot: CableRobot) -> torch.Tensor:
    """Size of the frame ``(X, Y, Z)`` [m] that position errors are taken relative to.

    ``X``, ``Y``: extent of the exit points along x and y; ``Z``: height of the highest exit point
    above the lower of the floor ``z = 0`` and the lowest exit point (the base frame's
    ``z = 0`` is the floor in every shipped config).

    Returns:
        ``(3,)`` [m].
    """
    a = robot.exit_points
    ext = a.amax(0) - a.amin(0)
    z = a[:, 2].amax() - torch.minimum(a[:, 2].amin(), torch.zeros((), dtype=a.dtype))
    return torch.stack([ext[0], ext[1], z])


def hardware_errors(
    robot: CableRobot, pose, tensions, lengths, true_pose=None, forces=None
) -> dict:
    """Per-sample errors of an FK answer, as in the paper's Fig. 11.

    Args:
        pose: ``(N, 6)`` the answer [m, rad]; tensions: ``(N, m)`` [N].
        lengths: ``(N, m)`` measured unstrained lengths [m].
        true_pose: ``(N, 6)`` ground truth (laser tracker), optional.
        forces: a sagging robot's ``(H, V)`` ``(N, m, 2)`` [N]: ``length_error_m`` is then the
            catenaries' chord miss (:func:`cdpr_fk.model.sag_evaluation.sag_misfit`).

    Returns:
        dict of tensors:

        * ``length_error_m`` ``(N, m)``: ``xi(s, t) - l_hat`` per cable (eq. 7 + 3/23) [m];
        * with ground truth, ``position_error_xyz_m`` ``(N, 3)``: ``p - p_true`` [m];
          ``position_error_rel`` ``(N, 3)``: ``|p - p_true|`` per axis divided by
          :func:`frame_size` (dimensionless; the paper reports < 3 %);
          ``orientation_error_xyz_deg`` ``(N, 3)``: ``(phi, theta, psi) - true`` wrapped to
          ``(-180, 180]`` [deg] (errors about x, y, z of the §4.2 angles).
    """
    s = robot.as_tensor(pose, "pose")
    t = robot.as_tensor(tensions, "tensions")
    lhat = robot.as_tensor(lengths, "lengths")
    if forces is not None:
        out = {"length_error_m": sag_misfit(robot, s, forces, lhat)[0]}
    else:
        out = {"length_error_m": robot.unstrained_lengths(s, t) - lhat}
    if true_pose is not None:
        st = robot.as_tensor(true_pose, "true_pose")
        dp = s[..., :3] - st[..., :3]
        da = wrap_angle(s[..., 3:] - st[..., 3:])
        out["position_error_xyz_m"] = dp
        out["position_error_rel"] = dp.abs() / frame_size(robot)
        out["orientation_error_xyz_deg"] = da * (180.0 / math.pi)
    return out


def hardware_summary(errors: dict) -> dict[str, float]:
    """Scalar hardware measures (paper §7) from :func:`hardware_errors`.

    The tracking summary (:func:`cdpr_fk.analysis.tables.summary_table`) takes its hardware
    measures from here.

    Returns:
        ``length_error_max_m_<i>`` (max over samples of ``|error|``, per cable ``i``, when the
        errors have ``length_error_m``), and with
        ground truth ``position_error_max_m_<axis>``, ``position_error_mean_m_<axis>``,
        ``position_error_rel_max_pct`` (largest per-axis error relative to the frame, %),
        ``orientation_error_max_deg_<axis>``, ``orientation_error_mean_deg_<axis>``.
    """
    out: dict[str, float] = {}
    if "length_error_m" in errors:
        le = errors["length_error_m"].abs()
        for i in range(le.shape[-1]):
            out[f"length_error_max_m_{i + 1}"] = float(le[:, i].amax())
    if "position_error_xyz_m" in errors:
        pe = errors["position_error_xyz_m"].abs()
        oe = errors["orientation_error_xyz_deg"].abs()
        for j, axis in enumerate("xyz"):
            out[f"position_error_max_m_{axis}"] = float(pe[:, j].amax())
            out[f"position_error_mean_m_{axis}"] = float(pe[:, j].mean())
        out["position_error_rel_max_pct"] = 100.0 * float(errors["position_error_rel"].amax())
        for j, axis in enumerate("xyz"):
            out[f"orientation_error_max_deg_{axis}"] = float(oe[:, j].amax())
            out[f"orientation_error_mean_deg_{axis}"] = float(oe[:, j].mean())
    return out
