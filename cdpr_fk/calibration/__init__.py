"""Self-calibration of a robot's sensors from its own static samples, with identifiability.

:func:`calibrate` estimates chosen parameters (:data:`PARAMETERS`: length offsets, swivel
offsets, inclinometer offsets, load-cell gains; ``model value = raw reading + offset``) jointly
with every pose and tension of the samples, and reports what the data can and cannot decide
(:func:`identifiability`). :func:`static_samples` picks the samples of a recording where the
platform rests; :func:`write_calibration` writes a calibration run's files.
"""

from .parameters import PARAMETERS, WEAK_STD, ParameterLayout
from .samples import static_samples
from .solve import CalibrationResult, Mode, calibrate, identifiability

__all__ = [
    "PARAMETERS",
    "WEAK_STD",
    "CalibrationResult",
    "Mode",
    "ParameterLayout",
    "calibrate",
    "identifiability",
    "static_samples",
]
