"""Second-order update of the UFKNN weights: Levenberg–Marquardt on the output layer ``V``.

The network output is linear in ``V`` (eq. 18): with the hidden features ``h = sigma(W x + B)``
fixed, ``y = y_0 + S (V h)`` (``S`` the fixed output scale). A change ``dV`` moves the raw
output ``v = V h`` by ``z = dV h``. Minimising the linearised objective of eq. 10,

.. math::
    \\min_{dV} \\; | \\rho + A \\, dV h |^2 + \\lambda' | dV |_F^2,
    \\qquad A = \\frac{\\partial \\rho}{\\partial y} S,

gives ``dV = z h^T / |h|^2`` with ``(A^T A + \\lambda I) z = -A^T \\rho`` (``lambda = lambda' /
|h|^2``): a Levenberg–Marquardt step in output space, realised by the minimum-norm change of
``V``. The paper (§5) names Newton, quasi-Newton and trust-region methods as solvers of the same
penalty problem; this is that, applied to the network's parameters. ``rho`` and ``d rho / d y``
come from :meth:`cdpr_fk.CableRobot.residuals_and_jacobian` (the model's analytic Jacobian).
"""

from __future__ import annotations

import torch

__all__ = ["GaussNewton"]

# Damping bounds (Madsen, Nielsen & Tingleff 2004, §3.2: mu between tiny and huge).
_DAMPING_MIN = 1e-15
_DAMPING_MAX = 1e12


class GaussNewton(torch.optim.Optimizer):
    """Levenberg–Marquardt (damped Gauss–Newton) on the output layer ``V`` of :class:`UFKNN`.

    A ``torch.optim.Optimizer`` over exactly one parameter, ``V`` (``(6+m, h)``); the UFKNN
    module hands it ``[net.V]`` because :attr:`output_layer_only` is set. :meth:`step` takes a
    closure ``closure(jacobian: bool)`` returning ``(rho, A, h)`` when ``jacobian`` is true
    (residuals ``(n,)``, ``A = d rho / d v`` ``(n, 6+m)``, hidden features ``(h,)``) and ``rho``
    otherwise, where ``v = V h`` is the raw network output.

    Damping: Marquardt scaling by ``diag(A^T A)`` and Nielsen's update (Madsen, Nielsen &
    Tingleff, "Methods for non-linear least squares problems", 2004, eq. 3.16): on an accepted
    step ``lambda *= max(1/3, 1 - (2 g - 1)^3)`` with ``g`` the gain ratio, on a rejected step
    ``lambda *= nu, nu *= 2``. A step is accepted when ``L_hat`` decreases.

    Args:
        params: ``[V]``.
        damping: initial ``lambda`` (small: the waypoints are warm-started).
        max_tries: rejected trials per :meth:`step` before giving up (the weights are then
            unchanged and the returned loss is the current one).
    """

    output_layer_only = True

    def __init__(self, params, damping: float = 1e-6, max_tries: int = 20) -> None:
        if not (damping > 0):
            raise ValueError(f"damping must be > 0, got {damping!r}")
        if int(max_tries) != max_tries or max_tries < 1:
            raise ValueError(f"max_tries must be a positive integer, got {max_tries!r}")
        super().__init__(params, dict(damping=float(damping), max_tries=int(max_tries)))
        ps = [p for g in self.param_groups for p in g["params"]]
        if len(ps) != 1 or ps[0].ndim != 2:
            raise ValueError(
                "GaussNewton updates exactly one 2-D parameter (the output layer V), got "
                f"{[tuple(p.shape) for p in ps]}"
            )

    @torch.no_grad()
    def step(self, closure) -> torch.Tensor:  # type: ignore[override]
        """One accepted LM update of ``V``; returns ``L_hat`` after it (0-dim tensor).

        Args:
            closure: ``closure(jacobian)`` as described in the class docstring.
        """
        group = self.param_groups[0]
        v_param = group["params"][0]
        state = self.state[v_param]
        lam = state.get("damping", group["damping"])
        nu = state.get("nu", 2.0)
        rho, a, h = closure(True)
        loss = rho @ rho
        ata = a.T @ a
        g = a.T @ rho
        diag = ata.diagonal().clamp_min(1e-12)
        hh = h @ h
        for _ in range(group["max_tries"]):
            # LU rather than Cholesky: MKL's threaded potrf costs ~10 ms on a (10, 10) matrix
            # when the cores are busy, getrf ~5 us; the damped matrix is SPD either way.
            lu, piv, info = torch.linalg.lu_factor_ex(ata + torch.diag_embed(lam * diag))
            if int(info) != 0:
                lam, nu = min(lam * nu, _DAMPING_MAX), 2.0 * nu
                continue
            z = -torch.linalg.lu_solve(lu, piv, g[:, None])[:, 0]
            dv = torch.outer(z, h / hh)
            v_param.add_(dv)
            rho_new = closure(False)
            new_loss = rho_new @ rho_new
            predicted = z @ (lam * diag * z - g)
            gain = float((loss - new_loss) / predicted) if float(predicted) > 0 else -1.0
            if gain > 0 and bool(torch.isfinite(new_loss)):
                lam = max(lam * max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3), _DAMPING_MIN)
                state["damping"], state["nu"] = lam, 2.0
                return new_loss
            v_param.sub_(dv)
            lam, nu = min(lam * nu, _DAMPING_MAX), 2.0 * nu
        state["damping"], state["nu"] = lam, nu
        return loss
