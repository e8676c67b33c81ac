"""The calibration parameters: their layout, units, the sensor each needs and how each enters
the readings (``model value = raw reading + offset``; load cells ``(1 + gain) x raw``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

__all__ = ["PARAMETERS", "ParameterLayout"]

PARAMETERS = ("length_offsets", "swivel_offsets", "inclinometer_offsets", "load_cell_gains")
"""Selectable parameters, in the order of the parameter vector."""

_SENSOR = {
    "length_offsets": None,
    "swivel_offsets": "swivels",
    "inclinometer_offsets": "inclinometer",
    "load_cell_gains": "load_cells",
}
_UNIT = {
    "length_offsets": "m",
    "swivel_offsets": "rad",
    "inclinometer_offsets": "rad",
    "load_cell_gains": "-",
}
WEAK_STD = {
    "length_offsets": 1e-3,
    "swivel_offsets": math.radians(0.25),
    "inclinometer_offsets": math.radians(0.25),
    "load_cell_gains": 0.02,
}
"""The deviation [m, rad, -] above which a parameter combination is called weakly observable
(1 mm, 0.25°, 2 %); also each parameter's scale in the identifiability analysis."""


@dataclass(frozen=True)
class ParameterLayout:
    """Which parameters are estimated and where each sits in the parameter vector ``theta``.

    Attributes:
        names: the selected parameter groups (a subset of :data:`PARAMETERS`, in that order).
        labels: ``(group, index)`` per entry of ``theta``; ``index`` 1-based (a cable, or
            1 = roll and 2 = pitch for the inclinometer).
        units: per entry; scales: :data:`WEAK_STD` per entry.
        slices: group → its slice of ``theta``.
    """

    names: tuple[str, ...]
    labels: tuple[tuple[str, int], ...]
    units: tuple[str, ...]
    scales: tuple[float, ...]
    slices: dict

    @classmethod
    def build(cls, robot, parameters: Sequence[str], sensors: Sequence[str]) -> ParameterLayout:
        """The layout for ``robot``; ``ValueError`` for an unknown parameter, a repeated one, an
        empty request, or one whose sensor is not among ``sensors``."""
        names = list(parameters)
        if isinstance(parameters, str):
            names = [parameters]
        unknown = [n for n in names if n not in PARAMETERS]
        if unknown:
            raise ValueError(
                f"calibrate: unknown parameter(s) {unknown} (known: {list(PARAMETERS)})"
            )
        if len(set(names)) != len(names) or not names:
            raise ValueError(f"calibrate: parameters must be distinct and not empty, got {names}")
        for n in names:
            need = _SENSOR[n]
            if need is not None and need not in sensors:
                raise ValueError(
                    f"calibrate: {n} needs the {need!r} sensor, which is not among the sensors"
                    f" used ({list(sensors)})"
                )
        m = robot.num_cables
        pulleys = [] if robot.pulleys is None else (robot.pulleys.index + 1).tolist()
        counts = {
            "length_offsets": list(range(1, m + 1)),
            "swivel_offsets": pulleys,
            "inclinometer_offsets": [1, 2],
            "load_cell_gains": list(range(1, m + 1)),
        }
        labels, slices, start = [], {}, 0
        for n in PARAMETERS:
            if n in names:
                labels += [(n, i) for i in counts[n]]
                slices[n] = slice(start, start + len(counts[n]))
                start += len(counts[n])
        return cls(
            names=tuple(n for n in PARAMETERS if n in names),
            labels=tuple(labels),
            units=tuple(_UNIT[g] for g, _ in labels),
            scales=tuple(WEAK_STD[g] for g, _ in labels),
            slices=slices,
        )

    @property
    def size(self) -> int:
        """Number of estimated values ``p``."""
        return len(self.labels)

    def readings(self, theta: torch.Tensor, lengths, sensors: dict):
        """The readings with the offsets ``theta`` applied: ``(lengths (K, m), sensors)``."""
        out = dict(sensors)
        if "length_offsets" in self.slices:
            lengths = lengths + theta[self.slices["length_offsets"]]
        if "swivel_offsets" in self.slices:
            out["swivels"] = out["swivels"] + theta[self.slices["swivel_offsets"]]
        if "inclinometer_offsets" in self.slices:
            out["inclinometer"] = out["inclinometer"] + theta[self.slices["inclinometer_offsets"]]
        if "load_cell_gains" in self.slices:
            out["load_cells"] = out["load_cells"] * (1.0 + theta[self.slices["load_cell_gains"]])
        return lengths, out

    def jacobian(self, objective, theta, sensors: dict, num_samples: int) -> torch.Tensor:
        """``d rho / d theta`` (K, n, p) of the objective's residuals: the readings enter each
        block linearly (lengths ``(l_hat - xi) / r``, a sensor ``c (h - z)``), so it is exact."""
        robot = objective.robot
        blocks = objective.block_slices
        out = torch.zeros(
            num_samples, objective.num_residuals, self.size, dtype=robot.dtype, device=robot.device
        )
        weight = {b.name: b.weight(robot) for b in objective.extra_blocks}
        r = robot.characteristic_length
        for name, cols in self.slices.items():
            k = torch.arange(cols.stop - cols.start, device=robot.device)
            if name == "length_offsets":
                out[:, blocks["lengths"].start + k, cols.start + k] = 1.0 / r
            elif name == "load_cell_gains":
                raw = sensors["load_cells"]
                rows = blocks["load_cells"].start + k
                out[:, rows, cols.start + k] = -weight["load_cells"] * raw
            else:
                sensor = _SENSOR[name]
                out[:, blocks[sensor].start + k, cols.start + k] = -weight[sensor]
        return out

    def offsets(self, robot, theta: torch.Tensor) -> dict[str, list[float]]:
        """The robot's ``sensor_offsets`` after adding the estimate ``theta`` (gains compose:
        ``(1 + g_old)(1 + g) - 1``)."""
        out = {k: list(v) for k, v in robot.sensor_offsets.items()}
        values = theta.detach().cpu().tolist()
        key = {
            "length_offsets": "lengths",
            "swivel_offsets": "swivels",
            "inclinometer_offsets": "inclinometer",
            "load_cell_gains": "load_cell_gains",
        }
        for (group, index), value in zip(self.labels, values, strict=True):
            entry = out[key[group]]
            if group == "load_cell_gains":
                entry[index - 1] = (1.0 + entry[index - 1]) * (1.0 + value) - 1.0
            else:
                entry[index - 1] += value
        return out
