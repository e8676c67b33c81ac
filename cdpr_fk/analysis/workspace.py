"""The workspace of a suspended robot point by point: its equilibrium, whether it is physical,
and how well forward kinematics can find it.

For a batch of sample points ``(x, y, z, psi)`` (position [m] and yaw [rad]) everything is
computed batched with the one model:

* the equilibrium (the IGSP, eq. 4: :func:`cdpr_fk.model.inverse_geometrico_static`): roll,
  pitch, tensions, and the unstrained lengths that hold it (eq. 3, 7), its Newton iterations
  in one compiled kernel per call of a working set where that kernel is on disk
  (:class:`~cdpr_fk.solvers.FusedNewton`; missing, it is built in the background);
* feasibility (tensions within the bounds) and stability (smallest eigenvalue of the stiffness,
  the energy Hessian): :func:`cdpr_fk.analysis.validity.physical_flags`;
* the FK sensitivity by the implicit-function theorem on the objective (eq. 10): at the
  equilibrium with exact readings every residual is zero, so a reading error ``dz`` moves the
  minimiser ``y = (s, t)`` by ``dy = -(J^T J)^{-1} J^T (d rho / d z) dz`` (Gauss–Newton);
  ``pos_sens_*`` is the largest singular value of ``dp / dl`` [m/m], ``ang_sens_*`` that of
  ``d(phi, theta, psi) / dl`` [deg/mm];
* the pose covariance of the same linearisation when every reading has the robot's
  ``sensors:`` deviation (:mod:`cdpr_fk.model.sensors`: each block is scaled so that its noise
  is ``sigma_l / r`` per residual), ``Cov(y) = (sigma_l / r)^2 M M^T`` with
  ``M = (J^T J)^{-1} J_n^T`` and ``J_n`` the rows of the noisy readings (the equilibrium block
  is a law, not a reading: no noise). ``pos_std_*`` is ``sqrt(trace Cov(p))`` [m] (the RMS of
  the position error), ``ang_std_*`` the same for the three angles [deg]. ``*_lengths``: FK from
  the lengths alone; ``*_sensors``: FK with every sensor of ``sensors`` as well;
* at a valid point (feasible and stable: a state the robot can sit in, whose lengths it can
  read), whether the cold-start batched LM FK (:class:`~cdpr_fk.solvers.LevenbergMarquardt`
  from :func:`~cdpr_fk.model.cold_start_pose`) from those lengths returns this equilibrium;
* on request, how many other valid equilibria :func:`~cdpr_fk.analysis.enumerate_equilibria`
  finds at those lengths (:func:`other_equilibria`, one point at a time: a subsample).

A point whose IGSP did not converge has ``igsp_converged = False``, NaN equilibrium columns and
``feasible = stable = cold_start = False``; a point where FK is singular has infinite or NaN
sensitivities. The columns are :func:`workspace_columns`.
"""

from __future__ import annotations

import logging
import math

import torch

from ..model import (
    DEFAULT_MU,
    SENSORS,
    CableRobot,
    FKObjective,
    inverse_geometrico_static,
    orientation_error,
    sensor_blocks,
)
from ..solvers import FusedNewton, LevenbergMarquardt
from .equilibria import enumerate_equilibria
from .validity import physical_flags

__all__ = [
    "COLUMN_DOCS",
    "default_bounds",
    "fk_sensitivity",
    "other_equilibria",
    "robot_sensors",
    "sample_points",
    "workspace_columns",
    "workspace_igsp",
    "workspace_points",
]

log = logging.getLogger(__name__)

BOUND_KEYS = ("x", "y", "z", "psi")
DEFAULT_YAW = (-math.radians(5.0), math.radians(5.0))  # [rad] the yaw range of a default box

COLUMN_DOCS = {
    "x, y, z, psi": "the sample: position [m] and yaw [rad]",
    "phi, theta": "its equilibrium roll and pitch [rad] (the IGSP; NaN where it did not converge)",
    "t_1..t_m": "the equilibrium tensions [N]",
    "l_1..l_m": "the unstrained cable lengths that hold it [m]",
    "igsp_converged": "the IGSP converged (a hanging equilibrium, |roll|, |pitch| < 90 deg)",
    "feasible, slack, over_tension": "tensions within [t_min, t_max]; some below; some above",
    "stable, min_eig": "a strict minimum of the energy; smallest stiffness eigenvalue [N/m]",
    "pos_sens_lengths, ang_sens_lengths": "FK from the lengths alone: largest singular value"
    " of dp/dl [m/m] and of d(phi, theta, psi)/dl [deg/mm]",
    "pos_std_lengths, ang_std_lengths": "the pose deviation of that FK with the robot's"
    " length deviation: sqrt(trace Cov(p)) [m], sqrt(trace Cov(angles)) [deg]",
    "pos_sens_sensors .. ang_std_sensors": "the same for FK with every sensor as well",
    "cold_start, cold_start_error": "the cold-start LM from l_1..l_m returns this equilibrium;"
    " its position error [m] (valid points only: False, NaN elsewhere)",
    "other_equilibria": "valid equilibria other than this one at l_1..l_m"
    " (enumerate_equilibria; -1 where not computed)",
}
"""What each column of a workspace map holds (the README's table)."""


def workspace_columns(m: int) -> list[str]:
    """The columns of a workspace map of an ``m``-cable robot, in order (:data:`COLUMN_DOCS`)."""
    cols = ["x", "y", "z", "psi", "phi", "theta"]
    cols += [f"t_{i + 1}" for i in range(m)] + [f"l_{i + 1}" for i in range(m)]
    cols += ["igsp_converged", "feasible", "slack", "over_tension", "stable", "min_eig"]
    for which in ("lengths", "sensors"):
        cols += [f"{q}_{which}" for q in ("pos_sens", "ang_sens", "pos_std", "ang_std")]
    return cols + ["cold_start", "cold_start_error", "other_equilibria"]


def robot_sensors(robot: CableRobot, sensors=None) -> list[str]:
    """The sensors of "every sensor": ``sensors`` checked, or (``None``) every sensor of
    :data:`~cdpr_fk.model.SENSORS` the robot can carry (swivel encoders need pulleys).

    Raises:
        ValueError: an unknown or repeated name, or swivels on a robot without pulleys.
    """
    if sensors is None:
        return [s for s in SENSORS if s != "swivels" or robot.pulleys is not None]
    blocks = sensor_blocks(list(sensors))
    for block in blocks:
        block.size(robot)  # swivels without pulleys: the block's own error
    return [b.name for b in blocks]


def default_bounds(robot: CableRobot, yaw=DEFAULT_YAW) -> dict:
    """The default sampling box ``{x, y, z, psi: (low, high)}`` [m, rad]: ``x, y`` the exit
    points' box; ``z`` their box too when it has a height, else (every exit point at one height,
    as on most suspended robots) from ``top`` down by the box's larger side, ``top`` the lowest
    exit point less the highest anchor (the platform below its exit points) less 5 % of that
    side; ``psi`` the given yaw range (default +-5 deg)."""
    a, b = robot.exit_points, robot.anchor_points
    lo, hi = a.amin(0).tolist(), a.amax(0).tolist()
    side = max(hi[0] - lo[0], hi[1] - lo[1])
    if hi[2] - lo[2] > 0.1 * side:
        z = (lo[2], hi[2])
    else:
        top = lo[2] - float(b[:, 2].max()) - 0.05 * side
        z = (top - side, top)
    return {"x": (lo[0], hi[0]), "y": (lo[1], hi[1]), "z": z, "psi": tuple(map(float, yaw))}


def sample_points(bounds: dict, start: int, count: int, seed: int = 0) -> torch.Tensor:
    """Points ``start .. start + count - 1`` of the scrambled Sobol sequence of ``seed``
    (:class:`torch.quasirandom.SobolEngine`, 4 dimensions) in the box ``bounds``
    (``{x, y, z, psi: (low, high)}`` [m, rad]): ``(count, 4)`` float64 ``(x, y, z, psi)``. The
    same points whatever the chunks they are drawn in (a low-discrepancy prefix, too)."""
    engine = torch.quasirandom.SobolEngine(4, scramble=True, seed=int(seed))
    if start:
        engine.fast_forward(int(start))
    u = engine.draw(int(count), dtype=torch.float64)
    lo = torch.tensor([float(bounds[k][0]) for k in BOUND_KEYS], dtype=torch.float64)
    hi = torch.tensor([float(bounds[k][1]) for k in BOUND_KEYS], dtype=torch.float64)
    return lo + (hi - lo) * u


def workspace_igsp(robot: CableRobot, p, psi, restart: bool = False, newton=None):
    """The IGSP (eq. 4) of a map's points as :func:`workspace_points` computes it: positions
    ``p`` ``(N, 3)`` [m], yaws ``psi`` ``(N,)`` [rad] -> ``(poses (N, 6), tensions (N, m),
    converged (N,))``, no warning for the unconverged (the map counts them). ``newton``: the
    IGSP's Newton (default :class:`~cdpr_fk.solvers.FusedNewton`: the fused kernel where one is
    on disk; pass :func:`~cdpr_fk.model.igsp.newton_iterations` for the eager one). A batch on
    which the model raises (e.g. an anchor inside a swivel pulley at a trial pose) is split in
    halves, and a single such row is returned unsolved."""
    newton = FusedNewton() if newton is None else newton
    try:
        res = inverse_geometrico_static(robot, p, psi, restart=restart, newton=newton, warn=False)
        return res.poses, res.tensions, res.converged
    except ValueError as exc:
        n, m = p.shape[0], robot.num_cables
        if n == 1:
            log.info("IGSP at %s failed: %s", p[0].tolist(), exc)
            nan = torch.full((1, 6 + m), math.nan, dtype=p.dtype, device=p.device)
            nan[0, :3], nan[0, 5] = p[0], psi[0]
            return nan[:, :6], nan[:, 6:], torch.zeros(1, dtype=torch.bool, device=p.device)
        h = n // 2
        halves = [
            workspace_igsp(robot, p[k], psi[k], restart, newton) for k in (slice(h), slice(h, n))
        ]
        return tuple(torch.cat([a, b]) for a, b in zip(*halves, strict=True))


def fk_sensitivity(objective: FKObjective, pose, tensions, lengths, jacobian=None) -> tuple:
    """The first-order response of the FK answer to its readings, at an exact equilibrium.

    The objective's residuals (eq. 10, with its sensor blocks) vanish at ``(s, t)`` when the
    readings are the model's own (the lengths ``lengths`` and each sensor's prediction), so by
    the implicit-function theorem on the Gauss–Newton normal equations
    ``dy = -(J^T J)^{-1} J^T d rho`` (``J = QR``; no second-order terms at a zero residual).

    Args:
        objective: the :class:`~cdpr_fk.model.FKObjective` (its robot, ``mu`` and sensors).
        pose: ``(N, 6)`` [m, rad]; tensions: ``(N, m)`` [N]; lengths: ``(N, m)`` unstrained [m].
        jacobian: the objective's Jacobian ``(N, n, 6 + m)`` there, when it is at hand (e.g.
            the first rows of one with more blocks); ``None``: evaluated here.

    Returns:
        ``(dpose_dl (N, 6, m) [m/m, rad/m], cov (N, 6, 6) [m^2, m rad, rad^2])``: the pose's
        derivative with respect to the measured lengths, and its covariance when every reading
        has its ``robot.sensor_std`` deviation (independent, zero mean). Non-finite where the
        Jacobian is singular (FK is not locally unique there).
    """
    robot = objective.robot
    m, r = robot.num_cables, robot.characteristic_length
    jac = _model_jacobian(objective, pose, tensions, lengths) if jacobian is None else jacobian
    q, upper = torch.linalg.qr(jac)  # reduced: (N, n, 6 + m), (N, 6 + m, 6 + m)
    eq = objective.block_slices["equilibrium"]
    noisy = [i for i in range(jac.shape[-2]) if not eq.start <= i < eq.stop]
    qn = q[..., noisy, :].transpose(-1, -2)  # (N, 6 + m, k)
    mmat = torch.linalg.solve_triangular(upper, qn, upper=True)[..., :6, :]  # dy/d rho_noisy
    dpose_dl = -mmat[..., :m] / r  # rho_len = (l_hat - xi) / r: d rho / d l_hat = 1 / r
    sigma = robot.sensor_std["lengths"] / r  # every block's noise per residual
    return dpose_dl, sigma**2 * (mmat @ mmat.transpose(-1, -2))


def _model_jacobian(objective: FKObjective, pose, tensions, lengths) -> torch.Tensor:
    """The objective's Jacobian ``(N, n, 6 + m)`` at exact readings (each sensor's prediction)."""
    robot = objective.robot
    meas = {b.name: b.predict(robot, pose, tensions, False)[0] for b in objective.extra_blocks}
    return objective.jacobian(pose, tensions, lengths, **meas)


def _sens_columns(objective, pose, t, lengths, idx, which: str, jacobian) -> dict:
    """``pos_sens, ang_sens, pos_std, ang_std`` of ``which`` FK at the rows ``idx`` (the
    objective's ``jacobian`` there, ``(len(idx), n, 6 + m)``), NaN elsewhere."""
    n = pose.shape[0]
    out = torch.full((4, n), math.nan, dtype=pose.dtype, device=pose.device)
    if idx.numel():
        d, cov = fk_sensitivity(objective, pose[idx], t[idx], lengths[idx], jacobian)
        deg_per_mm = math.degrees(1.0) * 1e-3  # rad/m -> deg/mm
        diag = cov.diagonal(dim1=-2, dim2=-1)
        out[:, idx] = torch.stack(
            [
                torch.linalg.matrix_norm(d[..., :3, :], ord=2),
                torch.linalg.matrix_norm(d[..., 3:, :], ord=2) * deg_per_mm,
                diag[..., :3].sum(-1).sqrt(),
                diag[..., 3:].sum(-1).sqrt().rad2deg(),
            ]
        )
    names = ("pos_sens", "ang_sens", "pos_std", "ang_std")
    return {f"{q}_{which}": v for q, v in zip(names, out, strict=True)}


def _cold_start(solver, robot, pose, lengths, ok, position_tol, angle_tol):
    """``(returns this equilibrium (N,), position error (N,) [m])`` of the cold-start FK."""
    n = pose.shape[0]
    found = torch.zeros(n, dtype=torch.bool, device=pose.device)
    error = torch.full((n,), math.nan, dtype=pose.dtype, device=pose.device)
    idx = (ok & (lengths > 0).all(-1)).nonzero().flatten()
    if idx.numel():
        res = solver.solve(lengths[idx])
        dp = torch.linalg.vector_norm(res.pose[:, :3] - pose[idx, :3], dim=-1)
        da = orientation_error(res.pose[:, 3:], pose[idx, 3:])
        found[idx] = res.converged & (dp <= position_tol) & (da <= angle_tol)
        error[idx] = dp
    return found, error


def _lengths_and_flags(robot: CableRobot, pose, t, conv):
    """The unstrained lengths ``(N, m)`` and the flags of the ``conv`` rows (NaN, False else)."""
    n, m = pose.shape[0], robot.num_cables
    lengths = torch.full((n, m), math.nan, dtype=pose.dtype, device=pose.device)
    no = torch.zeros(n, dtype=torch.bool, device=pose.device)
    flags = {k: no.clone() for k in ("feasible", "slack", "over_tension", "stable")}
    flags["min_eig"] = torch.full((n,), math.nan, dtype=pose.dtype, device=pose.device)
    idx = conv.nonzero().flatten()
    if idx.numel():
        lengths[idx] = robot.unstrained_lengths(pose[idx], t[idx])
        one = physical_flags(robot, pose[idx], t[idx], lengths[idx])
        flags["feasible"][idx], flags["slack"][idx] = one.feasible, one.slack
        flags["over_tension"][idx], flags["stable"][idx] = one.over_tension, one.stable
        flags["min_eig"][idx] = one.min_eigenvalue
    return lengths, flags


def workspace_points(
    robot: CableRobot,
    points,
    sensors=None,
    mu: float = DEFAULT_MU,
    igsp_restart: bool = False,
    solver=None,
    position_tol: float = 1e-6,
    angle_tol: float = 1e-6,
) -> dict[str, torch.Tensor]:
    """Every column of :func:`workspace_columns` but ``other_equilibria`` at the sample points.

    Args:
        robot: the model.
        points: ``(N, 4)`` ``(x, y, z, psi)`` [m, rad] (:func:`sample_points`).
        sensors: the sensors of the ``*_sensors`` columns (:func:`robot_sensors`; ``None``:
            every sensor the robot can carry), with the robot's ``sensors:`` deviations.
        mu: the equilibrium weight of the FK objective (eq. 10; Table 1: 50).
        igsp_restart: restart the rows the IGSP's Newton from the level pose cannot solve from
            its angle grid (:func:`~cdpr_fk.model.inverse_geometrico_static`; some 10 ms a row,
            where nearly every such row needs a negative tension); ``False`` flags them
            ``igsp_converged = False``.
        solver: the cold-start FK solver (``solve(lengths) -> FKResult``); default the LM.
        position_tol, angle_tol: [m], [rad] the cold-start answer is this equilibrium within.

    Returns:
        column name -> ``(N,)`` tensor (float64, or bool for the flags).
    """
    pts = robot.as_tensor(points, "points")
    if pts.ndim != 2 or pts.shape[-1] != 4 or not torch.isfinite(pts).all():
        raise ValueError(
            f"points must be finite with shape (N, 4) (x, y, z, psi), got {tuple(pts.shape)}"
        )
    m = robot.num_cables
    pose, t, conv = workspace_igsp(robot, pts[:, :3], pts[:, 3], igsp_restart)
    nan = torch.tensor(math.nan, dtype=pose.dtype, device=pose.device)
    pose = torch.cat([pts[:, :3], torch.where(conv[:, None], pose[:, 3:5], nan), pts[:, 3:]], -1)
    t = torch.where(conv[:, None], t, nan)
    lengths, flags = _lengths_and_flags(robot, pose, t, conv)
    cols = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], "psi": pts[:, 3]}
    cols |= {"phi": pose[:, 3], "theta": pose[:, 4]}
    cols |= {f"t_{i + 1}": t[:, i] for i in range(m)}
    cols |= {f"l_{i + 1}": lengths[:, i] for i in range(m)}
    cols |= {"igsp_converged": conv} | flags
    ok = conv & torch.isfinite(torch.cat([pose, t, lengths], -1)).all(-1)  # no NaN into LAPACK
    plain = FKObjective(robot, mu)
    every = plain.with_blocks(sensor_blocks(robot_sensors(robot, sensors)))
    idx = ok.nonzero().flatten()
    # one Jacobian: the lengths-alone objective's rows are the first of every sensor's
    jac = _model_jacobian(every, pose[idx], t[idx], lengths[idx]) if idx.numel() else None
    n_plain = plain.num_residuals
    sub = None if jac is None else jac[..., :n_plain, :]
    cols |= _sens_columns(plain, pose, t, lengths, idx, "lengths", sub)
    cols |= _sens_columns(every, pose, t, lengths, idx, "sensors", jac)
    solver = LevenbergMarquardt(robot, compile=False) if solver is None else solver
    valid = ok & flags["feasible"] & flags["stable"]  # FK of a state the robot can be in
    found, error = _cold_start(solver, robot, pose, lengths, valid, position_tol, angle_tol)
    cols |= {"cold_start": found, "cold_start_error": error}
    return cols


def other_equilibria(
    robot: CableRobot, pose, lengths, num_starts: int = 64, seed: int = 0, tol: float = 1e-6
) -> int:
    """How many valid equilibria other than ``pose`` the robot has at ``lengths``
    (:func:`~cdpr_fk.analysis.enumerate_equilibria`: multi-start, not a proof of completeness).

    Args:
        robot: the model; pose: ``(6,)`` this equilibrium [m, rad]; lengths: ``(m,)`` [m];
        num_starts, seed: of the enumeration; tol: [m, rad] an equilibrium this close to
        ``pose`` (position and orientation) is this one.
    """
    eq = enumerate_equilibria(robot, lengths, num_starts=num_starts, seed=seed)
    if len(eq) == 0:
        return 0
    s = robot.as_tensor(pose, "pose").expand(len(eq), 6)
    dp = torch.linalg.vector_norm(eq.result.pose[:, :3] - s[:, :3], dim=-1)
    same = (dp <= tol) & (orientation_error(eq.result.pose[:, 3:], s[:, 3:]) <= tol)
    return int((eq.valid & ~same).sum())
