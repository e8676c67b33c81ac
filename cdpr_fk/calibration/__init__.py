"""Self-calibration of a robot's sensors from its own static samples, with identifiability.

:func:`calibrate` estimates chosen parameters (:data:`PARAMETERS`: length offsets, swivel
offsets, inclinometer offsets, load-cell gains — ``model value = raw reading + offset`` —, the
geometry: exit / pulley entry points, anchors, centre of mass, mass, and the cables'
compliance ``1 / (E0 A0)``) jointly
with every pose and tension of the samples, and reports what the data can and cannot decide
(:func:`identifiability`, with deviations that account for correlated samples:
:func:`autocorrelation_time`). :func:`check_prior` checks a prior. :func:`static_samples` picks the samples of a recording where the
platform rests (every reading still: :func:`static_mask`; :func:`pick_samples` reads a config's
choice); :func:`write_calibration` writes a calibration run's files (with
:func:`identifiability_report` and the calibrated robot's config, :func:`robot_yaml`), but not
a robot the data cannot separate from the pose (:func:`robot_verdict`, :class:`CalibrationRefused`)
unless forced; :func:`calibration_summary` is the short table of the estimates.
"""

from .modes import Mode, autocorrelation_time, identifiability
from .parameters import PARAMETERS, WEAK_STD, ParameterLayout
from .report import calibration_summary, identifiability_report, robot_yaml, write_calibration
from .samples import STATIC_RATES, pick_samples, static_mask, static_samples
from .solve import CalibrationResult, calibrate, check_prior
from .verdict import POSE_TOLERANCE, CalibrationRefused, RobotVerdict, robot_verdict

__all__ = [
    "PARAMETERS",
    "POSE_TOLERANCE",
    "STATIC_RATES",
    "WEAK_STD",
    "CalibrationRefused",
    "CalibrationResult",
    "Mode",
    "ParameterLayout",
    "RobotVerdict",
    "autocorrelation_time",
    "calibrate",
    "calibration_summary",
    "check_prior",
    "identifiability",
    "identifiability_report",
    "pick_samples",
    "robot_verdict",
    "robot_yaml",
    "static_mask",
    "static_samples",
    "write_calibration",
]
