"""The elastic catenary (Irvine): a heavy, linear-elastic cable between two points.

Conventions (per cable, in the vertical plane through its exit point and its platform anchor):
the platform end is the origin, ``x`` horizontal toward the exit, ``z`` up. ``(H, V)`` [N] is the
force the cable exerts on the platform (``H >= 0`` toward the exit, ``V`` up), ``L0`` [m] the
unstrained length of the hanging part, ``w`` [N/m] its weight per unstrained length (linear
density times ``g``) and ``c = 1 / (E A)`` [1/N] its compliance (``c = 0``: inextensible). With
``W = V + w L0`` the vertical force at the exit, the chord from the platform end to the exit is

.. math::
    x_h = c H L_0 + \\frac{H}{w}\\Big[\\operatorname{asinh}\\frac{W}{H}
          - \\operatorname{asinh}\\frac{V}{H}\\Big], \\qquad
    z_h = c V L_0 + \\frac{c w L_0^2}{2} + \\frac{1}{w}\\Big[\\sqrt{H^2 + W^2}
          - \\sqrt{H^2 + V^2}\\Big].

The forms used here have no difference of nearly equal numbers (no ``0 / 0`` at ``w = 0``, where
they equal the elastic straight cable): with ``T_a = |(H, V)|`` (platform end) and
``T_b = |(H, W)|`` (exit), ``z_h - c L_0 (V + W) / 2 = L_0 (V + W) / (T_a + T_b)``, and the
``asinh`` difference is ``asinh(q)`` with ``q = w L_0 / T_m``, ``T_m = (W T_a + V T_b) / (V + W)``
when ``V`` and ``W`` have the same sign (then ``x_h - c H L_0 = L_0 (H / T_m) asinh(q) / q``), or
``q = (W T_a - V T_b) / H^2`` when the cable dips below the platform end (``V < 0 < W``).

The cable is evaluated at ``H`` no smaller than :data:`H_FLOOR` times ``|V| + |W|``: a vertical
or loose cable (``H -> 0``) gives finite values (the limit), and :func:`vertical` flags it. Every
function is pure torch, batched over ``(..., m)`` (the cable parameters ``(m,)`` or broadcastable),
float64 or float32, and differentiable.
"""

from __future__ import annotations

import math

import torch

__all__ = [
    "H_FLOOR",
    "chord",
    "chord_and_derivatives",
    "end_tensions",
    "forces_for_chord",
    "max_sag",
    "profile",
    "profile_in_space",
    "stretched_length",
    "vertical",
]

H_FLOOR = 1e-9
"""The smallest horizontal force the catenary is evaluated at, relative to ``|V| + |W|``; at or
below it a cable is :func:`vertical` (hanging straight down, or loose and folded)."""

_SERIES_Q = 1e-4  # asinh(q) / q by its series below this
_LOG_Q = 1e8  # asinh(q) = log(2 q) above this


def _floor(h, v, big_w):
    """``H`` raised to the floor (module docstring), never 0 (the tiniest normal number)."""
    tiny = torch.finfo(h.dtype).tiny ** 0.5
    low = H_FLOOR * (v.abs() + big_w.abs()) + tiny
    return torch.maximum(h, low)


def _asinhc(q):
    """``asinh(q) / q`` (1 at ``q = 0``), for ``q >= 0``, without ``0 / 0``."""
    small = q < _SERIES_Q
    qs = torch.where(small, torch.ones_like(q), q)
    q2 = q * q
    return torch.where(small, 1.0 - q2 / 6.0 + 0.075 * q2 * q2, torch.asinh(qs) / qs)


def _terms(h, v, l0, w):
    """The shared quantities of the chord and its derivatives (module docstring).

    Returns ``(H, W, Ta, Tb, xc, xc_h, k)``: ``H`` floored, ``W = V + w L0``, the end tensions,
    ``xc = x_h - c H L0`` [m], ``xc_h = xc / H`` [m/N] and ``k = (W/Tb - V/Ta) / (W - V)`` [1/N]
    (so that ``(1/w) (W/Tb - V/Ta) = L0 k``).
    """
    big_w = v + w * l0
    h = _floor(h, v, big_w)
    ta, tb = torch.hypot(h, v), torch.hypot(h, big_w)
    dips = (v < 0) & (big_w > 0)  # the lowest point lies between the ends
    # same sign: T_m, a weighted mean of Ta and Tb (Ta where V = W = 0)
    vw = v + big_w
    vw_s = torch.where(vw == 0, torch.ones_like(vw), vw)
    tm = torch.where(vw == 0, ta, (big_w * ta + v * tb) / vw_s)
    tm = torch.where(dips, ta, tm)  # (unused where it dips; kept finite)
    q_same = w * l0 / tm
    xc_h_same = l0 * _asinhc(q_same) / tm
    k_same = h * h / (tm * ta * tb)
    # dips: W - V = w L0 > |V| > 0; asinh of q = (W Ta - V Tb) / H^2 (log form when huge)
    span = torch.where(dips, big_w - v, torch.ones_like(v))
    num = torch.where(dips, big_w * ta - v * tb, torch.ones_like(v))
    log_q = math.log(2.0) + torch.log(num) - 2.0 * torch.log(h)
    huge = log_q > math.log(2.0 * _LOG_Q)
    q_dip = torch.where(huge, torch.ones_like(num), num / (h * h))
    asinh_dip = torch.where(huge, log_q, torch.asinh(q_dip))
    xc_h = torch.where(dips, l0 * asinh_dip / span, xc_h_same)
    k = torch.where(dips, num / (span * ta * tb), k_same)
    return h, big_w, ta, tb, h * xc_h, xc_h, k


def chord(h, v, l0, w, c):
    """The chord ``(x_h, z_h)`` [m] of the elastic catenary (module docstring).

    Args:
        h: horizontal force on the platform ``H`` (..., m) [N], toward the exit.
        v: vertical force on the platform ``V`` (..., m) [N], up.
        l0: unstrained length ``L0`` (..., m) [m].
        w: weight per unstrained length (m,) or broadcastable [N/m], >= 0.
        c: compliance ``1 / (E A)`` (m,) or broadcastable [1/N], >= 0.

    Returns:
        ``(x_h, z_h)``, each (..., m) [m]: horizontal distance to the exit, height of the exit
        above the platform end.
    """
    hf, big_w, ta, tb, xc, _, _ = _terms(h, v, l0, w)
    x = c * hf * l0 + xc
    z = c * l0 * (v + big_w) / 2.0 + l0 * (v + big_w) / (ta + tb)
    return x, z


def chord_and_derivatives(h, v, l0, w, c):
    """The chord (:func:`chord`) and its exact partial derivatives (closed form).

    Args:
        h, v, l0, w, c: as :func:`chord`.

    Returns:
        ``(x_h, z_h, jac)``: the chord (..., m) [m] and ``jac`` (..., m, 2, 3), rows ``(x_h,
        z_h)``, columns ``(H, V, L0)``: ``dx/dH = c L0 + x/H - L0 k``, ``dx/dV = dz/dH =
        -H L0 (V + W) / ((Ta + Tb) Ta Tb)``, ``dx/dL0 = c H + H / Tb``, ``dz/dV = c L0 + L0 k``,
        ``dz/dL0 = c W + W / Tb`` (``k = (W/Tb - V/Ta) / (W - V)``) [m/N, m/N, 1].
    """
    hf, big_w, ta, tb, xc, xc_h, k = _terms(h, v, l0, w)
    vw = v + big_w
    x = c * hf * l0 + xc
    z = c * l0 * vw / 2.0 + l0 * vw / (ta + tb)
    cl = c * l0
    cross = -hf * l0 * vw / ((ta + tb) * ta * tb)
    dx = torch.stack(torch.broadcast_tensors(cl + xc_h - l0 * k, cross, c * hf + hf / tb), -1)
    dz = torch.stack(torch.broadcast_tensors(cross, cl + l0 * k, c * big_w + big_w / tb), -1)
    return x, z, torch.stack([dx, dz], -2)


def end_tensions(h, v, l0, w):
    """Tensions at both ends ``(T_low, T_top)`` (..., m) [N]: at the platform ``|(H, V)|``, at
    the exit ``|(H, V + w L0)|`` (``T_top^2 - T_low^2 = (2 V + w L0) w L0``)."""
    return torch.hypot(h, v), torch.hypot(h, v + w * l0)


def stretched_length(h, v, l0, w, c):
    """Stretched (arc) length ``L0 + c * integral of T`` [m] (..., m) of the catenary:

    .. math:: L = L_0 + \\frac{c}{2 w}\\Big[W T_b - V T_a + H^2\\big(\\operatorname{asinh}
              \\tfrac{W}{H} - \\operatorname{asinh}\\tfrac{V}{H}\\big)\\Big]

    (the ``H^2`` term included), in a form without cancellation (``L0 (1 + c T)`` at ``w = 0``).
    Args as :func:`chord`.
    """
    hf, big_w, ta, tb, xc, _, _ = _terms(h, v, l0, w)
    dips = (v < 0) & (big_w > 0)
    vw = v + big_w
    vw_s = torch.where(vw == 0, torch.ones_like(vw), vw)
    tt = torch.where(vw == 0, ta, (big_w * tb + v * ta) / vw_s)  # same sign: > 0
    tt = torch.where(dips, torch.ones_like(tt), tt)
    same = l0 * (hf * hf + big_w * big_w + v * v) / (2.0 * tt)
    span = torch.where(dips, big_w - v, torch.ones_like(v))
    dip = l0 * (big_w * tb - v * ta) / (2.0 * span)
    return l0 + c * (torch.where(dips, dip, same) + hf * xc / 2.0)


def vertical(h, v, l0, w) -> torch.Tensor:
    """Whether the cable hangs vertically or loose (``H`` at or below the floor: no horizontal
    force; :data:`H_FLOOR`), (..., m) bool."""
    big_w = v + w * l0
    return h <= H_FLOOR * (v.abs() + big_w.abs()) + torch.finfo(h.dtype).tiny ** 0.5


def max_sag(h, v, l0, w, c):
    """Maximum vertical distance [m] (..., m) of the cable below its chord (0 for a straight
    cable), where the slope ``(V + w s) / H`` equals the chord's. Args as :func:`chord`."""
    x, z = chord(h, v, l0, w, c)
    hf = _floor(h, v, v + w * l0)
    w_b = torch.broadcast_to(torch.as_tensor(w, dtype=x.dtype, device=x.device), x.shape)
    heavy = w_b > 0
    w_s = torch.where(heavy, w_b, torch.ones_like(w_b))
    x_s = torch.where(x > 0, x, torch.ones_like(x))
    s_star = ((hf * z / x_s - v) / w_s).clamp(min=0.0)
    s_star = torch.minimum(s_star, l0.expand_as(s_star))
    xs, zs = chord(h, v, s_star, w, c)
    sag = xs * z / x_s - zs
    return torch.where(heavy & (x > 0), sag, torch.zeros_like(sag))


def profile(h, v, l0, w, c, points: int = 50) -> torch.Tensor:
    """Points along the cable in its plane (module docstring), ``(..., m, points, 2)`` [m]:
    ``(x, z)`` at unstrained arc lengths ``s = L0 k / (points - 1)``, from the platform end
    (``(0, 0)``) to the exit (the chord). Args as :func:`chord`; ``points >= 2``."""
    if isinstance(points, bool) or not isinstance(points, int) or points < 2:
        raise ValueError(f"points must be an int >= 2, got {points!r}")
    frac = torch.linspace(0.0, 1.0, points, dtype=l0.dtype, device=l0.device)
    x, z = chord(h[..., None], v[..., None], l0[..., None] * frac, _last(w), _last(c))
    return torch.stack([x, z], -1)


def _last(value):
    """A per-cable parameter with a trailing axis for the points of :func:`profile`."""
    value = torch.as_tensor(value)
    return value[..., None] if value.ndim else value


def profile_in_space(anchors, exits, plane_points) -> torch.Tensor:
    """The points of :func:`profile` in the base frame, ``(..., m, points, 3)`` [m].

    Args:
        anchors: platform ends ``B_i`` (..., m, 3) [m], base frame.
        exits: exit points ``a_i`` (..., m, 3) or (m, 3) [m].
        plane_points: ``(..., m, points, 2)`` ``(x, z)`` from :func:`profile`.

    A vertical cable (no horizontal chord) is drawn in the plane of ``x`` (any plane holds it).
    """
    d = (exits - anchors)[..., :2]
    n = torch.linalg.vector_norm(d, dim=-1, keepdim=True)
    unit = torch.where(n > 0, d / torch.where(n > 0, n, torch.ones_like(n)), torch.zeros_like(d))
    unit = torch.where(n > 0, unit, torch.tensor([1.0, 0.0], dtype=d.dtype, device=d.device))
    e = torch.cat([unit, torch.zeros_like(n)], -1)  # horizontal, toward the exit
    up = torch.zeros_like(e)
    up[..., 2] = 1.0
    x, z = plane_points[..., 0:1], plane_points[..., 1:2]
    return anchors[..., None, :] + x * e[..., None, :] + z * up[..., None, :]


def _chord_start(x, z, l0, w, c):
    """A first ``(H, V)`` for :func:`forces_for_chord`: the larger of the taut (straight elastic)
    and the parabolic (slack, ``L0 - d = w^2 x^4 / (24 H^2 d)``) estimates of ``H``."""
    d = torch.hypot(x, z)
    c_s = torch.where(c > 0, c, torch.full_like(c, 1e-12)) if torch.is_tensor(c) else max(c, 1e-12)
    h_taut = ((d / l0 - 1.0) / c_s).clamp(min=0.0) * x / d
    extra = torch.maximum(l0 - d, 1e-3 * d)
    h_slack = w * x * x * torch.sqrt(x / (24.0 * extra * d))
    h = torch.maximum(torch.maximum(h_taut, h_slack), 1e-6 * (w * l0 + 1.0))
    return h, h * z / x - w * l0 / 2.0


def forces_for_chord(x, z, l0, w, c, iterations: int = 60):
    """The force ``(H, V)`` [N] on the platform of a cable of unstrained length ``l0`` whose
    chord is ``(x, z)`` (:func:`chord` solved for the force): Newton's method on the closed-form
    derivatives with a backtracking line search, ``H`` kept > 0. A cable longer than its chord
    still pulls (it hangs, ``H > 0``).

    Args:
        x: horizontal distance from the platform end to the exit (..., m) [m], > 0.
        z: height of the exit above the platform end (..., m) [m].
        l0: unstrained lengths (..., m) [m]; w, c: as :func:`chord`.
        iterations: Newton steps at most.

    Returns:
        ``(H, V, residual)``: the forces (..., m) [N] and the chord's miss ``|(x_h, z_h) - (x,
        z)|`` (..., m) [m] at them (a few 1e-15 m when solved; larger where no force reaches
        the chord, e.g. an inextensible cable shorter than its chord).
    """
    h, v = _chord_start(x, z, l0, w, c)
    target = torch.stack(torch.broadcast_tensors(x, z), -1)
    xh, zh, jac = chord_and_derivatives(h, v, l0, w, c)
    res = torch.stack([xh, zh], -1) - target
    for _ in range(iterations):
        norm = torch.linalg.vector_norm(res, dim=-1)
        step = torch.linalg.solve(jac[..., :2], res[..., None])[..., 0]
        alpha = torch.ones_like(h)
        for _ in range(30):  # halve until H stays > 0 and the miss decreases
            h_new, v_new = h - alpha * step[..., 0], v - alpha * step[..., 1]
            xn, zn, jn = chord_and_derivatives(h_new, v_new, l0, w, c)
            rn = torch.stack([xn, zn], -1) - target
            ok = (h_new > 0) & (torch.linalg.vector_norm(rn, dim=-1) < norm) | (norm == 0)
            if bool(ok.all()):
                break
            alpha = torch.where(ok, alpha, alpha / 2.0)
        ok = ok[..., None]
        h, v = torch.where(ok[..., 0], h_new, h), torch.where(ok[..., 0], v_new, v)
        res, jac = torch.where(ok, rn, res), torch.where(ok[..., None], jn, jac)
        if bool((torch.linalg.vector_norm(res, dim=-1) <= 1e-14 * (1.0 + l0)).all()):
            break
    return h, v, torch.linalg.vector_norm(res, dim=-1)
