"""The scipy baseline: eq. 10's residual and analytic Jacobian in numpy, as a scipy user writes it.

No solver uses it; :func:`check_against_model` compares it with :class:`cdpr_fk.FKObjective`
before anything is timed. Scope: rigid or elastic cables, an explicit external wrench.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from cdpr_fk.model import CableRobot, ElasticCable, FKObjective, RigidCable


def _rotation_and_derivatives(angles: np.ndarray) -> np.ndarray:
    """``[R, dR/dphi, dR/dtheta, dR/dpsi]`` (4, 3, 3) of ``R = Rz(psi) Ry(theta) Rx(phi)``."""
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
    """Residual ``rho(y)`` (m + 6,) of eq. 10 and its Jacobian for one problem, ``y = (s, t)``.

    The robot (geometry, mass, cable law, ``r``) is copied to numpy once; ``mu`` is the
    equilibrium weight. ``ValueError`` for a cable law other than rigid / elastic.
    """

    def __init__(self, robot: CableRobot, mu: float = 50.0) -> None:
        def np64(x):
            return x.detach().cpu().double().numpy()

        m, cable = robot.num_cables, robot.cable
        self.a, self.b = np64(robot.exit_points), np64(robot.anchor_points)
        self.r = robot.characteristic_length
        self.cw = math.sqrt(mu) / robot.weight
        if isinstance(cable, ElasticCable):
            self.k, self.h = np64(1.0 / cable.stiffness()), np64(cable.drum_length.expand(m))
        elif isinstance(cable, RigidCable):
            self.k, self.h = np.zeros(m), np.zeros(m)
        else:
            raise ValueError(
                f"cable: the baseline knows RigidCable and ElasticCable, got {cable!r}"
            )
        self.m = m
        self._eye = np.eye(3)

    def problem(self, lengths, wrench) -> tuple[np.ndarray, np.ndarray]:
        """One problem's ``lengths`` (m,) [m] and ``wrench`` (6,) [N, N·m], checked, in numpy."""
        lhat = np.asarray(lengths, dtype=np.float64).reshape(-1)
        w = np.asarray(wrench, dtype=np.float64).reshape(-1)
        if lhat.shape != (self.m,):
            raise ValueError(f"lengths must have {self.m} values, got shape {lhat.shape}")
        if w.shape != (6,):
            raise ValueError(f"wrench must have 6 values [N, N·m], got shape {w.shape}")
        return lhat, w

    def _geometry(self, y: np.ndarray):
        rb_all = np.einsum("jkl,il->jik", _rotation_and_derivatives(y[3:6]), self.b)  # (4, m, 3)
        vec = y[:3] + rb_all[0] - self.a
        length = np.sqrt((vec * vec).sum(-1))
        return rb_all, rb_all[0], length, vec / length[:, None]

    def residuals(self, y: np.ndarray, lhat: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        """``rho`` (m + 6,) at ``y`` (6 + m,) for lengths (m,) [m] and wrench (6,) [N, N·m]."""
        _, rb, length, u = self._geometry(y)
        t = y[6:]
        kt = self.k * t
        xi = (length - kt * self.h) / (1.0 + kt)
        rho_f = self.cw * (t @ u - wrench[:3])
        rho_tau = (self.cw / self.r) * (t @ np.cross(rb, u) - wrench[3:])
        return np.concatenate([(lhat - xi) / self.r, rho_f, rho_tau])

    def jacobian(self, y: np.ndarray, lhat=None, wrench=None) -> np.ndarray:
        """``d rho / d y`` (m + 6, m + 6); it does not depend on the measurements."""
        rb_all, rb, length, u = self._geometry(y)
        t, m, r = y[6:], self.m, self.r
        drb = rb_all[1:].transpose(1, 2, 0)  # (m, 3, 3): [i, xyz, angle j]
        g = np.concatenate([np.broadcast_to(self._eye, drb.shape), drb], axis=-1)  # (m, 3, 6)
        dl = np.einsum("ik,ikq->iq", u, g)  # (m, 6)
        du = (g - u[:, :, None] * dl[:, None, :]) / length[:, None, None]
        drb6 = np.concatenate([np.zeros_like(drb), drb], axis=-1)
        dmoment = np.cross(drb6, u[:, :, None], axisa=1, axisb=1, axisc=1) + np.cross(
            rb[:, :, None], du, axisa=1, axisb=1, axisc=1
        )
        inv = 1.0 / (1.0 + self.k * t)
        dxi_dt = -self.k * (self.h + length) * inv * inv
        jac = np.empty((m + 6, m + 6))
        jac[:m, :6] = (-inv / r)[:, None] * dl
        jac[:m, 6:] = np.diag(-dxi_dt / r)
        jac[m : m + 3, :6] = self.cw * np.einsum("i,ikq->kq", t, du)
        jac[m + 3 :, :6] = (self.cw / r) * np.einsum("i,ikq->kq", t, dmoment)
        jac[m : m + 3, 6:] = self.cw * u.T
        jac[m + 3 :, 6:] = (self.cw / r) * np.cross(rb, u).T
        return jac


def check_against_model(
    robot: CableRobot, poses, unknowns, lengths, wrenches, mu: float = 50.0, baseline=None
) -> float:
    """Largest ``|rho_np - rho|`` or ``|J_np - J|`` of the numpy ``baseline`` (a class of
    ``(robot, mu)``: :class:`NumpyResidual` by default) against :class:`FKObjective`, float64.

    Shapes: poses (N, 6) [m, rad], unknowns (N, k) the tensions (N, m) [N] (a sagging robot's
    forces ``(H, V)`` (N, 2m)), lengths (N, m) [m], wrenches (N, 6).
    """
    model = robot.to(dtype=torch.float64, device="cpu")
    s = model.as_tensor(poses).reshape(-1, 6)
    t = model.as_tensor(unknowns).reshape(s.shape[0], -1)
    lhat = model.as_tensor(lengths).reshape(s.shape[0], -1)
    w = model.as_tensor(wrenches).reshape(s.shape[0], 6)
    rho, jac = FKObjective(model, mu).residuals_and_jacobian(s, t, lhat, w)
    f, worst = (NumpyResidual if baseline is None else baseline)(model, mu), 0.0
    problem = getattr(f, "problem", lambda lk, wk: (lk, wk))  # its per-problem constants
    for k in range(s.shape[0]):
        lk, wk = problem(lhat[k].numpy(), w[k].numpy())
        y = torch.cat([s[k], t[k]]).numpy()
        worst = max(
            worst,
            float(np.abs(f.residuals(y, lk, wk) - rho[k].numpy()).max()),
            float(np.abs(f.jacobian(y, lk) - jac[k].numpy()).max()),
        )
    return worst


@dataclass
class ScipySolve:
    """One ``least_squares`` call: ``y`` (m + 6,), ``loss`` = ``|rho|^2``, ``iterations`` (njev),
    ``nfev``, ``converged`` (status > 0) and its wall time ``time_s`` [s]."""

    y: np.ndarray
    loss: float
    iterations: int
    nfev: int
    converged: bool
    time_s: float


def scipy_solve(
    model: NumpyResidual, lengths, wrench, init_pose, init_tensions, method="lm", tol=1e-12
) -> ScipySolve:
    """One FK problem with ``scipy.optimize.least_squares`` (``ftol = xtol = gtol = tol``), timed.

    Shapes: lengths (m,) [m], wrench (6,) [N, N·m], init_pose (6,), init_tensions (m,) [N].
    """
    from scipy.optimize import least_squares

    start = time.perf_counter()
    lhat, w = model.problem(lengths, wrench)
    y0 = np.concatenate([np.asarray(init_pose, np.float64), np.asarray(init_tensions, np.float64)])
    tols = dict(ftol=tol, xtol=tol, gtol=tol)
    sol = least_squares(model.residuals, y0, model.jacobian, method=method, args=(lhat, w), **tols)
    elapsed = time.perf_counter() - start
    return ScipySolve(
        y=sol.x,
        loss=float(2.0 * sol.cost),
        iterations=int(sol.njev if sol.njev is not None else sol.nfev),
        nfev=int(sol.nfev),
        converged=bool(sol.status > 0),
        time_s=elapsed,
    )
