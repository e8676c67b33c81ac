"""The forward-kinematics objective as an object: named residual blocks, one weight ``mu``.

.. math::
    \\hat{\\mathcal L}(s, t) = |\\rho|^2, \\qquad
    \\rho = \\Big[\\underbrace{\\frac{\\hat\\ell_a - \\xi(s, t)}{r}}_{\\text{lengths}} ;\\;
    \\underbrace{\\sqrt{\\mu}\\, \\frac{W(s) t - w_e}{m_E g}}_{\\text{equilibrium}} ;\\;
    \\text{extra blocks}\\Big]   \\quad (\\text{eq. 10})

Every solver minimises this one object (the LM, UFKNN); the IGSP and the validity flags read
its blocks. The two core blocks are evaluated together by :mod:`cdpr_fk.model.evaluation`;
more blocks (a sensor's residuals) are objects with a ``name``, a ``size`` and an
``evaluate(robot, pose, tensions, measurement, jacobian)`` method, appended with
``FKObjective(robot, mu, extra_blocks=[...])``; their measurements are passed by name.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import torch

from .checks import is_positive_number
from .evaluation import (
    DEFAULT_MU,
    EvaluationTables,
    batch_last_size,
    evaluate,
    evaluate_flat,
)
from .kinematics import shared_pose_geometry
from .robot import CableRobot
from .sag import end_tensions
from .sag_evaluation import (
    check_sag_robot,
    evaluate_sag,
    exit_tensions,
    hanging_length,
    is_sagging,
    sag_geometry,
    split_forces,
)
from .shapes import broadcast_shapes

SAG_LOAD_CELLS = "load_cells"  # a sagging robot's load cells read the tension at the exits
SAG_POSE_BLOCKS = ("inclinometer", "yaw")  # functions of the pose alone: as on any robot

__all__ = [
    "DEFAULT_MU",
    "MOVING_FORCE_STD",
    "FKObjective",
    "ResidualBlock",
    "as_objective",
    "check_mu",
    "equilibrium_std",
    "moving_objective",
    "mu_for_force_std",
]

MOVING_FORCE_STD = 50.0
"""The equilibrium's force deviation [N] of :func:`moving_objective`: about the inertial force of
a 13 kg platform swung by hand (median 2.6, p95 5.6 m/s^2). On the real IRMA4U swung with its
winches locked, every deviation from 5 N to 200 N gives the same answers (3.3 mm / 1.1 degrees
median from motion capture, against 22 mm / 12 degrees with Table 1's mu = 50); 50 N stays right
with fewer sensors (swivels alone need >= 20 N)."""

CORE_BLOCKS = ("lengths", "equilibrium")


def check_mu(mu) -> float:
    """``mu`` (the equilibrium weight of eq. 10) as a float; ``ValueError`` unless finite and > 0."""
    if not is_positive_number(mu):
        raise ValueError(f"mu must be a finite number > 0, got {mu!r}")
    return float(mu)


def equilibrium_std(robot: CableRobot, mu) -> float:
    """The force deviation [N] the equilibrium block of weight ``mu`` acts like (eq. 10, beside
    the sensor blocks of :mod:`cdpr_fk.model.sensors`, which are scaled like a length sensor of
    deviation ``sigma_l = sensors["lengths"]`` in the lengths block ``(l_hat - xi) / r``):

    .. math:: \\sigma_F = \\frac{m_E g\\, \\sigma_l}{r \\sqrt{\\mu}}

    (torques in ``sigma_F r``). Table 1's ``mu = 50`` is a ``sigma_F`` of about 0.1 N: the
    platform held at rest."""
    std = robot.sensor_std["lengths"]
    return robot.weight * std / (robot.characteristic_length * math.sqrt(check_mu(mu)))


def mu_for_force_std(robot: CableRobot, force_std) -> float:
    """The weight ``mu`` of eq. 10 at which the equilibrium block is a force "sensor" of
    deviation ``force_std`` [N] (the inverse of :func:`equilibrium_std`):
    ``mu = (m_E g sigma_l / (r sigma_F))^2``.

    Raises:
        ValueError: ``force_std`` not a finite number > 0 [N].
    """
    if not is_positive_number(force_std):
        raise ValueError(f"force_std must be a finite number > 0 [N], got {force_std!r}")
    return (equilibrium_std(robot, 1.0) / float(force_std)) ** 2  # sigma_F scales as mu^-1/2


def moving_objective(
    robot: CableRobot, force_std=MOVING_FORCE_STD, extra_blocks=(), tables=None
) -> FKObjective:
    """The objective for a moving platform (``motion=moving``): eq. 10 with the equilibrium
    block a soft force prior of deviation ``force_std`` [N] (:func:`mu_for_force_std`), so that
    the inertial wrench of a swinging platform, which the static model leaves out, does not pull
    the answer off what the kinematic sensors (swivels, inclinometer, yaw) measure. It needs
    those sensors: with the lengths alone the pose of an under-constrained robot is fixed by the
    statics, and the answer is the static one.

    Args:
        robot: the model; force_std: [N] (:data:`MOVING_FORCE_STD`); extra_blocks, tables: as
            :class:`FKObjective`.
    """
    return FKObjective(robot, mu_for_force_std(robot, force_std), extra_blocks, tables)


def as_objective(objective) -> FKObjective:
    """What a solver minimises: ``objective`` if it is an :class:`FKObjective`, the default
    objective of a :class:`~cdpr_fk.model.robot.CableRobot` (``mu`` of Table 1, no extra
    blocks: the short form ``LevenbergMarquardt(robot)``).

    Raises:
        ValueError: anything else, naming its type.
    """
    if isinstance(objective, FKObjective):
        return objective
    if isinstance(objective, CableRobot):
        return FKObjective(objective)
    raise ValueError(
        f"a solver needs an FKObjective (or a CableRobot for its default objective), got"
        f" {type(objective).__name__}"
    )


class ResidualBlock(Protocol):
    """An extra block of residuals (e.g. a sensor), weighted by the block itself."""

    name: str

    def size(self, robot: CableRobot) -> int:
        """Number of residuals ``k``."""
        ...

    def evaluate(self, robot: CableRobot, pose, tensions, measurement, jacobian: bool):
        """``(rho (..., k), d rho / d(s, t) (..., k, 6 + m) or None)`` (dimensionless)."""
        ...


class FKObjective:
    """The homogenized objective of eq. 10 for one robot, with its blocks and weight ``mu``.

    Args:
        robot: the :class:`~cdpr_fk.model.robot.CableRobot`.
        mu: penalty weight of the equilibrium block (Table 1: 50), finite and > 0.
        extra_blocks: more :class:`ResidualBlock` objects, appended in order.
        tables: the evaluation's constant tables
            (:class:`~cdpr_fk.model.evaluation.EvaluationTables`); ``None`` builds them (once
            per robot).

    Example:
        >>> objective = FKObjective(robot, mu=50.0)                           # doctest: +SKIP
        >>> rho, jac = objective.residuals_and_jacobian(pose, tensions, lengths)  # doctest: +SKIP
        >>> objective.split(rho)["equilibrium"]                               # doctest: +SKIP
    """

    def __init__(
        self,
        robot: CableRobot,
        mu: float = DEFAULT_MU,
        extra_blocks: Sequence = (),
        tables: EvaluationTables | None = None,
    ) -> None:
        if not isinstance(robot, CableRobot):
            raise ValueError(f"robot must be a CableRobot, got {type(robot).__name__}")
        names = [*CORE_BLOCKS, *(b.name for b in extra_blocks)]
        if len(set(names)) != len(names):
            raise ValueError(f"residual block names must be distinct, got {names}")
        self.robot = robot
        self.mu = check_mu(mu)
        self.extra_blocks = tuple(extra_blocks)
        # sagging cables (cdpr_fk.model.sag_evaluation): the unknowns are (s, H, V)
        self.sagging = is_sagging(robot)
        if self.sagging:
            check_sag_robot(robot)
            allowed = (SAG_LOAD_CELLS, *SAG_POSE_BLOCKS)
            other = [b.name for b in self.extra_blocks if b.name not in allowed]
            if other:
                raise ValueError(
                    "a robot with a SaggingCable takes no extra residual blocks but load_cells,"
                    f" inclinometer and yaw (sensors: {other}): the sag model has no swivel"
                    " pulleys"
                )
        # the evaluation's constant tables, the objective's own (built once per robot)
        self.tables = EvaluationTables.of(robot) if tables is None else tables

    def with_blocks(self, extra_blocks: Sequence) -> FKObjective:
        """This objective (robot, ``mu``, tables, its own extra blocks) with ``extra_blocks``
        added after its own (a block of a name it has already is its own: not added twice)."""
        own = {b.name for b in self.extra_blocks}
        added = [b for b in extra_blocks if b.name not in own]
        return FKObjective(self.robot, self.mu, [*self.extra_blocks, *added], self.tables)

    def __repr__(self) -> str:
        return f"FKObjective(mu={self.mu:g}, blocks={self.block_names})"

    # ------------------------------------------------------------------ layout
    @property
    def block_names(self) -> tuple[str, ...]:
        """Names of the residual blocks, in the order of the residual vector."""
        return (*CORE_BLOCKS, *(b.name for b in self.extra_blocks))

    @property
    def block_slices(self) -> dict[str, slice]:
        """Block name → its slice of the residual vector."""
        m = self.robot.num_cables
        sizes = [2 * m if self.sagging else m, 6, *(b.size(self.robot) for b in self.extra_blocks)]
        out, start = {}, 0
        for name, size in zip(self.block_names, sizes, strict=True):
            out[name] = slice(start, start + size)
            start += size
        return out

    @property
    def num_residuals(self) -> int:
        """Length ``n`` of the residual vector (``m + 6`` without extra blocks)."""
        return max(s.stop for s in self.block_slices.values())

    def split(self, x: torch.Tensor, dim: int = -1) -> dict[str, torch.Tensor]:
        """Residuals ``(..., n)`` cut into their blocks along ``dim`` (``dim=-2`` for the rows
        of a Jacobian ``(..., n, 6 + m)``)."""
        return {k: x.narrow(dim, s.start, s.stop - s.start) for k, s in self.block_slices.items()}

    # ------------------------------------------------------------------ evaluation
    def residuals_and_jacobian(self, pose, tensions, lengths, wrench=None, jacobian=True, **meas):
        """Residuals ``rho`` (..., n) and ``d rho / d(s, t)`` (..., n, 6 + m) (eq. 10).

        Args:
            pose: ``(..., 6)`` [m, rad]; tensions: ``(..., m)`` [N]; lengths: measured unstrained
                lengths ``(..., m)`` [m]; wrench: physical external wrench ``(..., 6)`` [N, N·m],
                base frame, about P, or ``None`` (gravity, recomputed from the pose).
            jacobian: ``False`` returns ``(rho, None)``.
            **meas: the measurement of each extra block, by block name.

        Returns:
            ``(rho, J)``; ``|rho|^2 = L_hat``.
        """
        if self.sagging:
            rho, jac = evaluate_sag(self.robot, pose, tensions, lengths, wrench, self.mu, jacobian)
            if not self.extra_blocks:
                return rho, jac
            return self._sag_blocks(pose, tensions, lengths, rho, jac, jacobian, meas)
        if not self.extra_blocks:
            return evaluate(
                self.robot, pose, tensions, lengths, wrench, self.mu, jacobian, self.tables
            )
        with shared_pose_geometry():
            return self._with_blocks(pose, tensions, lengths, wrench, jacobian, meas)

    def _with_blocks(self, pose, tensions, lengths, wrench, jacobian, meas):
        rho, jac = evaluate(
            self.robot, pose, tensions, lengths, wrench, self.mu, jacobian, self.tables
        )
        rhos, jacs = [rho], [jac]
        for block in self.extra_blocks:
            if block.name not in meas:
                raise ValueError(
                    f"residual block {block.name!r} needs its measurement {block.name}="
                )
            r_b, j_b = block.evaluate(self.robot, pose, tensions, meas[block.name], jacobian)
            batch = broadcast_shapes(rho.shape[:-1], r_b.shape[:-1])
            rhos = [x.expand(batch + x.shape[-1:]) for x in (*rhos, r_b)]
            if jacobian:
                jacs = [x.expand(batch + x.shape[-2:]) for x in (*jacs, j_b)]
        rho = torch.cat(rhos, -1)
        return rho, (torch.cat(jacs, -2) if jacobian else None)

    def _sag_blocks(self, pose, forces, lengths, rho, jac, jacobian, meas):
        """A sagging robot's residuals with its sensor blocks appended, each weighted as on a
        straight robot (:mod:`cdpr_fk.model.sensors`): the load cells read the tension at the
        exit (:func:`~cdpr_fk.model.sag_evaluation.exit_tensions`), the inclinometer and yaw
        their functions of the pose (their Jacobian's force columns, ``2m``, zero)."""
        rhos, jacs = [rho], [jac]
        for block in self.extra_blocks:
            if block.name not in meas:
                raise ValueError(
                    f"residual block {block.name!r} needs its measurement {block.name}="
                )
            z = block.measurement(self.robot, meas[block.name])
            c = block.weight(self.robot)
            if block.name == SAG_LOAD_CELLS:
                value, grad = exit_tensions(self.robot, forces, lengths, jacobian)
            else:  # the pose alone: the block's own model, padded to the 2m force columns
                value, grad = block.predict(self.robot, pose, None, jacobian)
                if jacobian:
                    grad = torch.nn.functional.pad(grad[..., :6], (0, forces.shape[-1]))
            r_b = c * block.difference(value, z)
            batch = broadcast_shapes(rhos[0].shape[:-1], r_b.shape[:-1])
            rhos = [x.expand(batch + x.shape[-1:]) for x in (*rhos, r_b)]
            if jacobian:
                jacs = [x.expand(batch + x.shape[-2:]) for x in (*jacs, c * grad)]
        rho = torch.cat(rhos, -1)
        return rho, (torch.cat(jacs, -2) if jacobian else None)

    def jacobian(self, pose, tensions, lengths, wrench=None, **meas) -> torch.Tensor:
        """``d rho / d(s, t)`` (..., n, 6 + m) (eq. 10): rows the residuals, columns
        ``(x, y, z, phi, theta, psi, t_1..t_m)``."""
        return self.residuals_and_jacobian(pose, tensions, lengths, wrench, True, **meas)[1]

    def residuals(self, pose, tensions, lengths, wrench=None, **meas) -> torch.Tensor:
        """Residual vector ``rho`` (..., n), ``|rho|^2 = L_hat`` (eq. 10)."""
        return self.residuals_and_jacobian(pose, tensions, lengths, wrench, False, **meas)[0]

    def loss(self, pose, tensions, lengths, wrench=None, **meas) -> torch.Tensor:
        """The objective ``L_hat`` (eq. 10), shape ``(...)``."""
        rho = self.residuals(pose, tensions, lengths, wrench, **meas)
        return (rho * rho).sum(-1)

    def equilibrium(self, pose, tensions, wrench=None, jacobian: bool = True):
        """The unweighted equilibrium block ``(W(s) t - w_e) / (m_E g)`` (eq. 4–5) and its Jacobian.

        Args:
            pose: ``(..., 6)`` [m, rad]; tensions: ``(..., m)`` [N]; wrench: physical
                ``(..., 6)`` [N, N·m] or ``None`` (gravity).
            jacobian: also return ``d / d(s, t)``.

        Returns:
            ``((..., 6), (..., 6, 6 + m) or None)`` (dimensionless). A sagging robot takes
            the forces ``(..., 2m)`` ``(H, V)`` for ``tensions`` (``6 + 2m`` columns). With
            the Jacobian, a large flat batch (:func:`~cdpr_fk.model.evaluation.batch_last_size`)
            takes the batch-last closed form (:func:`~cdpr_fk.model.evaluation.evaluate_flat`,
            its equilibrium rows alone; the same numbers to roundoff).
        """
        if self.sagging:
            return evaluate_sag(self.robot, pose, tensions, None, wrench, 1.0, jacobian)
        n = batch_last_size(self.robot, pose, (tensions,), wrench) if jacobian else 0
        if n:  # a large flat batch: the batch-last closed form, the same block to roundoff
            return evaluate_flat(self.robot, pose, tensions, None, wrench, 1.0, self.tables)
        return evaluate(self.robot, pose, tensions, None, wrench, 1.0, jacobian, self.tables)

    def blocks(self, pose, tensions, lengths, wrench=None, jacobian: bool = True):
        """The core blocks unweighted, by name: ``{"lengths": (rho, J), "equilibrium": (rho, J)}``.

        ``lengths``: ``(l_hat - xi) / r`` (..., m); ``equilibrium``: ``(W t - w_e) / (m_E g)``
        (..., 6); Jacobians with respect to ``(s, t)`` (eq. 10 with ``mu = 1``). A sagging
        robot: ``tensions`` the forces ``(H, V)`` (..., 2m) and ``lengths`` its chord rows (2m).
        """
        if self.sagging:
            rho, jac = evaluate_sag(self.robot, pose, tensions, lengths, wrench, 1.0, jacobian)
        else:
            rho, jac = evaluate(
                self.robot, pose, tensions, lengths, wrench, 1.0, jacobian, self.tables
            )
        m = 2 * self.robot.num_cables if self.sagging else self.robot.num_cables
        return {
            "lengths": (rho[..., :m], None if jac is None else jac[..., :m, :]),
            "equilibrium": (rho[..., m:], None if jac is None else jac[..., m:, :]),
        }

    # ------------------------------------------------------------------ the unknowns
    @property
    def num_forces(self) -> int:
        """Force unknowns beside the pose: ``m`` tensions, or ``2m`` forces ``(H, V)`` for a
        sagging robot (:mod:`cdpr_fk.model.sag_evaluation`)."""
        return (2 if self.sagging else 1) * self.robot.num_cables

    def start(self, pose: torch.Tensor, tensions: torch.Tensor) -> torch.Tensor:
        """The unknowns ``y`` (..., 6 + num_forces) of a start at ``pose`` (..., 6) [m, rad]
        with straight-cable tensions ``tensions`` (..., m) [N]: ``(s, t)``, or for a sagging
        robot ``(s, H, V)`` with the tension along the straight chord (``H = t cos``, ``V = t
        sin`` of its elevation)."""
        if not self.sagging:
            return torch.cat([pose, tensions], -1)
        _, rho, height, *_ = sag_geometry(self.robot, pose, derivatives=False)
        chord = torch.hypot(rho, height)
        return torch.cat([pose, tensions * rho / chord, tensions * height / chord], -1)

    def answer(self, y: torch.Tensor) -> dict[str, torch.Tensor]:
        """The :class:`~cdpr_fk.core.FKResult` fields of unknowns ``y`` (..., 6 + num_forces):
        ``pose``, ``tensions`` (..., m) [N] and, for a sagging robot, ``tensions`` the tension at
        the platform end ``|(H, V)|``, ``cable_forces`` (..., m, 2) ``(H, V)`` [N] and
        (the tension at the exit needs the lengths: :meth:`exit_tensions`)."""
        if not self.sagging:
            return {"pose": y[..., :6], "tensions": y[..., 6:]}
        h, v = split_forces(self.robot, y[..., 6:])
        return {
            "pose": y[..., :6],
            "tensions": torch.hypot(h, v),
            "cable_forces": torch.stack([h, v], -1),
        }

    def exit_tensions(self, result, lengths) -> torch.Tensor:
        """Tensions at the exit ``|(H, V + w L_c)|`` (..., m) [N] of a sagging robot's
        ``result`` at its unstrained lengths ``lengths`` (..., m) [m] (``L_c`` the hanging
        part, :func:`~cdpr_fk.model.sag_evaluation.hanging_length`)."""
        h, v = result.cable_forces[..., 0], result.cable_forces[..., 1]
        lc, _ = hanging_length(self.robot, h, v, lengths)
        return end_tensions(h, v, lc, self.robot.cable.weight_per_length(self.robot.gravity))[1]

    def unknowns(self, result) -> torch.Tensor:
        """The unknowns ``y`` of an :class:`~cdpr_fk.core.FKResult` (the inverse of
        :meth:`answer`): ``(pose, tensions)`` or ``(pose, H, V)``."""
        if not self.sagging:
            return torch.cat([result.pose, result.tensions], -1)
        f = result.cable_forces
        return torch.cat([result.pose, f[..., 0], f[..., 1]], -1)
