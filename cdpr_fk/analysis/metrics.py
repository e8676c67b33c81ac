"""Accuracy measures of an FK answer against ground truth (paper §6.2), computed with the model."""

from __future__ import annotations

import math

import torch

from ..model import CableRobot

__all__ = ["waypoint_metrics", "orientation_error"]


def orientation_error(robot: CableRobot, pose, true_pose) -> torch.Tensor:
    """Angle of the relative rotation ``R_true^T R`` [rad], shape ``(...)``.

    Computed as ``atan2(|axial(rel)|, (tr(rel) - 1) / 2)``, exact down to roundoff (``arccos`` of
    the trace alone bottoms out near 1e-8 rad).
    """
    r = robot.rotation(pose)
    rt = robot.rotation(true_pose)
    rel = rt.transpose(-1, -2) @ r
    skew = rel - rel.transpose(-1, -2)
    sin = 0.5 * torch.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]], -1).norm(dim=-1)
    cos = 0.5 * (rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0)
    return torch.atan2(sin, cos)


def waypoint_metrics(
    robot: CableRobot, pose, tensions, lengths, wrench=None, true_pose=None, true_tensions=None
) -> dict[str, torch.Tensor]:
    """Per-waypoint accuracy measures.

    Args:
        pose, tensions: the answer, ``(..., 6)`` and ``(..., m)``.
        lengths: measured unstrained lengths ``(..., m)`` [m]; wrench: physical ``(..., 6)`` or
            ``None`` (gravity).
        true_pose, true_tensions: ground truth, optional.

    Returns:
        dict of ``(...)`` tensors: ``length_error_max_m`` (max_i |xi_i(s, t) - l_hat_i|),
        ``wrench_residual`` (|W(s) t - w_e| in homogenized newtons, eq. 4), and with ground truth
        ``position_error_m`` (|p - p_true|), ``orientation_error_deg`` (angle of
        ``R_true^T R``), ``tension_error_max_n`` (max_i |t_i - t_true_i|).
    """
    s = robot.as_tensor(pose, "pose")
    t = robot.as_tensor(tensions, "tensions")
    lhat = robot.as_tensor(lengths, "lengths")
    w = robot.gravity_wrench(s) if wrench is None else robot.as_tensor(wrench, "wrench")
    out = {
        "length_error_max_m": (robot.unstrained_lengths(s, t) - lhat).abs().amax(-1),
        "wrench_residual": torch.linalg.vector_norm(
            (robot.wrench_matrix(s) @ t[..., None])[..., 0] - robot.homogenize(w), dim=-1
        ),
    }
    if true_pose is not None:
        st = robot.as_tensor(true_pose, "true_pose")
        out["position_error_m"] = torch.linalg.vector_norm(s[..., :3] - st[..., :3], dim=-1)
        out["orientation_error_deg"] = orientation_error(robot, s, st) * (180.0 / math.pi)
    if true_tensions is not None:
        tt = robot.as_tensor(true_tensions, "true_tensions")
        out["tension_error_max_n"] = (t - tt).abs().amax(-1)
    return out
