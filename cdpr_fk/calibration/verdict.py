"""Whether a calibration may be written as a robot: how far it moves the poses, and whether the
data can tell its parameters from the poses.

A calibration changes the robot, and with it every pose FK will compute: the calibrated poses
(the joint estimate) move from the uncalibrated ones (per-sample FK with the robot as given).
For a sound calibration that move is real: on a simulated pulley robot with length offsets of
up to 5 mm and swivel offsets up to 1° (12 poses), the poses move 3.6 mm (RMS), more than the
2.4 mm of three deviations, from 2.9 to 0.5 mm of the truth. What makes a
calibration *wrong* is a move that the data does not vouch for: a parameter combination the
data cannot separate from the pose, which the solve then drives with whatever the model does
not explain (a swinging platform, a sensor's systematic error), carrying the poses along.

**The rule** (:func:`robot_verdict`). For each combination of the identifiability analysis
(:class:`~cdpr_fk.calibration.Mode`), its *pose deviation* is its deviation times how far the
poses move per unit of it (``Mode.position_motion``, ``Mode.orientation_motion``, RMS over the
samples). A combination is **not separated from the pose** when it is weak or unobservable
(deviation above its scale, or no information at all) and its pose deviation exceeds
:data:`POSE_TOLERANCE` (1 mm or 0.25°): the data leaves the poses uncertain by more than that
along it. A combination whose parameters all have a prior is decided by the prior, not the
data, and is not counted. A calibration with such a combination is **refused**:
:func:`~cdpr_fk.calibration.write_calibration` writes every file but the robot
(``robot.yaml``, ``conf/robot/<name>_calibrated.yaml``) and raises :class:`CalibrationRefused`,
unless ``force``. Its message says which parameter groups, how far the calibrated poses move
from the uncalibrated ones (RMS over the samples) and how far the parameters' deviations allow
(:data:`ALLOWED_DEVIATIONS` times the pose deviation of all combinations together, the modes
being uncorrelated), and names the combination with the largest pose deviation.

The move alone is not the test: a well-determined correction moves the poses by more than its
own deviations allow (that is what makes it significant), and refusing it would refuse every
useful calibration. A weak combination that does
not move the poses (load-cell gains that trade with the tensions only) is not refused either:
it is written, with a warning in the robot's header.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..model.rotation import orientation_error
from .parameters import PARAMETERS

__all__ = [
    "ALLOWED_DEVIATIONS",
    "POSE_TOLERANCE",
    "CalibrationRefused",
    "RobotVerdict",
    "robot_verdict",
]

POSE_TOLERANCE = (1e-3, math.radians(0.25))
"""Pose deviation [m, rad] above which a weak or unobservable combination is not separated from
the pose: the scales of the length and angle parameters (1 mm, 0.25°)."""
ALLOWED_DEVIATIONS = 3.0
"""The move the parameters' deviations allow, in deviations."""


@dataclass(frozen=True)
class RobotVerdict:
    """What :func:`robot_verdict` found.

    Attributes:
        refused: a combination is not separated from the pose (module docstring).
        message: one line, why (``None`` when not refused).
        position_move, orientation_move: RMS over the samples of the calibrated poses'
            distance [m] and rotation angle [rad] from the uncalibrated ones (``nan`` unknown).
        position_allowed, orientation_allowed: :data:`ALLOWED_DEVIATIONS` pose deviations of
            all the combinations the data decides, together [m, rad] (``inf`` with an
            unobservable one).
        coupled: the combinations not separated from the pose, largest pose deviation first.
    """

    refused: bool
    message: str | None
    position_move: float
    orientation_move: float
    position_allowed: float
    orientation_allowed: float
    coupled: tuple = ()

    def line(self) -> str:
        """The move and what the deviations allow, in mm and degrees, on one line."""
        move = (
            f"the calibrated poses move {_mm(self.position_move)} mm and"
            f" {_deg(self.orientation_move)} deg (RMS) from the uncalibrated ones"
        )
        if math.isinf(self.position_allowed):
            return move + "; the parameters' deviations do not bound them (unobservable)"
        return (
            f"{move}; the parameters' deviations allow at most {_mm(self.position_allowed)} mm"
            f" and {_deg(self.orientation_allowed)} deg ({ALLOWED_DEVIATIONS:g} deviations)"
        )


class CalibrationRefused(ValueError):
    """A calibration :func:`~cdpr_fk.calibration.write_calibration` would not write as a robot
    (:func:`robot_verdict`); ``files`` are those it wrote, ``verdict`` the reason."""

    def __init__(self, message: str, files: dict, verdict: RobotVerdict):
        super().__init__(message)
        self.files = files
        self.verdict = verdict


def _mm(value: float) -> str:
    return (
        "(unknown)"
        if math.isnan(value)
        else "no bound"
        if math.isinf(value)
        else f"{value * 1e3:.3g}"
    )


def _deg(value: float) -> str:
    if math.isnan(value):
        return "(unknown)"
    return "no bound" if math.isinf(value) else f"{math.degrees(value):.3g}"


def _groups(result, mode) -> list[str]:
    """The parameter groups a combination is made of (components of 0.2 or more)."""
    names = {
        g for g, c in zip(result.layout.groups, mode.vector.tolist(), strict=True) if abs(c) >= 0.2
    }
    return [g for g in PARAMETERS if g in names]


def _pose_deviation(mode, std: float | None = None) -> tuple[float, float]:
    """``(position [m], orientation [rad])`` deviation of the poses along ``mode`` (with the
    deviation ``std`` in scaled units, default the mode's)."""
    std = mode.std if std is None else std
    if not math.isfinite(std):
        return math.inf, math.inf
    return std * mode.position_motion, std * mode.orientation_motion


def _with_prior(result, mode) -> float:
    """The mode's deviation [scaled units] with the prior's information added:
    ``(1 / std^2 + sum_j v_j^2 (scale_j / sigma_j)^2)^(-1/2)``."""
    info = 0.0 if not math.isfinite(mode.std) else mode.std**-2
    for group, scale, v in zip(
        result.layout.groups, result.layout.scales, mode.vector.tolist(), strict=True
    ):
        if group in result.prior:
            info += (v * scale / float(result.prior[group])) ** 2
    return math.inf if info == 0.0 else info**-0.5


def _move(result) -> tuple[float, float]:
    """RMS distance [m] and rotation angle [rad] of the calibrated poses from the uncalibrated."""
    before = getattr(result, "poses_before", None)
    if before is None:
        return math.nan, math.nan
    after = result.poses.to(before)
    distance = (after[:, :3] - before[:, :3]).norm(dim=-1)
    angle = orientation_error(after[:, 3:6], before[:, 3:6])
    return float(torch.sqrt((distance**2).mean())), float(torch.sqrt((angle**2).mean()))


def robot_verdict(result) -> RobotVerdict:
    """Whether a calibration may be written as a robot (the rule: module docstring).

    Args:
        result: a :class:`~cdpr_fk.calibration.CalibrationResult`.

    Returns:
        :class:`RobotVerdict`; ``message`` (when refused), e.g. ``"length_offsets + pose: the
        calibrated poses move 263 mm and 0.635 deg (RMS) from the uncalibrated ones; the
        parameters' deviations allow at most 119 mm and 0.214 deg (3 deviations); the data
        cannot separate them: 3 combinations move the poses by more than 1 mm or 0.25 deg per
        deviation, the largest (weak, deviation 51.1 of its scale: ±39.6 mm, ±0.00179 deg of
        pose) common length offset: +0.46 length_offsets[1] ..."`` (a real platform's 40
        samples at rest, swivel and length offsets).
    """
    prior = set(getattr(result, "prior", None) or {})
    tol_p, tol_r = POSE_TOLERANCE
    coupled, var_p, var_r = [], 0.0, 0.0
    for mode in result.modes:
        groups = _groups(result, mode)
        if groups and set(groups) <= prior:  # decided by the prior
            dp, dr = _pose_deviation(mode, _with_prior(result, mode))
            var_p, var_r = var_p + dp * dp, var_r + dr * dr
            continue
        dp, dr = _pose_deviation(mode)
        var_p, var_r = var_p + dp * dp, var_r + dr * dr
        if mode.kind != "observable" and (dp > tol_p or dr > tol_r):
            coupled.append((max(dp / tol_p, dr / tol_r), mode, dp, dr))
    coupled.sort(key=lambda c: -c[0])
    move_p, move_r = _move(result)
    allowed_p = ALLOWED_DEVIATIONS * math.sqrt(var_p)
    allowed_r = ALLOWED_DEVIATIONS * math.sqrt(var_r)
    verdict = RobotVerdict(False, None, move_p, move_r, allowed_p, allowed_r)
    if not coupled:
        return verdict
    _, worst, dp, dr = coupled[0]
    groups = [g for g in PARAMETERS if any(g in _groups(result, c[1]) for c in coupled)]
    if math.isfinite(worst.std):
        std = f"deviation {worst.std:.3g} of its scale: ±{_mm(dp)} mm, ±{_deg(dr)} deg of pose"
    else:
        std = "no deviation: it trades exactly with the poses"
    combination = worst.words.partition(" ↔ ")[0]
    n = len(coupled)
    message = (
        f"{' + '.join(groups)} + pose: {verdict.line()}; the data cannot separate them:"
        f" {n} combination{'s' if n > 1 else ''} move{'' if n > 1 else 's'} the poses by more"
        f" than {tol_p * 1e3:g} mm or {math.degrees(tol_r):g} deg per deviation, the largest"
        f" ({worst.kind}, {std}) {combination}"
    )
    return RobotVerdict(
        True, message, move_p, move_r, allowed_p, allowed_r, tuple(c[1] for c in coupled)
    )
