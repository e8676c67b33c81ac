"""Ground truth of a path for a robot with sagging cables (the elastic catenary).

The gravity equilibrium at each pose by :func:`~cdpr_fk.model.sag_igsp.sag_inverse_kinematics`
(the solver input: the unstrained lengths of the catenaries that hold the platform there); for
``m < 6`` the roll and pitch are solved (the IGSP), for ``m >= 6`` the pose is kept and the
tension distribution chosen as that function documents.
"""

from __future__ import annotations

import logging

import torch

from ..model import CableRobot
from ..model.sag_igsp import sag_inverse_kinematics
from ..model.statics import tension_bound_violations
from .dataset import PathData

__all__ = ["sag_ground_truth"]

log = logging.getLogger(__name__)


def sag_ground_truth(robot: CableRobot, poses, mode: str = "gravity", tensions=None) -> PathData:
    """Solver input and ground truth of a sagging robot at ``poses`` (module docstring).

    Args:
        robot: a robot with a :class:`~cdpr_fk.model.SaggingCable`.
        poses: ``(N, 6)`` [m, rad].
        mode: ``"gravity"`` (the only mode: one tension per cable does not fix a catenary).
        tensions: reference tensions for ``m > 6`` (``(m,)`` [N]) or ``None``.

    Returns:
        :class:`~cdpr_fk.data.PathData` (``source="gravity_sag"``; ``tensions`` at the platform
        end; ``in_bounds`` both ends within the robot's tension bounds, others logged).

    Raises:
        ValueError: ``mode="fixed_tension"``, or a waypoint without an equilibrium (named).
    """
    if mode != "gravity":
        raise ValueError(
            f"path.mode={mode!r}: a robot with a SaggingCable has only the gravity ground truth"
            " (one fixed tension per cable does not fix a catenary's force); use path.mode=gravity"
        )
    s = robot.check_pose(poses, "poses")
    ik = sag_inverse_kinematics(robot, s, tensions)
    if not bool(ik.converged.all()):
        bad = (~ik.converged).nonzero().flatten().tolist()
        raise ValueError(
            f"sag ground truth: no static equilibrium with positive H found at waypoints {bad}"
            f" (positions {s[bad, :3].tolist()}, chord miss {ik.residual[bad].tolist()} m)"
        )
    ok = torch.ones(len(ik.poses), dtype=torch.bool, device=s.device)
    for t in (ik.tensions, ik.exit_tensions):
        slack, over = tension_bound_violations(robot, t)
        ok &= ~slack & ~over
    if not bool(ok.all()):
        log.warning(
            "sag ground truth: tensions leave the bounds %s N at waypoints %s (kept, flagged)",
            list(robot.tension_bounds),
            (~ok).nonzero().flatten().tolist(),
        )
    return PathData(
        poses=ik.poses,
        tensions=ik.tensions,
        lengths=ik.lengths,
        wrenches=robot.gravity_wrench(ik.poses),
        in_bounds=ok,
        source="gravity_sag",
    )
