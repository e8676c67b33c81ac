"""The joint calibration problem's normal equations: its residuals and the Gauss–Newton blocks.

At ``(y, theta)`` (per sample ``k`` its pose and tensions ``y_k``, the parameters ``theta``
shared by all samples): the per-sample blocks ``U_k = J_k^T J_k``, their coupling to ``theta``
``W_k = J_k^T A_k`` (``A_k = d rho_k / d theta``), ``V = sum_k A_k^T A_k`` and the gradients
(``g_k = J_k^T rho_k``, ``gt = sum_k A_k^T rho_k``, and each sample's ``gt_k = A_k^T rho_k``,
without the prior), with an optional prior on ``theta``. The joint solve (:mod:`cdpr_fk.calibration.solve`) steps on
them, the identifiability analysis (:mod:`cdpr_fk.calibration.modes`) reads them at its solution.
"""

from __future__ import annotations

import torch


def _normal(objective, layout, theta, y, lengths, raw, prior):
    """Residuals and the blocks of the normal equations at ``(y, theta)``."""
    lhat, meas = layout.readings(theta, lengths, raw)
    objective = layout.objective_at(objective, theta)
    rho, jac = objective.residuals_and_jacobian(y[:, :6], y[:, 6:], lhat, **meas)
    a = layout.jacobian(objective, theta, raw, y)
    jt = jac.transpose(-1, -2)
    at = a.transpose(-1, -2)
    per_sample = (at @ rho[..., None])[..., 0]
    blocks = {
        "U": jt @ jac,
        "W": jt @ a,
        "V": (at @ a).sum(0),
        "g": (jt @ rho[..., None])[..., 0],
        "gt_k": per_sample,
        "gt": per_sample.sum(0),
    }
    loss = (rho * rho).sum()
    if prior is not None:
        p = prior * theta
        blocks["V"] = blocks["V"] + torch.diag(prior * prior)
        blocks["gt"] = blocks["gt"] + prior * p
        loss = loss + (p * p).sum()
    return loss, blocks
