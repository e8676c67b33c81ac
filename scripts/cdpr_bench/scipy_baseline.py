"""The benchmark's scipy baseline: what a scipy user would write for one FK problem.

This module exists for ``scripts/benchmark.py`` only. It re-states the residual of eq. 10 and its
analytic Jacobian in vectorised numpy (one problem at a time, the way
``scipy.optimize.least_squares`` consumes them), because the baseline a user would otherwise pick
is exactly that. **No solver of this package uses it**: the physics of the package is the torch
model, :class:`cdpr_fk.CableRobot`. To make sure the baseline solves the same problem, the
benchmark calls :func:`check_against_model` (and a test does too): residual and Jacobian must agree
with :meth:`cdpr_fk.CableRobot.residuals_and_jacobian` to 1e-12 before anything is timed.

Scope: massless rigid or elastic cables (eq. 3 / eq. 23), and an explicit physical external
wrench (the ground truth of the benchmark always provides one), base frame, about ``P``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from cdpr_fk.model import CableRobot, ElasticCable, RigidCable

__all__ = ["NumpyResidual", "ScipySolve", "check_against_model", "scipy_solve"]


def _rotation_and_derivatives(angles: np.ndarray) -> np.ndarray:
    """``[R, dR/dphi, dR/dtheta, dR/dpsi]`` (4, 3, 3) with ``R = Rz(psi) Ry(theta) Rx(phi)``."""
    phi, theta, psi = angles
    cx, sx = math.cos(phi), math.sin(phi)
    cy, sy = math.cos(theta), math.sin(theta)
    cz, sz = math.cos(psi), math.sin(psi)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    drx = np.array([[0.0, 0.0, 0.0], [0.0, -sx, -cx], [0.0, cx, -sx]])
    dry = np.array([[-sy, 0.0, cy], [0.0, 0.0, 0.0], [-cy, 0.0, -sy]])
    drz = np.array([[-sz, -cz, 0.0], [cz, -sz, 0.0], [0.0, 0.0, 0.0]])
    rzy = rz @ ry
    return np.stack([rzy @ rx, rzy @ drx, rz @ dry @ rx, drz @ ry @ rx])


class NumpyResidual:
    """Residual ``rho(y)`` of eq. 10 and its analytic Jacobian for one problem, in numpy.

    .. math::
        \\rho = \\left[ \\frac{\\hat\\ell_a - \\xi(s, t)}{r} ;\\;
                 \\sqrt{\\mu} \\frac{W(s) t - w_e}{m_E g} \\right], \\qquad y = (s, t)

    The robot is copied to numpy once (as a scipy user would set up their model); the
    measurements of each problem come in per call (``least_squares(..., args=(lengths, wrench))``).

    Args:
        robot: the robot (its geometry, mass, cable model and ``r`` are copied to numpy).
        mu: equilibrium weight (Table 1: 50).

    Raises:
        ValueError: for a cable model other than rigid / elastic.
    """

    def __init__(self, robot: CableRobot, mu: float = 50.0) -> None:
        m = robot.num_cables
        self.a = robot.exit_points.detach().cpu().double().numpy()
        self.b = robot.anchor_points.detach().cpu().double().numpy()
        self.r = robot.characteristic_length
        self.cw = math.sqrt(mu) / robot.weight
        cable = robot.cable
        if isinstance(cable, ElasticCable):
            self.k = (1.0 / cable.stiffness()).detach().cpu().double().numpy()
            self.h = cable.drum_length.expand(m).detach().cpu().double().numpy()
        elif isinstance(cable, RigidCable):
            self.k = np.zeros(m)
            self.h = np.zeros(m)
        else:
            raise ValueError(
                f"cable: the numpy baseline knows RigidCable and ElasticCable, got {cable!r}"
            )
        self.m = m
        self._eye = np.eye(3)

    def problem(self, lengths, wrench) -> tuple[np.ndarray, np.ndarray]:
        """Check and convert one problem's ``(lengths (m,) [m], wrench (6,) [N, N·m])``."""
        lhat = np.asarray(lengths, dtype=np.float64).reshape(-1)
        w = np.asarray(wrench, dtype=np.float64).reshape(-1)
        if lhat.shape != (self.m,):
            raise ValueError(f"lengths must have {self.m} values, got shape {lhat.shape}")
        if w.shape != (6,):
            raise ValueError(f"wrench must have 6 values [N, N·m], got shape {w.shape}")
        return lhat, w

    def _geometry(self, y: np.ndarray):
        rots = _rotation_and_derivatives(y[3:6])
        rb_all = np.einsum("jkl,il->jik", rots, self.b)  # (4, m, 3): R b_i, dR_j b_i
        rb = rb_all[0]
        vec = y[:3] + rb - self.a
        length = np.sqrt((vec * vec).sum(-1))
        u = vec / length[:, None]
        return rb_all, rb, length, u

    def residuals(self, y: np.ndarray, lhat: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        """``rho(y)`` (m + 6,) for ``y = (x, y, z, phi, theta, psi, t_1..t_m)``.

        ``lhat`` (m,) [m] and ``wrench`` (6,) [N, N·m] as returned by :meth:`problem`.
        """
        _, rb, length, u = self._geometry(y)
        t = y[6:]
        kt = self.k * t
        xi = (length - kt * self.h) / (1.0 + kt)
        moment = np.cross(rb, u)
        rho_f = self.cw * (t @ u - wrench[:3])
        rho_tau = (self.cw / self.r) * (t @ moment - wrench[3:])
        return np.concatenate([(lhat - xi) / self.r, rho_f, rho_tau])

    def jacobian(self, y: np.ndarray, lhat=None, wrench=None) -> np.ndarray:
        """``d rho / d y`` (m + 6, m + 6) (independent of the measurements)."""
        rb_all, rb, length, u = self._geometry(y)
        t = y[6:]
        m, r = self.m, self.r
        drb = rb_all[1:].transpose(1, 2, 0)  # (m, 3, 3): [i, xyz, angle j]
        g = np.concatenate([np.broadcast_to(self._eye, drb.shape), drb], axis=-1)  # (m, 3, 6)
        dl = np.einsum("ik,ikq->iq", u, g)  # (m, 6)
        du = (g - u[:, :, None] * dl[:, None, :]) / length[:, None, None]
        drb6 = np.concatenate([np.zeros_like(drb), drb], axis=-1)
        dmoment = np.cross(drb6, u[:, :, None], axisa=1, axisb=1, axisc=1) + np.cross(
            rb[:, :, None], du, axisa=1, axisb=1, axisc=1
        )
        dforce = np.einsum("i,ikq->kq", t, du)
        dmom = np.einsum("i,ikq->kq", t, dmoment)
        inv = 1.0 / (1.0 + self.k * t)
        dxi_dl = inv
        dxi_dt = -self.k * (self.h + length) * inv * inv
        n = m + 6
        jac = np.empty((n, n))
        jac[:m, :6] = (-dxi_dl / r)[:, None] * dl
        jac[:m, 6:] = np.diag(-dxi_dt / r)
        jac[m : m + 3, :6] = self.cw * dforce
        jac[m + 3 :, :6] = (self.cw / r) * dmom
        jac[m : m + 3, 6:] = self.cw * u.T
        jac[m + 3 :, 6:] = (self.cw / r) * np.cross(rb, u).T
        return jac


def check_against_model(
    robot: CableRobot, poses, tensions, lengths, wrenches, mu: float = 50.0
) -> float:
    """Largest absolute difference between the numpy baseline and the torch model.

    Compares :meth:`NumpyResidual.residuals` / :meth:`NumpyResidual.jacobian` with
    :meth:`cdpr_fk.CableRobot.residuals_and_jacobian` at every given point (float64).

    Args:
        poses: ``(N, 6)`` [m, rad]; tensions: ``(N, m)`` [N]; lengths: ``(N, m)`` [m];
        wrenches: ``(N, 6)`` [N, N·m].

    Returns:
        ``max |rho_np - rho_torch|`` and ``max |J_np - J_torch|`` over all points, the larger.
    """
    model = robot.to(dtype=torch.float64, device="cpu")
    s = torch.as_tensor(poses, dtype=torch.float64).reshape(-1, 6)
    t = torch.as_tensor(tensions, dtype=torch.float64).reshape(s.shape[0], -1)
    lhat = torch.as_tensor(lengths, dtype=torch.float64).reshape(s.shape[0], -1)
    w = torch.as_tensor(wrenches, dtype=torch.float64).reshape(s.shape[0], 6)
    rho, jac = model.residuals_and_jacobian(s, t, lhat, w, mu)
    worst = 0.0
    f = NumpyResidual(model, mu)
    for k in range(s.shape[0]):
        lk, wk = f.problem(lhat[k].numpy(), w[k].numpy())
        y = torch.cat([s[k], t[k]]).numpy()
        worst = max(
            worst,
            float(np.abs(f.residuals(y, lk, wk) - rho[k].numpy()).max()),
            float(np.abs(f.jacobian(y) - jac[k].numpy()).max()),
        )
    return worst


@dataclass
class ScipySolve:
    """One ``scipy.optimize.least_squares`` call.

    Attributes:
        y: ``(m + 6,)`` solution ``(s, t)``; loss: ``|rho|^2`` (eq. 10); iterations: Jacobian
        evaluations (``njev``, one per iteration); nfev: residual evaluations; converged:
        ``status > 0``; time_s: wall time of the call [s].
    """

    y: np.ndarray
    loss: float
    iterations: int
    nfev: int
    converged: bool
    time_s: float


def scipy_solve(
    model: NumpyResidual,
    lengths,
    wrench,
    init_pose,
    init_tensions,
    method: str = "lm",
    tol: float = 1e-12,
    max_nfev: int | None = None,
) -> ScipySolve:
    """Solve one FK problem with ``scipy.optimize.least_squares`` (eq. 10), numpy residual.

    Timed: the conversion of this problem's inputs to numpy and the ``least_squares`` call.

    Args:
        model: the :class:`NumpyResidual` of the robot (built once).
        lengths: ``(m,)`` [m]; wrench: ``(6,)`` [N, N·m]; init_pose ``(6,)``; init_tensions
            ``(m,)``.
        method: ``"lm"`` (MINPACK) or ``"trf"``.
        tol: used for ``ftol``, ``xtol`` and ``gtol`` alike.

    Returns:
        :class:`ScipySolve`.
    """
    from scipy.optimize import least_squares

    start = time.perf_counter()
    lhat, w = model.problem(lengths, wrench)
    y0 = np.concatenate(
        [np.asarray(init_pose, dtype=np.float64), np.asarray(init_tensions, dtype=np.float64)]
    )
    sol = least_squares(
        model.residuals,
        y0,
        jac=model.jacobian,
        method=method,
        ftol=tol,
        xtol=tol,
        gtol=tol,
        max_nfev=max_nfev,
        args=(lhat, w),
    )
    elapsed = time.perf_counter() - start
    return ScipySolve(
        y=sol.x,
        loss=float(2.0 * sol.cost),
        iterations=int(sol.njev if sol.njev is not None else sol.nfev),
        nfev=int(sol.nfev),
        converged=bool(sol.status > 0),
        time_s=elapsed,
    )
