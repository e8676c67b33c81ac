"""The calibration parameters: their layout, units, the sensor each needs and how each enters
the readings (``model value = raw reading + offset``; load cells ``(1 + gain) x raw``), the
geometry (:mod:`cdpr_fk.calibration.geometry`) or the cable law
(:mod:`cdpr_fk.calibration.compliance`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ..model import FKObjective
from .compliance import COMPLIANCE, calibrated_cable, compliance_columns, trial_cable
from .geometry import GEOMETRY, geometry_columns

__all__ = ["PARAMETERS", "ParameterLayout"]

PARAMETERS = (
    "length_offsets",
    "swivel_offsets",
    "inclinometer_offsets",
    "load_cell_gains",
    *GEOMETRY,
    *COMPLIANCE,
)
"""Selectable parameters, in the order of the parameter vector: the sensor offsets and gains,
then the geometry (exit points or pulley entry points, anchors, centre of mass, mass), then the
cables' compliance ``1 / (E0 A0)`` (one per cable, or one for all)."""

_SENSOR = {
    "length_offsets": None,
    "swivel_offsets": "swivels",
    "inclinometer_offsets": "inclinometer",
    "load_cell_gains": "load_cells",
    **{g: None for g in GEOMETRY + COMPLIANCE},
}
_UNIT = {
    "length_offsets": "m",
    "swivel_offsets": "rad",
    "inclinometer_offsets": "rad",
    "load_cell_gains": "-",
    "exit_points": "m",
    "anchor_points": "m",
    "com": "m",
    "mass": "kg",
    "cable_compliance": "1/N",
    "common_cable_compliance": "1/N",
}
WEAK_STD = {
    "length_offsets": 1e-3,
    "swivel_offsets": math.radians(0.25),
    "inclinometer_offsets": math.radians(0.25),
    "load_cell_gains": 0.02,
    "exit_points": 1e-3,
    "anchor_points": 1e-3,
    "com": 1e-3,
    "mass": 0.05,
    "cable_compliance": 1e-5,
    "common_cable_compliance": 1e-5,
}
"""The deviation [m, rad, -, kg, 1/N] above which a parameter combination is called weakly
observable (1 mm, 0.25°, 2 %, 1 mm for points, 50 g, a compliance of 1e-5 1/N: 1 mm of
elongation at 100 N on a 1 m cable); also each parameter's scale in the identifiability
analysis."""


@dataclass(frozen=True)
class ParameterLayout:
    """Which parameters are estimated and where each sits in the parameter vector ``theta``.

    Attributes:
        names: the selected parameter groups (a subset of :data:`PARAMETERS`, in that order).
        labels: ``(name, index)`` per entry of ``theta``; ``index`` 1-based (a cable, or
            1 = roll and 2 = pitch for the inclinometer, 1..3 = x, y, z for the centre of mass);
            points are named by coordinate (``exit_points_x``, cable).
        groups: the group of each entry.
        units: per entry; scales: :data:`WEAK_STD` per entry.
        slices: group → its slice of ``theta``.
    """

    names: tuple[str, ...]
    labels: tuple[tuple[str, int], ...]
    groups: tuple[str, ...]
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
        if set(COMPLIANCE) <= set(names):
            raise ValueError(
                "calibrate: cable_compliance (one per cable) and common_cable_compliance (one for"
                " all) are the same cables' compliance: choose one"
            )
        for n in names:
            need = _SENSOR[n]
            if need is not None and need not in sensors:
                raise ValueError(
                    f"calibrate: {n} needs the {need!r} sensor, which is not among the sensors"
                    f" used ({list(sensors)})"
                )
        m = robot.num_cables
        pulleys = [] if robot.pulleys is None else (robot.pulleys.index + 1).tolist()
        cables = list(range(1, m + 1))
        points = [(axis, i) for i in cables for axis in "xyz"]  # cable-major
        labels_of = {
            "length_offsets": [("length_offsets", i) for i in cables],
            "swivel_offsets": [("swivel_offsets", i) for i in pulleys],
            "inclinometer_offsets": [("inclinometer_offsets", 1), ("inclinometer_offsets", 2)],
            "load_cell_gains": [("load_cell_gains", i) for i in cables],
            "exit_points": [(f"exit_points_{a}", i) for a, i in points],
            "anchor_points": [(f"anchor_points_{a}", i) for a, i in points],
            "com": [("com", 1), ("com", 2), ("com", 3)],
            "mass": [("mass", 1)],
            "cable_compliance": [("cable_compliance", i) for i in cables],
            "common_cable_compliance": [("common_cable_compliance", 1)],
        }
        labels, groups, slices = [], [], {}
        for n in PARAMETERS:
            if n in names:
                slices[n] = slice(len(labels), len(labels) + len(labels_of[n]))
                labels += labels_of[n]
                groups += [n] * len(labels_of[n])
        return cls(
            names=tuple(n for n in PARAMETERS if n in names),
            labels=tuple(labels),
            groups=tuple(groups),
            units=tuple(_UNIT[g] for g in groups),
            scales=tuple(WEAK_STD[g] for g in groups),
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

    def jacobian(self, objective, theta, sensors: dict, y: torch.Tensor) -> torch.Tensor:
        """``d rho / d theta`` (K, n, p) of the objective's residuals at ``y`` (K, 6 + m): the
        readings enter each block linearly (lengths ``(l_hat - xi) / r``, a sensor
        ``c (h - z)``), the geometry by the chain rule (:mod:`cdpr_fk.calibration.geometry`);
        exact, no finite differences."""
        robot = objective.robot
        blocks = objective.block_slices
        out = torch.zeros(
            y.shape[0], objective.num_residuals, self.size, dtype=robot.dtype, device=robot.device
        )
        weight = {b.name: b.weight(robot) for b in objective.extra_blocks}
        r = robot.characteristic_length
        geometry = [n for n in self.names if n in GEOMETRY]
        columns = geometry_columns(objective, y, geometry) if geometry else {}
        for name, cols in self.slices.items():
            k = torch.arange(cols.stop - cols.start, device=robot.device)
            if name in columns:
                out[:, :, cols] = columns[name]
            elif name in COMPLIANCE:
                out[:, :, cols] = compliance_columns(objective, y, name)
            elif name == "length_offsets":
                out[:, blocks["lengths"].start + k, cols.start + k] = 1.0 / r
            elif name == "load_cell_gains":
                raw = sensors["load_cells"]
                rows = blocks["load_cells"].start + k
                out[:, rows, cols.start + k] = -weight["load_cells"] * raw
            else:
                sensor = _SENSOR[name]
                out[:, blocks[sensor].start + k, cols.start + k] = -weight[sensor]
        return out

    def objective_at(self, objective, theta: torch.Tensor):
        """The objective of the robot with the geometry and cable compliance of ``theta`` (the
        same objective when neither is estimated)."""
        if not any(n in GEOMETRY + COMPLIANCE for n in self.names):
            return objective
        robot = self.robot_at(objective.robot, theta, sensor_offsets=False)
        return FKObjective(robot, objective.mu, objective.extra_blocks)

    def robot_at(self, robot, theta: torch.Tensor, sensor_offsets: bool = True):
        """``robot`` with the estimate ``theta`` applied: its geometry moved, its cables'
        compliance changed and (with ``sensor_offsets``: the calibrated robot) its offsets
        composed (:meth:`offsets`); with new anchors ``r`` is held at the robot's (written
        explicitly in its config). Without ``sensor_offsets`` (the solve's iterates) a
        compliance may take any value; the calibrated robot's cable is an
        :class:`~cdpr_fk.model.cables.ElasticCable` (``ValueError`` for a compliance <= 0)."""
        # new anchors would re-derive r (eq. 5) and with it the objective's weights: held
        changes = {}
        if "anchor_points" in self.slices:
            changes["characteristic_length"] = robot.characteristic_length
        geometry = {
            "exit_points": robot.exit_points,
            "anchor_points": robot.anchor_points,
            "com": robot.com,
        }
        th = theta.detach()
        for group in ("exit_points", "anchor_points", "com"):
            if group in self.slices:
                shape = geometry[group].shape
                changes[group] = (geometry[group] + th[self.slices[group]].reshape(shape)).cpu()
        if "mass" in self.slices:
            changes["mass"] = robot.mass + float(th[self.slices["mass"]][0])
        for group in COMPLIANCE:
            if group in self.slices:
                cable = calibrated_cable if sensor_offsets else trial_cable
                changes["cable"] = cable(robot, th[self.slices[group]], group)
        if sensor_offsets:
            changes["sensor_offsets"] = self.offsets(robot, theta)
        return robot.replace(**changes)

    def offsets(self, robot, theta: torch.Tensor) -> dict[str, list[float]]:
        """The robot's ``sensor_offsets`` after adding the estimate ``theta`` (gains compose:
        ``(1 + g_old)(1 + g) - 1``; geometry entries are not offsets and are left out)."""
        out = {k: list(v) for k, v in robot.sensor_offsets.items()}
        values = theta.detach().cpu().tolist()
        key = {
            "length_offsets": "lengths",
            "swivel_offsets": "swivels",
            "inclinometer_offsets": "inclinometer",
            "load_cell_gains": "load_cell_gains",
        }
        for group, (_, index), value in zip(self.groups, self.labels, values, strict=True):
            if group not in key:
                continue
            entry = out[key[group]]
            if group == "load_cell_gains":
                entry[index - 1] = (1.0 + entry[index - 1]) * (1.0 + value) - 1.0
            else:
                entry[index - 1] += value
        return out
