"""Sensor residual blocks of a multi-sensor FK: load cells, swivel encoders, inclinometer, yaw.

A real robot measures more than its cable lengths. Each sensor adds a block of residuals to the
objective of eq. 10 (:class:`~cdpr_fk.model.objective.FKObjective`), the model's prediction minus
the reading divided by the sensor's standard deviation ``sigma_s``, and scaled so that the blocks
keep eq. 10's relative weights: the lengths block ``(l_hat - xi) / r`` is a length sensor of
deviation ``sigma_l`` scaled by ``sigma_l / r``, so every sensor block is

.. math:: \\rho_s = \\frac{\\sigma_\\ell}{r} \\cdot \\frac{h_s(s, t) - z_s}{\\sigma_s}

(``sigma_l = sensors["lengths"]``; with it the equilibrium block of weight ``mu`` acts like a
force sensor of deviation ``m_E g sigma_l / (r sqrt(mu))``: equilibrium is held far tighter than
any load cell). With more residuals than unknowns the minimum is not zero; its value per sensor,
``chi^2 / k``, says which sensor disagrees (:func:`sensor_fit`).

Sensors, their block names, what they read and the model ``h_s``:

* ``load_cells`` ``(m,)`` [N]: the cable tensions, ``h = t``.
* ``swivels`` ``(P,)`` [rad], the pulley cables in cable order: the swivel angles
  ``sigma_i = atan2(j . d, i . d)`` (:mod:`cdpr_fk.model.pulleys`); residuals wrapped to
  ``[-pi, pi)``.
* ``inclinometer`` ``(2,)`` [rad]: roll and pitch of the platform from the direction of gravity
  in the platform frame ``g = R^T e_z`` (what an inclinometer or IMU senses), with the tilt
  formulas ``roll = atan2(g_y, g_z)``, ``pitch = atan2(-g_x, sqrt(g_y^2 + g_z^2))``; for
  ``R = Rz(psi) Ry(theta) Rx(phi)`` these are exactly ``phi`` and ``theta``, for another
  convention they are not its angles, which is why the sensor is modelled by ``g``.
* ``yaw`` ``(1,)`` [rad]: heading ``atan2(R_10, R_00)`` (an IMU's yaw relative to the base
  frame's x axis, zeroed at a level home pose); wrapped.

Default standard deviations (:data:`SENSOR_DEFAULTS`, overridden by a robot's ``sensors:``
config): lengths 2 mm, swivels 0.5°, inclinometer 0.3°, yaw 1°, load cells 15 N — the size of
the systematic disagreement of each sensor with the model on a real swivel-pulley robot, which
dominates their noise.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from .checks import (
    OFFSET_FIELDS,
    SENSOR_DEFAULTS,
    SENSOR_UNITS,
    check_sensor_offsets,
    check_sensor_std,
)
from .kinematics import anchor_derivatives, pose_geometry
from .objective import as_objective, equilibrium_std
from .rotation import rotation_and_derivatives, wrap_angle
from .sag_evaluation import exit_tensions, sag_misfit
from .shapes import broadcast_shapes

__all__ = [
    "SENSORS",
    "SENSOR_BLOCKS",
    "SENSOR_DEFAULTS",
    "SENSOR_UNITS",
    "Inclinometer",
    "LoadCells",
    "SwivelEncoders",
    "Yaw",
    "OFFSET_FIELDS",
    "check_sensor_names",
    "check_sensor_offsets",
    "check_sensor_std",
    "corrected_readings",
    "raw_readings",
    "sensor_blocks",
    "sensor_fit",
]

SENSORS = ("swivels", "inclinometer", "yaw", "load_cells")
"""The sensors that can be added to the lengths, in the order of their blocks."""


class _Block:
    """Shared part of the sensor blocks: the name, the weight and the measurement check."""

    name = ""

    def size(self, robot) -> int:  # pragma: no cover - every block overrides it
        raise NotImplementedError

    def weight(self, robot) -> float:
        """``(sigma_l / r) / sigma_s``: this block's scale in the objective."""
        std = robot.sensor_std
        return std["lengths"] / robot.characteristic_length / std[self.name]

    def measurement(self, robot, value) -> torch.Tensor:
        """``value`` as a ``(..., k)`` tensor; ``ValueError`` naming the sensor otherwise."""
        z = robot.as_tensor(value, self.name)
        k = self.size(robot)
        if z.ndim == 0 or z.shape[-1] != k:
            raise ValueError(
                f"{self.name} measurements must have shape (..., {k}), got {tuple(z.shape)}"
            )
        return z

    def evaluate(self, robot, pose, tensions, measurement, jacobian: bool):
        """``(rho (..., k), d rho / d(s, t) (..., k, 6 + m) or None)``; see the module."""
        s = robot.check_pose(pose)
        t = robot.check_per_cable(tensions, "tensions")
        z = self.measurement(robot, measurement)
        value, grad = self.predict(robot, s, t, jacobian)
        c = self.weight(robot)
        rho = c * self.difference(value, z)
        if not jacobian:
            return rho, None
        batch = broadcast_shapes(rho.shape[:-1], grad.shape[:-2])
        return rho.expand(batch + rho.shape[-1:]), (c * grad).expand(batch + grad.shape[-2:])

    angular = False  # readings are angles: differences wrapped to [-pi, pi)

    def difference(self, value, z):
        """Model minus reading, in sensor units (wrapped for angles)."""
        return wrap_angle(value - z) if self.angular else value - z

    def predict(self, robot, s, t, jacobian):  # pragma: no cover - every block overrides it
        raise NotImplementedError


class LoadCells(_Block):
    """Load cells on the cables: ``h = t`` [N], ``m`` residuals."""

    name = "load_cells"

    def size(self, robot) -> int:
        return robot.num_cables

    def predict(self, robot, s, t, jacobian):
        m = robot.num_cables
        if not jacobian:
            return t, None
        eye = torch.eye(m, dtype=t.dtype, device=t.device)
        grad = torch.cat([torch.zeros(m, 6, dtype=t.dtype, device=t.device), eye], -1)
        return t, grad.expand(s.shape[:-1] + grad.shape)


class SwivelEncoders(_Block):
    """Encoders on the swivel axes of the pulleys: ``h = sigma_i`` [rad], one per pulley."""

    name = "swivels"
    angular = True

    def size(self, robot) -> int:
        if robot.pulleys is None:
            raise ValueError("swivels: this robot has no swivel pulleys (pulleys: null)")
        return len(robot.pulleys.index)

    def predict(self, robot, s, t, jacobian):
        self.size(robot)
        _, _, routing, drb = pose_geometry(robot, s, derivatives=jacobian)
        if not jacobian:
            return routing.swivel, None
        da = anchor_derivatives(drb).index_select(-3, robot.pulleys.index)  # (..., P, 6, 3)
        dsig = (da @ routing.swivel_grad[..., None])[..., 0]  # (..., P, 6)
        zeros = torch.zeros(dsig.shape[:-1] + (robot.num_cables,), dtype=s.dtype, device=s.device)
        return routing.swivel, torch.cat([dsig, zeros], -1)


def _tilt(g: torch.Tensor):
    """Roll and pitch (..., 2) [rad] of a gravity direction ``g`` (..., 3) in the platform frame,
    and their derivatives with respect to ``g`` (..., 2, 3)."""
    gx, gy, gz = g.unbind(-1)
    hyz = gy * gy + gz * gz
    h = torch.sqrt(hyz)
    roll = torch.atan2(gy, gz)
    pitch = torch.atan2(-gx, h)
    zero = torch.zeros_like(gx)
    d_roll = torch.stack([zero, gz / hyz, -gy / hyz], -1)
    n2 = gx * gx + hyz
    d_pitch = torch.stack([-h / n2, gx * gy / (h * n2), gx * gz / (h * n2)], -1)
    return torch.stack([roll, pitch], -1), torch.stack([d_roll, d_pitch], -2)


def _rotations(robot, s):
    """``[R, dR/dphi, dR/dtheta, dR/dpsi]`` (..., 4, 3, 3), shared with the pulley model's
    evaluation of the same poses when it has one."""
    if robot.pulleys is not None:
        return pose_geometry(robot, s, derivatives=True)[0]
    return rotation_and_derivatives(s[..., 3:])


class Inclinometer(_Block):
    """An inclinometer or IMU on the platform: roll and pitch of ``g = R^T e_z`` [rad]."""

    name = "inclinometer"
    angular = True

    def size(self, robot) -> int:
        return 2

    def predict(self, robot, s, t, jacobian):
        rots = _rotations(robot, s)  # (..., 4, 3, 3)
        g = rots[..., 2, :]  # rows z of R, R' ...: (R^T e_z) and its angle derivatives
        tilt, d_tilt = _tilt(g[..., 0, :])
        if not jacobian:
            return tilt, None
        d_ang = d_tilt @ g[..., 1:, :].transpose(-1, -2)  # (..., 2, 3 angles)
        pad = (3, robot.num_cables)
        return tilt, torch.nn.functional.pad(d_ang, pad)


class Yaw(_Block):
    """Yaw of the platform, ``atan2(R_10, R_00)`` [rad] (an IMU's heading)."""

    name = "yaw"
    angular = True

    def size(self, robot) -> int:
        return 1

    def predict(self, robot, s, t, jacobian):
        rots = _rotations(robot, s)
        r00, r10 = rots[..., 0, 0, 0], rots[..., 0, 1, 0]
        yaw = torch.atan2(r10, r00)[..., None]
        if not jacobian:
            return yaw, None
        h = r00 * r00 + r10 * r10
        d = (r00[..., None] * rots[..., 1:, 1, 0] - r10[..., None] * rots[..., 1:, 0, 0]) / h[
            ..., None
        ]
        return yaw, torch.nn.functional.pad(d, (3, robot.num_cables))[..., None, :]


SENSOR_BLOCKS = {cls.name: cls for cls in (SwivelEncoders, Inclinometer, Yaw, LoadCells)}
"""The sensor block class of each sensor name."""


def sensor_blocks(names: Sequence[str]) -> list:
    """The residual blocks of sensors ``names`` (any of :data:`SENSORS`), in the fixed order of
    :data:`SENSORS` whatever the order of ``names`` (so one set of sensors is one objective).

    Raises:
        ValueError: an unknown or repeated sensor name.
    """
    names = check_sensor_names(names)
    return [SENSOR_BLOCKS[n]() for n in SENSORS if n in names]


def check_sensor_names(names, prefix: str = "") -> list[str]:
    """``names`` as a list of known (:data:`SENSORS`), distinct sensor names.

    Raises:
        ValueError: an unknown or repeated name (the message starts with ``prefix``).
    """
    names = list(names)
    unknown = [n for n in names if n not in SENSORS]
    if unknown:
        raise ValueError(f"{prefix}unknown sensor(s) {unknown} (known: {list(SENSORS)})")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"{prefix}sensor(s) {twice} named more than once")
    return names


def sensor_fit(objective, pose, tensions, lengths, sensors=None, wrench=None, forces=None):
    """How well an answer fits each sensor: residuals in sensor units and ``chi^2 / k``.

    Args:
        objective: the :class:`~cdpr_fk.model.objective.FKObjective` the answer minimised (its
            robot; its ``mu``, the equilibrium weight, sets the equilibrium's effective
            deviation, module docstring), or a :class:`~cdpr_fk.model.robot.CableRobot` for
            its default objective; pose ``(..., 6)`` [m, rad]; tensions ``(..., m)`` [N];
            lengths the measured unstrained lengths ``(..., m)`` [m].
        sensors: the other sensors' readings by name (as for the objective), or ``None``.
        wrench: physical ``(..., 6)`` [N, N·m] or ``None`` (gravity).
        forces: for a robot with sagging cables, the answer's ``(H, V)`` ``(..., m, 2)`` [N]
            (:class:`~cdpr_fk.FKResult`'s ``cable_forces``): the lengths' residual is then the
            catenaries' chord miss [m], the load cells' model the tension at the exit
            (:func:`_sag_fit`); ``tensions`` is not read.

    Returns:
        ``{name: (residual (..., k), chi2 (...))}`` for ``"lengths"`` (``xi(s, t) - l_hat`` [m]),
        ``"equilibrium"`` (``W t - w_e`` [N], homogenized) and each sensor (model minus reading,
        [rad] or [N]); ``chi2`` is ``mean_k (residual / sigma)^2`` with the robot's deviations
        (for the equilibrium ``m_E g sigma_l / (r sqrt(mu))``).
    """
    objective = as_objective(objective)
    if objective.sagging:
        return _sag_fit(objective, pose, forces, lengths, sensors, wrench)
    robot, mu = objective.robot, objective.mu
    s = robot.check_pose(pose)
    t = robot.check_per_cable(tensions, "tensions")
    lhat = robot.check_per_cable(lengths, "lengths")
    std = robot.sensor_std
    w = robot.gravity_wrench(s) if wrench is None else robot.check_wrench(wrench)
    eq = (robot.wrench_matrix(s) @ t[..., None])[..., 0] - robot.homogenize(w)
    sigma_eq = equilibrium_std(robot, mu)
    out = {
        "lengths": (robot.unstrained_lengths(s, t) - lhat, std["lengths"]),
        "equilibrium": (eq, sigma_eq),
    }
    for block in sensor_blocks(tuple(sensors or ())):
        z = block.measurement(robot, sensors[block.name])
        out[block.name] = (
            block.difference(block.predict(robot, s, t, False)[0], z),
            std[block.name],
        )
    return {k: (r, ((r / sigma) ** 2).mean(-1)) for k, (r, sigma) in out.items()}


def _sag_fit(objective, pose, forces, lengths, sensors, wrench):
    """:func:`sensor_fit` of a sagging robot's answer (forces ``(..., m, 2)`` ``(H, V)`` [N]):
    the chord miss [m] (:func:`~cdpr_fk.model.sag_evaluation.sag_misfit`), the equilibrium of
    the catenaries' forces [N, homogenized], the load cells against the exit tension, the
    inclinometer and yaw against their functions of the pose."""
    robot, mu = objective.robot, objective.mu
    if forces is None:
        raise ValueError("sensor_fit of a sagging robot needs the answer's forces= (H, V)")
    f = robot.as_tensor(forces, "forces")
    flat = torch.cat([f[..., 0], f[..., 1]], -1)  # (..., 2m): H then V
    s, lhat, std = (
        robot.check_pose(pose),
        robot.check_per_cable(lengths, "lengths"),
        robot.sensor_std,
    )
    miss = sag_misfit(robot, s, f, lhat, wrench)[0]
    eq = objective.equilibrium(s, flat, wrench, jacobian=False)[0] * robot.weight
    out = {"lengths": (miss, std["lengths"]), "equilibrium": (eq, equilibrium_std(robot, mu))}
    for block in sensor_blocks(tuple(sensors or ())):
        z = block.measurement(robot, sensors[block.name])
        if block.name == "load_cells":
            value = exit_tensions(robot, flat, lhat, False)[0]
        else:  # the inclinometer, the yaw: the pose alone (FKObjective refuses the swivels)
            value = block.predict(robot, s, None, False)[0]
        out[block.name] = (block.difference(value, z), std[block.name])
    return {k: (r, ((r / sigma) ** 2).mean(-1)) for k, (r, sigma) in out.items()}


def corrected_readings(robot, lengths, sensors=None):
    """Raw readings corrected by the robot's ``sensor_offsets`` (:data:`OFFSET_FIELDS`): what the
    model sees, ``lengths + offset`` [m], ``swivels + offset`` and ``inclinometer + offset``
    [rad], ``load_cells x (1 + gain)`` [N]; the yaw has no offset.

    Args:
        robot: the model; lengths: raw ``(..., m)`` [m], or ``None`` (only the sensors);
            sensors: raw readings by name (``swivels`` ``(..., P)``, ``inclinometer``
            ``(..., 2)``, ``yaw`` ``(..., 1)``, ``load_cells`` ``(..., m)``), or ``None``.

    Returns:
        ``(lengths, sensors)`` as the model sees them (inputs returned as they are when the
        robot has no offsets). :func:`raw_readings` is the inverse.
    """
    return _offset_readings(robot, lengths, sensors, inverse=False)


def raw_readings(robot, lengths, sensors=None):
    """The raw readings that :func:`corrected_readings` turns into these model values: the
    inverse correction ``lengths - offset`` [m], ``swivels - offset``, ``inclinometer - offset``
    [rad], ``load_cells / (1 + gain)`` [N] (what the instruments of a robot with these
    ``sensor_offsets`` read; the simulator writes them).

    Args and returns: as :func:`corrected_readings`, model values in, raw readings out.
    """
    return _offset_readings(robot, lengths, sensors, inverse=True)


def _offset_readings(robot, lengths, sensors, inverse: bool):
    """The offset correction (``inverse=False``) or its inverse, once for both directions."""
    off = robot.sensor_offsets
    lengths = None if lengths is None else robot.as_tensor(lengths, "lengths")
    if not any(any(v) for v in off.values()):
        return lengths, sensors
    tensor = robot.as_tensor
    sign = -1.0 if inverse else 1.0
    out = dict(sensors or {})
    if lengths is not None:
        lengths = lengths + sign * tensor(off["lengths"])
    if "swivels" in out and robot.pulleys is not None:
        swivel = tensor(off["swivels"])[robot.pulleys.index]
        out["swivels"] = tensor(out["swivels"]) + sign * swivel
    if "inclinometer" in out:
        out["inclinometer"] = tensor(out["inclinometer"]) + sign * tensor(off["inclinometer"])
    if "load_cells" in out:
        scale = 1.0 + tensor(off["load_cell_gains"])
        cells = tensor(out["load_cells"])
        out["load_cells"] = cells / scale if inverse else cells * scale
    return lengths, (out if sensors is not None else None)
