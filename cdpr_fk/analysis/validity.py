"""Physical validity of a forward-kinematics answer: slack, over-tension and stability.

An under-constrained suspended robot has several equilibria for the same cable lengths
(Carricato & Merlet, IEEE T-RO 2013); some need negative tensions, some are unstable. These
flags say which kind a solver found. Everything is computed from the one model (the blocks of
:class:`cdpr_fk.model.FKObjective`), batched, without Python loops over instances.

Stability, at fixed unstrained lengths ``l_a``:

* Elastic cables, gravity only (``wrench=None``): the potential energy

  .. math::
      U(s) = m g\\, z_G(s) + \\sum_{i\\ \\text{taut}} \\frac{k_i}{2} (\\ell_i(s) - \\ell_{a,i})^2,
      \\qquad k_i = \\frac{E_0 A_0}{\\ell_{a,i} + H_i}

  (eq. 3, or eq. 23 with the drum length ``H_i``; the cable law ``t = k_i (l - l_a)``), and the
  equilibrium is stable iff the Hessian ``d^2 U / d s^2`` is positive definite.
  The stiffness ``k_i = dt_i/dl_i`` is not re-derived here: it comes from the model's own
  Jacobian of the length residual by the implicit-function theorem,
  ``dt/ds = -(d rho_len/d t)^{-1} d rho_len/d s``, so it follows whatever cable law the model has.
* Rigid cables: the reduced Hessian of the Lagrangian
  ``L(s, t) = m g z_G(s) + sum_i t_i (l_i(s) - l_a,i)`` projected on the null space of the
  gradients of the taut cables' lengths (second-order sufficient condition; a pose held by six
  independent taut cables has a trivial null space and is stable).
* A constant external wrench ``w = (f, tau)`` (base frame, about P) is in general not
  conservative; the symmetric part of the stiffness matrix ``K = -d w_net / d s`` is used,
  with ``w_net = w - (cable wrench)`` the net wrench on the platform.

In each case the matrix is taken in generalized coordinates: ``K_Q = G(s)^T K`` with
``G = blockdiag(I, E(s))`` and ``E`` the map from Euler-angle rates to the angular velocity
(``omega^ = dR R^T``). At an equilibrium (net wrench zero) this is exactly the Hessian of
``U`` in the conservative case. The angular coordinates are scaled by the characteristic length
``r`` (``s~ = (p, r angles)``), so every entry is in N/m; positive definiteness does not depend
on that scaling (a congruence), only the tolerance does. The matrix is singular at
gimbal lock (``theta = +-pi/2``), where ``stable`` is False by construction.

Tolerance: an eigenvalue counts as positive when it exceeds ``rtol * scale`` with ``scale`` the
largest absolute eigenvalue of the (full, unreduced) scaled stiffness matrix, floored at
``m g / r``; ``rtol = 1e-9`` by default (round-off of the analytic Jacobian is ~1e-15 relative;
a neutral direction, e.g. yaw of a robot whose cables all meet at one point, gives ~1e-15).

A cable is *taut* when its tension is positive. ``stable`` also requires that no tension be
below ``-tension_atol`` (default ``1e-8 m g``): a state that needs a pushing cable is not an
equilibrium of the physical system at all. A row with a non-finite pose or tension is flagged
slack, over-tension and not stable (nothing about it can be trusted).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from ..core.results import FKResult
from ..model import CableRobot, FKObjective, rotation_and_derivatives, tension_bound_violations
from ..model.shapes import broadcast_shapes

__all__ = [
    "PhysicalFlags",
    "flag_result",
    "physical_flags",
    "stiffness_matrix",
    "trustworthy",
]

DEFAULT_RTOL = 1e-9  # relative eigenvalue tolerance of the stability test (see module doc)
DEFAULT_TENSION_ATOL = 1e-8  # tensions above -1e-8 m g count as non-negative
RANK_RTOL = 1e-9  # relative singular-value cut for the rank of the taut-cable constraints


@dataclass
class PhysicalFlags:
    """Physical validity of a batch of equilibria (shapes ``(...)``, the batch of the input).

    Attributes:
        slack: bool, some tension below the lower bound ``t_min`` (or not finite).
        over_tension: bool, some tension above the upper bound ``t_max`` (or not finite).
        stable: bool, strict local minimum of the potential energy (see the module doc).
        min_eigenvalue: float [N/m], smallest eigenvalue of the scaled symmetric stiffness
            matrix (rigid cables: of the reduced Hessian; ``+inf`` when the taut cables leave no
            free motion; ``nan`` for a non-finite row).
        tolerance: float [N/m], the threshold ``min_eigenvalue`` was compared with.
        taut: ``(..., m)`` bool, cables with positive tension (the ones that carry stiffness).
    """

    slack: torch.Tensor
    over_tension: torch.Tensor
    stable: torch.Tensor
    min_eigenvalue: torch.Tensor
    tolerance: torch.Tensor
    taut: torch.Tensor

    @property
    def feasible(self) -> torch.Tensor:
        """``~slack & ~over_tension`` (tensions within the bounds)."""
        return ~self.slack & ~self.over_tension

    @property
    def valid(self) -> torch.Tensor:
        """``feasible & stable``: an equilibrium the physical robot can actually sit in."""
        return self.feasible & self.stable


def _angular_velocity_map(angles: torch.Tensor) -> torch.Tensor:
    """``E(angles)`` (..., 3, 3): ``omega = E d(phi, theta, psi)/dt``, column j = vee(dR_j R^T)."""
    rots = rotation_and_derivatives(angles)  # (..., 4, 3, 3)
    omega = rots[..., 1:, :, :] @ rots[..., :1, :, :].transpose(-1, -2)  # (..., 3, 3, 3)
    vee = torch.stack([omega[..., 2, 1], omega[..., 0, 2], omega[..., 1, 0]], dim=-1)
    return vee.transpose(-1, -2)  # columns: angle j


def stiffness_matrix(
    robot: CableRobot, pose, tensions, lengths, wrench=None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Scaled stiffness matrices of the platform in generalized (pose) coordinates.

    .. math::
        \\tilde K = D\\, G(s)^T \\Big( -\\frac{\\partial w_{net}}{\\partial s} \\Big) D,
        \\qquad D = \\mathrm{diag}(1, 1, 1, 1/r, 1/r, 1/r)

    Non-taut cables (``t <= 0``) are left out (a slack cable exerts nothing).

    Args:
        robot: the model.
        pose: ``(..., 6)`` [m, rad]; tensions ``(..., m)`` [N]; lengths ``(..., m)`` unstrained
            [m]; wrench: physical ``(..., 6)`` [N, N·m] or ``None`` (gravity, recomputed from
            the pose).

    Returns:
        ``(K_fixed, K, A)``: ``K_fixed`` (..., 6, 6) the stiffness at fixed tensions (the
        Hessian of the Lagrangian for rigid cables); ``K`` (..., 6, 6) with the cables' axial
        stiffness added (elastic cables; equal to ``K_fixed`` for rigid ones); ``A`` (..., m, 6)
        the scaled gradients of the taut cables' lengths (zero rows for the others), returned for
        rigid cables only (``None`` otherwise). Not symmetrized; units N/m.
    """
    s = robot.as_tensor(pose, "pose")
    t = robot.as_tensor(tensions, "tensions")
    r = robot.characteristic_length
    taut = t > 0
    t_used = torch.where(taut, t, torch.zeros_like(t))
    blocks = FKObjective(robot).blocks(s, t_used, lengths, wrench)
    j_len, j_eq = blocks["lengths"][1], blocks["equilibrium"][1]
    weight = robot.weight  # J_eq = (1 / (m g)) d(W t - w_e)/d(s, t)
    j_ls = j_len[..., :6]  # d rho_len / d s = -(d xi / d l) grad l / r
    j_lt = j_len[..., 6:].diagonal(dim1=-2, dim2=-1)  # d rho_len / d t_i = -(d xi/d t_i) / r
    k_fixed = weight * j_eq[..., :6]  # homogenized: rows (f, tau / r), columns s
    wmat = weight * j_eq[..., 6:]  # W(s) (..., 6, m)
    rigid = robot.cable.stiffness() is None
    if rigid:
        k_full = k_fixed
    else:
        # implicit-function theorem on rho_len(s, t) = const: dt/ds = -(d rho/d t)^-1 d rho/d s
        dt_ds = -j_ls / j_lt[..., None]
        dt_ds = torch.where(taut[..., None], dt_ds, torch.zeros_like(dt_ds))
        k_full = k_fixed + wmat @ dt_ds
    e_t = _angular_velocity_map(s[..., 3:]).transpose(-1, -2)
    d = torch.tensor([1.0, 1.0, 1.0, 1.0 / r, 1.0 / r, 1.0 / r], dtype=s.dtype, device=s.device)

    def congruence(k):
        # D G^T diag(1, r) K_h D = blockdiag(I, E^T) K_h D (the homogenized rows carry the 1/r)
        return torch.cat([k[..., :3, :], e_t @ k[..., 3:, :]], dim=-2) * d

    k_fixed_s = congruence(k_fixed)
    k_full_s = k_fixed_s if rigid else congruence(k_full)
    a = None
    if rigid:
        grad_l = -r * j_ls  # d xi / d l = 1 for a rigid cable
        a = torch.where(taut[..., None], grad_l, torch.zeros_like(grad_l)) * d
    return k_fixed_s, k_full_s, a


def _sym(k: torch.Tensor) -> torch.Tensor:
    return 0.5 * (k + k.transpose(-1, -2))


def _reduced_min_eigenvalue(h: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """Smallest eigenvalue of ``Z^T h Z``, ``Z`` a basis of the null space of ``a`` (..., m, 6).

    ``+inf`` where the null space is trivial. Batched by grouping instances of equal rank.
    """
    batch = h.shape[:-2]
    hf = h.reshape(-1, 6, 6)
    af = a.reshape(-1, a.shape[-2], 6)
    _, sv, vh = torch.linalg.svd(af, full_matrices=True)  # vh (B, 6, 6)
    smax = sv[:, :1].clamp_min(torch.finfo(h.dtype).tiny)
    rank = (sv > RANK_RTOL * smax).sum(-1)
    out = torch.full(rank.shape, float("inf"), dtype=h.dtype, device=h.device)
    for k in torch.unique(rank).tolist():
        if k >= 6:
            continue
        rows = (rank == k).nonzero().flatten()
        z = vh[rows, k:, :].transpose(-1, -2)  # (n, 6, 6 - k)
        red = z.transpose(-1, -2) @ hf[rows] @ z
        out[rows] = torch.linalg.eigvalsh(_sym(red))[..., 0]
    return out.reshape(batch)


def _flag_inputs(robot: CableRobot, pose, tensions, lengths, wrench):
    """The inputs of :func:`physical_flags`, checked and broadcast to one batch shape."""
    s = robot.check_pose(pose)
    t = robot.check_per_cable(tensions, "tensions")
    lhat = robot.check_per_cable(lengths, "lengths")
    m = robot.num_cables
    batch = broadcast_shapes(s.shape[:-1], t.shape[:-1], lhat.shape[:-1])
    if wrench is not None:
        w = robot.check_wrench(wrench)
        batch = broadcast_shapes(batch, w.shape[:-1])
        w = w.expand(batch + (6,))
        w_ok = torch.isfinite(w).all(-1)
    else:
        w = None
        w_ok = torch.ones(batch, dtype=torch.bool, device=s.device)
    return s.expand(batch + (6,)), t.expand(batch + (m,)), lhat.expand(batch + (m,)), w, w_ok


def physical_flags(
    robot: CableRobot,
    pose,
    tensions,
    lengths,
    wrench=None,
    rtol: float = DEFAULT_RTOL,
    tension_atol: float = DEFAULT_TENSION_ATOL,
) -> PhysicalFlags:
    """Slack, over-tension and stability of equilibria ``(s, t)`` at lengths ``l_a``.

    See the module docstring for the definitions (elastic: Hessian of
    ``U(s) = m g z_G(s) + sum k_i / 2 (l_i(s) - l_a,i)^2``; rigid: reduced Hessian of the
    Lagrangian; constant wrench: symmetric part of ``-d w_net / d s``) and the tolerances.

    Args:
        robot: the model.
        pose: ``(..., 6)`` [m, rad].
        tensions: ``(..., m)`` [N].
        lengths: ``(..., m)`` unstrained lengths ``l_a`` [m].
        wrench: physical external wrench ``(..., 6)`` [N, N·m] or ``None`` (gravity alone).
        rtol: relative eigenvalue tolerance (default ``1e-9``).
        tension_atol: tensions down to ``-tension_atol * m g`` count as zero (default ``1e-8``).

    Returns:
        :class:`PhysicalFlags` with the broadcast batch shape of the inputs.

    Example:
        >>> flags = physical_flags(robot, pose, tensions, lengths)
        >>> flags.valid  # feasible tensions and a stable equilibrium
    """
    s, t, lhat, w, w_ok = _flag_inputs(robot, pose, tensions, lengths, wrench)
    t_ok = torch.isfinite(t).all(-1)
    ok = t_ok & torch.isfinite(s).all(-1) & torch.isfinite(lhat).all(-1) & w_ok
    slack, over = tension_bound_violations(robot, t)

    t_in = t
    all_ok = bool(ok.all())
    if not all_ok:
        # Evaluate on sanitized rows (a benign pose for the non-finite ones, masked after).
        safe_pose = torch.zeros(6, dtype=s.dtype, device=s.device)
        safe_pose[:3] = robot.exit_points.mean(0)
        safe_pose[2] -= 1.0
        s = torch.where(ok[..., None], s, safe_pose)
        t = torch.where(ok[..., None], t, torch.ones_like(t))
        lhat = torch.where(ok[..., None], lhat, torch.ones_like(lhat))
        w = None if w is None else torch.where(ok[..., None], w, torch.zeros_like(w))
    k_fixed, k_full, a = stiffness_matrix(robot, s, t, lhat, w)
    finite_k = torch.isfinite(k_full).all(-1).all(-1) & torch.isfinite(k_fixed).all(-1).all(-1)
    ok = ok & finite_k
    all_ok = all_ok and bool(finite_k.all())
    eye = torch.eye(6, dtype=s.dtype, device=s.device)

    def clean(k):
        return _sym(k) if all_ok else torch.where(ok[..., None, None], _sym(k), eye)

    eig = torch.linalg.eigvalsh(clean(k_full))
    scale = eig.abs().amax(-1).clamp_min(robot.weight / robot.characteristic_length)
    if a is None:
        min_eig = eig[..., 0]
    else:
        if not all_ok:
            a = torch.where(ok[..., None, None], a, torch.zeros_like(a))
        min_eig = _reduced_min_eigenvalue(clean(k_fixed), a)
    tol = rtol * scale
    pulls = (t_in >= -tension_atol * robot.weight).all(-1)
    stable = ok & pulls & (min_eig > tol)
    nan = torch.full_like(min_eig, float("nan"))
    return PhysicalFlags(
        slack=slack,
        over_tension=over,
        stable=stable,
        min_eigenvalue=torch.where(ok, min_eig, nan),
        tolerance=tol,
        taut=t_in > 0,
    )


def flag_result(robot: CableRobot, result: FKResult, lengths, wrench=None) -> FKResult:
    """A copy of ``result`` with ``slack``, ``over_tension`` and ``stable`` filled in.

    The flags are :func:`physical_flags` at ``(result.pose, result.tensions)`` and the given
    lengths and wrench (the solver's inputs); their shape is the batch shape of the result
    (``(B,)``, or ``()`` for an unbatched result). ``converged`` is left as the solver set it.
    ``stable`` is only claimed for a converged row: a point the solver did not converge to is
    not an equilibrium, so it cannot be a stable one (``stable = converged & physical``).
    ``slack`` and ``over_tension`` describe the returned tensions whatever the status.
    A trustworthy answer is ``converged & ~slack & ~over_tension & stable``.

    Args:
        robot: the model the solver used.
        result: the solver's :class:`~cdpr_fk.core.FKResult`.
        lengths: ``(B, m)`` or ``(m,)`` unstrained lengths [m].
        wrench: physical ``(B, 6)`` / ``(6,)`` [N, N·m] or ``None`` (gravity alone).

    Returns:
        a new :class:`FKResult` (the input is not modified).
    """
    flags = physical_flags(robot, result.pose, result.tensions, lengths, wrench)
    shape = result.pose.shape[:-1]
    if flags.stable.shape != shape:
        raise ValueError(
            f"lengths / wrench broadcast to batch {tuple(flags.stable.shape)} but the result has"
            f" batch {tuple(shape)}"
        )
    converged = torch.as_tensor(result.converged, dtype=torch.bool, device=flags.stable.device)
    return dataclasses.replace(
        result,
        slack=flags.slack,
        over_tension=flags.over_tension,
        stable=flags.stable & converged,
    )


def trustworthy(robot: CableRobot, lengths, wrenches=None):
    """A ``trust(result, k)`` test for the path loop: waypoint ``k``'s answer is physical.

    True when :func:`physical_flags` at the answer and the path's lengths / wrench of waypoint
    ``k`` say ``valid`` (tensions within the bounds, a stable equilibrium); the path loop only
    warm-starts from such answers (:class:`cdpr_fk.loops.PathTracker`).

    Args:
        robot: the model.
        lengths: ``(N, m)`` unstrained lengths [m]; wrenches: ``(N, 6)`` [N, N·m] or ``None``.

    Returns:
        ``trust(result, k) -> bool``.
    """

    def trust(result: FKResult, k: int) -> bool:
        w = None if wrenches is None else wrenches[k]
        with torch.no_grad():
            flags = physical_flags(robot, result.pose, result.tensions, lengths[k], w)
        return bool(flags.valid)

    return trust
