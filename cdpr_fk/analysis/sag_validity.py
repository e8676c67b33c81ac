"""Physical flags of equilibria of a robot with sagging cables (the elastic catenary).

Slack: a cable with no horizontal force (vertical or loose, :func:`cdpr_fk.model.sag.vertical`)
or a tension below ``t_min`` at either end; over-tension: a tension above ``t_max`` at either end
(the exit's is the larger when ``2 V + w L0 > 0``); stable: the symmetric part of the scaled
stiffness with the catenaries' own stiffness
(:func:`~cdpr_fk.model.sag_stiffness.sag_stiffness_matrix`) positive definite, its smallest
eigenvalue above ``rtol`` times its largest (at least ``m_E g / r``).
"""

from __future__ import annotations

import torch

from ..model import CableRobot, tension_bound_violations
from ..model import sag as catenary
from ..model.sag_evaluation import hanging_length
from ..model.sag_stiffness import sag_stiffness_matrix

__all__ = ["sag_physical_flags"]


def sag_physical_flags(
    robot: CableRobot, pose, forces, lengths, wrench=None, rtol: float = 1e-9
) -> dict:
    """Slack, over-tension and stability (module docstring) of sagging equilibria.

    Args:
        robot: a robot with a :class:`~cdpr_fk.model.SaggingCable`.
        pose: ``(..., 6)`` [m, rad]; forces: ``(..., m, 2)`` ``(H, V)`` [N] (an
            :class:`~cdpr_fk.FKResult`'s ``cable_forces``) or ``(..., 2m)``; lengths ``(..., m)``
            unstrained [m]; wrench: physical ``(..., 6)`` [N, N·m] or ``None`` (gravity).
        rtol: relative eigenvalue tolerance.

    Returns:
        the fields of a :class:`~cdpr_fk.analysis.validity.PhysicalFlags` by name (``taut``:
        cables with ``H`` above the floor).
    """
    m = robot.num_cables
    f = robot.as_tensor(forces, "forces")
    if f.shape[-2:] == (m, 2):
        f = torch.cat([f[..., 0], f[..., 1]], -1)
    lhat = robot.check_per_cable(lengths, "lengths")
    h, v = f[..., :m], f[..., m:]
    w = robot.cable.weight_per_length(robot.gravity)
    lc, _ = hanging_length(robot, h, v, lhat)
    low, top = catenary.end_tensions(h, v, lc, w)
    loose = catenary.vertical(h, v, lc, w)
    slack_low, over_low = tension_bound_violations(robot, low)
    slack_top, over_top = tension_bound_violations(robot, top)
    k = sag_stiffness_matrix(robot, pose, f, lhat, wrench)
    finite = torch.isfinite(k).all(-1).all(-1)
    eye = torch.eye(6, dtype=k.dtype, device=k.device)
    sym = torch.where(finite[..., None, None], (k + k.transpose(-1, -2)) / 2, eye)
    eig = torch.linalg.eigvalsh(sym)
    scale = eig.abs().amax(-1).clamp_min(robot.weight / robot.characteristic_length)
    tol = rtol * scale
    min_eig = torch.where(finite, eig[..., 0], torch.full_like(eig[..., 0], float("nan")))
    return dict(
        slack=slack_low | slack_top | loose.any(-1),
        over_tension=over_low | over_top,
        stable=finite & ~loose.any(-1) & (min_eig > tol),
        min_eigenvalue=min_eig,
        tolerance=tol,
        taut=~loose,
    )
