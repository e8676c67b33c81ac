"""Cable compliance as a calibration parameter: ``1 / (E0 A0)`` per cable or one for all.

The cable law (paper eq. 3 / 23, :class:`~cdpr_fk.model.cables.ElasticCable`) maps the
elongated length ``l_e`` and tension ``t`` to the unstrained (encoder) length
``xi = (l_e - k t H) / (1 + k t)`` with the compliance ``k = 1 / (E0 A0)`` [1/N] and the
drum-to-exit length ``H`` [m]. The calibration estimates ``k`` rather than the stiffness
``E0 A0``: it is zero for an inextensible cable (:class:`~cdpr_fk.model.cables.RigidCable`,
where a calibration of a rigid robot starts), the residuals are smooth in it through zero, and
its deviation is finite where the stiffness's would not be. The estimate is added to the
robot's compliance (0 for a rigid cable); only the lengths block depends on it:

.. math:: \\frac{\\partial \\rho_{l,i}}{\\partial k_i} = -\\frac{1}{r}
          \\frac{\\partial \\xi_i}{\\partial k_i} = \\frac{t_i (H_i + l_{e,i})}{r (1 + k_i t_i)^2}

(``common_cable_compliance``: one column, the sum over the cables). During the solve the
compliance may take any value with ``1 + k t > 0``; the calibrated robot's cable is an
:class:`~cdpr_fk.model.cables.ElasticCable` with ``E0 A0 = 1 / k``: the same diameter and a
new Young's modulus for a cable given by them, ``axial_stiffness`` for a rigid one. A total
compliance ``<= 0`` (stiffer than inextensible) is refused.
"""

from __future__ import annotations

import math

import torch

from ..model.cables import ElasticCable
from ..model.kinematics import pose_geometry

__all__ = ["COMPLIANCE", "calibrated_cable", "compliance_columns", "robot_compliance"]

COMPLIANCE = ("cable_compliance", "common_cable_compliance")
"""The compliance groups: ``(m,)`` one per cable, ``(1,)`` one for all [1/N]."""


class _TrialCable(ElasticCable):
    """A cable law with any compliance ``k`` (m,) [1/N] and drum length ``H`` (m,) [m]: the
    calibration's iterates (``1 + k t > 0`` assumed); never written."""

    def __init__(self, compliance: torch.Tensor, drum: torch.Tensor):
        self.youngs_modulus = self.diameter = None
        self.axial_stiffness = None
        self.drum_length = drum
        self._compliance, self._drum = compliance, drum

    def bind(self, num_cables: int, dtype: torch.dtype, device: torch.device) -> _TrialCable:
        return _TrialCable(
            self._compliance.to(dtype=dtype, device=device),
            self._drum.to(dtype=dtype, device=device),
        )

    def stiffness(self) -> torch.Tensor:
        return 1.0 / self._compliance

    def __repr__(self) -> str:
        return f"calibration trial cable (compliance {self._compliance.tolist()} 1/N)"


def robot_compliance(robot) -> tuple[torch.Tensor, torch.Tensor]:
    """The robot's compliance ``k`` (m,) [1/N] (0 for a rigid cable) and drum length ``H`` (m,)
    [m]."""
    zeros = torch.zeros(robot.num_cables, dtype=robot.dtype, device=robot.device)
    if not isinstance(robot.cable, ElasticCable):
        return zeros, zeros
    k, h = robot.cable._bound()
    return k, h


def trial_cable(robot, theta: torch.Tensor, group: str) -> _TrialCable:
    """The robot's cable with its compliance plus ``theta`` ((m,) or (1,) [1/N])."""
    k, h = robot_compliance(robot)
    return _TrialCable((k + theta).detach().cpu(), h.detach().cpu())


def calibrated_cable(robot, theta: torch.Tensor, group: str) -> ElasticCable:
    """The calibrated robot's :class:`~cdpr_fk.model.cables.ElasticCable` (module docstring).

    Raises:
        ValueError: a total compliance ``<= 0``, naming the cables and values.
    """
    k, h = robot_compliance(robot)
    total = (k + theta.detach()).expand(robot.num_cables).cpu()
    bad = (total <= 0).nonzero().flatten().tolist()
    if bad:
        values = ", ".join(f"{float(total[i]):.3g}" for i in bad)
        raise ValueError(
            f"calibrate: {group} comes out <= 0 for cable(s) {[i + 1 for i in bad]} ({values}"
            " 1/N: stiffer than an inextensible cable): the data show no elasticity there;"
            f" leave {group} out"
            + (" or use common_cable_compliance" if group == "cable_compliance" else "")
        )
    spec = robot.cable_spec
    drum = h.cpu() if isinstance(spec, ElasticCable) else 0.0
    if isinstance(spec, ElasticCable) and spec.diameter is not None:
        area = math.pi * spec.diameter**2 / 4.0
        return ElasticCable(1.0 / (total * area), spec.diameter, drum)
    return ElasticCable(axial_stiffness=1.0 / total, drum_length=drum)


def compliance_columns(objective, y: torch.Tensor, group: str) -> torch.Tensor:
    """``d rho / d k`` (K, n, m) or (K, n, 1) of the objective's residuals at ``y = (s, t)``
    (K, 6 + m), its robot's cable at the current compliance (module docstring)."""
    robot = objective.robot
    s, t = y[:, :6], y[:, 6:]
    k, h = robot_compliance(robot)
    length = pose_geometry(robot, s, derivatives=False)[2].length
    rows = objective.block_slices["lengths"]
    m = robot.num_cables
    column = t * (h + length) / (robot.characteristic_length * (1.0 + k * t) ** 2)  # (K, m)
    out = torch.zeros(y.shape[0], objective.num_residuals, m, dtype=y.dtype, device=y.device)
    cables = torch.arange(m, device=y.device)
    out[:, rows.start + cables, cables] = column
    return out if group == "cable_compliance" else out.sum(-1, keepdim=True)
