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
come from :meth:`cdpr_fk.model.FKObjective.residuals_and_jacobian` (the analytic Jacobian).
"""

from __future__ import annotations

import torch

from ...model.linalg import spd_solve
from ..damping import LAMBDA_MAX, NielsenDamping

__all__ = ["GaussNewton", "damped_trial"]

_NIELSEN = NielsenDamping()


def damped_trial(ata, g, diag, lam, loss, evaluate):
    """One damped Gauss–Newton trial in output space (MNT 2004 Algorithm 3.16, the module
    docstring): solve ``(A^T A + lambda D) z = -A^T rho`` by Cholesky, evaluate the trial and
    its gain ratio (eq. 2.18). The one trial of :meth:`GaussNewton.step` (eagerly, stopping at
    the first accepted trial) and of :meth:`UFKNNModule.gn_block` (masked, in a kernel).

    Args:
        ata: ``(n, n)``; g: ``A^T rho`` (n,); diag: Marquardt's scaling (n,); lam: damping
            (``()`` or ``(1,)``); loss: ``L_hat`` now (same shape);
            evaluate: ``evaluate(z, ok) -> (trial, trial L_hat)`` for the output change ``z``
            (``ok`` false: the factorisation failed and ``z`` is meaningless).

    Returns:
        ``(z, trial, trial L_hat, gain)``: ``gain`` (shape of ``lam``) is ``-1`` for a trial
        that failed (no factorisation, no predicted decrease, a non-finite loss).
    """
    z, ok = spd_solve(ata + torch.diag_embed(lam * diag), g)
    z = -z
    trial, trial_loss = evaluate(z, ok)
    predicted = (z * (lam * diag * z - g)).sum(-1, keepdim=True).reshape(lam.shape)
    fine = ok & (predicted > 0) & torch.isfinite(trial_loss)
    gain = torch.where(fine, (loss - trial_loss) / predicted, -1.0)
    return z, trial, trial_loss, gain


class GaussNewton(torch.optim.Optimizer):
    """Levenberg–Marquardt (damped Gauss–Newton) on the output layer ``V`` of :class:`UFKNN`.

    A ``torch.optim.Optimizer`` over exactly one parameter, ``V`` (``(6+m, h)``); the UFKNN
    module hands it ``[net.V]`` because :attr:`output_layer_only` is set. :meth:`step` takes a
    closure ``closure(jacobian: bool)`` returning ``(rho, A, h)`` when ``jacobian`` is true
    (residuals ``(n,)``, ``A = d rho / d v`` ``(n, 6+m)``, hidden features ``(h,)``) and ``rho``
    otherwise, where ``v = V h`` is the raw network output.

    Damping: the LM solver's own Marquardt scaling and Nielsen update
    (:class:`~cdpr_fk.solvers.damping.NielsenDamping`, Madsen, Nielsen & Tingleff 2004,
    eq. 2.21). A step is accepted when ``L_hat`` decreases.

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
        rho, a, h = closure(True)
        kw = {"dtype": rho.dtype, "device": rho.device}
        lam = state.get("damping", torch.tensor(group["damping"], **kw))
        nu = state.get("nu", torch.tensor(2.0, **kw))
        loss = rho @ rho
        ata = a.T @ a
        g = a.T @ rho
        diag = _NIELSEN.scaling(ata)
        direction = h / (h @ h)

        saved = v_param.clone()  # a rejected trial restores V exactly (as the kernel does)

        def evaluate(z, ok):
            if not bool(ok):
                return None, torch.tensor(float("inf"), **kw)
            v_param.add_(torch.outer(z, direction))
            rho_new = closure(False)
            return True, rho_new @ rho_new

        for _ in range(group["max_tries"]):
            _, moved, new_loss, gain = damped_trial(ata, g, diag, lam, loss, evaluate)
            accepted = bool(gain > 0)
            lam, nu = _NIELSEN.update(lam, nu, torch.tensor(accepted, device=rho.device), gain)
            if accepted:
                state["damping"], state["nu"] = lam, nu
                return new_loss
            if moved:
                v_param.copy_(saved)
            if float(lam) >= LAMBDA_MAX:
                break
        state["damping"], state["nu"] = lam, nu
        return loss
