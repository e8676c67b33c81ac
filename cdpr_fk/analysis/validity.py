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
import weakref
from dataclasses import dataclass

import torch

from ..core.results import FKResult
from ..model import CableRobot, tension_bound_violations
from ..model.shapes import broadcast_shapes
from ..model.stiffness import stiffness_matrix
from ..solvers.kernels import get_kernel_policy, stiffness_kernel_for
from .sag_validity import sag_physical_flags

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


_STIFFNESS_KERNELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _stiffness_ref(robot: CableRobot, wrench: bool):
    """The robot's stiffness kernel handle (with or without a wrench), looked up once."""
    refs = _STIFFNESS_KERNELS.setdefault(robot, {})
    if wrench not in refs:
        refs[wrench] = stiffness_kernel_for(robot, wrench)
    return refs[wrench]


def _stiffness(robot: CableRobot, s, t, lhat, w):
    """:func:`~cdpr_fk.model.stiffness.stiffness_matrix` of finite inputs; one problem on the
    CPU runs in its compiled kernel when there is one (:mod:`cdpr_fk.solvers.kernels`: the same
    code; a missing one is built by the kernel policy, meanwhile this is eager)."""
    if s.shape[:-1].numel() != 1 or s.device.type != "cpu" or get_kernel_policy() == "off":
        return stiffness_matrix(robot, s, t, lhat, w)
    ref = _stiffness_ref(robot, w is not None)
    kernel = None if ref is None else ref.get()
    if kernel is None:
        return stiffness_matrix(robot, s, t, lhat, w)
    m, batch = robot.num_cables, s.shape[:-1]
    state = [s.reshape(1, 6), t.reshape(1, m), lhat.reshape(1, m)]
    k_fixed, k_full, a = kernel(*state, *(() if w is None else (w.reshape(1, 6),)))
    rigid = robot.cable.stiffness() is None
    shape = batch + (6, 6)
    return (
        k_fixed.reshape(shape),
        k_full.reshape(shape),
        a.reshape(batch + (m, 6)) if rigid else None,
    )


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
    k_fixed, k_full, a = (_stiffness if all_ok else stiffness_matrix)(robot, s, t, lhat, w)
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
    flags = _flags_of(robot, result, lengths, wrench)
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

    if robot.device.type == "cpu" and get_kernel_policy() != "off":
        # its kernel looked up (loaded, or its build started) now, not in the first waypoint's
        # trust test: check_time_s measures the test alone
        if (ref := _stiffness_ref(robot, wrenches is not None)) is not None:
            ref.get()

    def trust(result: FKResult, k: int) -> bool:
        w = None if wrenches is None else wrenches[k]
        with torch.no_grad():
            flags = _flags_of(robot, result, lengths[k], w)
        return bool(flags.valid)

    return trust


def _flags_of(robot: CableRobot, result: FKResult, lengths, wrench) -> PhysicalFlags:
    """:func:`physical_flags` of an answer; for sagging cables (``result.cable_forces``) the
    catenary's own flags (:func:`cdpr_fk.analysis.sag_validity.sag_physical_flags`)."""
    if result.cable_forces is not None:
        forces = result.cable_forces
        return PhysicalFlags(**sag_physical_flags(robot, result.pose, forces, lengths, wrench))
    return physical_flags(robot, result.pose, result.tensions, lengths, wrench)
