"""The scipy baseline of the sag model: the DGSP with elastic catenaries in numpy, as a scipy user
writes it (the textbook chord equations and their derivatives).

Unknowns ``y = (s, H_1..H_m, V_1..V_m)``; residuals ``[(x_h - rho_i) / r ; (z_h - h_i) / r ;
sqrt(mu) (-sum_i [f_i ; R b_i x f_i / r] - w_e) / (m_E g)]`` with ``f_i = H_i e_i + V_i e_z``,
as :mod:`cdpr_fk.model.sag_evaluation`. No solver uses it; :func:`check_sag_against_model`
compares it with :class:`cdpr_fk.FKObjective` before anything is timed. Scope: a
:class:`~cdpr_fk.model.SaggingCable` without drum length, ``w > 0``, an explicit external wrench.
"""

from __future__ import annotations

import math

import numpy as np

from cdpr_fk.model import CableRobot, SaggingCable

from .scipy_baseline import _rotation_and_derivatives, check_against_model


class NumpySagResidual:
    """Residual (2m + 6,) and Jacobian (2m + 6, 6 + 2m) of the sag DGSP for one problem."""

    def __init__(self, robot: CableRobot, mu: float = 50.0) -> None:
        cable = robot.cable
        if not isinstance(cable, SaggingCable):
            raise ValueError(f"cable: the sag baseline needs a SaggingCable, got {cable!r}")
        self.c = cable.compliance().detach().cpu().double().numpy()
        self.w = cable.weight_per_length(robot.gravity).detach().cpu().double().numpy()
        if (cable.drum().cpu().numpy() != 0).any() or (self.w <= 0).any():
            raise ValueError("the sag baseline covers drum_length 0 and linear_density > 0 only")
        self.a = robot.exit_points.detach().cpu().double().numpy()
        self.b = robot.anchor_points.detach().cpu().double().numpy()
        self.m, self.r = robot.num_cables, robot.characteristic_length
        self.cw = math.sqrt(mu) / robot.weight

    def _geometry(self, y):
        rots = _rotation_and_derivatives(y[3:6])
        rb_all = np.einsum("jkl,il->jik", rots, self.b)  # (4, m, 3): R b, dR/d angle b
        d = self.a - (y[:3] + rb_all[0])  # anchor -> exit
        rho = np.hypot(d[:, 0], d[:, 1])
        e = np.zeros_like(d)
        e[:, :2] = d[:, :2] / rho[:, None]
        return rb_all, d, rho, e

    def _chord(self, h, v, l0):
        c, w = self.c, self.w
        big_w = v + w * l0
        ta, tb = np.hypot(h, v), np.hypot(h, big_w)
        ash = np.arcsinh(big_w / h) - np.arcsinh(v / h)
        x = c * h * l0 + h / w * ash
        z = c * v * l0 + c * w * l0 * l0 / 2.0 + (tb - ta) / w
        k = (big_w / tb - v / ta) / w
        cross = h / w * (1.0 / tb - 1.0 / ta)
        return x, z, (c * l0 + ash / w - k, cross, cross, c * l0 + k)

    def residuals(self, y, lhat, wrench):
        """``rho`` (2m + 6,) at ``y`` (6 + 2m,), lengths (m,) [m], wrench (6,) [N, N·m]."""
        m, r = self.m, self.r
        h, v = y[6 : 6 + m], y[6 + m :]
        rb_all, d, rho, e = self._geometry(y)
        x, z, _ = self._chord(h, v, lhat)
        f = h[:, None] * e
        f[:, 2] += v
        moment = np.cross(rb_all[0], f).sum(0)
        eq = self.cw * (
            -np.concatenate([f.sum(0), moment / r]) - wrench * [1, 1, 1, 1 / r, 1 / r, 1 / r]
        )
        return np.concatenate([(x - rho) / r, (z - d[:, 2]) / r, eq])

    def jacobian(self, y, lhat, wrench=None):
        """``d rho / d y`` (2m + 6, 6 + 2m)."""
        m, r = self.m, self.r
        h, v = y[6 : 6 + m], y[6 + m :]
        rb_all, d, rho, e = self._geometry(y)
        _, _, (dxh, dxv, dzh, dzv) = self._chord(h, v, lhat)
        drb = rb_all[1:].transpose(1, 2, 0)  # (m, 3, 3): [i, xyz, angle]
        db = np.concatenate([np.broadcast_to(np.eye(3), drb.shape), drb], -1)  # dB_i/dq (m, 3, 6)
        e2 = e[:, :2]
        dd2 = -db[:, :2, :]
        drho = np.einsum("ik,ikq->iq", e2, dd2)
        de = np.zeros((m, 3, 6))
        de[:, :2, :] = (dd2 - e2[:, :, None] * drho[:, None, :]) / rho[:, None, None]
        jac = np.zeros((2 * m + 6, 6 + 2 * m))
        idx = np.arange(m)
        jac[:m, :6] = -drho / r
        jac[m : 2 * m, :6] = db[:, 2, :] / r
        jac[idx, 6 + idx], jac[idx, 6 + m + idx] = dxh / r, dxv / r
        jac[m + idx, 6 + idx], jac[m + idx, 6 + m + idx] = dzh / r, dzv / r
        f = h[:, None] * e
        f[:, 2] += v
        df = h[:, None, None] * de  # (m, 3, 6)
        drb6 = np.concatenate([np.zeros_like(drb), drb], -1)
        rb = rb_all[0]
        dmom = np.cross(drb6, f[:, :, None], axisa=1, axisb=1, axisc=1)
        dmom += np.cross(rb[:, :, None], df, axisa=1, axisb=1, axisc=1)
        jac[2 * m : 2 * m + 3, :6] = -self.cw * df.sum(0)
        jac[2 * m + 3 :, :6] = -self.cw / r * dmom.sum(0)
        ez = np.zeros_like(e)
        ez[:, 2] = 1.0
        jac[2 * m : 2 * m + 3, 6 : 6 + m] = -self.cw * e.T
        jac[2 * m + 3 :, 6 : 6 + m] = -self.cw / r * np.cross(rb, e).T
        jac[2 * m : 2 * m + 3, 6 + m :] = -self.cw * ez.T
        jac[2 * m + 3 :, 6 + m :] = -self.cw / r * np.cross(rb, ez).T
        return jac


def check_sag_against_model(robot: CableRobot, poses, forces, lengths, wrenches, mu=50.0):
    """Largest ``|rho_np - rho|`` or ``|J_np - J|`` of :class:`NumpySagResidual` against
    :class:`FKObjective` (float64, a sagging robot): poses (N, 6) [m, rad], forces (N, 2m)
    ``(H, V)`` [N], lengths (N, m) [m], wrenches (N, 6) [N, N·m]."""
    return check_against_model(robot, poses, forces, lengths, wrenches, mu, NumpySagResidual)
