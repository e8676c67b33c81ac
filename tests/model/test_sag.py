"""The elastic catenary (cdpr_fk.model.sag) and the SaggingCable law."""

from __future__ import annotations

import pytest
import torch

import cdpr_fk
from cdpr_fk.model import CableRobot, ElasticCable, SaggingCable, sag

F64 = torch.float64


def _cables(dtype=F64, batch=(6,), seed=0):
    """Random forces, lengths and cable parameters: (H, V, L0, w, c), (batch..., 4)."""
    gen = torch.Generator().manual_seed(seed)

    def rand(*shape):
        return torch.rand(*shape, generator=gen, dtype=F64)

    h = rand(*batch, 4) * 500.0 + 5.0
    v = (rand(*batch, 4) - 0.4) * 600.0  # some dip below the platform end (V < 0)
    l0 = rand(*batch, 4) * 60.0 + 1.0
    w = torch.tensor([1.94, 0.5, 3.0, 10.0], dtype=F64)
    c = 1.0 / torch.tensor([2.7e5, 1e5, 2e4, 7e4], dtype=F64)
    return tuple(x.to(dtype) for x in (h, v, l0, w, c))


def _textbook(h, v, l0, w, c):
    """The chord as the textbook writes it (asinh differences)."""
    big_w = v + w * l0
    x = c * h * l0 + h / w * (torch.asinh(big_w / h) - torch.asinh(v / h))
    z = c * v * l0 + c * w * l0**2 / 2 + (torch.hypot(h, big_w) - torch.hypot(h, v)) / w
    return x, z


def test_chord_equals_the_textbook_form():
    h, v, l0, w, c = _cables()
    x, z = sag.chord(h, v, l0, w, c)
    xr, zr = _textbook(h, v, l0, w, c)
    torch.testing.assert_close(x, xr, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(z, zr, rtol=1e-12, atol=1e-12)


def test_vertical_force_at_the_exit_is_v_plus_w_l0():
    # the cable's slope at the exit is the L0-derivative of the chord: (H, V + w L0) direction
    h, v, l0, w, c = _cables()
    l0 = l0.requires_grad_()
    x, z = sag.chord(h, v, l0, w, c)
    dx = torch.autograd.grad(x.sum(), l0, retain_graph=True)[0]
    dz = torch.autograd.grad(z.sum(), l0)[0]
    torch.testing.assert_close(dz / dx, (v + w * l0.detach()) / h, rtol=1e-12, atol=0)
    t_low, t_top = sag.end_tensions(h, v, l0.detach(), w)
    torch.testing.assert_close(t_top, torch.hypot(h, v + w * l0.detach()), rtol=1e-14, atol=0)


def test_end_tension_identity():
    h, v, l0, w, _ = _cables()
    t_low, t_top = sag.end_tensions(h, v, l0, w)
    torch.testing.assert_close(
        t_top**2 - t_low**2, (2 * v + w * l0) * w * l0, rtol=1e-11, atol=1e-9
    )
    assert bool((t_top > t_low).all()) == bool(((2 * v + w * l0) > 0).all())


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("batch", [(1,), (5, 3)])
def test_derivatives_match_autograd(dtype, batch):
    h, v, l0, w, c = _cables(dtype, batch, seed=3)
    hh, vv, ll = (t.clone().requires_grad_() for t in (h, v, l0))
    x, z, jac = sag.chord_and_derivatives(hh, vv, ll, w, c)
    assert jac.shape == (*batch, 4, 2, 3) and jac.dtype == dtype
    tol = {"rtol": 1e-10, "atol": 1e-12} if dtype == F64 else {"rtol": 2e-4, "atol": 1e-6}
    for row, f in enumerate((x, z)):
        grads = torch.autograd.grad(f.sum(), (hh, vv, ll), retain_graph=True)
        for col, g in enumerate(grads):
            torch.testing.assert_close(jac[..., row, col], g, **tol)


def test_zero_weight_is_the_elastic_straight_cable():
    h, v, l0, _, c = _cables()
    zero = torch.zeros(4, dtype=F64)
    x, z = sag.chord(h, v, l0, zero, c)
    assert torch.isfinite(x).all() and torch.isfinite(z).all()
    t = torch.hypot(h, v)
    stretched = l0 * (1 + c * t)
    torch.testing.assert_close(x, stretched * h / t, rtol=0, atol=1e-9)
    torch.testing.assert_close(z, stretched * v / t, rtol=0, atol=1e-9)
    torch.testing.assert_close(
        sag.stretched_length(h, v, l0, zero, c), stretched, rtol=0, atol=1e-9
    )
    # ElasticCable reads back the same unstrained lengths from the chord and the tension
    straight = ElasticCable(axial_stiffness=(1 / c).tolist()).bind(4, F64, torch.device("cpu"))
    torch.testing.assert_close(straight.unstrained(torch.hypot(x, z), t), l0, rtol=0, atol=1e-9)
    # a tiny weight is continuous with it, derivatives too
    x1, z1, j1 = sag.chord_and_derivatives(h, v, l0, torch.full((4,), 1e-12, dtype=F64), c)
    _, _, j0 = sag.chord_and_derivatives(h, v, l0, zero, c)
    torch.testing.assert_close(x1, x, rtol=0, atol=1e-9)
    torch.testing.assert_close(z1, z, rtol=0, atol=1e-9)
    torch.testing.assert_close(j1, j0, rtol=1e-7, atol=1e-12)
    assert (sag.max_sag(h, v, l0, zero, c) == 0).all()


def test_stretched_length_is_the_integral_of_the_tension():
    h, v, l0, w, c = _cables()
    s = torch.linspace(0, 1, 20001, dtype=F64)
    tension = torch.hypot(h[..., None], v[..., None] + w[:, None] * l0[..., None] * s)
    expected = l0 * (1 + c * torch.trapezoid(tension, s, dim=-1))
    torch.testing.assert_close(sag.stretched_length(h, v, l0, w, c), expected, rtol=0, atol=1e-9)


def test_no_horizontal_force_is_flagged_and_finite():
    # hanging straight down (V > 0), loose and folded (V < 0 < V + w L0), no force at all
    v = torch.tensor([100.0, -5.0, 0.0], dtype=F64)
    l0 = torch.full((3,), 10.0, dtype=F64)
    h = torch.zeros(3, dtype=F64)
    w, c = torch.tensor(2.0, dtype=F64), torch.tensor(1e-5, dtype=F64)
    x, z, jac = sag.chord_and_derivatives(h, v, l0, w, c)
    assert torch.isfinite(jac).all() and sag.vertical(h, v, l0, w).all()
    torch.testing.assert_close(x, torch.zeros(3, dtype=F64), rtol=0, atol=1e-6)
    # vertical: the elastic hanging cable; folded: up (V + w L0) / w and down |V| / w
    assert float(z[0]) == pytest.approx(10.0 * (1 + 1e-5 * 110.0), abs=1e-9)
    assert float(z[1]) == pytest.approx(10.0 / 2.0 + 1e-5 * 10.0 * 5.0, abs=1e-9)
    assert not sag.vertical(torch.tensor([1e-3], dtype=F64), v[:1], l0[:1], w).any()
    for f in (sag.stretched_length, sag.max_sag):
        assert torch.isfinite(f(h, v, l0, w, c)).all()


def test_a_cable_longer_than_its_chord_still_pulls():
    # a level 10 m span hung with 10.5 m of chain: H from 2 (H/w) sinh(w x / (2 H)) = L0
    w, c = torch.tensor(2.0, dtype=F64), torch.tensor(1e-9, dtype=F64)
    x, z, l0 = (torch.tensor([v], dtype=F64) for v in (10.0, 0.0, 10.5))
    h, v, miss = sag.forces_for_chord(x, z, l0, w, c)
    assert float(miss) < 1e-12 and float(h) > 0
    torch.testing.assert_close(v, -w * l0 / 2, rtol=1e-9, atol=0)  # symmetric: half the weight
    span = 2 * h / w * torch.sinh(w * x / (2 * h)) * (1 + c * h)  # nearly inextensible
    torch.testing.assert_close(span, l0, rtol=1e-6, atol=0)
    t_low, t_top = sag.end_tensions(h, v, l0, w)
    assert float(t_low) > 18.0 and float(t_top) == pytest.approx(float(t_low), rel=1e-12)
    expected_sag = h / w * (torch.cosh(w * x / (2 * h)) - 1)
    torch.testing.assert_close(sag.max_sag(h, v, l0, w, c), expected_sag, rtol=1e-5, atol=0)


def test_forces_for_chord_inverts_the_chord():
    h, v, l0, w, c = _cables(batch=(3,), seed=5)
    x, z = sag.chord(h, v, l0, w, c)
    h2, v2, miss = sag.forces_for_chord(x, z, l0, w, c)
    assert float(miss.max()) < 1e-11
    torch.testing.assert_close(h2, h, rtol=1e-8, atol=1e-8)
    torch.testing.assert_close(v2, v, rtol=1e-8, atol=1e-8)


def test_profile_ends_at_the_chord_and_hangs_below_it():
    h, v, l0, w, c = _cables(batch=(2,))
    pts = sag.profile(h, v, l0, w, c, points=41)
    assert pts.shape == (2, 4, 41, 2)
    x, z = sag.chord(h, v, l0, w, c)
    torch.testing.assert_close(pts[..., -1, 0], x, rtol=1e-14, atol=1e-12)
    torch.testing.assert_close(pts[..., -1, 1], z, rtol=1e-14, atol=1e-12)
    assert (pts[..., 0, :] == 0).all()
    below = pts[..., 0] * (z / x)[..., None] - pts[..., 1]  # the chord minus the cable
    assert float(below.amax(-1).sub(sag.max_sag(h, v, l0, w, c)).abs().max()) < 1e-2
    assert float(below.min()) > -1e-9
    anchors = torch.zeros(2, 4, 3, dtype=F64)
    exits = torch.stack([x, torch.zeros_like(x), z], -1)
    space = sag.profile_in_space(anchors, exits, pts)
    torch.testing.assert_close(space[..., -1, :], exits, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="points must be an int >= 2, got 1"):
        sag.profile(h, v, l0, w, c, points=1)


def test_sagging_cable_law():
    assert cdpr_fk.SaggingCable is SaggingCable
    cable = SaggingCable(1.77e9, 0.014, 0.198, drum_length=[0, 1, 2, 3])
    robot = CableRobot(
        [[5, 5, 5], [-5, 5, 5], [-5, -5, 5], [5, -5, 5]],
        [[0.1, 0.1, 0], [-0.1, 0.1, 0], [-0.1, -0.1, 0], [0.1, -0.1, 0]],
        10.0,
        cable,
        gravity=9.8,
    )
    torch.testing.assert_close(
        robot.cable.weight_per_length(robot.gravity), torch.full((4,), 0.198 * 9.8, dtype=F64)
    )
    torch.testing.assert_close(
        robot.cable.stiffness(),
        torch.full((4,), 1.77e9 * 3.14159265358979 * 0.014**2 / 4, dtype=F64),
    )
    torch.testing.assert_close(robot.cable.drum(), torch.arange(4, dtype=F64))
    assert "linear_density=0.198" in repr(cable)
    with pytest.raises(ValueError, match="SaggingCable needs linear_density"):
        SaggingCable(1e9, 0.01)
    with pytest.raises(ValueError, match="linear_density must be >= 0, got -0.1"):
        SaggingCable(1e9, 0.01, -0.1)
    with pytest.raises(ValueError, match="linear_density has 2 values but the robot has 4"):
        robot.replace(cable=SaggingCable(axial_stiffness=1e5, linear_density=[0.1, 0.2]))
    with pytest.raises(ValueError, match="SaggingCable: a sagging cable's unstrained length"):
        robot.unstrained_lengths(torch.zeros(6), torch.ones(4))
