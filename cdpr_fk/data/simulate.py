"""A realistic hardware recording, simulated (paper §7 set-up): what ``load_recording`` reads.

The "true" robot is the nominal one with its exit points perturbed (calibration error) and a
drum-to-exit length ``H`` in its cables (eq. 23). At random positions near the frame centre the
platform hangs in gravity equilibrium (IGSP, eq. 4, on the true robot); the encoders report the
unstrained lengths ``xi(s, t)`` of the true robot (optionally quantized), the laser tracker the
marker positions with noise ``sigma = a + b d`` (``d`` the distance to the tracker), the load
cells the tensions with noise, and the other sensors of :mod:`cdpr_fk.model.sensors` their
model's readings at the true pose with noise: the swivel encoders of a robot with swivel pulleys
(``swivel_i``), an inclinometer (``incl_roll, incl_pitch``: the tilt of ``g = R^T e_z``) and,
when asked for, a yaw sensor (``incl_yaw``). Every random draw comes from one seeded generator.

The columns are RAW readings, as a real robot's instruments give them: for a robot with
``sensor_offsets`` (its calibration, ``model value = raw + offset``) the encoders, swivels and
inclinometer read the model's value less the offset and the load cells the tension divided by
``1 + gain`` (:func:`~cdpr_fk.model.sensors.raw_readings`, the inverse of the correction that
:func:`~cdpr_fk.data.load_recording` applies), so that loading the simulation of a calibrated
robot with that robot gives back the model's values.

A robot with sagging cables (:class:`~cdpr_fk.model.SaggingCable`) is simulated with its own
model: the equilibria are the sag IK's (:func:`~cdpr_fk.model.sag_igsp.sag_inverse_kinematics`:
for ``m < 6`` roll and pitch solved at the given position and yaw), the encoders read the
catenaries' unstrained lengths, the load cells the tension at the exit ``|(H, V + w L_c)|`` and
the inclinometer and yaw their functions of the pose; swivel pulleys are refused with a sagging
cable, so there are no swivel columns.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import torch

from ..model import (
    POSE_CONVENTIONS,
    CableRobot,
    ElasticCable,
    RigidCable,
    SaggingCable,
    convert_angles,
    inverse_geometrico_static,
    sensor_blocks,
    tension_bound_violations,
)
from ..model.igsp import positions_and_yaw
from ..model.sag_evaluation import is_sagging
from ..model.sag_igsp import sag_inverse_kinematics
from ..model.sensors import raw_readings
from .paths import frame_centre

__all__ = ["SimulatedRecording", "simulate_recording", "perturbed_robot"]

log = logging.getLogger(__name__)

# The paper's instruments (§7): Leica AT901-MR laser tracker +-(10 um + 5 um/m), FUTEK LSB205
# load cells +-2 N. The "+-" figures are used as one standard deviation per coordinate.
TRACKER_NOISE = (10e-6, 5e-6)  # (a [m], b [m/m])
TENSION_NOISE = 2.0  # [N]
# Swivel encoders and inclinometer: 0.02 deg, the noise of the real swivel-pulley robot's
# sensors at a static pose (their disagreement with the model is larger, and systematic).
ANGLE_NOISE = math.radians(0.02)  # [rad]


@dataclass
class SimulatedRecording:
    """What :func:`simulate_recording` made.

    Attributes:
        table: the recording as written (one row per pose).
        path: where it was written (``None`` if not written).
        poses: ``(N, 6)`` true poses [m, rad]; tensions: ``(N, m)`` true tensions [N] (for
            sagging cables at the platform end; the load cells read those at the exit,
            ``sensors["load_cells"]``).
        true_robot: the robot that made the data (perturbed exit points, drum length).
        sensors: the noise-free model values of the sensors (the sensor models of
            :mod:`cdpr_fk.model.sensors` at the true poses and tensions of ``true_robot``):
            what :func:`~cdpr_fk.data.load_recording` returns once the robot's
            ``sensor_offsets`` have corrected the raw columns (the columns themselves are the
            raw readings, these less the offsets, plus noise), keyed by sensor name:
            ``"load_cells"`` ``(N, m)`` [N], ``"swivels"`` ``(N, P)``, ``"inclinometer"``
            ``(N, 2)``, ``"yaw"`` ``(N, 1)`` [rad].
        velocities: for a swing (:func:`~cdpr_fk.data.simulate_swing`) the true velocities
            ``(N, 6)``: the centre of mass's [m/s] and the angular velocity [rad/s], base
            frame; ``None`` for poses at rest.
        forces: for sagging cables the true ``(H, V)`` ``(N, m, 2)`` [N] of each catenary on
            the platform; ``None`` otherwise.
    """

    table: pd.DataFrame
    path: Path | None
    poses: torch.Tensor
    tensions: torch.Tensor
    true_robot: CableRobot
    sensors: dict[str, torch.Tensor] | None = None
    velocities: torch.Tensor | None = None
    forces: torch.Tensor | None = None


def perturbed_robot(
    robot: CableRobot,
    calibration_error: float = 0.0,
    drum_length: float | Sequence[float] = 0.0,
    generator: torch.Generator | None = None,
) -> CableRobot:
    """The robot with exit points moved by ``N(0, calibration_error^2)`` per coordinate [m] and
    cables with drum-to-exit length ``H = drum_length`` [m] (eq. 23; an elastic or sagging
    cable)."""
    if not (math.isfinite(calibration_error) and calibration_error >= 0):
        raise ValueError(f"calibration_error must be >= 0 [m], got {calibration_error!r}")
    a = robot.exit_points.cpu()
    if calibration_error > 0:
        a = a + calibration_error * torch.randn(a.shape, generator=generator, dtype=a.dtype)
    cable = robot.cable
    if isinstance(cable, SaggingCable):
        cable = SaggingCable(
            cable.youngs_modulus,
            cable.diameter,
            cable.linear_density,
            drum_length,
            cable.axial_stiffness,
        )
    elif isinstance(cable, ElasticCable):
        cable = ElasticCable(
            cable.youngs_modulus, cable.diameter, drum_length, cable.axial_stiffness
        )
    elif isinstance(cable, RigidCable):
        if torch.as_tensor(drum_length).abs().max() > 0:
            raise ValueError("drum_length needs an elastic cable (eq. 23); the robot's is rigid")
    return robot.replace(exit_points=a, cable=cable, name=f"{robot.name or 'robot'} (true)")


@dataclass
class _Equilibria:
    """Static equilibria of the true robot: poses (N, 6) [m, rad], tensions (N, m) [N] (the
    platform end for sagging cables), the encoders' unstrained lengths (N, m) [m], what the
    load cells read (N, m) [N] (the exit for sagging cables), the sag forces ``(H, V)``
    (N, m, 2) [N] or ``None``, which rows converged (N,) and a message."""

    poses: torch.Tensor
    tensions: torch.Tensor
    lengths: torch.Tensor
    cells: torch.Tensor
    forces: torch.Tensor | None
    converged: torch.Tensor
    message: str

    def rows(self, keep: torch.Tensor) -> _Equilibria:
        """The rows ``keep`` (a mask or indices)."""
        pick = {
            k: None if v is None else v[keep]
            for k, v in self.__dict__.items()
            if torch.is_tensor(v) or v is None
        }
        return _Equilibria(**pick, message=self.message)

    def in_bounds(self, robot) -> torch.Tensor:
        """Converged rows with both ends' tensions within the robot's bounds (N,)."""
        ok = self.converged.clone()
        for t in (self.tensions, self.cells):
            slack, over = tension_bound_violations(robot, t)
            ok &= ~slack & ~over
        return ok


def _static_equilibria(true_robot, positions, yaw) -> _Equilibria:
    """The gravity equilibria at ``positions`` (N, 3) [m] with ``yaw`` [rad]: the IGSP (eq. 4)
    for straight cables, the sag IK for sagging ones (roll and pitch solved for ``m < 6``)."""
    if not is_sagging(true_robot):
        sol = inverse_geometrico_static(true_robot, positions, yaw=yaw)
        lengths = true_robot.unstrained_lengths(sol.poses, sol.tensions)
        return _Equilibria(
            sol.poses, sol.tensions, lengths, sol.tensions, None, sol.converged, sol.message
        )
    pos, psi = positions_and_yaw(true_robot, positions, yaw)  # (the IGSP's checks)
    zeros = torch.zeros_like(psi)
    ik = sag_inverse_kinematics(true_robot, torch.stack([*pos.unbind(-1), zeros, zeros, psi], -1))
    m = true_robot.num_cables
    forces = torch.stack([ik.forces[:, :m], ik.forces[:, m:]], -1)
    message = f"sag IK: {int(ik.converged.sum())} of {len(ik.converged)} rows converged"
    return _Equilibria(
        ik.poses, ik.tensions, ik.lengths, ik.exit_tensions, forces, ik.converged, message
    )


def _sample_poses(true_robot, num_poses, region, z_range, yaw_range, gen, max_tries=50):
    """``num_poses`` gravity-equilibrium poses with tensions inside the bounds."""
    cx, cy = frame_centre(true_robot)
    ext = true_robot.exit_points.amax(0) - true_robot.exit_points.amin(0)
    found = []
    have = 0
    for _ in range(max_tries):
        k = 4 * num_poses
        u = torch.rand(k, 4, generator=gen, dtype=torch.float64)
        pos = torch.stack(
            [
                cx + region * float(ext[0]) * (u[:, 0] - 0.5),
                cy + region * float(ext[1]) * (u[:, 1] - 0.5),
                z_range[0] + (z_range[1] - z_range[0]) * u[:, 2],
            ],
            -1,
        )
        yaw = yaw_range * (2 * u[:, 3] - 1)
        eq = _static_equilibria(true_robot, pos, yaw)
        ok = eq.in_bounds(true_robot)
        found.append(eq.rows(ok))
        have += int(ok.sum())
        if have >= num_poses:
            return _concat(found).rows(slice(0, num_poses))
    t_min, t_max = true_robot.tension_bounds
    raise ValueError(
        f"found only {have} of {num_poses} equilibrium poses with tensions in [{t_min}, {t_max}] N"
        f" in region={region}, z_range={tuple(z_range)}: shrink the region or change z_range"
    )


def _concat(parts: list[_Equilibria]) -> _Equilibria:
    """The rows of ``parts`` one after the other."""
    first = parts[0]
    fields = {
        k: None if v is None else torch.cat([getattr(p, k) for p in parts])
        for k, v in first.__dict__.items()
        if torch.is_tensor(v) or v is None
    }
    return _Equilibria(**fields, message=first.message)


def _ground_truth_columns(
    true_robot, poses, ground_truth, tracker_noise, tracker_position, gen, convention="zyx"
):
    """Marker columns (laser tracker noise ``a + b d``), pose columns (angles in
    ``convention``), or none."""
    a_noise, b_noise = (float(v) for v in tracker_noise)
    columns: dict[str, torch.Tensor] = {}
    if ground_truth == "markers":
        mk = true_robot.markers
        q = poses[:, None, :3] + mk @ true_robot.rotation(poses).transpose(-1, -2)  # (N, K, 3)
        tracker = torch.as_tensor(tracker_position, dtype=q.dtype)
        sigma = a_noise + b_noise * torch.linalg.vector_norm(q - tracker, dim=-1, keepdim=True)
        q = q + sigma * torch.randn(q.shape, generator=gen, dtype=q.dtype)
        for k in range(mk.shape[0]):
            for j, axis in enumerate("xyz"):
                columns[f"marker_{k + 1}_{axis}"] = q[:, k, j]
    elif ground_truth == "pose":
        angles = convert_angles(poses[:, 3:], "zyx", convention)
        names = ("phi", "theta", "psi") if convention == "zyx" else ("a", "b", "c")
        for j, name in enumerate(("x", "y", "z")):
            columns[name] = poses[:, j]
        for j, name in enumerate(names):
            columns[name] = angles[:, j]
    return columns


def _sensor_names(robot: CableRobot, sensors) -> list[str]:
    """The sensors to write: ``sensors``, or by default the load cells, the inclinometer and
    (for a robot with pulleys) the swivels; ``ValueError`` for an unknown or unusable one."""
    if sensors is None:
        names = ["load_cells", "inclinometer"] + (["swivels"] if robot.pulleys is not None else [])
    elif isinstance(sensors, str):
        raise ValueError(f"sensors must be null or a list of sensor names, got {sensors!r}")
    else:
        names = list(sensors)
    names = [b.name for b in sensor_blocks(names)]  # ValueError: unknown or repeated names
    if "swivels" in names and robot.pulleys is None:
        raise ValueError(
            f"sensors: 'swivels' needs a robot with swivel pulleys; {robot.name or 'the robot'}"
            " has none"
        )
    return names


def _sensor_columns(true_robot, poses, tensions, names, noise, gen):
    """The sensor columns (raw readings: the model's values at the true poses less the robot's
    ``sensor_offsets``, :func:`~cdpr_fk.model.sensors.raw_readings`, plus the instruments'
    noise) and the noise-free model values; ``tensions`` (N, m) [N] are what the load cells
    read (at the exit for sagging cables).

    The load-cell noise is drawn first (then the swivels, the inclinometer, the yaw), so that a
    recording without the other sensors draws what it always drew.
    """
    columns: dict[str, torch.Tensor] = {}
    readings: dict[str, torch.Tensor] = {}
    m = true_robot.num_cables
    headers = {
        "load_cells": [f"t_{i + 1}" for i in range(m)],
        "swivels": None
        if true_robot.pulleys is None
        else [f"swivel_{i + 1}" for i in true_robot.pulleys.index.tolist()],
        "inclinometer": ["incl_roll", "incl_pitch"],
        "yaw": ["incl_yaw"],
    }
    blocks = {b.name: b for b in sensor_blocks(names)}
    for name in ("load_cells", "swivels", "inclinometer", "yaw"):
        if name in blocks:
            readings[name] = blocks[name].predict(true_robot, poses, tensions, False)[0]
    _, raw = raw_readings(true_robot, None, readings)
    for name, value in raw.items():
        noisy = value + noise[name] * torch.randn(value.shape, generator=gen, dtype=value.dtype)
        columns.update({c: noisy[:, j] for j, c in enumerate(headers[name])})
    return columns, readings


def _write(table: pd.DataFrame, path: Path) -> Path:
    """Write ``table`` as parquet (``.parquet``, ``.pq``) or CSV (round-trip floats)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() in (".parquet", ".pq"):
        table.to_parquet(path, index=False)
    else:
        table.to_csv(path, index=False)
    return path


_NOISE_OPTIONS = {
    "load_cells": "tension_noise",
    "swivels": "swivel_noise",
    "inclinometer": "inclinometer_noise",
    "yaw": "yaw_noise",
}


def _equilibria(true_robot, positions, yaw, sampling, gen) -> _Equilibria:
    """The equilibria at ``positions`` (with ``yaw``), else ``sampling = (num_poses, region,
    z_range, yaw_range)`` random ones."""
    if positions is None:
        return _sample_poses(true_robot, *sampling, gen)
    eq = _static_equilibria(true_robot, positions, yaw)
    if not bool(eq.converged.all()):
        raise ValueError(
            f"positions: no equilibrium at rows "
            f"{(~eq.converged).nonzero().flatten().tolist()}: {eq.message}"
        )
    return eq


def _check_convention(pose_convention) -> None:
    """``ValueError`` unless ``pose_convention`` is one of :data:`POSE_CONVENTIONS`."""
    if pose_convention not in POSE_CONVENTIONS:
        raise ValueError(
            f"pose_convention must be one of {list(POSE_CONVENTIONS)}, got {pose_convention!r}"
        )


def _length_columns(true_robot, poses, tensions, encoder_resolution, sample_period, lengths=None):
    """The ``time`` [s] and raw encoder ``l_i`` [m] columns: the unstrained lengths (``lengths``
    (N, m) [m], else those of ``poses`` (N, 6) and ``tensions`` (N, m)) less the robot's
    ``sensor_offsets.lengths`` (:func:`~cdpr_fk.model.sensors.raw_readings`), rounded to
    ``encoder_resolution``."""
    if lengths is None:
        lengths = true_robot.unstrained_lengths(poses, tensions)
    lengths, _ = raw_readings(true_robot, lengths)
    if encoder_resolution > 0:
        lengths = torch.round(lengths / encoder_resolution) * encoder_resolution
    columns = {"time": sample_period * torch.arange(len(lengths), dtype=torch.float64)}
    columns.update({f"l_{i + 1}": lengths[:, i] for i in range(true_robot.num_cables)})
    return columns


def _check_options(robot, num_poses, ground_truth, tracker_noise, encoder_resolution, noise):
    """``ValueError`` naming the first bad option of :func:`simulate_recording`."""
    if int(num_poses) != num_poses or num_poses < 1:
        raise ValueError(f"num_poses must be an integer >= 1, got {num_poses!r}")
    if ground_truth not in ("markers", "pose", "none"):
        raise ValueError(f"ground_truth must be 'markers', 'pose' or 'none', got {ground_truth!r}")
    if ground_truth == "markers" and robot.markers is None:
        raise ValueError(
            "ground_truth='markers' needs the robot's marker positions (config key 'markers:');"
            " set them or use ground_truth='pose'"
        )
    a_noise, b_noise = (float(v) for v in tracker_noise)
    for name, v in (
        ("tracker_noise", a_noise),
        ("tracker_noise", b_noise),
        *((_NOISE_OPTIONS[k], v) for k, v in noise.items()),
        ("encoder_resolution", encoder_resolution),
    ):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be >= 0, got {v!r}")


def simulate_recording(
    robot: CableRobot,
    output: str | Path | None = None,
    num_poses: int = 10,
    positions=None,
    yaw: float = 0.0,
    region: float = 0.3,
    z_range: Sequence[float] = (0.7, 1.5),
    yaw_range: float = 0.0,
    calibration_error: float = 0.0,
    drum_length: float | Sequence[float] = 0.0,
    tracker_noise: Sequence[float] = TRACKER_NOISE,
    tracker_position: Sequence[float] = (0.0, 0.0, 0.0),
    tension_noise: float = TENSION_NOISE,
    encoder_resolution: float = 0.0,
    ground_truth: str = "markers",
    sample_period: float = 1.0,
    seed: int = 0,
    sensors: Sequence[str] | None = None,
    swivel_noise: float = ANGLE_NOISE,
    inclinometer_noise: float = ANGLE_NOISE,
    yaw_noise: float = ANGLE_NOISE,
    pose_convention: str = "zyx",
) -> SimulatedRecording:
    """Simulate a hardware recording of ``robot`` (paper §7) and write it as CSV.

    Args:
        robot: the nominal robot (what the solvers will be given).
        output: file to write (``.csv`` or ``.parquet``); ``None`` writes nothing.
        num_poses: number of samples (the paper: 10).
        positions: ``(N, 3)`` positions [m] instead of random ones (with ``yaw`` [rad]); they
            must have an equilibrium (``ValueError`` otherwise).
        region: random positions fill this fraction of the frame's x / y extent about its centre.
        z_range: ``(z_min, z_max)`` [m] of the random positions.
        yaw_range: random yaw in ``[-yaw_range, yaw_range]`` [rad].
        calibration_error: std of the exit-point error of the true robot [m] (e.g. 0.003).
        drum_length: drum-to-exit length ``H`` [m] of the true robot's cables (eq. 23); give the
            solvers ``robot.cable.drum_length=H`` to model it.
        tracker_noise: ``(a, b)``: marker noise std ``a + b d`` [m], ``d`` the distance [m] to
            ``tracker_position``; ``(0, 0)`` for none. Default the paper's +-(10 um + 5 um/m).
        tension_noise: load-cell noise std [N] (default the paper's 2 N); 0 for none.
        encoder_resolution: lengths are rounded to multiples of this [m]; 0 for none.
        ground_truth: ``"markers"`` (marker columns; needs ``robot.markers``), ``"pose"`` (the
            exact pose columns) or ``"none"``.
        sample_period: the ``time`` column step [s].
        seed: seed of the one generator all draws use.
        sensors: the sensor columns to write (names of :data:`~cdpr_fk.model.SENSORS`):
            ``None`` writes the load cells ``t_i``, the inclinometer ``incl_roll, incl_pitch``
            and, for a robot with swivel pulleys, the swivel encoders ``swivel_i`` of its pulley
            cables; add ``"yaw"`` for ``incl_yaw``. ``"swivels"`` needs a robot with pulleys.
        swivel_noise, inclinometer_noise, yaw_noise: noise std of the swivel encoders, of the
            inclinometer's roll and pitch and of the yaw [rad] (default 0.02 deg); 0 for none.
        pose_convention: angles of the ``ground_truth="pose"`` columns: ``"zyx"`` writes
            ``phi, theta, psi`` (cdpr_fk's), ``"xyz"`` writes ``a, b, c`` (R = Rx Ry Rz).

    Returns:
        :class:`SimulatedRecording`.
    """
    noise = (tension_noise, swivel_noise, inclinometer_noise, yaw_noise)
    noise = dict(zip(_NOISE_OPTIONS, noise, strict=True))  # by sensor
    _check_options(robot, num_poses, ground_truth, tracker_noise, encoder_resolution, noise)
    _check_convention(pose_convention)
    names = _sensor_names(robot, sensors)
    gen = torch.Generator().manual_seed(int(seed))
    true_robot = perturbed_robot(robot, calibration_error, drum_length, gen)
    sampling = (int(num_poses), region, z_range, yaw_range)
    eq = _equilibria(true_robot, positions, yaw, sampling, gen)
    poses, t = eq.poses, eq.tensions
    columns = _length_columns(true_robot, poses, t, encoder_resolution, sample_period, eq.lengths)
    tracker = (tracker_noise, tracker_position)
    columns.update(
        _ground_truth_columns(true_robot, poses, ground_truth, *tracker, gen, pose_convention)
    )
    sensor_columns, readings = _sensor_columns(true_robot, poses, eq.cells, names, noise, gen)
    columns.update(sensor_columns)
    table = pd.DataFrame({k: v.cpu().numpy() for k, v in columns.items()})
    path = None if output is None else _write(table, Path(output))
    if path is not None:
        log.info("wrote %d samples of %s to %s", len(table), robot.name or "robot", path)
    return SimulatedRecording(table, path, poses, t, true_robot, readings, forces=eq.forces)
