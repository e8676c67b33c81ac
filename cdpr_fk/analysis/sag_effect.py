"""What sag changes: the straight-cable model's answer beside the sag model's, same lengths.

A robot with :class:`~cdpr_fk.model.SaggingCable` cables is solved twice at the same unstrained
lengths: with its catenaries (the sag model, :mod:`cdpr_fk.model.sag_evaluation`) and with its
straight twin, the same robot with massless elastic cables of the same ``E A``
(:func:`~cdpr_fk.model.sag_igsp.straight_twin`, the ``w -> 0`` limit). The straight answer's
pose and tension errors against the sag answer are what ignoring sag costs.

When sag can be ignored: with ``q = w L0 / T`` (the hanging cable's weight over its tension at
the platform), a catenary's sag below its chord is ``~ q L0 cos(theta) / 8`` and its chord is
shorter than the straight cable by ``~ L0 q^2 cos(theta)^2 / 24`` (``theta`` the chord's
elevation); the tangent at the platform turns from the chord by ``~ q cos(theta) / 2`` rad.
:attr:`SagEffect.chord_shortening` is that shortening, measured (the catenary's stretched arc
length minus its chord, :func:`~cdpr_fk.model.sag.stretched_length`). A second effect, the larger
one on short stiff cables: the tension grows by ``w`` per metre of height along a catenary, and its
own weight stretches it by up to ``w L0^2 / (2 E A)`` (:attr:`SagEffect.weight_stretch`), which
a straight model with one tension per cable misses. The platform's error is of the order of the
larger of the two, times what the geometry makes of a length error (docs/sagging_cables.md gives
the measured table).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import torch

from ..model import CableRobot, orientation_error
from ..model import sag as catenary
from ..model.sag_evaluation import hanging_length, is_sagging, sag_geometry
from ..model.sag_igsp import straight_twin
from ..solvers import LevenbergMarquardt

__all__ = ["SagEffect", "sag_effect"]

log = logging.getLogger(__name__)


@dataclass
class SagEffect:
    """The straight-cable model's answer against the sag model's at ``N`` sets of lengths.

    Attributes:
        position_error: ``(N,)`` ``|p_straight - p_sag|`` [m].
        orientation_error: ``(N,)`` angle of the relative rotation [rad].
        tension_error: ``(N, m)`` straight tension minus the sag tension at the platform end [N].
        exit_tension_error: ``(N, m)`` straight tension minus the sag tension at the exit (what
            a load cell at the exit reads) [N].
        max_sag: ``(N, m)`` the catenary's largest distance below its chord [m].
        weight_ratio: ``(N, m)`` ``q = w L0 / T_low``: the hanging cable's weight over its
            tension at the platform (module docstring).
        chord_shortening: ``(N, m)`` the catenary's stretched (arc) length minus its chord [m]
            (``~ L0 q^2 cos^2 / 24``).
        weight_stretch: ``(N, m)`` ``w L0^2 / (2 E A)`` [m]: how much the cable's own weight
            stretches it (a vertical cable's; the straight model's uniform tension misses it).
        converged: ``(N,)`` both models converged.
    """

    position_error: torch.Tensor
    orientation_error: torch.Tensor
    tension_error: torch.Tensor
    exit_tension_error: torch.Tensor
    max_sag: torch.Tensor
    weight_ratio: torch.Tensor
    chord_shortening: torch.Tensor
    weight_stretch: torch.Tensor
    converged: torch.Tensor

    def summary(self) -> dict[str, float]:
        """Mean / max over the converged rows: position [mm], orientation [deg], tension at the
        exit and at the platform [N] (largest over the cables), the largest sag [m], ``q``, chord
        shortening and weight stretch [mm]; ``converged`` the fraction of rows where both models converged."""
        ok = self.converged
        if not bool(ok.any()):
            return {"converged": 0.0}
        pos, ang = 1e3 * self.position_error[ok], torch.rad2deg(self.orientation_error[ok])
        top = self.exit_tension_error[ok].abs().amax(-1)
        low = self.tension_error[ok].abs().amax(-1)
        out = {"position_mean_mm": pos.mean(), "position_max_mm": pos.max()}
        out |= {"orientation_mean_deg": ang.mean(), "orientation_max_deg": ang.max()}
        out |= {"exit_tension_mean_n": top.mean(), "exit_tension_max_n": top.max()}
        out |= {"tension_max_n": low.max(), "max_sag_m": self.max_sag[ok].max()}
        out |= {"weight_ratio_max": self.weight_ratio[ok].max()}
        out |= {"chord_shortening_max_mm": 1e3 * self.chord_shortening[ok].max()}
        out |= {"weight_stretch_max_mm": 1e3 * self.weight_stretch[ok].max()}
        out = {k: float(v) for k, v in out.items()}
        return out | {"converged": float(ok.double().mean())}


def sag_effect(robot: CableRobot, lengths, init_pose, wrench=None, **lm_options) -> SagEffect:
    """Solve ``robot`` (sagging) and its straight twin at the same ``lengths`` and compare.

    Both are solved by :class:`~cdpr_fk.LevenbergMarquardt` (eager, batched), each row started
    at ``init_pose`` (e.g. the ground truth's poses: the sag answer is then the catenaries'
    equilibrium nearest it, the straight one the straight model's nearest it).

    Args:
        robot: a :class:`~cdpr_fk.model.CableRobot` with a :class:`~cdpr_fk.model.SaggingCable`.
        lengths: unstrained lengths ``(N, m)`` [m].
        init_pose: starts ``(N, 6)`` or ``(6,)`` [m, rad].
        wrench: physical external wrench ``(N, 6)`` [N, N·m] or ``None`` (gravity).
        lm_options: further :class:`~cdpr_fk.LevenbergMarquardt` arguments (both solvers).

    Returns:
        :class:`SagEffect` (rows where a model did not converge are flagged, not dropped).

    Raises:
        ValueError: a robot without sagging cables, lengths not ``(N, m)``.
    """
    if not is_sagging(robot):
        raise ValueError(
            f"sag_effect needs a robot with a SaggingCable cable law; {robot.name!r} has"
            f" {type(robot.cable_spec).__name__}"
        )
    m = robot.num_cables
    lhat = robot.as_tensor(lengths, "lengths")
    if lhat.ndim != 2 or lhat.shape[-1] != m:
        raise ValueError(f"lengths must have shape (N, {m}), got {tuple(lhat.shape)}")
    start = robot.check_pose(init_pose, "init_pose").expand(lhat.shape[0], 6)
    options = {"compile": False, **lm_options}
    sagged = LevenbergMarquardt(robot, **options).solve(lhat, wrench, init_pose=start)
    straight_robot = straight_twin(robot)
    straight = LevenbergMarquardt(straight_robot, **options).solve(lhat, wrench, init_pose=start)
    h, v = sagged.cable_forces[..., 0], sagged.cable_forces[..., 1]
    cable = robot.cable
    w, c = cable.weight_per_length(robot.gravity), cable.compliance()
    lc, _ = hanging_length(robot, h, v, lhat)
    low, top = catenary.end_tensions(h, v, lc, w)
    _, rho, height, *_ = sag_geometry(robot, sagged.pose, derivatives=False)
    shortening = catenary.stretched_length(h, v, lc, w, c) - torch.hypot(rho, height)
    out = SagEffect(
        position_error=torch.linalg.vector_norm(straight.pose[:, :3] - sagged.pose[:, :3], dim=-1),
        orientation_error=orientation_error(straight.pose[:, 3:], sagged.pose[:, 3:]),
        tension_error=straight.tensions - low,
        exit_tension_error=straight.tensions - top,
        max_sag=catenary.max_sag(h, v, lc, w, c),
        weight_ratio=w * lc / low.clamp_min(torch.finfo(low.dtype).tiny),
        chord_shortening=shortening,
        weight_stretch=w * lc * lc * c / 2.0,
        converged=sagged.converged & straight.converged,
    )
    if not bool(out.converged.all()):
        log.warning(
            "sag_effect: %d of %d rows did not converge in both models (flagged)",
            int((~out.converged).sum()),
            len(out.converged),
        )
    return out
