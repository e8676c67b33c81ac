"""Accuracy measures of an FK answer against ground truth (paper §6.2), computed with the model."""

from __future__ import annotations

import math

import torch

from ..core.callbacks import WaypointRecord
from ..model import CableRobot, orientation_error
from ..model.sag_evaluation import is_sagging, sag_misfit

__all__ = ["LoggedMetrics", "waypoint_metrics"]


def waypoint_metrics(
    robot: CableRobot,
    pose,
    tensions,
    lengths,
    wrench=None,
    true_pose=None,
    true_tensions=None,
    forces=None,
) -> dict[str, torch.Tensor]:
    """Per-waypoint accuracy measures.

    Args:
        pose, tensions: the answer, ``(..., 6)`` and ``(..., m)``.
        lengths: measured unstrained lengths ``(..., m)`` [m]; wrench: physical ``(..., 6)`` or
            ``None`` (gravity).
        true_pose, true_tensions: ground truth, optional.
        forces: a sagging robot's ``(H, V)`` ``(..., m, 2)`` [N] (``FKResult.cable_forces``):
            the fit is the catenary's (:func:`cdpr_fk.model.sag_evaluation.sag_misfit`; NaN
            without them).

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
    if is_sagging(robot):  # the catenary's fit (NaN without the answer's forces)
        miss, wres = (
            sag_misfit(robot, s, forces, lhat, w)
            if forces is not None
            else (torch.full_like(t, math.nan), torch.full_like(t[..., 0], math.nan))
        )
        out = {"length_error_max_m": miss.abs().amax(-1), "wrench_residual": wres}
    else:
        out = {
            "length_error_max_m": (robot.unstrained_lengths(s, t) - lhat).abs().amax(-1),
            "wrench_residual": torch.linalg.vector_norm(
                (robot.wrench_matrix(s) @ t[..., None])[..., 0] - robot.homogenize(w), dim=-1
            ),
        }
    if true_pose is not None:
        st = robot.as_tensor(true_pose, "true_pose")
        out["position_error_m"] = torch.linalg.vector_norm(s[..., :3] - st[..., :3], dim=-1)
        out["orientation_error_deg"] = orientation_error(s[..., 3:], st[..., 3:]) * (180 / math.pi)
    if true_tensions is not None:
        tt = robot.as_tensor(true_tensions, "true_tensions")
        out["tension_error_max_n"] = (t - tt).abs().amax(-1)
    return out


# waypoint_metrics key -> (logged tag, factor to the logged unit)
_LOGGED = {
    "position_error_m": ("position_error_mm", 1e3),
    "orientation_error_deg": ("orientation_error_deg", 1.0),
    "length_error_max_m": ("length_error_max_mm", 1e3),
    "tension_error_max_n": ("tension_error_max_n", 1.0),
    "wrench_residual": ("wrench_residual", 1.0),
}


class LoggedMetrics:
    """The accuracy measures of a waypoint record, in logged units (mm, deg, N).

    A ``metrics`` callable for :class:`cdpr_fk.loops.TensorBoardLogger`: ``metrics(record)``
    is :func:`waypoint_metrics` of the record's answer at the path's inputs, keyed
    ``length_error_max_mm``, ``wrench_residual`` and, with ground truth, ``position_error_mm``,
    ``orientation_error_deg``, ``tension_error_max_n``.

    Args:
        robot: the model.
        lengths: ``(N, m)`` solver input [m]; wrenches: ``(N, 6)`` [N, N·m] or ``None``.
        true_poses: ``(N, 6)``, true_tensions: ``(N, m)``: ground truth, optional.
    """

    def __init__(
        self, robot: CableRobot, lengths, wrenches=None, true_poses=None, true_tensions=None
    ):
        def as_t(v, name):
            return None if v is None else robot.as_tensor(v, name)

        self.robot = robot
        self.lengths = as_t(lengths, "lengths")
        self.wrenches = as_t(wrenches, "wrenches")
        self.true_poses = as_t(true_poses, "true_poses")
        self.true_tensions = as_t(true_tensions, "true_tensions")

    def __call__(self, record: WaypointRecord) -> dict[str, float]:
        k = record.index
        if not 0 <= k < len(self.lengths):
            return {}

        def pick(v):
            return None if v is None else v[k]

        met = waypoint_metrics(
            self.robot,
            record.pose,
            record.tensions,
            self.lengths[k],
            pick(self.wrenches),
            pick(self.true_poses),
            pick(self.true_tensions),
        )
        return {_LOGGED[key][0]: float(v) * _LOGGED[key][1] for key, v in met.items()}
