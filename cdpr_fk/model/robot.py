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
from .rotation import _compose, _elementary_homogeneous, rotation_matrix
from .shapes import broadcast_shapes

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
        if isinstance(mass, bool) or not isinstance(mass, (int, float)):
            raise ValueError(f"mass must be a finite number > 0 [kg], got {mass!r}")
        if not math.isfinite(mass) or mass <= 0:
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

    # The geometry of eqs. 1, 5–7, once: every public method and _evaluate go through these.
    def _lever_arms(self, rot: torch.Tensor) -> torch.Tensor:
        """``R b_i`` (..., m, 3) for rotations ``rot`` (..., 3, 3)."""
        return self.anchor_points @ rot.transpose(-1, -2)

    def _cables(self, s: torch.Tensor, rb: torch.Tensor):
        """Cable vectors ``L_i = p + R b_i - a_i`` (eq. 6), lengths ``l_i`` (eq. 7), unit ``u_i``."""
        vec = s[..., None, :3] + rb - self.exit_points
        length = torch.linalg.vector_norm(vec, dim=-1)
        return vec, length, vec / length[..., None]

    def _wrench_rows(self, rb: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Columns of ``W`` (eq. 5) as rows ``[u_i ; (R b_i x u_i) / r]`` (..., m, 6)."""
        return torch.cat([u, torch.linalg.cross(rb, u, dim=-1) / self._r], dim=-1)

    def _gravity_torque(self, rot: torch.Tensor) -> torch.Tensor:
        """``tau = (R c) x f`` (..., 3) [N·m], ``f = (0, 0, -m g)``."""
        rc = rot @ self.com
        f = torch.zeros_like(rc)
        f[..., 2] = -self.weight
        return torch.linalg.cross(rc, f, dim=-1)

    def anchors_in_base(self, pose) -> torch.Tensor:
        """Anchor points in the base frame ``B_i = p + R b_i`` (..., m, 3) [m] (eq. 1)."""
        s = self._pose(pose)
        return s[..., None, :3] + self._lever_arms(rotation_matrix(s[..., 3:]))

    def cable_vectors(self, pose) -> torch.Tensor:
        """Cable vectors from exit to anchor ``L_i = p + R b_i - a_i`` (..., m, 3) [m] (eq. 6)."""
        s = self._pose(pose)
        return self._cables(s, self._lever_arms(rotation_matrix(s[..., 3:])))[0]

    def cable_lengths(self, pose) -> torch.Tensor:
        """Elongated cable lengths ``l_i = |p + R b_i - a_i|`` (eq. 7).

        Args:
            pose: ``(..., 6)`` [m, rad].

        Returns:
            ``(..., m)`` [m].
        """
        s = self._pose(pose)
        return self._cables(s, self._lever_arms(rotation_matrix(s[..., 3:])))[1]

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
        rb = self._lever_arms(rotation_matrix(s[..., 3:]))
        return self._wrench_rows(rb, self._cables(s, rb)[2]).transpose(-1, -2)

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
        return torch.cat([f, self._gravity_torque(rotation_matrix(s[..., 3:]))], dim=-1)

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

    def _constants(self, gravity: bool) -> tuple[torch.Tensor, ...]:
        """Constants of :meth:`_evaluate`, built once per robot (and per ``gravity``).

        * ``C`` (108, K): every pose derivative of the per-cable quantities (the cable vector
          ``L_i`` and the moment ``R b_i x L_i``) is multilinear in the per-angle vectors
          ``(1, cos, sin)`` and affine in the position, so all of them are ``F(s) @ C`` with
          ``F`` the 108 products of those (:func:`_features`). ``C`` is exact: the homogeneous
          form of the model (:func:`_multilinear_blocks`) evaluated on the 108 basis inputs.
          ``gravity=True`` appends the derivatives of the gravity wrench of a centre of mass
          off P as a pseudo-cable of weight 1.
        * the index and sign pattern of ``R = Rz Ry Rx`` in the 27 angle monomials (each entry
          is a sum of at most two of them; an element-wise sum, so batch-invariant);
        * the gravity force ``(0, 0, -m_E g)`` and the homogenizing scale ``(1, 1, 1, 1/r x3)``.

        Built on first use, outside any compiled region when the LM solver compiles.
        """
        cache = self.__dict__.setdefault("_constants_cache", {})
        if gravity not in cache:
            kw = {"dtype": torch.float64}
            eye, eye4 = torch.eye(3, **kw), torch.eye(4, **kw)
            idx = torch.cartesian_prod(*(torch.arange(k) for k in (3, 3, 3, 4)))
            blocks = _multilinear_blocks(
                eye[idx[:, 0]],
                eye[idx[:, 1]],
                eye[idx[:, 2]],
                eye4[idx[:, 3]],
                self.exit_points.to("cpu", torch.float64),
                self.anchor_points.to("cpu", torch.float64),
                self.com.to("cpu", torch.float64) if gravity else None,
                self.weight,
                self._r,
            )
            coef = blocks.flatten(1)
            # R in the monomials: the coefficients of the constant-position features.
            rot = _multilinear_rotation(eye[idx[:, 0]], eye[idx[:, 1]], eye[idx[:, 2]])
            rot = rot.flatten(1)[idx[:, 3] == 0]  # (27, 9)
            nz = rot != 0
            if int(nz.sum(0).max()) > 2:
                raise AssertionError("rotation entries are sums of at most two monomials")
            order = torch.sort(nz.to(torch.int8), dim=0, descending=True, stable=True).indices
            pick = order[:2]  # (2, 9) monomial indices, the second may be a zero coefficient
            sign = torch.gather(rot, 0, pick)
            force = torch.tensor([0.0, 0.0, -self.weight], **kw)
            scale = torch.tensor([1.0] * 3 + [1.0 / self._r] * 3, **kw)
            cache[gravity] = tuple(
                x.to(device=self.device, dtype=dt).contiguous()
                for x, dt in (
                    (coef, self.dtype),
                    (pick.flatten(), torch.int64),
                    (sign, self.dtype),
                    (force, self.dtype),
                    (scale, self.dtype),
                )
            )
        return cache[gravity]

    def _evaluate(self, pose, tensions, lengths, wrench, mu, jacobian: bool):
        """Residuals (eq. 10) and, when asked, their Jacobian, in few large kernels.

        Latency at B = 1 is the number of kernels (``SOLVER_NOTES.md``). The residuals are
        computed element-wise from ``R`` (batch-invariant to the last bit); every pose
        derivative of the cable vectors and moments comes out of one matrix product
        ``F(s) @ C`` (:meth:`_constants`) and their tension-weighted sum out of one batched
        product.
        """
        s = self._pose(pose)
        t = self._per_cable(tensions, "tensions")
        lhat = self._per_cable(lengths, "lengths")
        m, r = self.num_cables, self._r
        if wrench is not None:
            w = self._wrench(wrench)
        gravity = wrench is None and not self._com_is_p
        coef, pick, sign, f_ext, scale = self._constants(gravity)
        mono, feats = _features(s, position=jacobian)
        rot = (mono.index_select(-1, pick).unflatten(-1, (2, 9)) * sign).sum(-2)
        rot = rot.unflatten(-1, (3, 3))  # R (..., 3, 3)
        rb = self._lever_arms(rot)  # R b_i (..., m, 3)
        _, length, u = self._cables(s, rb)  # l_i (..., m), u_i (..., m, 3)
        xi = self.cable.unstrained(length, t)
        wcols = self._wrench_rows(rb, u)  # columns of W (eq. 5) as rows (..., m, 6)
        cw = math.sqrt(mu) / self.weight
        wt = (t[..., None] * wcols).sum(-2)  # W t (..., 6)
        if wrench is not None:
            w_h = w * scale
        elif self._com_is_p:
            w_h = torch.cat([f_ext, torch.zeros_like(f_ext)])  # tau = 0, homogenized alike
        else:
            tau = self._gravity_torque(rot)
            w_h = torch.cat([f_ext.expand_as(tau), tau / r], -1)
        rho_w = cw * (wt - w_h)
        batch = broadcast_shapes(rho_w.shape[:-1], xi.shape[:-1], lhat.shape[:-1])
        rho_len = _expand((lhat - xi) / r, batch + (m,))
        rho_w = _expand(rho_w, batch + (6,))
        if not jacobian:
            return torch.cat([rho_len, rho_w], dim=-1), None

        dv = _mm(feats[..., None, :], coef)[..., 0, :].unflatten(
            -1, (-1, 36)
        )  # dV_i/dq (..., m (+1), 36), V = l wcol
        k = t / length
        kp = torch.nn.functional.pad(k, (0, 1), value=1.0) if gravity else k
        # d(W t)/dq = sum_i k_i dV_i/dq - wcol_i (k_i dl_i/dq)^T, k_i = t_i / l_i
        dl = _mm(u[..., None, :], dv[..., :m, :18].unflatten(-1, (3, 6)))[..., 0, :]
        dwt = _mm(kp[..., None, :], dv)[..., 0, :].unflatten(-1, (6, 6))
        dwt = dwt - _mm(wcols.transpose(-1, -2), k[..., None] * dl)
        dxi_dl, dxi_dt = self.cable.derivatives(length, t)
        top = [
            _expand((-dxi_dl / r)[..., None] * dl, batch + (m, 6)),
            _expand(torch.diag_embed(-dxi_dt / r), batch + (m, m)),
        ]
        bottom = [
            _expand(cw * dwt, batch + (6, 6)),
            _expand(cw * wcols.transpose(-1, -2), batch + (6, m)),
        ]
        out = torch.cat([torch.cat(top, dim=-1), torch.cat(bottom, dim=-1)], dim=-2)
        return torch.cat([rho_len, rho_w], dim=-1), out


def _mm(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a @ b``; under ``torch.compile`` as a product-and-sum, which inductor fuses with its
    neighbours instead of calling an external (per-call costly) matmul kernel."""
    if torch.compiler.is_compiling():
        return (a[..., :, :, None] * b[..., None, :, :]).sum(-2)
    return a @ b


def _expand(x: torch.Tensor, shape) -> torch.Tensor:
    return x if x.shape == shape else x.expand(shape)


def _features(s: torch.Tensor, position: bool = True):
    """Angle monomials (..., 27) ``v_phi[a] v_theta[b] v_psi[c]``, ``v = (1, cos, sin)`` of each
    angle, and (``position=True``) the features ``F(s)`` (..., 108): those times ``w[d]``,
    ``w = (1, x, y, z)``; ``None`` in their place otherwise (the residuals need only R)."""
    ang = s[..., 3:]
    v = torch.nn.functional.pad(
        torch.stack([torch.cos(ang), torch.sin(ang)], -1), (1, 0), value=1.0
    )
    f = (v[..., 0, :, None] * v[..., 1, None, :]).flatten(-2)
    f = (f[..., :, None] * v[..., 2, None, :]).flatten(-2)
    if not position:
        return f, None
    w = torch.nn.functional.pad(s[..., :3], (1, 0), value=1.0)
    return f, (f[..., :, None] * w[..., None, :]).flatten(-2)


def _multilinear_blocks(vx, vy, vz, w, a, b, com, weight, r):
    """Homogeneous (degree one in each of ``vx, vy, vz, w``) form of the per-cable quantities.

    With ``v = (1, cos, sin)`` of each angle and ``w = (1, p)`` it is the model itself:
    per cable ``[V_i, dV_i/dq]`` (42 values), ``V_i = [L_i ; (R b_i x L_i) / r]`` with
    ``L_i = p + R b_i - a_i`` (eq. 6, 5) and ``dV_i/dq`` (6 x 6, row-major, columns
    ``(x, y, z, phi, theta, psi)``); with ``com`` a last block ``-[w_e, dw_e/dq]`` of the
    homogenized gravity wrench ``w_e = (f, (R c x f) / r)``, ``f = (0, 0, -m_E g)``.
    Inputs ``(N, 3)`` x3, ``(N, 4)``; output ``(N, m (+1), 42)``.
    """
    rots = _multilinear_rotation(vx, vy, vz, derivatives=True)
    one = (vx[:, 0] * vy[:, 0] * vz[:, 0])[:, None, None]  # the constant monomial
    w0, pp = w[:, 0, None, None], w[:, None, 1:]
    rb_all = b @ rots.transpose(-1, -2)  # (N, 4, m, 3)
    rb, drb = rb_all[:, 0], rb_all[:, 1:]  # (N, m, 3), (N, 3 angles, m, 3)
    m = a.shape[0]
    eye = torch.eye(3, dtype=torch.float64)
    dvec_dp = (one * w0)[..., None] * eye.expand(len(w), m, 3, 3)  # [i, xyz, p_j]
    dvec_da = (w0[..., None] * drb).permute(0, 2, 3, 1)  # [i, xyz, angle j]
    dmom_dp = w0[..., None] * torch.linalg.cross(
        rb[:, :, None, :].expand(-1, -1, 3, -1), eye.expand(len(w), m, 3, 3), dim=-1
    ).transpose(-1, -2)  # [i, xyz, p_j]: rb x e_j
    lever = pp - w0 * a  # p - a_i, (N, m, 3)
    dmom_da = torch.linalg.cross(drb, lever[:, None].expand_as(drb), dim=-1).permute(0, 2, 3, 1)
    dv = torch.cat(
        [torch.cat([dvec_dp, dvec_da], -1), torch.cat([dmom_dp, dmom_da], -1) / r], -2
    )  # (N, m, 6, 6)
    blocks = dv.flatten(-2)  # (N, m, 36)
    if com is None:
        return blocks
    f = torch.tensor([0.0, 0.0, -weight], dtype=torch.float64)
    rc_all = rots @ com  # (N, 4, 3)
    tau = torch.linalg.cross(rc_all, f.expand_as(rc_all), dim=-1)  # (N, 4, 3)
    ext = torch.zeros(len(w), 6, 6, dtype=torch.float64)
    ext[:, 3:, 3:] = w0 * tau[:, 1:].transpose(-1, -2) / r
    return torch.cat([blocks, -ext.flatten(1)[:, None]], 1)


def _multilinear_rotation(vx, vy, vz, derivatives: bool = False):
    """``R = Rz Ry Rx`` (N, 3, 3) in homogeneous form, ``v = (1, cos, sin)`` of each angle
    (paper §4.2); with ``derivatives`` (N, 4, 3, 3): ``[R, dR/dphi, dR/dtheta, dR/dpsi]``."""
    one, c, s = torch.stack([vx, vy, vz], 1).unbind(-1)  # (N, 3 axes) each
    e, de = _elementary_homogeneous(one, c, s)
    if not derivatives:
        return e[:, 2] @ e[:, 1] @ e[:, 0]
    return _compose(e, de)
