"""Self-calibration: a joint least-squares estimate of sensor offsets with every pose and tension.

Unknowns: per sample ``k`` its pose and tensions ``y_k = (s_k, t_k)`` and, shared by all samples,
the parameters ``theta`` (:class:`~cdpr_fk.calibration.parameters.ParameterLayout`). Residuals: the
multi-sensor objective of every sample (eq. 10 plus the sensor blocks,
:class:`~cdpr_fk.model.FKObjective`) with the readings corrected by ``theta``
(``model value = raw reading + offset``; load cells ``(1 + gain) x raw``), plus an optional prior
``theta_j / sigma_j``. The normal matrix is block-arrow: per-sample blocks ``U_k = J_k^T J_k``
coupled only through ``theta``, so each Levenberg–Marquardt step eliminates the poses by the
Schur complement

.. math::
    S = V - \\sum_k W_k^T U_k^{-1} W_k, \\qquad S\\, \\delta\\theta = -g_\\theta +
    \\sum_k W_k^T U_k^{-1} g_k, \\qquad \\delta y_k = -U_k^{-1} (g_k + W_k \\delta\\theta)

(``W_k = J_k^T A_k``, ``A_k = d rho_k / d theta``, ``V = sum_k A_k^T A_k``), batched over the
samples: the cost is linear in their number (the blocks: :mod:`cdpr_fk.calibration.normal`).

What the data can and cannot decide of ``theta``, at the solution, and how far its deviations
are inflated for correlated samples (consecutive samples of a recording):
:mod:`cdpr_fk.calibration.modes`.

The samples are taken in the data's row order; a row whose readings (lengths and every sensor
used) repeat an earlier row's exactly is counted once, with a warning naming both rows: a
repeated reading is no new measurement (a logger that wrote a sample twice, an encoder that did
not change at a rest), and counted twice it would shrink the deviations by ``sqrt(2)``. Merging
rather than refusing keeps a recording usable whose quantised readings repeat at the rests.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch

from ..data import PathData
from ..model import as_objective, sensor_blocks, sensor_fit
from ..model.checks import is_positive_number
from ..solvers import LevenbergMarquardt
from ..solvers.damping import LAMBDA_MAX, NielsenDamping
from .modes import identifiability
from .normal import _normal
from .parameters import ParameterLayout

__all__ = ["CalibrationResult", "calibrate", "check_prior"]

log = logging.getLogger(__name__)
_NIELSEN = NielsenDamping()  # the LM's damping update, for the joint solve too

LOSS_RTOL = 1e-13  # a predicted decrease below this fraction of the loss: stationary


@dataclass
class CalibrationResult:
    """What :func:`calibrate` found.

    Attributes:
        layout: the parameters (:class:`ParameterLayout`).
        theta: ``(p,)`` the estimate [m, rad, -, kg] (added to the robot's existing offsets and
            geometry).
        std: ``(p,)`` deviations from the Gauss–Newton covariance scaled by the residual, each
            mode's inflated by its samples' correlation (``sqrt(tau)``,
            :mod:`cdpr_fk.calibration.modes`; ``nan`` where a combination is unobservable and
            no prior decides it).
        robot: the calibrated :class:`~cdpr_fk.CableRobot` (``replace`` of its offsets and
            geometry; with new anchors its ``r`` is held at the old robot's).
        poses, tensions: ``(K, 6)``, ``(K, m)`` the jointly estimated poses and tensions.
        samples: ``(K,)`` the rows of the data used, ascending (without ``repeats``).
        modes: the identifiability analysis (:class:`~cdpr_fk.calibration.Mode` list,
            weakest first).
        before, after: :func:`cdpr_fk.model.sensor_fit` of each sample with the robot as given
            (independent per-sample FK) and with the calibrated robot (the joint estimate).
        loss_before, loss_after: the stacked objective before and after.
        iterations, converged: the joint LM's.
        singular_values: of the scaled reduced parameter Jacobian, largest first.
        prior: the prior deviations used, by group (empty for none).
        repeats: ``(R, 2)`` rows left out because their readings repeat an earlier row's
            exactly: ``(row, the row it repeats)``, 0-based rows of the data.
        poses_before: ``(K, 6)`` each sample's pose by FK with the robot as given (the
            uncalibrated poses; :func:`~cdpr_fk.calibration.robot_verdict` compares ``poses``
            with them), or ``None`` (unknown).
    """

    layout: ParameterLayout
    theta: torch.Tensor
    std: torch.Tensor
    robot: object
    poses: torch.Tensor
    tensions: torch.Tensor
    samples: torch.Tensor
    modes: list
    before: dict
    after: dict
    loss_before: float
    loss_after: float
    iterations: int
    converged: bool
    singular_values: torch.Tensor
    prior: dict = field(default_factory=dict)
    repeats: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 2, dtype=torch.int64))
    poses_before: torch.Tensor | None = None

    def table(self) -> list[dict]:
        """Rows ``{name, index, value, std, unit}``, one per estimated value."""
        return [
            {"name": g, "index": i, "value": float(v), "std": float(s), "unit": u}
            for (g, i), v, s, u in zip(
                self.layout.labels,
                self.theta.tolist(),
                self.std.tolist(),
                self.layout.units,
                strict=True,
            )
        ]


def _problem(robot, data: PathData, sensors, samples):
    """The selected rows and sensors: ``(rows, lengths, readings, names)``."""
    if not isinstance(data, PathData):
        raise ValueError(f"calibrate: data must be a PathData, got {type(data).__name__}")
    present = tuple((data.sensors or {}).keys())
    names = present if sensors is None else tuple(sensors)
    missing = [n for n in names if n not in present]
    if missing:
        raise ValueError(f"calibrate: the data has no {missing} readings (it has {list(present)})")
    rows = torch.arange(len(data)) if samples is None else _rows(samples, len(data)).sort()[0]
    picked = data[rows]
    lengths = robot.as_tensor(picked.lengths, "lengths")
    readings = {n: robot.as_tensor(picked.sensors[n], n) for n in names}
    keep, repeats = _distinct(rows, lengths, readings, data)
    if len(repeats):
        rows, lengths = rows[keep], lengths[keep]
        readings = {n: r[keep] for n, r in readings.items()}
    order = tuple(b.name for b in sensor_blocks(names))
    return rows, lengths, readings, order, repeats


def _distinct(rows, lengths, readings, data):
    """``(keep (K,) bool, repeats (R, 2))``: the first of every set of rows with identical
    readings; the others, each with the row it repeats, are logged (1-based data rows)."""
    table = torch.cat([lengths, *readings.values()], -1)
    _, inverse = torch.unique(table, dim=0, return_inverse=True)
    k = torch.arange(len(rows))
    first = torch.full((int(inverse.max()) + 1,), len(rows)).scatter_reduce(0, inverse, k, "amin")[
        inverse
    ]
    keep = first == k
    repeats = torch.stack([rows[~keep], rows[first[~keep]]], -1)
    if len(repeats):
        where = f"{Path(data.path).name}: " if data.path else ""
        pairs = [f"{a + 1} (= {b + 1})" for a, b in repeats[:10].tolist()]
        more = f", ... ({len(repeats)} in all)" if len(repeats) > 10 else ""
        log.warning(
            "calibrate: %sdata rows %s%s (1-based, the first row after the header) repeat an"
            " earlier row's readings exactly: each reading is counted once (a repeated row is no"
            " new measurement; counted twice it would shrink the deviations)",
            where,
            ", ".join(pairs),
            more,
        )
    return keep, repeats


def _rows(samples, n: int) -> torch.Tensor:
    """``samples`` as distinct row indices in ``[0, n)``; ``ValueError`` otherwise (a boolean
    mask, fractions, repeated rows — counted twice they would shrink the deviations)."""
    rows = torch.as_tensor(samples)
    bad = (
        rows.dtype == torch.bool or rows.is_floating_point() and bool((rows != rows.round()).any())
    )
    if bad or rows.ndim != 1 or len(rows) == 0:
        raise ValueError(f"calibrate: samples must be row indices in [0, {n}), got {samples!r}")
    rows = rows.long()
    if bool((rows < 0).any() | (rows >= n).any()):
        raise ValueError(f"calibrate: samples must be row indices in [0, {n}), got {samples!r}")
    if len(torch.unique(rows)) != len(rows):
        raise ValueError(f"calibrate: samples must be distinct rows, got {samples!r}")
    return rows


def _step(blocks, lam: float):
    """The damped Schur-complement step ``(dy (K, q), dtheta (p,))`` (module docstring)."""
    u, w, v = blocks["U"], blocks["W"], blocks["V"]
    du = torch.diagonal(u, dim1=-2, dim2=-1).clamp_min(1e-30)
    dv = torch.diagonal(v).clamp_min(1e-30)
    chol = torch.linalg.cholesky(u + torch.diag_embed(lam * du))
    uw = torch.cholesky_solve(w, chol)  # U^-1 W (K, q, p)
    ug = torch.cholesky_solve(blocks["g"][..., None], chol)[..., 0]  # U^-1 g (K, q)
    s = v + torch.diag(lam * dv) - (w.transpose(-1, -2) @ uw).sum(0)
    rhs = -blocks["gt"] + (w.transpose(-1, -2) @ ug[..., None])[..., 0].sum(0)
    dtheta = torch.linalg.solve(s, rhs)
    dy = -(ug + (uw @ dtheta[:, None])[..., 0])
    return dy, dtheta


def _damped(lam: float, nu: float, accepted: bool, gain: float) -> tuple[float, float]:
    """The LM's Nielsen update of the damping after a trial step
    (:class:`~cdpr_fk.solvers.damping.NielsenDamping`, MNT 2004 eq. 2.21), on numbers."""
    lam_t, nu_t = _NIELSEN.update(
        torch.tensor([lam], dtype=torch.float64),
        torch.tensor([nu], dtype=torch.float64),
        torch.tensor([accepted]),
        torch.tensor([gain], dtype=torch.float64),
    )
    return float(lam_t), float(nu_t)


def _joint_lm(objective, layout, y, lengths, raw, prior, max_iters, tol):
    """Levenberg–Marquardt on the stacked problem (Marquardt scaling, Nielsen's update)."""
    theta = torch.zeros(layout.size, dtype=y.dtype, device=y.device)
    loss, blocks = _normal(objective, layout, theta, y, lengths, raw, prior)
    lam, nu, converged, it = 1e-3, 2.0, False, 0
    while it < max_iters:
        it += 1
        try:
            dy, dth = _step(blocks, lam)
        except torch.linalg.LinAlgError:
            lam, nu = _damped(lam, nu, False, -1.0)
            continue
        y_new, th_new = y + dy, theta + dth
        loss_new, blocks_new = _normal(objective, layout, th_new, y_new, lengths, raw, prior)
        g = torch.cat([blocks["g"].flatten(), blocks["gt"]])
        h = torch.cat([dy.flatten(), dth])
        damp = torch.cat(
            [torch.diagonal(blocks["U"], dim1=-2, dim2=-1).flatten(), torch.diagonal(blocks["V"])]
        )
        predicted = float((h * (lam * damp * h - g)).sum())
        gain = float(loss - loss_new) / predicted if predicted > 0 else -1.0
        # at the minimum of a non-zero loss no step lowers it by more than roundoff: a
        # predicted decrease below LOSS_RTOL of the loss is a stationary point
        flat = predicted <= LOSS_RTOL * float(loss)
        accepted = math.isfinite(float(loss_new)) and gain > 0
        lam, nu = _damped(lam, nu, accepted, gain)
        if accepted:
            small = float(h.norm()) <= tol * (float(torch.cat([y.flatten(), theta]).norm()) + tol)
            y, theta, loss, blocks = y_new, th_new, loss_new, blocks_new
            if small or flat:
                converged = True
                break
        elif flat or lam >= LAMBDA_MAX:
            converged = flat
            break
    return y, theta, float(loss), it, converged, blocks


def calibrate(
    objective,
    data: PathData,
    parameters: Sequence[str] = ("swivel_offsets",),
    sensors: Sequence[str] | None = None,
    samples=None,
    prior: dict | None = None,
    max_iters: int = 100,
    tol: float = 1e-10,
) -> CalibrationResult:
    """Self-calibration of a robot's sensor offsets and geometry from its own static samples.

    Args:
        objective: the :class:`~cdpr_fk.model.FKObjective` of the robot (its ``mu``; the
            sensors' blocks are added to it), or the :class:`~cdpr_fk.CableRobot` for its
            default objective; the robot's existing ``sensor_offsets`` are the starting point
            (the estimate is added to them).
        data: a :class:`~cdpr_fk.data.PathData` with sensor readings (static poses, or a
            recording with :func:`~cdpr_fk.calibration.static_samples` as ``samples``).
        parameters: any of :data:`~cdpr_fk.calibration.PARAMETERS`: ``length_offsets`` [m],
            ``swivel_offsets`` [rad], ``inclinometer_offsets`` (roll, pitch) [rad],
            ``load_cell_gains`` [-] (each needs its sensor among ``sensors``) and the geometry
            ``exit_points`` (the pulley entry points of pulley cables) and ``anchor_points``
            ``(m, 3)`` [m], ``com`` ``(3,)`` [m], ``mass`` [kg] (:mod:`.geometry`), the
            cables' compliance ``1 / (E0 A0)`` [1/N] per cable (``cable_compliance``) or for
            all (``common_cable_compliance``; :mod:`.compliance`).
        sensors: the sensors in the objective (default every sensor of ``data``).
        samples: distinct row indices of ``data``, in any order (default all rows), used in
            row order, a row repeating an earlier one's readings once (module docstring).
        prior: optional deviations by parameter group, in the group's unit (e.g.
            ``{"length_offsets": 0.005}`` [m]): a zero-mean prior that decides combinations
            the data cannot (:func:`check_prior`).
        max_iters, tol: of the joint Levenberg–Marquardt (relative step tolerance).

    Returns:
        :class:`CalibrationResult`.

    Raises:
        ValueError: unknown parameters or sensors, a parameter without its sensor, bad
            ``samples``, a bad ``prior``, an unobservable combination no prior covers (the
            message names it), a cable compliance estimated ``<= 0``.
    """
    prior = check_prior(prior, "calibrate: prior")
    base = as_objective(objective)
    robot = base.robot
    rows, lengths, raw, names, repeats = _problem(robot, data, sensors, samples)
    layout = ParameterLayout.build(robot, parameters, names)
    objective = base.with_blocks(sensor_blocks(names))
    first = LevenbergMarquardt(base, compile=False).solve(lengths, sensors=raw or None)
    y0 = torch.cat([first.pose, first.tensions], -1)
    dof = y0.shape[0] * objective.num_residuals - y0.numel() - layout.size
    prior_vec = _prior(layout, prior, robot)
    loss0 = float(objective.loss(y0[:, :6], y0[:, 6:], lengths, **raw).sum())
    modes, _, _ = identifiability(objective, layout, y0, lengths, raw, loss0, dof)
    _refuse_unobservable(modes, layout, prior_vec)
    y, theta, _, iters, converged, _ = _joint_lm(
        objective, layout, y0, lengths, raw, prior_vec, max_iters, tol
    )
    problem = (objective, layout, y, lengths, raw, theta, prior_vec, dof)
    data_loss, modes, sv, std, after = _analysis(problem)
    return CalibrationResult(
        layout=layout,
        theta=theta.detach(),
        std=std,
        robot=layout.robot_at(robot, theta),
        poses=y[:, :6].detach(),
        tensions=y[:, 6:].detach(),
        samples=rows,
        modes=sorted(modes, key=lambda mode: -mode.std),
        before=sensor_fit(objective, first.pose, first.tensions, lengths, raw),
        after=after,
        loss_before=loss0,
        loss_after=data_loss,
        iterations=iters,
        converged=converged,
        singular_values=sv,
        prior=dict(prior or {}),
        repeats=repeats,
        poses_before=first.pose.detach(),
    )


def _analysis(problem):
    """At the joint solution: the data's loss, the modes (weak ones logged), the singular
    values, the deviations and each sample's sensor fit."""
    objective, layout, y, lengths, raw, theta, prior_vec, dof = problem
    lhat, meas = layout.readings(theta, lengths, raw)
    data_loss = float(
        layout.objective_at(objective, theta).loss(y[:, :6], y[:, 6:], lhat, **meas).sum()
    )
    modes, sv, cov = identifiability(objective, layout, y, lengths, raw, data_loss, dof, theta)
    for mode in modes:
        if mode.kind == "weak":
            log.warning(
                "calibrate: weakly observable: %s (deviation %.3g of its scale)",
                mode.words,
                mode.std,
            )
    if prior_vec is None:
        std = torch.sqrt(torch.diagonal(cov).clamp_min(0))
    else:
        std = _prior_std(modes, layout, prior_vec, data_loss, dof)
    after = sensor_fit(layout.objective_at(objective, theta), y[:, :6], y[:, 6:], lhat, meas)
    return data_loss, modes, sv, std, after


def check_prior(prior, key: str = "prior") -> dict | None:
    """A calibration prior, checked: ``None`` (or empty) for none, else a mapping of parameter
    group to a deviation, a finite number > 0 in the group's unit (m, rad, -, kg), e.g.
    ``{"length_offsets": 0.005, "swivel_offsets": 0.002}``.

    A single number is refused rather than applied to every group: the groups have different
    units (a length offset of 0.01 m and a swivel offset of 0.01 rad are not one deviation).

    Args:
        prior: the prior as given (a dict, or a Hydra config's mapping).
        key: how the message names it (``"calibrate.prior"`` for the script's config).

    Returns:
        a plain ``dict`` (``None`` for none).

    Raises:
        ValueError: not a mapping, or a deviation that is not a finite number > 0 (the
            message names ``key``, the group and the value).
    """
    if prior is None or (isinstance(prior, Mapping) and not prior):
        return None
    if not isinstance(prior, Mapping):
        raise ValueError(
            f"{key} must be a mapping {{group: deviation}} in the group's unit, e.g."
            f" {{length_offsets: 0.005}} [m] or {{swivel_offsets: 0.002}} [rad], or null;"
            f" got {prior!r}"
        )
    for group, sigma in prior.items():
        if not is_positive_number(sigma):
            raise ValueError(
                f"{key}.{group} must be a deviation, a finite number > 0 in the group's unit,"
                f" got {sigma!r}"
            )
    return dict(prior)


def _prior(layout, prior, robot):
    """``(p,)`` prior weights ``(sigma_l / r) / sigma_j`` (scaled like the sensor blocks), or
    ``None``; ``ValueError`` for a group that is not estimated (``prior`` already checked by
    :func:`check_prior`)."""
    if not prior:
        return None
    weights = torch.zeros(layout.size, dtype=robot.dtype, device=robot.device)
    scale = robot.sensor_std["lengths"] / robot.characteristic_length
    for group, sigma in prior.items():
        if group not in layout.slices:
            raise ValueError(
                f"calibrate: prior for {group!r}, which is not estimated ({list(layout.names)})"
            )
        weights[layout.slices[group]] = scale / float(sigma)
    return weights


def _refuse_unobservable(modes, layout, prior_vec) -> None:
    for mode in modes:
        if mode.kind != "unobservable":
            continue
        covered = prior_vec is not None and bool((prior_vec[mode.vector.abs() >= 1e-6] > 0).all())
        if not covered:
            raise ValueError(
                "calibrate: the data cannot determine " + mode.words + "; leave those"
                " parameters out, add the sensors that see them, or give a prior for them"
                " (prior={group: deviation})"
            )


def _prior_std(modes, layout, prior_vec, loss, dof):
    """Deviations with the prior: ``sqrt(diag((S_eff + P)^-1)) s`` [SI], ``S_eff`` the data's
    information with each mode's divided by its correlation time (``sum_v lambda_v / tau_v
    v v^T`` in the scales)."""
    scale = torch.tensor(layout.scales, dtype=prior_vec.dtype, device=prior_vec.device)
    info = torch.zeros(layout.size, layout.size, dtype=prior_vec.dtype, device=prior_vec.device)
    for mode in modes:
        vec = mode.vector.to(prior_vec) / scale
        info = info + torch.outer(vec, vec) * (max(mode.eigenvalue, 0.0) / mode.correlation_time)
    info = info + torch.diag(prior_vec * prior_vec)
    return torch.sqrt(torch.diagonal(torch.linalg.inv(info)).clamp_min(0) * loss / max(dof, 1))
