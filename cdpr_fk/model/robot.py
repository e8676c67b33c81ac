"""The CDPR description and its differentiable geometrico-static model (paper §2–§4).

Everything a solver needs lives here, in torch, once: inverse kinematics (eq. 7 + eq. 3/23),
the homogenized wrench matrix (eq. 5), the gravity wrench, the residual vector whose squared
norm is the homogenized objective (eq. 10) and its analytic Jacobian.

Frames (``DESIGN.md``): exit points ``a_i`` in the base frame, anchors ``b_i`` in the platform
frame, ``R = Rz(psi) Ry(theta) Rx(phi)`` maps platform to base, anchor in the base frame
``B_i = p + R b_i``. The paper prints ``R^T b_i`` in eqs. 5–7; with ``R`` mapping platform to base
(as its §2 defines ``bR_p``), ``R b_i`` is the consistent form and is what is used here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from .cables import CableModel, RigidCable
from .rotation import rotation_and_derivatives, rotation_matrix

__all__ = ["CableRobot"]

Tensorish = torch.Tensor | Sequence | float


def _as_matrix(name: str, value, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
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


def _check_distinct(name: str, points: torch.Tensor, tol: float = 1e-9) -> None:
    d = torch.cdist(points, points)
    d = d + torch.eye(len(points), dtype=d.dtype, device=d.device) * (1.0 + tol)
    if (d <= tol).any():
        i, j = (d <= tol).nonzero()[0].tolist()
        raise ValueError(f"{name}: points {i} and {j} coincide ({points[i].tolist()})")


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
        name: str | None = None,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ) -> None:
        device = torch.device(device) if device is not None else torch.device("cpu")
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
        _check_distinct("exit_points", a)
        _check_distinct("anchor_points", b)
        m = a.shape[0]
        if not isinstance(mass, (int, float)) or not math.isfinite(mass) or mass <= 0:
            raise ValueError(f"mass must be a finite number > 0 [kg], got {mass!r}")
        if not isinstance(gravity, (int, float)) or not math.isfinite(gravity) or gravity <= 0:
            raise ValueError(f"gravity must be a finite number > 0 [m/s^2], got {gravity!r}")
        cable = RigidCable() if cable is None else cable
        if not isinstance(cable, CableModel):
            raise ValueError(
                f"cable must be a CableModel (RigidCable, ElasticCable), got {cable!r}"
            )
        if com is None:
            c = torch.zeros(3, dtype=dtype, device=device)
        else:
            c = torch.as_tensor(com, dtype=dtype, device=device)
            if c.shape != (3,) or not torch.isfinite(c).all():
                raise ValueError(f"com must be 3 finite numbers [m], got {c.tolist()}")
        try:
            t_min, t_max = (float(v) for v in tension_bounds)
        except (TypeError, ValueError):
            raise ValueError(
                f"tension_bounds must be (t_min, t_max), got {tension_bounds!r}"
            ) from None
        if not (math.isfinite(t_min) and math.isfinite(t_max) and 0.0 <= t_min < t_max):
            raise ValueError(
                f"tension_bounds must satisfy 0 <= t_min < t_max, got {(t_min, t_max)}"
            )
        if characteristic_length is None:
            r = float(torch.sqrt((b**2).sum() / m))
            if r <= 0:
                raise ValueError(
                    "characteristic_length: all anchors are at P, so r cannot be derived from them;"
                    " set characteristic_length explicitly"
                )
        else:
            r = characteristic_length
            if not isinstance(r, (int, float)) or not math.isfinite(r) or r <= 0:
                raise ValueError(
                    f"characteristic_length must be a finite number > 0 [m], got {r!r}"
                )
        if markers is not None:
            mk = _as_matrix("markers", markers, dtype, device)
            if mk.shape[0] < 3:
                raise ValueError(f"markers: need at least 3 markers, got {mk.shape[0]}")
        else:
            mk = None

        self.exit_points = a
        self.anchor_points = b
        self.mass = float(mass)
        self.gravity = float(gravity)
        self.com = c
        self.tension_bounds = (t_min, t_max)
        self.markers = mk
        self.name = name
        self._r = float(r)
        self._cable_spec = cable
        self.cable = cable.bind(m, dtype, device)
        self.dtype = dtype
        self.device = device
        self._com_is_p = bool((c == 0).all())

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
        return self.mass * self.gravity

    def to(self, device=None, dtype: torch.dtype | None = None) -> CableRobot:
        """A copy of the robot with its tensors on ``device`` / of ``dtype``."""
        return CableRobot(
            self.exit_points.cpu(),
            self.anchor_points.cpu(),
            self.mass,
            self._cable_spec,
            com=self.com.cpu(),
            tension_bounds=self.tension_bounds,
            characteristic_length=self._r,
            gravity=self.gravity,
            markers=None if self.markers is None else self.markers.cpu(),
            name=self.name,
            dtype=dtype or self.dtype,
            device=device or self.device,
        )

    def __repr__(self) -> str:
        name = f"{self.name!r}, " if self.name else ""
        return (
            f"CableRobot({name}m={self.num_cables}, mass={self.mass} kg, "
            f"r={self._r:.4g} m, cable={self._cable_spec!r})"
        )

    # ------------------------------------------------------------------ helpers
    def as_tensor(self, value, name: str = "value") -> torch.Tensor:
        """``value`` as a tensor of the robot's dtype and device (no copy when it already is)."""
        try:
            return torch.as_tensor(value, dtype=self.dtype, device=self.device)
        except (TypeError, ValueError, RuntimeError) as exc:
            raise ValueError(f"{name} must be numeric: {exc}") from None

    def _pose(self, pose) -> torch.Tensor:
        s = self.as_tensor(pose, "pose")
        if s.ndim == 0 or s.shape[-1] != 6:
            raise ValueError(f"pose must have shape (..., 6), got {tuple(s.shape)}")
        return s

    def _per_cable(self, value, name: str) -> torch.Tensor:
        t = self.as_tensor(value, name)
        if t.ndim == 0 or t.shape[-1] != self.num_cables:
            raise ValueError(
                f"{name} must have shape (..., {self.num_cables}) for this {self.num_cables}-cable"
                f" robot, got {tuple(t.shape)}"
            )
        return t

    def _wrench(self, wrench) -> torch.Tensor:
        w = self.as_tensor(wrench, "wrench")
        if w.ndim == 0 or w.shape[-1] != 6:
            raise ValueError(f"wrench must have shape (..., 6) [N, N·m], got {tuple(w.shape)}")
        return w

    # ------------------------------------------------------------------ kinematics
    def rotation(self, pose) -> torch.Tensor:
        """Rotation matrix ``R = Rz(psi) Ry(theta) Rx(phi)`` (§4.2), platform to base.

        Args:
            pose: ``(..., 6)`` ``(x, y, z, phi, theta, psi)`` [m, rad].

        Returns:
            ``(..., 3, 3)``.
        """
        return rotation_matrix(self._pose(pose)[..., 3:])

    def anchors_in_base(self, pose) -> torch.Tensor:
        """Anchor points in the base frame ``B_i = p + R b_i`` (..., m, 3) [m] (eq. 1)."""
        s = self._pose(pose)
        rb = self.anchor_points @ rotation_matrix(s[..., 3:]).transpose(-1, -2)
        return s[..., None, :3] + rb

    def cable_vectors(self, pose) -> torch.Tensor:
        """Cable vectors from exit to anchor ``L_i = p + R b_i - a_i`` (..., m, 3) [m] (eq. 6)."""
        return self.anchors_in_base(pose) - self.exit_points

    def cable_lengths(self, pose) -> torch.Tensor:
        """Elongated cable lengths ``l_i = |p + R b_i - a_i|`` (eq. 7).

        Args:
            pose: ``(..., 6)`` [m, rad].

        Returns:
            ``(..., m)`` [m].
        """
        return torch.linalg.vector_norm(self.cable_vectors(pose), dim=-1)

    def unstrained_lengths(self, pose, tensions) -> torch.Tensor:
        """Inverse geometrico-static map ``xi(s, t)``: unstrained (encoder) lengths (eq. 7 + 3/23).

        Args:
            pose: ``(..., 6)`` [m, rad].
            tensions: ``(..., m)`` [N].

        Returns:
            ``(..., m)`` unstrained lengths ``l_a`` [m].
        """
        t = self._per_cable(tensions, "tensions")
        return self.cable.unstrained(self.cable_lengths(pose), t)

    # ------------------------------------------------------------------ statics
    def wrench_matrix(self, pose) -> torch.Tensor:
        """Homogenized wrench matrix ``W(s)`` (eq. 5), column i ``[u_i ; (R b_i x u_i) / r]``.

        Static equilibrium (eq. 4) reads ``W(s) t = w_e``.

        Args:
            pose: ``(..., 6)`` [m, rad].

        Returns:
            ``(..., 6, m)`` (dimensionless).
        """
        s = self._pose(pose)
        rb = self.anchor_points @ rotation_matrix(s[..., 3:]).transpose(-1, -2)
        vec = s[..., None, :3] + rb - self.exit_points
        u = vec / torch.linalg.vector_norm(vec, dim=-1, keepdim=True)
        moment = torch.linalg.cross(rb, u, dim=-1) / self._r
        return torch.cat([u, moment], dim=-1).transpose(-1, -2)

    def gravity_wrench(self, pose) -> torch.Tensor:
        """Physical gravity wrench on the platform, base frame, about P.

        ``f = (0, 0, -m g)``, ``tau = (R c) x f`` with ``c`` the platform-frame centre of mass.

        Args:
            pose: ``(..., 6)`` [m, rad].

        Returns:
            ``(..., 6)`` [N, N·m].
        """
        s = self._pose(pose)
        f = torch.zeros(s.shape[:-1] + (3,), dtype=s.dtype, device=s.device)
        f[..., 2] = -self.weight
        if self._com_is_p:
            return torch.cat([f, torch.zeros_like(f)], dim=-1)
        rc = rotation_matrix(s[..., 3:]) @ self.com
        return torch.cat([f, torch.linalg.cross(rc, f, dim=-1)], dim=-1)

    def homogenize(self, wrench) -> torch.Tensor:
        """Homogenize a physical wrench: ``w_e = (f, tau / r)`` (eq. 5 text).

        Args:
            wrench: ``(..., 6)`` [N, N·m].

        Returns:
            ``(..., 6)`` [N].
        """
        w = self._wrench(wrench)
        return torch.cat([w[..., :3], w[..., 3:] / self._r], dim=-1)

    def dehomogenize(self, wrench) -> torch.Tensor:
        """Inverse of :meth:`homogenize`: ``(f, r tau_h)`` (..., 6) [N, N·m]."""
        w = self._wrench(wrench)
        return torch.cat([w[..., :3], w[..., 3:] * self._r], dim=-1)

    # ------------------------------------------------------------------ objective
    def residuals(self, pose, tensions, lengths, wrench=None, mu: float = 50.0) -> torch.Tensor:
        """Residual vector of the homogenized objective, ``|rho|^2 = L_hat`` (eq. 10).

        .. math::
            \\rho = \\left[ \\frac{\\hat\\ell_a - \\xi(s, t)}{r} ;\\;
                     \\sqrt{\\mu} \\frac{W(s) t - w_e}{m_E g} \\right]

        Args:
            pose: ``(..., 6)`` [m, rad].
            tensions: ``(..., m)`` [N].
            lengths: measured unstrained lengths ``l_hat_a`` (..., m) [m].
            wrench: physical external wrench (..., 6) [N, N·m], base frame, about P; ``None``
                means gravity alone, recomputed from the pose (it depends on it when the centre
                of mass is off P).
            mu: penalty weight of the equilibrium term (Table 1: 50).

        Returns:
            ``(..., m + 6)`` (dimensionless).
        """
        return self._evaluate(pose, tensions, lengths, wrench, mu, jacobian=False)[0]

    def loss(self, pose, tensions, lengths, wrench=None, mu: float = 50.0) -> torch.Tensor:
        """Homogenized objective ``L_hat`` (eq. 10), shape ``(...)``; see :meth:`residuals`."""
        rho = self.residuals(pose, tensions, lengths, wrench, mu)
        return (rho * rho).sum(-1)

    def jacobian(self, pose, tensions, lengths, wrench=None, mu: float = 50.0) -> torch.Tensor:
        """Analytic Jacobian of :meth:`residuals` with respect to ``y = (s, t)``.

        Returns:
            ``(..., m + 6, m + 6)``: rows the residuals, columns ``(x, y, z, phi, theta, psi,
            t_1..t_m)``.
        """
        return self._evaluate(pose, tensions, lengths, wrench, mu, jacobian=True)[1]

    def residuals_and_jacobian(
        self, pose, tensions, lengths, wrench=None, mu: float = 50.0
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(rho, d rho / d y)`` in one pass: shapes ``(..., m + 6)`` and ``(..., m + 6, m + 6)``."""
        return self._evaluate(pose, tensions, lengths, wrench, mu, jacobian=True)

    def _evaluate(self, pose, tensions, lengths, wrench, mu, jacobian: bool):
        s = self._pose(pose)
        t = self._per_cable(tensions, "tensions")
        lhat = self._per_cable(lengths, "lengths")
        m, r = self.num_cables, self._r
        batch = torch.broadcast_shapes(s.shape[:-1], t.shape[:-1], lhat.shape[:-1])
        if wrench is not None:
            w = self._wrench(wrench)
            batch = torch.broadcast_shapes(batch, w.shape[:-1])

        rots = rotation_and_derivatives(s[..., 3:])  # (..., 4, 3, 3)
        # R b_i and (dR/dangle_j) b_i for every cable: (..., 4, m, 3)
        rb_all = self.anchor_points @ rots.transpose(-1, -2)
        rb = rb_all[..., 0, :, :]
        vec = s[..., None, :3] + rb - self.exit_points  # L_i (..., m, 3)
        length = torch.linalg.vector_norm(vec, dim=-1)  # l_i (..., m)
        u = vec / length[..., None]
        xi = self.cable.unstrained(length, t)
        moment = torch.linalg.cross(rb, u, dim=-1)  # R b_i x u_i (..., m, 3)
        force_sum = (t[..., None] * u).sum(-2)  # (..., 3)
        moment_sum = (t[..., None] * moment).sum(-2)
        cw = math.sqrt(mu) / self.weight
        if wrench is None:
            f_ext = torch.zeros(3, dtype=s.dtype, device=s.device)
            f_ext[2] = -self.weight
            if self._com_is_p:
                tau_ext = torch.zeros(3, dtype=s.dtype, device=s.device)
            else:
                rc_all = rots @ self.com  # (..., 4, 3): R c and dR_j c
                tau_ext = torch.linalg.cross(rc_all[..., 0, :], f_ext.expand_as(rc_all[..., 0, :]))
        else:
            f_ext, tau_ext = w[..., :3], w[..., 3:]
        rho_len = (lhat - xi) / r
        rho_f = cw * (force_sum - f_ext)
        rho_tau = (cw / r) * (moment_sum - tau_ext)
        rho = torch.cat(
            [
                rho_len.expand(batch + (m,)),
                rho_f.expand(batch + (3,)),
                rho_tau.expand(batch + (3,)),
            ],
            dim=-1,
        )
        if not jacobian:
            return rho, None

        # d L_i / d q: translation part is the identity, rotation part is dR_j b_i.
        drb = rb_all[..., 1:, :, :].movedim(-3, -1)  # (..., m, 3, 3): [i, xyz, angle j]
        eye = torch.eye(3, dtype=s.dtype, device=s.device).expand(drb.shape)
        g = torch.cat([eye, drb], dim=-1)  # (..., m, 3, 6)
        dl = (u[..., :, None] * g).sum(-2)  # dl_i/dq (..., m, 6)
        du = (g - u[..., :, None] * dl[..., None, :]) / length[..., None, None]  # (..., m, 3, 6)
        drb6 = torch.cat([torch.zeros_like(drb), drb], dim=-1)  # d(R b_i)/dq (..., m, 3, 6)
        dmoment = torch.linalg.cross(drb6, u[..., None].expand_as(du), dim=-2) + torch.linalg.cross(
            rb[..., None].expand_as(du), du, dim=-2
        )
        tw = t[..., :, None, None]
        dforce = (tw * du).sum(-3)  # (..., 3, 6)
        dmom = (tw * dmoment).sum(-3)
        if wrench is None and not self._com_is_p:
            drc = rc_all[..., 1:, :]  # (..., 3 angles, 3)
            dtau_ext = torch.linalg.cross(drc, f_ext.expand_as(drc), dim=-1).transpose(-1, -2)
            dmom = dmom - torch.cat([torch.zeros_like(dtau_ext), dtau_ext], dim=-1)
        dxi_dl, dxi_dt = self.cable.derivatives(length, t)
        top = torch.cat([(-dxi_dl / r)[..., None] * dl, torch.diag_embed(-dxi_dt / r)], dim=-1)
        wmat = torch.cat([u, moment / r], dim=-1).transpose(-1, -2)  # (..., 6, m)
        bottom = cw * torch.cat([torch.cat([dforce, dmom / r], dim=-2), wmat], dim=-1)
        n = m + 6
        jac = torch.cat([top.expand(batch + (m, n)), bottom.expand(batch + (6, n))], dim=-2)
        return rho, jac
