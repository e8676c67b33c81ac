"""Cable routing: fixed exit points and swivel pulleys, with the derivatives the statics need.

A cable leaves the frame either from a **fixed exit point** ``a_i`` (the paper's model, eq. 6–7)
or over a **swivel pulley**: a pulley of radius ``r`` that turns about a fixed swivel axis
``k`` through the cable entry point ``D`` (where the cable arrives from the winch), so that
the pulley's plane always contains the anchor ``A = p + R b``. With ``i, j`` the reference
directions of the swivel angle (orthonormal, both orthogonal to ``k``):

.. math::
    d = A - D, \\quad w = \\frac{k \\times d}{|k \\times d|}, \\quad
    u = \\frac{w \\times k}{|w \\times k|}, \\quad \\sigma = \\operatorname{atan2}(j \\cdot d,\\, i \\cdot d)

    \\psi = 2 \\arctan\\Big(\\frac{d_k}{d_u} + \\sqrt{\\big(\\tfrac{d_k}{d_u}\\big)^2 + 1
            - \\tfrac{2 r}{d_u}}\\Big), \\quad d_k = d \\cdot k,\\ d_u = d \\cdot u

    n = \\cos\\psi\\, u + \\sin\\psi\\, k, \\quad E = D + r (u + n), \\quad
    \\ell = r (\\pi - \\psi) + |A - E|, \\quad t = \\frac{A - E}{|A - E|}

``sigma`` is the swivel angle (what a pulley encoder reads), ``psi`` the tangency angle, ``E``
the point where the cable leaves the pulley, ``ell`` the cable length from ``D`` (the arc
wrapped on the pulley plus the straight segment) and ``t`` the direction of the cable force on
the platform (its wrench column is ``[t ; R b x t]``).

Derivatives with respect to the anchor ``A`` (used by the analytic Jacobian):
``d ell / dA = t`` (the wrapped arc changes exactly as the straight segment's projection),
``dt / dA = n n^T / |A - E| + (t . u) / d_u w w^T`` (in the pulley's plane the exit point slides
along the cable, so ``t`` turns like a cable from a fixed point; out of the plane the whole
pulley swivels about ``k`` by ``(w . dA) / d_u``), and
``d sigma / dA = ((i . d) j - (j . d) i) / ((i . d)^2 + (j . d)^2)``.
For a fixed exit point ``ell = |A - a|``, ``t = (A - a) / ell`` and ``dt/dA = (I - t t^T) / ell``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import torch

from .checks import is_positive_number
from .geometry import segments

__all__ = ["PULLEY_FIELDS", "Pulleys", "Routing", "check_pulleys", "route_cables"]

PULLEY_FIELDS = ("axis", "i", "j", "radius")
"""Keys of one swivel pulley in a robot config (the entry point ``D`` is its exit-point row)."""

_UNIT_TOL = 1e-6  # |k| = 1, i.j = 0 ... to this tolerance (configs give 4-6 digits)


@dataclass(frozen=True)
class Pulleys:
    """The swivel pulleys of a robot, stacked: ``index`` (P,) the cables that have one,
    ``fixed`` (m - P,) the others, ``axis``, ``i``, ``j`` (P, 3), ``radius`` (P,) [m],
    ``order`` (m,) the permutation that puts ``[fixed, pulleys]`` back in cable order and
    ``specs`` the validated per-cable entries (``None`` for a fixed exit point)."""

    index: torch.Tensor
    fixed: torch.Tensor
    axis: torch.Tensor
    i: torch.Tensor
    j: torch.Tensor
    radius: torch.Tensor
    order: torch.Tensor
    specs: tuple


@dataclass(frozen=True)
class Routing:
    """Per-cable routing at some poses; shapes ``(..., m)`` / ``(..., m, 3)`` / ``(..., m, 3, 3)``.

    ``length`` [m] from the exit point (fixed) or the entry point ``D`` (pulley, arc included);
    ``direction`` the unit vector ``t`` from the exit point to the anchor; ``exit`` the exit point
    ``E`` (base frame) [m]; ``straight`` the vector ``A - E`` [m]; ``turn`` ``dt/dA`` [1/m]
    (``None`` unless asked); ``swivel`` and ``tangency`` [rad] and ``swivel_grad``
    ``d sigma / dA`` [rad/m] (``(..., P)``, ``(..., P, 3)``: the pulley cables only, ``None``
    without pulleys); ``inside`` ``(..., m)`` bool, anchors inside their pulley (no tangent).
    """

    length: torch.Tensor
    direction: torch.Tensor
    exit: torch.Tensor
    straight: torch.Tensor
    turn: torch.Tensor | None
    swivel: torch.Tensor | None
    tangency: torch.Tensor | None
    swivel_grad: torch.Tensor | None
    inside: torch.Tensor


def _vector(value, cable: int, field: str, dtype, device) -> torch.Tensor:
    where = f"pulleys[{cable}].{field} (cable {cable + 1})"
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{where} must be 3 numbers, got the string {value!r}")
    try:
        v = torch.as_tensor(list(value), dtype=dtype, device=device)
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(f"{where} must be 3 numbers, got {value!r}") from None
    if v.shape != (3,) or not torch.isfinite(v).all():
        raise ValueError(f"{where} must be 3 finite numbers, got {value!r}")
    return v


def _check_one(spec, cable: int, dtype, device) -> dict:
    if not isinstance(spec, Mapping):
        raise ValueError(
            f"pulleys[{cable}] (cable {cable + 1}) must be null (a fixed exit point) or a mapping"
            f" with {list(PULLEY_FIELDS)}, got {spec!r}"
        )
    unknown = sorted(set(spec) - set(PULLEY_FIELDS))
    missing = [f for f in PULLEY_FIELDS if f not in spec]
    if unknown or missing:
        raise ValueError(
            f"pulleys[{cable}] (cable {cable + 1}): unknown field(s) {unknown}, missing {missing}"
            f" (a swivel pulley has {list(PULLEY_FIELDS)})"
        )
    out = {f: _vector(spec[f], cable, f, dtype, device) for f in ("axis", "i", "j")}
    for f in ("axis", "i", "j"):
        norm = float(torch.linalg.vector_norm(out[f]))
        if abs(norm - 1.0) > _UNIT_TOL:
            raise ValueError(
                f"pulleys[{cable}].{f} (cable {cable + 1}) must be a unit vector, got"
                f" {out[f].tolist()} (norm {norm:.9g})"
            )
    for a, b in (("i", "axis"), ("j", "axis"), ("i", "j")):
        dot = float(out[a] @ out[b])
        if abs(dot) > _UNIT_TOL:
            raise ValueError(
                f"pulleys[{cable}].{a} (cable {cable + 1}) must be orthogonal to {b}, got"
                f" {a}.{b} = {dot:.6g}"
            )
    radius = spec["radius"]
    if not is_positive_number(radius):
        raise ValueError(
            f"pulleys[{cable}].radius (cable {cable + 1}) must be a finite number > 0 [m],"
            f" got {radius!r}"
        )
    out["radius"] = float(radius)
    return out


def check_pulleys(pulleys, num_cables: int, dtype, device) -> Pulleys | None:
    """Validate a robot's ``pulleys`` (``None``, or ``m`` entries each ``None`` or a mapping with
    ``axis``, ``i``, ``j`` (unit 3-vectors, ``i, j`` orthogonal to the axis and to each other)
    and ``radius`` [m] > 0). ``ValueError`` naming the cable and field otherwise.

    Returns:
        the stacked :class:`Pulleys`, or ``None`` when no cable has a pulley.
    """
    if pulleys is None:
        return None
    if isinstance(pulleys, (str, bytes, Mapping)):
        raise ValueError(f"pulleys must be a list of {num_cables} entries, got {pulleys!r}")
    entries = list(pulleys)
    if len(entries) != num_cables:
        raise ValueError(
            f"pulleys must have one entry per cable ({num_cables}), got {len(entries)}"
        )
    specs = tuple(
        None if spec is None else _check_one(spec, c, dtype, device)
        for c, spec in enumerate(entries)
    )
    used = [c for c, spec in enumerate(specs) if spec is not None]
    if not used:
        return None
    fixed = [c for c, spec in enumerate(specs) if spec is None]
    order = torch.argsort(torch.tensor(fixed + used))
    long = {"dtype": torch.int64, "device": device}

    def stack(field):
        return torch.stack([specs[c][field] for c in used])

    return Pulleys(
        index=torch.tensor(used, **long),
        fixed=torch.tensor(fixed, **long),
        axis=stack("axis"),
        i=stack("i"),
        j=stack("j"),
        radius=torch.tensor([specs[c]["radius"] for c in used], dtype=dtype, device=device),
        order=order.to(device),
        specs=tuple(
            None
            if s is None
            else {**{k: s[k].tolist() for k in ("axis", "i", "j")}, "radius": s["radius"]}
            for s in specs
        ),
    )


def _fixed(anchor: torch.Tensor, exit_points: torch.Tensor, turn: bool):
    vec, length, t = segments(anchor, exit_points)
    g = None
    if turn:
        eye = torch.eye(3, dtype=t.dtype, device=t.device)
        g = (eye - t[..., :, None] * t[..., None, :]) / length[..., None, None]
    return length, t, exit_points.expand_as(vec), vec, g


def _swivel(anchor: torch.Tensor, entry: torch.Tensor, p: Pulleys, turn: bool):
    """The pulley formulas of the module docstring for ``anchor`` (..., P, 3)."""
    k, radius = p.axis, p.radius
    d = anchor - entry
    dk = (d * k).sum(-1)
    perp = d - dk[..., None] * k
    du = torch.linalg.vector_norm(perp, dim=-1)
    u = perp / du[..., None]
    w = torch.linalg.cross(k.expand_as(u), u, dim=-1)
    ratio = dk / du
    disc = ratio * ratio + 1.0 - 2.0 * radius / du  # > 0 iff A is outside the pulley
    inside = ~(disc > 0)
    psi = 2.0 * torch.atan(ratio + torch.sqrt(disc))
    n = torch.cos(psi)[..., None] * u + torch.sin(psi)[..., None] * k
    exit_point = entry + radius[..., None] * (u + n)
    vec = anchor - exit_point
    straight = torch.linalg.vector_norm(vec, dim=-1)
    t = vec / straight[..., None]
    length = radius * (math.pi - psi) + straight
    di, dj = (d * p.i).sum(-1), (d * p.j).sum(-1)
    sigma = torch.atan2(dj, di)
    dsigma = (di[..., None] * p.j - dj[..., None] * p.i) / (di * di + dj * dj)[..., None]
    g = None
    if turn:
        tu = (t * u).sum(-1)
        g = (n[..., :, None] * n[..., None, :]) / straight[..., None, None] + (tu / du)[
            ..., None, None
        ] * (w[..., :, None] * w[..., None, :])
    return length, t, exit_point, vec, g, sigma, psi, dsigma, inside


def route_cables(
    anchor: torch.Tensor, exit_points: torch.Tensor, pulleys: Pulleys | None, turn: bool = False
) -> Routing:
    """Routing of every cable to its anchor (module docstring; eq. 6–7 for fixed exit points).

    Args:
        anchor: ``(..., m, 3)`` anchors in the base frame ``A_i = p + R b_i`` [m].
        exit_points: ``(m, 3)`` fixed exit points ``a_i``, or the entry points ``D_i`` of the
            cables on a pulley [m].
        pulleys: the robot's :class:`Pulleys`, or ``None`` (all exit points fixed).
        turn: also compute ``dt/dA`` (..., m, 3, 3).

    Returns:
        a :class:`Routing`.
    """
    if pulleys is None:
        length, t, exit_point, vec, g = _fixed(anchor, exit_points, turn)
        inside = torch.zeros(length.shape, dtype=torch.bool, device=length.device)
        return Routing(length, t, exit_point, vec, g, None, None, None, inside)
    fx, px = pulleys.fixed, pulleys.index
    fixed = _fixed(anchor.index_select(-2, fx), exit_points.index_select(0, fx), turn)
    pull = _swivel(anchor.index_select(-2, px), exit_points.index_select(0, px), pulleys, turn)
    order = pulleys.order

    def merge(a, b, dim):
        return torch.cat([a, b], dim).index_select(dim, order)

    fixed_inside = torch.zeros(fixed[0].shape, dtype=torch.bool, device=anchor.device)
    return Routing(
        length=merge(fixed[0], pull[0], -1),
        direction=merge(fixed[1], pull[1], -2),
        exit=merge(fixed[2], pull[2], -2),
        straight=merge(fixed[3], pull[3], -2),
        turn=merge(fixed[4], pull[4], -3) if turn else None,
        swivel=pull[5],
        tangency=pull[6],
        swivel_grad=pull[7],
        inside=merge(fixed_inside, pull[8], -1),
    )
