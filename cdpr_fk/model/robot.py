"""The CDPR description and its differentiable geometrico-static model (paper §2–§4).

:class:`CableRobot` is an immutable description (change it with :meth:`CableRobot.replace`)
with the model's maps: inverse kinematics (eq. 7 + eq. 3/23), the homogenized wrench matrix
(eq. 5), the gravity wrench and the residuals of the homogenized objective (eq. 10) with their
analytic Jacobian (computed by :mod:`cdpr_fk.model.evaluation`).

Frames: exit points ``a_i`` in the base frame, anchors ``b_i`` in the platform frame,
``R = Rz(psi) Ry(theta) Rx(phi)`` maps platform to base, anchor in the base frame
``B_i = p + R b_i`` (see :mod:`cdpr_fk.model.geometry` for why ``R b_i`` and not the paper's
printed ``R^T b_i``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from .cables import CableModel, RigidCable
from .checks import (
    as_tensor,
    check_inertia,
    check_numbers,
    check_sensor_offsets,
    check_sensor_std,
    is_positive_number,
)
from .geometry import gravity_torque, lever_arms, wrench_rows
from .pulleys import Routing, check_pulleys, route_cables
from .rotation import rotation_matrix

__all__ = ["CableRobot"]

Tensorish = torch.Tensor | Sequence | float

_MAX_FRAME_M = 1000.0  # exit points spread over more than this [m] are taken for millimetres


def _device(device) -> torch.device:
    try:
        dev = torch.device(device) if device is not None else torch.device("cpu")
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device: {exc}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            f"device {str(dev)!r} is not available here (torch.cuda.is_available() is False)"
        )
    return dev


def _as_matrix(name: str, value, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be an (m, 3) array of numbers, got the string {value!r}")
    check_numbers(value, name)
    try:
        t = torch.as_tensor(value, dtype=dtype, device=device)
    except (TypeError, ValueError, RuntimeError) as exc:
        raise ValueError(f"{name} must be an (m, 3) array of numbers: {exc}") from None
    if t.ndim != 2 or t.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (m, 3), got {tuple(t.shape)}")
    if not torch.isfinite(t).all():
        row = int((~torch.isfinite(t)).any(-1).nonzero()[0])
        raise ValueError(f"{name} must be finite, row {row} is {t[row].tolist()}")
    return t


def _com(com, dtype, device) -> torch.Tensor:
    if com is None:
        return torch.zeros(3, dtype=dtype, device=device)
    c = torch.as_tensor(com, dtype=dtype, device=device)
    if c.shape != (3,) or not torch.isfinite(c).all():
        raise ValueError(f"com must be 3 finite numbers [m], got {c.tolist()}")
    return c


def _markers(markers, dtype, device) -> torch.Tensor:
    mk = _as_matrix("markers", markers, dtype, device)
    if mk.shape[0] < 3:
        raise ValueError(f"markers: need at least 3 markers, got {mk.shape[0]}")
    return mk


def _check_distinct(name: str, points: torch.Tensor, tol: float = 1e-9) -> None:
    d = torch.cdist(points, points)
    d = d + torch.eye(len(points), dtype=d.dtype, device=d.device) * (1.0 + tol)
    if (d <= tol).any():
        i, j = (d <= tol).nonzero()[0].tolist()
        raise ValueError(f"{name}: points {i} and {j} coincide ({points[i].tolist()})")


def _positive(name: str, value, unit: str) -> float:
    if not is_positive_number(value):
        raise ValueError(f"{name} must be a finite number > 0 [{unit}], got {value!r}")
    return float(value)


def _tension_bounds(bounds) -> tuple[float, float]:
    try:
        values = list(bounds) if not isinstance(bounds, (str, bytes)) else None
    except TypeError:
        values = None
    if values is None or any(isinstance(v, (str, bytes, bool)) for v in values):
        raise ValueError(f"tension_bounds must be two numbers (t_min, t_max) [N], got {bounds!r}")
    try:
        t_min, t_max = (float(v) for v in values)
    except (TypeError, ValueError):
        raise ValueError(f"tension_bounds must be (t_min, t_max), got {bounds!r}") from None
    if not (math.isfinite(t_min) and math.isfinite(t_max) and 0.0 <= t_min < t_max):
        raise ValueError(f"tension_bounds must satisfy 0 <= t_min < t_max, got {(t_min, t_max)}")
    return t_min, t_max


def _characteristic_length(anchors: torch.Tensor, value) -> float:
    """``r``: the given value, else ``r^2 = (1/m) sum |b_i|^2`` (eq. 5 text)."""
    if value is None:
        r = float(torch.sqrt((anchors**2).sum() / anchors.shape[0]))
        if r <= 0:
            raise ValueError(
                "characteristic_length: all anchors are at P, so r cannot be derived from them;"
                " set characteristic_length explicitly"
            )
        return r
    return _positive("characteristic_length", value, "m")


class CableRobot:
    """A suspended cable-driven parallel robot with ``m`` massless cables.

    Args:
        exit_points: ``(m, 3)`` exit points ``a_i`` in the base frame [m].
        anchor_points: ``(m, 3)`` anchor points ``b_i`` in the platform frame [m].
        mass: platform mass ``m_E`` [kg], > 0.
        cable: a :class:`~cdpr_fk.model.cables.CableModel` (``RigidCable()``,
            ``ElasticCable(E0, d0, H)``); per-cable values broadcast to ``(m,)``.
        com: centre of mass in the platform frame ``(3,)`` [m]; default ``P`` (the origin).
        tension_bounds: ``(t_min, t_max)`` [N] with ``0 <= t_min < t_max`` (paper §2: 1–86 N).
        characteristic_length: ``r`` [m] homogenizing moments; default
            ``r^2 = (1/m) sum |b_i|^2`` (eq. 5 text).
        gravity: ``g`` [m/s^2], > 0; gravity acts along ``-z`` of the base frame.
        markers: optional ``(K, 3)`` platform-frame positions of laser-tracker markers [m].
        pulleys: optional list of ``m`` entries, ``None`` for a cable that leaves from its fixed
            exit point, or a swivel pulley ``{axis, i, j, radius}`` (unit swivel axis ``k``,
            reference directions ``i, j`` of the swivel angle, radius [m]) whose cable entry
            point ``D`` is that cable's row of ``exit_points``
            (:mod:`cdpr_fk.model.pulleys`).
        sensors: standard deviations of the robot's sensors, weighting them in a multi-sensor
            FK (:mod:`cdpr_fk.model.sensors`; keys ``lengths`` [m], ``swivels`` [rad],
            ``inclinometer`` [rad], ``yaw`` [rad], ``load_cells`` [N]); missing keys take the
            documented defaults.
        inertia: optional inertia tensor of the platform about its centre of mass, in platform
            axes, ``(3, 3)`` or principal moments ``(3,)`` [kg m^2]; only the dynamics of a
            moving platform (:mod:`cdpr_fk.model.dynamics`, the swing simulator) read it.
        sensor_offsets: the robot's sensor calibration, ``model value = raw reading + offset``
            (keys ``lengths`` (m,) [m], ``swivels`` (m,) [rad], ``inclinometer`` (2,) [rad],
            ``load_cell_gains`` (m,): tension = (1 + gain) x raw); applied where raw readings
            enter (:func:`cdpr_fk.data.load_recording`,
            :func:`cdpr_fk.model.sensors.corrected_readings`); zero by default.
        dtype, device: where the model's tensors live (float64 by default).

    Example:
        >>> robot = CableRobot([[0, 0, 3], [1, 0, 3], [0, 1, 3]], [[0, 0, 0]] * 3, 1.0, RigidCable())
        Traceback (most recent call last):
        ...
        ValueError: anchor_points: points 0 and 1 coincide ([0.0, 0.0, 0.0])
    """

    def __init__(
        self,
        exit_points: Tensorish,
        anchor_points: Tensorish,
        mass: float,
        cable: CableModel | None = None,
        com: Tensorish | None = None,
        tension_bounds: Sequence[float] = (1.0, 86.0),
        characteristic_length: float | None = None,
        gravity: float = 9.81,
        markers: Tensorish | None = None,
        pulleys: Sequence | None = None,
        sensors=None,
        sensor_offsets=None,
        name: str | None = None,
        inertia=None,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ) -> None:
        device = _device(device)
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float64 (default) or torch.float32, got {dtype}")
        a = _as_matrix("exit_points", exit_points, dtype, device)
        b = _as_matrix("anchor_points", anchor_points, dtype, device)
        if a.shape[0] < 3:
            raise ValueError(
                f"exit_points: a suspended robot needs m >= 3 cables, got {a.shape[0]}"
            )
        if b.shape != a.shape:
            raise ValueError(
                f"anchor_points has shape {tuple(b.shape)} but exit_points has {tuple(a.shape)}"
            )
        spread = float((a.amax(0) - a.amin(0)).max().detach())
        if spread > _MAX_FRAME_M:
            raise ValueError(
                f"exit_points spread over {spread:g} m: are they in millimetres? cdpr_fk works in"
                " metres (divide by 1000)"
            )
        for field, points in (("exit_points", a), ("anchor_points", b)):
            _check_distinct(field, points)
        m = a.shape[0]
        mass = _positive("mass", mass, "kg")
        gravity = _positive("gravity", gravity, "m/s^2")
        cable = RigidCable() if cable is None else cable
        if not isinstance(cable, CableModel):
            raise ValueError(
                f"cable must be a CableModel (RigidCable, ElasticCable), got {cable!r}"
            )
        c = _com(com, dtype, device)
        t_min, t_max = _tension_bounds(tension_bounds)
        r = _characteristic_length(b, characteristic_length)
        mk = None if markers is None else _markers(markers, dtype, device)
        routing = check_pulleys(pulleys, m, dtype, device)
        fields = {
            "exit_points": a,
            "anchor_points": b,
            "mass": float(mass),
            "gravity": float(gravity),
            "com": c,
            "inertia": check_inertia(inertia, dtype, device),
            "tension_bounds": (t_min, t_max),
            "markers": mk,
            "pulleys": routing,
            "sensor_std": check_sensor_std(sensors),
            "sensor_offsets": check_sensor_offsets(
                sensor_offsets, m, None if routing is None else routing.index.tolist()
            ),
            "name": name,
            "cable_spec": cable,
            "cable": cable.bind(m, dtype, device),
            "dtype": dtype,
            "device": device,
            "com_at_origin": bool((c == 0).all()),
            "_reach_gap": torch.cdist(a, a) - torch.cdist(b, b),
            "_r": float(r),
            "_weight": float(mass) * float(gravity),
            "_explicit_r": characteristic_length is not None,
        }
        for key, value in fields.items():
            object.__setattr__(self, key, value)

    def __setattr__(self, name, value):
        raise AttributeError(
            f"CableRobot is immutable: use robot.replace({name}=...) for a changed copy"
        )

    # ------------------------------------------------------------------ properties
    @property
    def num_cables(self) -> int:
        """Number of cables ``m``."""
        return self.exit_points.shape[0]

    @property
    def characteristic_length(self) -> float:
        """Characteristic length ``r`` [m] (eq. 5 text)."""
        return self._r

    @property
    def weight(self) -> float:
        """Platform weight ``m_E g`` [N] (the force scale of eq. 10)."""
        return self._weight

    @property
    def reach_gap(self) -> torch.Tensor:
        """``|a_i - a_j| - |b_i - b_j|`` (m, m) [m]: what two cables must span between them
        through the platform (:func:`~cdpr_fk.model.statics.geometrically_unreachable`); a
        property of the fixed points."""
        return self._reach_gap

    def replace(self, **changes) -> CableRobot:
        """A copy with some constructor arguments changed, validated like a new robot.

        Args:
            **changes: any of the constructor's arguments (``exit_points``, ``cable``,
                ``mass``, ``dtype``, ``device``, ...). A derived ``r`` stays derived (from the
                new anchors, if they change); a ``characteristic_length`` set explicitly is kept.

        Returns:
            a new :class:`CableRobot`.

        Example:
            >>> heavier = robot.replace(mass=10.0)           # doctest: +SKIP
        """
        unknown = sorted(set(changes) - set(_ARGUMENTS))
        if unknown:
            raise ValueError(f"replace: unknown CableRobot argument(s) {unknown}")
        args = {
            "exit_points": self.exit_points.cpu(),
            "anchor_points": self.anchor_points.cpu(),
            "mass": self.mass,
            "cable": self.cable_spec,
            "com": self.com.cpu(),
            "tension_bounds": self.tension_bounds,
            "characteristic_length": self._r if self._explicit_r else None,
            "gravity": self.gravity,
            "markers": None if self.markers is None else self.markers.cpu(),
            "pulleys": None if self.pulleys is None else list(self.pulleys.specs),
            "sensors": dict(self.sensor_std),
            "sensor_offsets": {k: list(v) for k, v in self.sensor_offsets.items()},
            "name": self.name,
            "inertia": None if self.inertia is None else self.inertia.cpu(),
            "dtype": self.dtype,
            "device": self.device,
        }
        args.update(changes)
        return CableRobot(**args)

    def to(self, device=None, dtype: torch.dtype | None = None) -> CableRobot:
        """A copy of the robot with its tensors on ``device`` / of ``dtype``."""
        return self.replace(device=device or self.device, dtype=dtype or self.dtype)

    def __repr__(self) -> str:
        name = f"{self.name!r}, " if self.name else ""
        pulleys = "" if self.pulleys is None else f"swivel pulleys={len(self.pulleys.index)}, "
        return (
            f"CableRobot({name}m={self.num_cables}, {pulleys}mass={self.mass} kg, "
            f"r={self._r:.4g} m, cable={self.cable_spec!r})"
        )

    # ------------------------------------------------------------------ input checks
    def as_tensor(self, value, name: str = "value") -> torch.Tensor:
        """``value`` as a tensor of the robot's dtype and device (no copy when it already is).

        Raises:
            ValueError: naming ``name``, for strings, low-precision floats, complex numbers or
                booleans (:func:`check_numbers`), or anything that is not numeric.
        """
        return as_tensor(value, name, self.dtype, self.device)

    def check_pose(self, pose, name: str = "pose") -> torch.Tensor:
        """``pose`` as a ``(..., 6)`` tensor [m, rad]; ``ValueError`` naming it otherwise."""
        s = self.as_tensor(pose, name)
        if s.ndim == 0 or s.shape[-1] != 6:
            raise ValueError(f"{name} must have shape (..., 6), got {tuple(s.shape)}")
        return s

    def check_per_cable(self, value, name: str) -> torch.Tensor:
        """``value`` as a ``(..., m)`` tensor; ``ValueError`` naming it otherwise."""
        t = self.as_tensor(value, name)
        if t.ndim == 0 or t.shape[-1] != self.num_cables:
            raise ValueError(
                f"{name} must have shape (..., {self.num_cables}) for this {self.num_cables}-cable"
                f" robot, got {tuple(t.shape)}"
            )
        return t

    def check_wrench(self, wrench, name: str = "wrench") -> torch.Tensor:
        """``wrench`` as a ``(..., 6)`` tensor [N, N·m]; ``ValueError`` naming it otherwise."""
        w = self.as_tensor(wrench, name)
        if w.ndim == 0 or w.shape[-1] != 6:
            raise ValueError(f"{name} must have shape (..., 6) [N, N·m], got {tuple(w.shape)}")
        return w

    # ------------------------------------------------------------------ kinematics
    def rotation(self, pose) -> torch.Tensor:
        """Rotation matrix ``R = Rz(psi) Ry(theta) Rx(phi)`` (§4.2), platform to base.

        Args:
            pose: ``(..., 6)`` ``(x, y, z, phi, theta, psi)`` [m, rad].

        Returns:
            ``(..., 3, 3)``.
        """
        return rotation_matrix(self.check_pose(pose)[..., 3:])

    def anchors_in_base(self, pose) -> torch.Tensor:
        """Anchor points in the base frame ``B_i = p + R b_i`` (..., m, 3) [m] (eq. 1)."""
        s = self.check_pose(pose)
        return s[..., None, :3] + lever_arms(self.anchor_points, rotation_matrix(s[..., 3:]))

    def _routing(self, s: torch.Tensor) -> tuple[torch.Tensor, Routing]:
        """``(R b_i, routing)`` at poses ``s``; ``ValueError`` for an anchor inside its pulley."""
        rb = lever_arms(self.anchor_points, rotation_matrix(s[..., 3:]))
        routing = route_cables(s[..., None, :3] + rb, self.exit_points, self.pulleys)
        if self.pulleys is not None and bool(routing.inside.any()):
            where = routing.inside.nonzero()[0].tolist()
            cable = where[-1]
            raise ValueError(
                f"cable {cable + 1}: at pose {s[tuple(where[:-1])].tolist()} its anchor is inside"
                f" its swivel pulley (no tangent from the pulley to the anchor; radius"
                f" {self.pulleys.specs[cable]['radius']} m)"
            )
        return rb, routing

    def routing(self, pose) -> Routing:
        """Cable routing at ``pose`` (..., 6): lengths, directions, exit points, swivel and
        tangency angles (:class:`~cdpr_fk.model.pulleys.Routing`, :mod:`cdpr_fk.model.pulleys`).

        Raises:
            ValueError: an anchor inside its swivel pulley, naming the cable.
        """
        return self._routing(self.check_pose(pose))[1]

    def cable_vectors(self, pose) -> torch.Tensor:
        """Straight cable segments from exit to anchor (..., m, 3) [m]: ``L_i = p + R b_i - a_i``
        (eq. 6) for a fixed exit point, ``A_i - E_i`` from the pulley's exit point ``E_i``."""
        return self.routing(pose).straight

    def cable_lengths(self, pose) -> torch.Tensor:
        """Elongated cable lengths: ``l_i = |p + R b_i - a_i|`` (eq. 7) for a fixed exit point;
        over a swivel pulley the arc wrapped on it plus the straight segment, from the entry
        point ``D_i`` (``r (pi - psi) + |A - E|``, :mod:`cdpr_fk.model.pulleys`).

        Args:
            pose: ``(..., 6)`` [m, rad].

        Returns:
            ``(..., m)`` [m].
        """
        return self.routing(pose).length

    def cable_exit_points(self, pose) -> torch.Tensor:
        """Where each cable leaves the frame (..., m, 3) [m]: ``a_i`` (fixed), ``E_i`` (pulley)."""
        return self.routing(pose).exit

    def swivel_angles(self, pose) -> torch.Tensor:
        """Swivel angles ``sigma_i = atan2(j . d, i . d)`` of the pulleys (..., m) [rad] (what a
        pulley encoder reads); ``NaN`` for cables with a fixed exit point."""
        return self._pulley_values(pose, "swivel")

    def tangency_angles(self, pose) -> torch.Tensor:
        """Tangency angles ``psi_i`` of the pulleys (..., m) [rad]; ``NaN`` for fixed exits."""
        return self._pulley_values(pose, "tangency")

    def _pulley_values(self, pose, field: str) -> torch.Tensor:
        if self.pulleys is None:
            raise ValueError(f"{field} angles: this robot has no swivel pulleys (pulleys: null)")
        routing = self.routing(pose)
        out = torch.full_like(routing.length, float("nan"))
        out[..., self.pulleys.index] = getattr(routing, field)
        return out

    def unstrained_lengths(self, pose, tensions) -> torch.Tensor:
        """Inverse geometrico-static map ``xi(s, t)``: unstrained (encoder) lengths (eq. 7 + 3/23).

        Args:
            pose: ``(..., 6)`` [m, rad].
            tensions: ``(..., m)`` [N].

        Returns:
            ``(..., m)`` unstrained lengths ``l_a`` [m].
        """
        t = self.check_per_cable(tensions, "tensions")
        return self.cable.unstrained(self.cable_lengths(pose), t)

    # ------------------------------------------------------------------ statics
    def wrench_matrix(self, pose) -> torch.Tensor:
        """Homogenized wrench matrix ``W(s)`` (eq. 5), column i ``[u_i ; (R b_i x u_i) / r]``
        (``u_i`` the direction of the straight segment, also over a pulley).

        Static equilibrium (eq. 4) reads ``W(s) t = w_e``.

        Args:
            pose: ``(..., 6)`` [m, rad].

        Returns:
            ``(..., 6, m)`` (dimensionless).
        """
        rb, routing = self._routing(self.check_pose(pose))
        return wrench_rows(rb, routing.direction, self._r).transpose(-1, -2)

    def gravity_wrench(self, pose) -> torch.Tensor:
        """Physical gravity wrench on the platform, base frame, about P.

        ``f = (0, 0, -m g)``, ``tau = (R c) x f`` with ``c`` the platform-frame centre of mass.

        Args:
            pose: ``(..., 6)`` [m, rad].

        Returns:
            ``(..., 6)`` [N, N·m].
        """
        s = self.check_pose(pose)
        f = torch.zeros(s.shape[:-1] + (3,), dtype=s.dtype, device=s.device)
        f[..., 2] = -self.weight
        if self.com_at_origin:
            return torch.cat([f, torch.zeros_like(f)], dim=-1)
        return torch.cat(
            [f, gravity_torque(rotation_matrix(s[..., 3:]), self.com, self.weight)], dim=-1
        )

    def homogenize(self, wrench) -> torch.Tensor:
        """Homogenize a physical wrench: ``w_e = (f, tau / r)`` (eq. 5 text).

        Args:
            wrench: ``(..., 6)`` [N, N·m].

        Returns:
            ``(..., 6)`` [N].
        """
        w = self.check_wrench(wrench)
        return torch.cat([w[..., :3], w[..., 3:] / self._r], dim=-1)

    def dehomogenize(self, wrench) -> torch.Tensor:
        """Inverse of :meth:`homogenize`: ``(f, r tau_h)`` (..., 6) [N, N·m]."""
        w = self.check_wrench(wrench)
        return torch.cat([w[..., :3], w[..., 3:] * self._r], dim=-1)


_ARGUMENTS = (
    "exit_points",
    "anchor_points",
    "mass",
    "cable",
    "com",
    "tension_bounds",
    "characteristic_length",
    "gravity",
    "markers",
    "pulleys",
    "sensors",
    "sensor_offsets",
    "name",
    "inertia",
    "dtype",
    "device",
)
