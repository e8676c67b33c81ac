"""One shape for what the solvers are given along a path and what they should find.

:class:`PathData` holds the solver input (cable lengths, optional external wrenches), the
optional ground truth or measurements (poses, tensions), and the first guess. A reference path
with its ground truth (:mod:`cdpr_fk.data.ground_truth`), a hardware recording
(:func:`cdpr_fk.data.load_recording`) and a user's own arrays are all a :class:`PathData`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields

import torch

__all__ = ["PathData"]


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
        }

    def __len__(self) -> int:
        return int(self.lengths.shape[0])

    def __getitem__(self, index) -> PathData:
        """The rows ``index`` (a slice or index tensor) of every per-waypoint field."""
        n, m = self.lengths.shape
        per_row = {k for k, shape in self._shapes(n, m).items() if shape[0] == n} | {"lengths"}
        values = {}
        for f in fields(self):
            v = getattr(self, f.name)
            values[f.name] = v[index] if f.name in per_row and v is not None else v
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
