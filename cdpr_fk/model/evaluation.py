"""Fast evaluation of the objective's residuals (eq. 10) and their analytic Jacobian.

The solvers' hot path. Every pose derivative of the per-cable quantities (the cable vector
``L_i`` and the moment ``R b_i x L_i``) is multilinear in the per-angle vectors
``v = (1, cos, sin)`` and affine in the position, so all of them are one product ``F(s) @ C``
with ``F`` the 108 products of those and ``C`` a constant table built once per robot
(:func:`tables`, held with the other constants by :class:`EvaluationTables`, which an objective
owns). The residuals are computed element-wise from ``R`` (batch-invariant to the
last bit) and the tension-weighted sums of the derivatives come out of one batched product.

Public interface (used by :class:`~cdpr_fk.model.objective.FKObjective` and the compiled
kernels): :func:`evaluate`, :class:`EvaluationTables`, :func:`tables`, :data:`DEFAULT_MU`.
"""

from __future__ import annotations

import copy
import math
import threading
import weakref

import torch

from .cables import ElasticCable, RigidCable
from .geometry import cable_geometry, gravity_torque, lever_arms, wrench_rows
from .kinematics import anchor_derivatives, pose_geometry
from .linalg import matmul as _mm
from .linalg import matmul_constant, sparse_columns, sum_rows
from .rotation import _compose, _elementary_homogeneous
from .shapes import broadcast_shapes

__all__ = [
    "DEFAULT_MU",
    "EvaluationTables",
    "evaluate",
    "batch_last_size",
    "evaluate_batch_last",
    "evaluate_flat",
    "evaluate_rows",
    "gravity_wrench_homogenized",
    "homogenizing_scale",
    "tables",
]

DEFAULT_MU = 50.0
"""Penalty weight ``mu`` of the equilibrium term of eq. 10 (Table 1)."""


def tables(robot, gravity: bool) -> tuple[torch.Tensor, ...]:
    """The constant tables of :func:`evaluate` for ``robot``, computed (not cached: see
    :class:`EvaluationTables`).

    * ``C`` (108, K): all pose derivatives of the per-cable quantities are ``F(s) @ C``
      (:func:`_features`); ``C`` is the homogeneous form of the model
      (:func:`_multilinear_blocks`) evaluated on the 108 basis inputs, exact. ``gravity=True``
      appends the derivatives of the gravity wrench of a centre of mass off ``P`` as a
      pseudo-cable of weight 1.
    * the index and sign pattern of ``R = Rz Ry Rx`` (paper §4.2) in the 27 angle monomials.

    Args:
        robot: a :class:`~cdpr_fk.model.robot.CableRobot`.
        gravity: whether the external wrench is gravity with the centre of mass off ``P``.

    Returns:
        ``(C, pick, sign)`` in the robot's dtype and device.
    """
    kw = {"dtype": torch.float64}
    eye, eye4 = torch.eye(3, **kw), torch.eye(4, **kw)
    idx = torch.cartesian_prod(*(torch.arange(k) for k in (3, 3, 3, 4)))
    blocks = _multilinear_blocks(
        eye[idx[:, 0]],
        eye[idx[:, 1]],
        eye[idx[:, 2]],
        eye4[idx[:, 3]],
        robot.exit_points.to("cpu", torch.float64),
        robot.anchor_points.to("cpu", torch.float64),
        robot.com.to("cpu", torch.float64) if gravity else None,
        robot.weight,
        robot.characteristic_length,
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
    return tuple(
        x.to(device=robot.device, dtype=dt).contiguous()
        for x, dt in ((coef, robot.dtype), (pick.flatten(), torch.int64), (sign, robot.dtype))
    )


class EvaluationTables:
    """The constants of :func:`evaluate` for one robot; an
    :class:`~cdpr_fk.model.objective.FKObjective` holds them (nothing is cached on the robot).

    Attributes:
        gravity_wrench: ``(0, 0, -m_E g, 0, 0, 0)`` [N] homogenized (centre of mass at ``P``).
        scale: ``(1, 1, 1, 1/r, 1/r, 1/r)``, the homogenization of a wrench (eq. 10).

    :meth:`fast` gives, for solves with (``gravity=False``) or without an external wrench,
    ``(coef, rot27, w_h0, one, sparse)``: ``coef`` the table ``C`` of :func:`tables` (108, K),
    ``rot27`` (27, 9) the dense form of its rotation pattern (``R`` flattened is
    ``f @ rot27``: two monomials times ``+-1`` per entry, the rest exact zeros, so the same
    sums), ``w_h0`` the homogenized gravity wrench of a centre of mass at ``P``, ``one`` a (1,)
    one for the features and ``sparse`` the non-zeros of ``coef`` and ``rot27`` by column
    (:func:`~cdpr_fk.model.linalg.sparse_columns`: what a compiled graph multiplies by;
    ``coef`` is 95 % zeros). Each variant is built on its first use (a robot with swivel
    pulleys never needs one: its routed evaluation reads none); :meth:`prepare` builds both now,
    before anything is traced or compiled.
    """

    def __init__(self, robot) -> None:
        self._robot = weakref.ref(robot)
        self._fast: dict = {}
        self._lock = threading.Lock()
        self.gravity_wrench = gravity_wrench_homogenized(robot)
        self.scale = homogenizing_scale(robot)

    @staticmethod
    def of(robot) -> EvaluationTables:
        """The tables of ``robot``, made on the first call for that robot and shared by every
        objective of it afterwards (held weakly: the robot may go; one per robot, also when
        several threads ask at once)."""
        with _TABLES_LOCK:
            out = _TABLES.get(robot)
            if out is None:
                out = _TABLES[robot] = EvaluationTables(robot)
        return out

    def fast(self, gravity: bool) -> tuple:
        """The constants of one variant (class docstring), built on its first use."""
        out = self._fast.get(gravity)
        if out is None:
            with self._lock:
                out = self._fast.get(gravity)
                if out is None:
                    out = self._fast[gravity] = self._build(gravity)
        return out

    def set_fast(self, gravity: bool, constants: tuple) -> None:
        """Give one variant's constants (:meth:`fast`) instead of building them: a compiled
        kernel's, made from its input numbers."""
        self._fast[gravity] = constants

    def prepare(self) -> EvaluationTables:
        """Build every variant this robot uses now (none for swivel pulleys); returns self."""
        robot = self._robot()
        if robot is not None and robot.pulleys is None:
            for gravity in (False, True):
                self.fast(gravity)
        return self

    def _build(self, gravity: bool) -> tuple:
        robot = self._robot()
        if robot is None:  # pragma: no cover - an objective keeps its robot alive
            raise RuntimeError("the robot of these evaluation tables is gone")
        coef, pick, sign = tables(robot, gravity)
        rot27 = torch.zeros(27, 9, dtype=robot.dtype, device=robot.device)
        cols = torch.arange(9, device=robot.device).repeat(2)
        rot27.index_put_((pick, cols), sign.flatten().to(robot.dtype), accumulate=True)
        one = torch.ones(1, dtype=robot.dtype, device=robot.device)
        sparse = (sparse_columns(coef), sparse_columns(rot27))
        return (coef, rot27, self.gravity_wrench, one, sparse)


_TABLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_TABLES_LOCK = threading.Lock()


def gravity_wrench_homogenized(robot) -> torch.Tensor:
    """Gravity ``(0, 0, -m_E g, 0, 0, 0)`` [N] homogenized, centre of mass at ``P`` (``m_E g``
    a number, or a compiled kernel's input tensor)."""
    value = torch.zeros(6, dtype=robot.dtype, device=robot.device)
    value[2] = -robot.weight
    return value


def homogenizing_scale(robot) -> torch.Tensor:
    """``(1, 1, 1, 1/r, 1/r, 1/r)`` in the robot's dtype and device (``r`` a number, or a
    compiled kernel's input tensor)."""
    value = torch.ones(6, dtype=robot.dtype, device=robot.device)
    value[3:] = 1.0 / robot.characteristic_length
    return value


def _checked(robot, value, n: int, check, *args):
    """``check(value, *args)``; a tensor that already is ``(..., n)`` of the robot's dtype and
    device is returned as is (what the check returns for it, without its per-call cost)."""
    if (
        type(value) is torch.Tensor
        and value.dtype == robot.dtype
        and value.device == robot.device
        and value.ndim > 0
        and value.shape[-1] == n
    ):
        return value
    return check(value, *args)


def evaluate(
    robot,
    pose,
    tensions,
    lengths,
    wrench=None,
    mu: float = DEFAULT_MU,
    jacobian: bool = True,
    tables: EvaluationTables | None = None,
):
    """Residual vector of the homogenized objective (eq. 10) and its Jacobian.

    .. math::
        \\rho = \\left[ \\frac{\\hat\\ell_a - \\xi(s, t)}{r} ;\\;
                 \\sqrt{\\mu} \\frac{W(s) t - w_e}{m_E g} \\right], \\qquad
        J = \\frac{\\partial \\rho}{\\partial (s, t)}

    Args:
        robot: a :class:`~cdpr_fk.model.robot.CableRobot`.
        pose: ``(..., 6)`` [m, rad]; tensions: ``(..., m)`` [N]; lengths: measured unstrained
            lengths ``(..., m)`` [m], or ``None`` for the equilibrium rows alone; wrench: physical ``(..., 6)`` [N, N·m] or ``None``
            (gravity, recomputed from the pose).
        mu: penalty weight of the equilibrium rows.
        jacobian: also return ``J``.
        tables: the robot's :class:`EvaluationTables` (an objective's), or ``None`` for
            :meth:`EvaluationTables.of`.

    Returns:
        ``(rho (..., m + 6), J (..., m + 6, 6 + m) or None)``; without lengths
        ``(..., 6)`` and ``(..., 6, 6 + m)``.
    """
    m = robot.num_cables
    s = _checked(robot, pose, 6, robot.check_pose)
    t = _checked(robot, tensions, m, robot.check_per_cable, "tensions")
    lhat = (
        None if lengths is None else _checked(robot, lengths, m, robot.check_per_cable, "lengths")
    )
    w = None if wrench is None else _checked(robot, wrench, 6, robot.check_wrench)
    tab = EvaluationTables.of(robot) if tables is None else tables
    if robot.pulleys is not None:
        return _evaluate_routed(robot, s, t, lhat, w, mu, jacobian, tab)
    r = robot.characteristic_length
    gravity = wrench is None and not robot.com_at_origin
    coef, rot27, w_h0, one, sparse = tab.fast(gravity)
    mono, feats = _features(s, one, position=jacobian)
    rot = matmul_constant(mono, rot27, sparse[1]).unflatten(-1, (3, 3))  # R (..., 3, 3)
    rb = lever_arms(robot.anchor_points, rot)  # R b_i (..., m, 3)
    _, length, u = cable_geometry(s[..., :3], rb, robot.exit_points)  # l_i, u_i
    wcols = wrench_rows(rb, u, r)  # columns of W (eq. 5) as rows (..., m, 6)
    cw = _sqrt(mu) / robot.weight
    wt = (t[..., None] * wcols).sum(-2)  # W t (..., 6)
    w_h = _external_wrench(robot, w, rot, w_h0, tab.scale)
    rho, batch = _residual_vector(robot, t, lhat, length, wt, w_h, cw)
    if not jacobian:
        return rho, None
    geometry = (feats, coef, sparse[0], gravity, t, length, u, wcols)
    return rho, _jacobian(robot, geometry, cw, batch, lengths_rows=lhat is not None)


def _external_wrench(robot, w, rot, w_h0, scale) -> torch.Tensor:
    """The homogenized external wrench ``w_e`` (..., 6) [N]: ``w`` given (homogenized by
    ``scale``), else gravity with its torque ``(R c) x f`` about ``P`` (``w_h0``: gravity with
    the centre of mass at ``P``)."""
    if w is not None:
        return w * scale
    if robot.com_at_origin:
        return w_h0  # tau = 0, homogenized alike
    tau = gravity_torque(rot, robot.com, robot.weight)
    return torch.cat([w_h0[:3].expand_as(tau), tau / robot.characteristic_length], -1)


def _residual_vector(robot, t, lhat, length, wt, w_h, cw: float):
    """``rho`` (..., [m +] 6) of eq. 10 from the cable lengths ``l_i``, ``W t`` and ``w_e``, and
    the batch shape."""
    m, r = robot.num_cables, robot.characteristic_length
    rho_w = cw * (wt - w_h)
    lead = (rho_w.shape[:-1], length.shape[:-1], t.shape[:-1])
    batch = broadcast_shapes(*lead, *(() if lhat is None else (lhat.shape[:-1],)))
    rho_w = _expand(rho_w, batch + (6,))
    if lhat is None:
        return rho_w, batch
    xi = robot.cable.unstrained(length, t)
    return torch.cat([_expand((lhat - xi) / r, batch + (m,)), rho_w], dim=-1), batch


def _stacked_jacobian(robot, dwt, wct, dl, length, t, cw: float, batch, lengths_rows: bool):
    """``J`` from ``d(W t)/dq`` (..., 6, 6), ``W`` (..., 6, m) and ``dl_i/dq`` (..., m, 6): the
    equilibrium rows ``cw [d(W t)/dq - d w_e/dq | W]`` below the lengths rows
    ``-(1/r) [dxi/dl dl/dq | diag(dxi/dt)]``."""
    m, r = robot.num_cables, robot.characteristic_length
    # cw * [dwt | W]: the same products as scaling each block
    bottom = cw * torch.cat([_expand(dwt, batch + (6, 6)), _expand(wct, batch + (6, m))], -1)
    if not lengths_rows:
        return bottom
    dxi_dl, dxi_dt = robot.cable.derivatives(length, t)
    top = [
        _expand((dxi_dl / -r)[..., None] * dl, batch + (m, 6)),  # x / -r == -x / r exactly
        _expand(torch.diag_embed(dxi_dt / -r), batch + (m, m)),
    ]
    return torch.cat([torch.cat(top, dim=-1), bottom], dim=-2)


def _evaluate_routed(robot, s, t, lhat, w, mu, jacobian, tab):
    """:func:`evaluate` for any cable routing (swivel pulleys): the same residuals, with the
    cable directions ``t_i`` and lengths of :func:`~cdpr_fk.model.pulleys.route_cables` and the
    Jacobian by the chain rule through ``dA_i/dq``."""
    r = robot.characteristic_length
    rots, rb, routing, drb = pose_geometry(robot, s, derivatives=jacobian)
    direction, length = routing.direction, routing.length
    wcols = wrench_rows(rb, direction, r)  # (..., m, 6)
    cw = _sqrt(mu) / robot.weight
    wt = (t[..., None] * wcols).sum(-2)
    w_h0 = tab.gravity_wrench
    w_h = _external_wrench(robot, w, rots[..., 0, :, :], w_h0, tab.scale)
    rho, batch = _residual_vector(robot, t, lhat, length, wt, w_h, cw)
    if not jacobian:
        return rho, None
    da = anchor_derivatives(drb)  # (..., m, 6, 3)
    dl = (da * direction[..., None, :]).sum(-1)  # d l_i / dq (..., m, 6)
    dt = _mm(da, routing.turn.transpose(-1, -2))  # rows q: d t_i / dq (..., m, 6, 3)
    dmom = torch.linalg.cross(drb, direction[..., None, :].expand_as(drb), dim=-1)
    dmom = dmom + torch.linalg.cross(rb[..., None, :].expand_as(dt), dt, dim=-1)
    dcol = torch.cat([dt, dmom / r], -1)  # d wcol_i / dq (..., m, 6q, 6)
    dwt = (t[..., None, None] * dcol).sum(-3).transpose(-1, -2)  # (..., 6, 6q)
    if w is None and not robot.com_at_origin:
        f_ext = w_h0[:3]
        rc = _mm(robot.com, rots[..., 1:, :, :].transpose(-1, -2))  # d(R c)/d angles (..., 3, 3)
        dtau = torch.linalg.cross(rc, f_ext.expand_as(rc), dim=-1).transpose(-1, -2) / r
        dwt = dwt - torch.nn.functional.pad(dtau, (3, 0, 3, 0))  # torque rows, angle columns
    wct = wcols.transpose(-1, -2)
    jac = _stacked_jacobian(robot, dwt, wct, dl, length, t, cw, batch, lhat is not None)
    return rho, jac


def _jacobian(robot, geometry, cw: float, batch, lengths_rows: bool) -> torch.Tensor:
    """The Jacobian of :func:`evaluate` from its intermediate geometry (see there)."""
    feats, coef, coef_columns, gravity, t, length, u, wcols = geometry
    m = robot.num_cables
    # dV_i/dq (..., m (+1), 36), V_i = [L_i ; (R b_i x L_i) / r]
    dv = matmul_constant(feats, coef, coef_columns).unflatten(-1, (-1, 36))
    k = t / length
    kp = torch.nn.functional.pad(k, (0, 1), value=1.0) if gravity else k
    # d(W t)/dq = sum_i k_i dV_i/dq - wcol_i (k_i dl_i/dq)^T, k_i = t_i / l_i
    dl = _mm(u[..., None, :], dv[..., :m, :18].unflatten(-1, (3, 6)))[..., 0, :]
    dwt = _mm(kp[..., None, :], dv)[..., 0, :].unflatten(-1, (6, 6))
    wct = wcols.transpose(-1, -2)
    dwt = dwt - _mm(wct, k[..., None] * dl)
    return _stacked_jacobian(robot, dwt, wct, dl, length, t, cw, batch, lengths_rows)


def _sqrt(x):
    """``sqrt(x)`` of a number, or of a tensor (``mu`` as a compiled kernel's input)."""
    return math.sqrt(x) if isinstance(x, (int, float)) else torch.sqrt(x)


def _expand(x: torch.Tensor, shape) -> torch.Tensor:
    return x if x.shape == shape else x.expand(shape)


def _features(s: torch.Tensor, one: torch.Tensor | None = None, position: bool = True):
    """Angle monomials (..., 27) ``v_phi[a] v_theta[b] v_psi[c]``, ``v = (1, cos, sin)`` of each
    angle, and (``position=True``) the features ``F(s)`` (..., 108): those times ``w[d]``,
    ``w = (1, x, y, z)``; ``None`` in their place otherwise (the residuals need only R).

    Outer products ``((v_phi v_theta) v_psi) w``, row-major as in ``C`` (a few broadcast
    products, eagerly and in a compiled graph alike: a gather on the last axis is slow eagerly)."""
    ang = s[..., 3:]
    if one is None:
        one = torch.ones(1, dtype=s.dtype, device=s.device)
    cos, sin, ones = torch.cos(ang), torch.sin(ang), one.expand(s.shape[:-1] + (1,))
    v = [torch.cat([ones, cos[..., i, None], sin[..., i, None]], -1) for i in range(3)]
    mono = (v[0][..., :, None] * v[1][..., None, :]).flatten(-2)
    mono = (mono[..., :, None] * v[2][..., None, :]).flatten(-2)
    if not position:
        return mono, None
    w = torch.cat([ones, s[..., :3]], -1)
    return mono, (mono[..., :, None] * w[..., None, :]).flatten(-2)


def _multilinear_blocks(vx, vy, vz, w, a, b, com, weight, r):
    """Homogeneous (degree one in each of ``vx, vy, vz, w``) form of the per-cable quantities.

    With ``v = (1, cos, sin)`` of each angle and ``w = (1, p)`` it is the model itself:
    per cable ``dV_i/dq`` (36 values), ``V_i = [L_i ; (R b_i x L_i) / r]`` with
    ``L_i = p + R b_i - a_i`` (eq. 6, 5) and ``dV_i/dq`` (6 x 6, row-major, columns
    ``(x, y, z, phi, theta, psi)``); with ``com`` a last block ``-[w_e, dw_e/dq]`` of the
    homogenized gravity wrench ``w_e = (f, (R c x f) / r)``, ``f = (0, 0, -m_E g)``.
    Inputs ``(N, 3)`` x3, ``(N, 4)``; output ``(N, m (+1), 36)``.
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


# ---------------------------------------------------------------------- batch-last evaluation
BATCH_LAST_MIN = 256
"""From this many problems the stiffness and the equilibrium block's Jacobian of a fixed-exit
robot take the batch-last closed form (:func:`evaluate_batch_last`: the same model to
roundoff, a quarter of the general form's time)."""


def batch_last_size(robot, pose, per_cable=(), wrench=None) -> int:
    """``N`` when :func:`evaluate_batch_last` can take these inputs as they are: ``pose`` a
    flat ``(N, 6)`` tensor, ``N >= BATCH_LAST_MIN``, each of ``per_cable`` (tensions, lengths)
    and ``wrench`` (or ``None``) a tensor of the pose's dtype and device of shape ``(N, k)`` or
    ``(k,)``, fixed exit points and a rigid or elastic cable; else ``0`` (the general
    evaluation, which checks and broadcasts its inputs)."""
    if not (isinstance(pose, torch.Tensor) and pose.dim() == 2 and pose.shape[1] == 6):
        return 0
    n, m = pose.shape[0], robot.num_cables

    def flat(x, k: int) -> bool:
        return (
            isinstance(x, torch.Tensor)
            and x.dtype == pose.dtype
            and x.device == pose.device
            and x.shape in ((n, k), (k,))
        )

    ok = (
        n >= BATCH_LAST_MIN
        and all(flat(x, m) for x in per_cable)
        and (wrench is None or flat(wrench, 6))
        and robot.pulleys is None
        and type(robot.cable) in (RigidCable, ElasticCable)
    )
    return n if ok else 0


def evaluate_batch_last(robot, y, lengths, wrench=None, mu: float = DEFAULT_MU, tables=None):
    """:func:`evaluate` for ``B`` problems stored *batch-last* (the batch the innermost,
    contiguous axis): the same residuals (eq. 10) and Jacobian, for large batches.

    Every quantity is a stack of ``(B,)`` rows, so each operation is one element-wise pass over
    the batch. The pose derivatives come in closed form instead of the feature product of
    :func:`evaluate`: with ``R = Rz Ry Rx`` the derivative of ``R b`` by an angle is
    ``omega_j x R b``, ``omega = (R e_x, (-sin psi, cos psi, 0), e_z)`` (the rotation axes of
    ``phi, theta, psi`` in the base frame), so ``d l_i / d angle_j = omega_j . (R b_i x u_i)``
    and ``d(W t)/dq = sum_i k_i dV_i/dq - sum_i k_i w_i (dl_i/dq)^T`` (``k_i = t_i / l_i``,
    ``V_i = [L_i ; R b_i x L_i / r]``) reduces to ``S = sum k_i R b_i`` and
    ``G = sum k_i R b_i (p - a_i)^T``. The same model to roundoff (tested against
    :func:`evaluate`); fixed exit points only (no swivel pulleys), the cable law the robot's.
    :func:`evaluate_rows` is the same closed form entry by entry (the compiled batch kernel's
    layout; eagerly its ten times more operations cost 1.3-2x on an LM working set that
    shrinks, so this stacked layout is the eager one; tested against each other).

    Args:
        robot: a :class:`~cdpr_fk.model.robot.CableRobot` without pulleys.
        y: ``(6 + m, B)`` the unknowns ``(x, y, z, phi, theta, psi, t_1..t_m)`` [m, rad, N].
        lengths: ``(m, B)`` measured unstrained lengths [m], or ``None`` (the equilibrium
            rows alone).
        wrench: ``(6, B)`` physical external wrench [N, N·m], or ``None`` (gravity).
        mu: penalty weight of the equilibrium rows; tables: the robot's
            :class:`EvaluationTables` (``None``: :meth:`EvaluationTables.of`).

    Returns:
        ``(rho (m + 6, B), J (m + 6, 6 + m, B))`` (``6`` rows without lengths).
    """
    if robot.pulleys is not None:
        raise ValueError("evaluate_batch_last needs fixed exit points (this robot has pulleys)")
    tab = EvaluationTables.of(robot) if tables is None else tables
    m, r = robot.num_cables, robot.characteristic_length
    p, ang, t = y[:3], y[3:6], y[6:]
    rt, omega = _rotation_batch_last(ang)
    # R b_i (m, 3, B): one product of the anchors with R's columns
    rb = (robot.anchor_points @ rt.flatten(1)).unflatten(1, (3, -1))
    pa = p[None] - robot.exit_points[..., None]  # p - a_i (m, 3, B)
    vec = rb + pa  # L_i (eq. 6)
    length = (vec * vec).sum(1).sqrt()  # (m, B)
    u = vec / length[:, None]
    arm = _cross(rb, u, 1)  # R b_i x u_i (m, 3, B)
    wcols = torch.cat([u, arm / r], 1)  # columns of W (eq. 5) (m, 6, B)
    cw = _sqrt(mu) / robot.weight
    wt = (t[:, None] * wcols).sum(0)  # W t (6, B)
    gravity = wrench is None and not robot.com_at_origin
    if wrench is not None:
        w_h = wrench * tab.scale[:, None]
    elif gravity:
        rc = (robot.com @ rt.flatten(1)).unflatten(0, (3, -1))  # R c (3, B)
        w_h = torch.cat(
            [tab.gravity_wrench[:3, None].expand(3, rc.shape[-1]), _tau(rc, robot.weight, 0) / r]
        )
    else:
        w_h = tab.gravity_wrench[:, None]
    rho = cw * (wt - w_h)
    if lengths is not None:
        xi = robot.cable.unstrained(length.T, t.T).T
        rho = torch.cat([(lengths - xi) / r, rho], 0)
    # the Jacobian: dl_i/dq = [u_i ; omega_j . (R b_i x u_i)] (m, 6, B)
    dl = torch.cat([u, (omega * arm[:, None]).sum(2)], 1)
    k = t / length
    dwt = _sum_k_dv(k, rb, pa, omega, r)
    kw = k[:, None] * wcols
    for i in range(m):  # - sum_i k_i w_i dl_i^T, in place
        dwt.addcmul_(kw[i, :, None], dl[i, None], value=-1.0)
    if gravity:  # d w_e / d angle_j: the torque (omega_j x R c) x f / r
        dtau = _tau(_cross(omega, rc[None], 1), robot.weight, 1)
        dwt[3:, 3:] -= dtau.transpose(0, 1) / r
    jac = rho.new_empty((rho.shape[0], 6 + m) + rho.shape[1:])  # each block written once
    if lengths is not None:
        dxi_dl, dxi_dt = (x.T for x in robot.cable.derivatives(length.T, t.T))
        torch.mul((dxi_dl / -r)[:, None], dl, out=jac[:m, :6])
        jac[:m, 6:].zero_()
        jac[:m, 6:].diagonal(0, 0, 1).copy_((dxi_dt / -r).T)
    eq = jac[-6:]
    torch.mul(dwt, cw, out=eq[:, :6])
    torch.mul(wcols.transpose(0, 1), cw, out=eq[:, 6:])
    return rho, jac


def evaluate_flat(robot, pose, tensions, lengths, wrench=None, mu: float = 1.0, tables=None):
    """:func:`evaluate_batch_last` of ``N`` problems given batch-first: ``pose (N, 6)`` [m,
    rad], ``tensions (N, m)`` or ``(m,)`` [N], ``lengths (N, m)``, ``(m,)`` [m] or ``None``
    (the equilibrium rows alone), ``wrench (N, 6)``, ``(6,)`` [N, N·m] or ``None`` (gravity);
    ``(rho (N, k), J (N, k, 6 + m))``, ``k = m + 6`` (``6`` without lengths). The eager
    large-batch form of :func:`evaluate` (:func:`batch_last_size` says when it applies)."""
    n, m = pose.shape[0], robot.num_cables
    y = torch.cat([pose, tensions.expand(n, m)], -1).T.contiguous()
    lhat = None if lengths is None else lengths.expand(n, m).T.contiguous()
    w = None if wrench is None else wrench.expand(n, 6).T.contiguous()
    rho, jac = evaluate_batch_last(robot, y, lhat, w, mu=mu, tables=tables)
    return rho.T, jac.permute(2, 0, 1)


def _rotation_batch_last(ang: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``R^T`` (3, 3, B) (row ``j`` the column ``j`` of ``R = Rz Ry Rx``, paper §4.2) and the
    rotation axes ``omega`` (3 angles, 3, B) of ``(phi, theta, psi)`` (``(3, B)`` angles)."""
    (cf, ct, cp), (sf, st, sp) = torch.cos(ang), torch.sin(ang)
    cs, ss = cp * st, sp * st
    rt = torch.stack(
        [cp * ct, sp * ct, -st, cs * sf - sp * cf, ss * sf + cp * cf, ct * sf]
        + [cs * cf + sp * sf, ss * cf - cp * sf, ct * cf]
    ).unflatten(0, (3, 3))
    zero, one = torch.zeros_like(cp), torch.ones_like(cp)
    omega = torch.stack([rt[0], torch.stack([-sp, cp, zero]), torch.stack([zero, zero, one])])
    return rt, omega


_ROLL: dict = {}


def _cross(a: torch.Tensor, b: torch.Tensor, dim: int) -> torch.Tensor:
    """``a x b`` along ``dim`` (broadcast), as ``a_{k+1} b_{k+2} - a_{k+2} b_{k+1}``: four
    gathers and three passes, cheaper than :func:`torch.linalg.cross` over a batch-last axis."""
    key = a.device
    if key not in _ROLL:
        _ROLL[key] = tuple(torch.tensor(i, device=a.device) for i in ([1, 2, 0], [2, 0, 1]))
    one, two = _ROLL[key]
    return a.index_select(dim, one) * b.index_select(dim, two) - a.index_select(
        dim, two
    ) * b.index_select(dim, one)


def _tau(v: torch.Tensor, weight, dim: int) -> torch.Tensor:
    """The torque ``v x f`` of gravity ``f = (0, 0, -m_E g)`` [N] at the lever ``v`` (its
    components along ``dim``), as :func:`~cdpr_fk.model.geometry.gravity_torque`."""
    f = torch.zeros_like(v)
    f.select(dim, 2).fill_(-weight)
    return _cross(v, f, dim)


def _sum_k_dv(k, rb, pa, omega, r) -> torch.Tensor:
    """``sum_i k_i dV_i/dq`` (6, 6, B), ``V_i = [L_i ; R b_i x (p - a_i) / r]``, in closed form:
    ``[[sum k I, omega_j x S], [[S]_x / r, (G - tr G) omega_j / r]]``."""
    s = (k[:, None] * rb).sum(0)  # S (3, B)
    g = ((k[:, None] * rb)[:, :, None] * pa[:, None]).sum(0)  # G (3, 3, B)
    trace = g[0, 0] + g[1, 1] + g[2, 2]
    turn = _cross(omega, s[None], 1)  # (3 angles, 3, B)
    moment = (g[None] * omega[:, None]).sum(2) - trace * omega  # (3 angles, 3, B)
    zero = torch.zeros_like(trace)
    sk = k.sum(0)
    skew = torch.stack([zero, -s[2], s[1], s[2], zero, -s[0], -s[1], s[0], zero]).unflatten(
        0, (3, 3)
    )
    eye = torch.stack([sk, zero, zero, zero, sk, zero, zero, zero, sk]).unflatten(0, (3, 3))
    top = torch.cat([eye, turn.transpose(0, 1)], 1)
    bottom = torch.cat([skew / r, moment.transpose(0, 1) / r], 1)
    return torch.cat([top, bottom], 0)


def _cross_rows(a, b):
    """``a x b`` of 3-vectors given as entries."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _dot_rows(a, b):
    """``a . b`` of 3-vectors given as entries."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def evaluate_rows(robot, y, lengths, wrench, mu, tab):
    """The closed form of :func:`evaluate_batch_last` entry by entry: the residuals (eq. 10)
    and their Jacobian as lists of ``(B,)`` rows (``None`` for the entries of the
    length rows that are zero by construction), for fixed exit points. ``y``: ``6 + m`` rows
    ``(x, y, z, phi, theta, psi, t_1..t_m)`` [m, rad, N]; ``lengths``: ``m`` rows [m], or
    ``None`` (the equilibrium rows alone); ``wrench``: ``(6, B)`` or ``None``. The same closed form (R b_i's angle derivatives
    ``omega_j x R b_i``; ``d(W t)/dq`` from ``S = sum k_i R b_i`` and
    ``G = sum k_i R b_i (p - a_i)^T``), written without any tensor of more than one row: the
    compiled batch kernels' layout. Eagerly the stacked :func:`evaluate_batch_last` (and
    :func:`evaluate_flat`) is faster (the equilibrium rows with their Jacobian of 300 / 10 000
    problems: 0.68 / 6.5 ms against 2.2 / 9.2 ms on one thread)."""
    m, r = robot.num_cables, robot.characteristic_length
    p, ang, t = y[:3], y[3:6], y[6:]
    (cf, ct, cp), (sf, st, sp) = [a.cos() for a in ang], [a.sin() for a in ang]
    cs, ss = cp * st, sp * st
    cols = [  # the columns of R = Rz Ry Rx (paper §4.2)
        [cp * ct, sp * ct, -st],
        [cs * sf - sp * cf, ss * sf + cp * cf, ct * sf],
        [cs * cf + sp * sf, ss * cf - cp * sf, ct * cf],
    ]
    zero, one = torch.zeros_like(cp), torch.ones_like(cp)
    omega = [cols[0], [-sp, cp, zero], [zero, zero, one]]
    anchors, exits = robot.anchor_points, robot.exit_points
    rb, pa, length, u, arm = [], [], [], [], []
    for i in range(m):
        b = anchors[i]
        rb.append([b[0] * cols[0][k] + b[1] * cols[1][k] + b[2] * cols[2][k] for k in range(3)])
        pa.append([p[k] - exits[i, k] for k in range(3)])
        vec = [rb[i][k] + pa[i][k] for k in range(3)]  # L_i (eq. 6)
        length.append(_dot_rows(vec, vec).sqrt())
        u.append([v / length[i] for v in vec])
        arm.append(_cross_rows(rb[i], u[i]))
    wcols = [u[i] + [a / r for a in arm[i]] for i in range(m)]  # columns of W (eq. 5)
    wt = [sum_rows([t[i] * wcols[i][k] for i in range(m)]) for k in range(6)]
    cw = _sqrt(mu) / robot.weight
    gravity = wrench is None and not robot.com_at_origin
    if wrench is not None:
        w_h = [w * tab.scale[k] for k, w in enumerate(wrench.unbind(0))]
    elif gravity:
        c = robot.com
        rc = [c[0] * cols[0][k] + c[1] * cols[1][k] + c[2] * cols[2][k] for k in range(3)]
        w_h = [tab.gravity_wrench[k] + zero for k in range(3)] + [
            v / r for v in _tau_rows(rc, robot.weight)
        ]
    else:
        w_h = [tab.gravity_wrench[k] for k in range(6)]
    dl = [u[i] + [_dot_rows(omega[j], arm[i]) for j in range(3)] for i in range(m)]
    rho, jac = [], []
    if lengths is not None:
        rho, jac = _length_rows(robot, length, t, lengths, dl)
    rho += [cw * (wt[k] - w_h[k]) for k in range(6)]
    kk = [t[i] / length[i] for i in range(m)]
    dwt = _sum_k_dv_rows(kk, rb, pa, omega, r, zero)
    for i in range(m):  # - sum_i k_i w_i dl_i^T
        kw = [kk[i] * w for w in wcols[i]]
        dwt = [[dwt[a][q] - kw[a] * dl[i][q] for q in range(6)] for a in range(6)]
    if gravity:  # the torque (omega_j x R c) x f / r
        dtau = [_tau_rows(_cross_rows(omega[j], rc), robot.weight) for j in range(3)]
        for a in range(3):
            for j in range(3):
                dwt[3 + a][3 + j] = dwt[3 + a][3 + j] - dtau[j][a] / r
    for a in range(6):
        jac.append([dwt[a][q] * cw for q in range(6)] + [wcols[i][a] * cw for i in range(m)])
    return rho, jac


def _length_rows(robot, length, t, lengths, dl):
    """The length block's rows ``(l_hat_i - xi_i) / r`` and their Jacobian rows (``None`` for
    the tensions of the other cables), each cable's law on its own ``(B, 1)``."""
    m, r = robot.num_cables, robot.characteristic_length
    rho, jac = [], []
    for i in range(m):
        law, li, ti = _cable_law(robot.cable, i), length[i][:, None], t[i][:, None]
        d_l, d_t = law.derivatives(li, ti)
        rho.append((lengths[i] - law.unstrained(li, ti)[:, 0]) / r)
        row = [(d_l[:, 0] / -r) * dl[i][q] for q in range(6)] + [None] * m
        row[6 + i] = d_t[:, 0] / -r
        jac.append(row)
    return rho, jac


def _cable_law(cable, i: int):
    """The cable law of cable ``i`` alone (an elastic cable's constants of that cable)."""
    if isinstance(cable, ElasticCable):
        k, h = cable._bound()
        law = copy.copy(cable)  # (its constants may be a compiled kernel's input tensors)
        object.__setattr__(law, "_compliance", k[i : i + 1])
        object.__setattr__(law, "_drum", h[i : i + 1])
        return law
    return cable


def _tau_rows(v, weight):
    """The torque ``v x f`` of gravity ``f = (0, 0, -m_E g)`` at the lever ``v``."""
    return [-weight * v[1], weight * v[0], v[2] * 0.0]


def _sum_k_dv_rows(k, rb, pa, omega, r, zero):
    """``sum_i k_i dV_i/dq`` (6 x 6 entries), ``V_i = [L_i ; R b_i x (p - a_i) / r]``:
    ``[[sum k I, omega_j x S], [[S]_x / r, (G - tr G) omega_j / r]]``."""
    m = len(k)
    s = [sum_rows([k[i] * rb[i][a] for i in range(m)]) for a in range(3)]
    g = [
        [sum_rows([k[i] * rb[i][a] * pa[i][b] for i in range(m)]) for b in range(3)]
        for a in range(3)
    ]
    trace = g[0][0] + g[1][1] + g[2][2]
    turn = [_cross_rows(omega[j], s) for j in range(3)]
    moment = [[_dot_rows(g[a], omega[j]) - trace * omega[j][a] for a in range(3)] for j in range(3)]
    sk = sum_rows(k)
    eye = [[sk if a == b else zero for b in range(3)] for a in range(3)]
    skew = [[zero, -s[2], s[1]], [s[2], zero, -s[0]], [-s[1], s[0], zero]]
    top = [eye[a] + [turn[j][a] for j in range(3)] for a in range(3)]
    bottom = [[x / r for x in skew[a]] + [moment[j][a] / r for j in range(3)] for a in range(3)]
    return top + bottom
