"""Self-calibration of a robot's sensors from its own static samples, with identifiability.

:func:`calibrate` estimates chosen parameters (:data:`PARAMETERS`: length offsets, swivel
offsets, inclinometer offsets, load-cell gains — ``model value = raw reading + offset`` — and the
geometry: exit / pulley entry points, anchors, centre of mass, mass) jointly
with every pose and tension of the samples, and reports what the data can and cannot decide
(:func:`identifiability`, with deviations that account for correlated samples:
:func:`autocorrelation_time`). :func:`check_prior` checks a prior. :func:`static_samples` picks the samples of a recording where the
platform rests; :func:`write_calibration` writes a calibration run's files (with
:func:`identifiability_report` and the calibrated robot's config, :func:`robot_yaml`);
:func:`calibration_summary` is the short table of the estimates.
"""

from .modes import Mode, autocorrelation_time, identifiability
from .parameters import PARAMETERS, WEAK_STD, ParameterLayout
from .report import calibration_summary, identifiability_report, robot_yaml, write_calibration
from .samples import static_samples
from .solve import CalibrationResult, calibrate, check_prior

__all__ = [
    "PARAMETERS",
    "WEAK_STD",
    "CalibrationResult",
    "Mode",
    "ParameterLayout",
    "autocorrelation_time",
    "calibrate",
    "calibration_summary",
    "check_prior",
    "identifiability",
    "identifiability_report",
    "robot_yaml",
    "static_samples",
    "write_calibration",
]
