"""One shape for what the solvers are given along a path and what they should find.

:class:`PathData` holds the solver input (cable lengths, optional external wrenches), the
optional ground truth or measurements (poses, tensions), and the first guess. A reference path
with its ground truth (:mod:`cdpr_fk.data.ground_truth`), a hardware recording
(:func:`cdpr_fk.data.load_recording`) and a user's own arrays are all a :class:`PathData`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, fields

import torch

from ..model import SENSORS

__all__ = ["PathData"]

# Fixed widths of the sensor readings (swivels: one per pulley cable, P, any width).
_SENSOR_WIDTHS = {"inclinometer": 2, "yaw": 1}


@dataclass
class PathData:
    """A path: solver input, optional ground truth / measurements, and the first guess.

    Attributes:
        lengths: ``(N, m)`` unstrained cable lengths ``l_hat_a`` [m] (solver input).
        wrenches: ``(N, 6)`` physical external wrench [N, N·m], base frame, about ``P``, or
            ``None`` (gravity alone; solver input).
        poses: ``(N, 6)`` true poses [m, rad] (ground truth: simulation, laser tracker) or
            ``None``.
        tensions: ``(N, m)`` true or measured (load cells) tensions [N], or ``None``.
        in_bounds: ``(N,)`` bool, true tensions within the robot's bounds, or ``None``.
        init_pose: ``(6,)`` first guess of waypoint 0 [m, rad]; ``None`` takes ``poses[0]``
            when there is ground truth (the paper's protocol), else the solver's cold start.
        init_tensions: ``(m,)`` [N]; ``None`` takes ``tensions[0]`` when known.
        source: a short description (``"fixed_tension"``, ``"gravity"``, ``"hardware:<file>"``).
        time: ``(N,)`` sample times [s] or ``None``.
        marker_residual: ``(N,)`` RMS laser-tracker marker fit residual [m] or ``None``.
        pose_source: where ``poses`` came from (``"pose"`` columns, ``"markers"``) or ``None``.
        path: the file the data was read from, or ``None``.
        sensors: the readings of other sensors that may enter a multi-sensor FK objective
            (:mod:`cdpr_fk.model.sensors`), keyed by sensor name, or ``None``: ``"swivels"``
            ``(N, P)`` [rad] (the ``P`` pulley cables, in cable order), ``"inclinometer"``
            ``(N, 2)`` [rad] (roll, pitch), ``"yaw"`` ``(N, 1)`` [rad], ``"load_cells"``
            ``(N, m)`` [N] (the load cells also fill ``tensions``).
        reference_poses: ``(N, 6)`` another estimate of the poses [m, rad] (e.g. the robot
            makers' own), in cdpr_fk's convention; reported as a distance, not ground truth.
        samples: ``(N,)`` int64 sample indices (e.g. rows of a longer recording) or ``None``.
    """

    lengths: torch.Tensor
    wrenches: torch.Tensor | None = None
    poses: torch.Tensor | None = None
    tensions: torch.Tensor | None = None
    in_bounds: torch.Tensor | None = None
    init_pose: torch.Tensor | None = None
    init_tensions: torch.Tensor | None = None
    source: str = ""
    time: torch.Tensor | None = None
    marker_residual: torch.Tensor | None = None
    pose_source: str | None = None
    path: str | None = None
    sensors: dict[str, torch.Tensor] | None = None
    reference_poses: torch.Tensor | None = None
    samples: torch.Tensor | None = None

    def __post_init__(self) -> None:
        lengths = torch.as_tensor(self.lengths)
        if lengths.ndim != 2 or lengths.shape[0] < 1:
            raise ValueError(
                f"PathData.lengths must have shape (N, m) with N >= 1, got {tuple(lengths.shape)}"
            )
        n, m = lengths.shape
        for name, shape in self._shapes(n, m).items():
            value = getattr(self, name)
            if value is not None and tuple(torch.as_tensor(value).shape) != shape:
                raise ValueError(
                    f"PathData.{name} must have shape {shape} for {n} waypoints of {m} "
                    f"cables, got {tuple(torch.as_tensor(value).shape)}"
                )
        if self.samples is not None and torch.as_tensor(self.samples).is_floating_point():
            raise ValueError("PathData.samples must be integer indices, got a floating dtype")
        if self.sensors is not None:
            self.sensors = self._checked_sensors(self.sensors, n, m)

    @staticmethod
    def _checked_sensors(sensors, n: int, m: int) -> dict[str, torch.Tensor]:
        """``sensors`` as a dict of tensors; ``ValueError`` naming the first bad sensor."""
        if not isinstance(sensors, Mapping):
            raise ValueError(
                f"PathData.sensors must be a mapping sensor name -> (N, k) tensor, got "
                f"{type(sensors).__name__}"
            )
        out = {}
        for name, value in sensors.items():
            if name not in SENSORS:
                raise ValueError(
                    f"PathData.sensors: unknown sensor {name!r} (known: {list(SENSORS)})"
                )
            z = torch.as_tensor(value)
            width = m if name == "load_cells" else _SENSOR_WIDTHS.get(name)
            if z.ndim != 2 or z.shape[0] != n or (width is not None and z.shape[1] != width):
                want = f"({n}, {width})" if width is not None else f"({n}, P)"
                raise ValueError(
                    f"PathData.sensors[{name!r}] must have shape {want} for {n} waypoints, got "
                    f"{tuple(z.shape)}"
                )
            bad = ~torch.isfinite(z)
            if bad.any():
                i, j = bad.nonzero()[0].tolist()
                raise ValueError(
                    f"PathData.sensors[{name!r}]: non-finite value {float(z[i, j])!r} at row "
                    f"{i} (0-based), column {j}"
                )
            out[name] = z
        return out

    @staticmethod
    def _shapes(n: int, m: int) -> dict[str, tuple[int, ...]]:
        return {
            "wrenches": (n, 6),
            "poses": (n, 6),
            "tensions": (n, m),
            "in_bounds": (n,),
            "init_pose": (6,),
            "init_tensions": (m,),
            "time": (n,),
            "marker_residual": (n,),
            "reference_poses": (n, 6),
            "samples": (n,),
        }

    def __len__(self) -> int:
        return int(self.lengths.shape[0])

    def __getitem__(self, index) -> PathData:
        """The rows ``index`` (a slice or index tensor) of every per-waypoint field."""
        # the fields sized by the waypoint count (found with a count no other size can equal)
        per_row = {k for k, shape in self._shapes(-1, -2).items() if shape[0] == -1} | {"lengths"}
        values = {}
        for f in fields(self):
            v = getattr(self, f.name)
            values[f.name] = v[index] if f.name in per_row and v is not None else v
        if self.sensors is not None:
            values["sensors"] = {k: v[index] for k, v in self.sensors.items()}
        return PathData(**values)

    @property
    def num_cables(self) -> int:
        """Number of cables ``m``."""
        return int(self.lengths.shape[1])

    @property
    def has_ground_truth(self) -> bool:
        """True when the true poses are known (position and orientation errors can be measured)."""
        return self.poses is not None

    @property
    def recorded(self) -> bool:
        """True for a recording (:func:`cdpr_fk.data.load_recording`, ``source`` ``"hardware:..."``):
        its ``tensions`` are load-cell readings, a measurement (and, when ``sensors`` has
        ``"load_cells"``, an input of the multi-sensor objective), not ground truth."""
        return self.source.startswith("hardware:")

    @property
    def initial_pose(self) -> torch.Tensor | None:
        """The first guess of waypoint 0: ``init_pose``, else the first true pose, else None."""
        if self.init_pose is not None:
            return self.init_pose
        return None if self.poses is None else self.poses[0]

    @property
    def initial_tensions(self) -> torch.Tensor | None:
        """``init_tensions``, else the first true tensions, else None."""
        if self.init_tensions is not None:
            return self.init_tensions
        return None if self.tensions is None else self.tensions[0]

    def replace(self, **changes) -> PathData:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)
