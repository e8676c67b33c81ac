"""UFKNN network (eq. 18), its module, the LM-on-V optimizer and the tracker's accuracy."""

from __future__ import annotations

import functools
import math

import pytest
import torch
from conftest import assert_close

import cdpr_fk
from cdpr_fk import FKObjective, UFKNNTracker, flag_result
from cdpr_fk.analysis.metrics import waypoint_metrics
from cdpr_fk.core import Status
from cdpr_fk.data import fixed_tension_ground_truth, spiral
from cdpr_fk.solvers import (
    UFKNN,
    GaussNewton,
    UFKNNModule,
    UFKNNSolver,
    get_kernel_policy,
    set_kernel_policy,
)

SGD = functools.partial(torch.optim.SGD, lr=1e-4)


@pytest.fixture(scope="module")
def paper_robot(craft4_paper):
    return craft4_paper


@pytest.fixture(scope="module")
def path(paper_robot):
    """The paper's fixed-tension spiral (§6): 50 waypoints."""
    return fixed_tension_ground_truth(paper_robot, spiral())


def _module(robot, path, optimizer=SGD, normalize=True, seed=0):
    net = UFKNN(robot, 160, normalize=normalize, seed=seed)
    net.set_reference(path.poses[0], path.tensions[0])
    mod = UFKNNModule(FKObjective(robot, 50.0), net, optimizer)
    opt = mod.configure_optimizers()
    x = net.inputs(path.lengths, path.wrenches)
    mod.fit_output(x[0], path.poses[0], path.tensions[0])
    return mod, opt, x


# ---------------------------------------------------------------------------- network, eq. 18
def test_literal_network_is_eq18_by_hand(craft4, gen):
    net = UFKNN(craft4, hidden=7, normalize=False, seed=3)
    x = torch.rand(10, generator=gen, dtype=torch.float64) * 3
    W, B, V = net.W.detach(), net.B.detach(), net.V.detach()
    y = torch.zeros(10, dtype=torch.float64)
    for u in range(10):  # eq. 19, term by term
        for j in range(7):
            pre = sum(W[j, i] * x[i] for i in range(10)) + B[j]
            y[u] += V[u, j] * (1.0 / (1.0 + math.exp(-float(pre))))
    assert_close(net(x), y)
    assert W.shape == (7, 10) and B.shape == (7,) and V.shape == (10, 7)
    assert {n for n, _ in net.named_parameters()} == {"W", "B", "V"}


def test_normalized_network_is_fixed_affine_around_eq18(paper_robot, gen):
    r, weight = paper_robot.characteristic_length, paper_robot.weight
    net = UFKNN(paper_robot, hidden=11, normalize=True, mu=50.0, seed=1)
    net.set_reference(
        torch.arange(6, dtype=torch.float64) / 10, torch.full((4,), 20.0, dtype=torch.float64)
    )
    x = torch.rand(3, 10, generator=gen, dtype=torch.float64)
    xs = x * torch.tensor([1 / r] * 4 + [1 / weight] * 6, dtype=torch.float64)
    raw = torch.sigmoid(xs @ net.W.T + net.B) @ net.V.T
    scale = torch.tensor([r] * 3 + [1.0] * 3 + [weight / math.sqrt(50.0)] * 4, dtype=torch.float64)
    offset = torch.cat(
        [torch.arange(6, dtype=torch.float64) / 10, torch.full((4,), 20.0, dtype=torch.float64)]
    )
    assert_close(net(x), offset + scale * raw)
    assert not any(b.requires_grad for b in net.buffers())


def test_seeded_initialisation_leaves_global_rng_alone(craft4):
    state = torch.random.get_rng_state()
    a, b, c = UFKNN(craft4, seed=5), UFKNN(craft4, seed=5), UFKNN(craft4, seed=6)
    assert torch.equal(torch.random.get_rng_state(), state)
    for name in ("W", "B", "V"):
        assert torch.equal(getattr(a, name), getattr(b, name))
        assert not torch.equal(getattr(a, name), getattr(c, name))
    assert a.W.dtype == torch.float64


def test_inputs_are_lengths_and_homogenized_wrench(paper_robot, path):
    net = UFKNN(paper_robot, normalize=False)
    x = net.inputs(path.lengths, path.wrenches)
    assert x.shape == (50, 10)
    torch.testing.assert_close(x[:, :4], path.lengths)
    torch.testing.assert_close(x[:, 4:], paper_robot.homogenize(path.wrenches))


@pytest.mark.parametrize(
    "kwargs, match",
    [(dict(hidden=0), "hidden"), (dict(mu=-1.0), "mu"), (dict(init_scale=float("nan")), "init")],
)
def test_bad_construction_raises(craft4, kwargs, match):
    with pytest.raises(ValueError, match=match):
        UFKNN(craft4, **kwargs)


def test_bad_input_shapes_raise(craft4):
    net = UFKNN(craft4)
    with pytest.raises(ValueError, match="lengths"):
        net.inputs(torch.ones(3, 5), torch.zeros(3, 6))
    with pytest.raises(ValueError, match="x must have shape"):
        net(torch.ones(9, dtype=torch.float64))


# ---------------------------------------------------------------------------- module
def test_warmup_fit_reproduces_first_pose(paper_robot, path):
    for normalize in (True, False):
        mod, _, x = _module(paper_robot, path, normalize=normalize)
        y = mod.net(x[0])
        torch.testing.assert_close(y[:6], path.poses[0], atol=1e-9, rtol=0)
        torch.testing.assert_close(y[6:], path.tensions[0], atol=1e-9, rtol=0)


def test_gradient_equals_autograd_through_the_objectives_loss(paper_robot, path):
    mod, _, x = _module(paper_robot, path)
    b = mod.make_batch(x[3], path.lengths[3], path.wrenches[3])
    loss = mod.training_step(b)
    mod.backward()
    grads = [p.grad.clone() for p in mod.net.parameters()]
    mod.net.zero_grad()
    y = mod.net(x[3])
    ref = FKObjective(paper_robot, 50.0).loss(y[:6], y[6:], path.lengths[3], path.wrenches[3])
    ref.backward()
    torch.testing.assert_close(loss, ref.detach(), atol=1e-14, rtol=1e-10)
    for g, p in zip(grads, mod.net.parameters(), strict=True):
        torch.testing.assert_close(g, p.grad, atol=1e-12, rtol=1e-9)


@pytest.mark.parametrize("normalize", [True, False])
@pytest.mark.parametrize("batch_shape", [(), (3,), (2, 2)])
def test_closed_form_parameter_gradients_equal_autograd(paper_robot, gen, normalize, batch_shape):
    net = UFKNN(paper_robot, hidden=23, normalize=normalize, seed=5)
    x = torch.rand(*batch_shape, 10, generator=gen, dtype=torch.float64) * 2
    grad_y = torch.randn(*batch_shape, 10, generator=gen, dtype=torch.float64)
    with torch.no_grad():
        y, xn, h = net.forward_features(x)
    assert torch.equal(y, net(x).detach())
    assert torch.equal(h, net.hidden_features(x).detach())
    grads = net.parameter_gradients(xn, h, grad_y)
    net(x).backward(grad_y)
    for g, p in zip(grads, (net.W, net.B, net.V), strict=True):
        assert g.shape == p.shape
        assert_close(g, p.grad)
        if not batch_shape:  # one input: the very operations of autograd's backward
            assert torch.equal(g, p.grad)


def _sgd_steps(robot, path, factory, n=5, hook=False):
    mod, opt, x = _module(robot, path, factory)
    if hook:
        calls = []
        opt.register_step_post_hook(lambda *_: calls.append(1))
    b = mod.make_batch(x[1], path.lengths[1], path.wrenches[1])
    loss = mod.training_step(b)
    losses = []
    for _ in range(n):
        loss = mod.optimizer_step(opt, b, loss)
        losses.append(loss)
    if hook:
        assert len(calls) == n
    return torch.stack(losses), [p.detach().clone() for p in mod.net.parameters()]


def _autograd_sgd_steps(robot, path, factory, n=5):
    """The reference: autograd through FKObjective.loss and optimizer.step()."""
    mod, opt, x = _module(robot, path, factory)
    net, losses = mod.net, []
    for _ in range(n):
        opt.zero_grad(set_to_none=True)
        y = net(x[1])
        FKObjective(robot, 50.0).loss(y[:6], y[6:], path.lengths[1], path.wrenches[1]).backward()
        opt.step()
        with torch.no_grad():
            y = net(x[1])
            losses.append(
                FKObjective(robot, 50.0).loss(y[:6], y[6:], path.lengths[1], path.wrenches[1])
            )
    return torch.stack(losses), [p.detach().clone() for p in net.parameters()]


@pytest.mark.parametrize(
    "factory",
    [
        SGD,
        functools.partial(torch.optim.SGD, lr=1e-4, momentum=0.9),
        functools.partial(torch.optim.Adam, lr=1e-5),
    ],
    ids=["sgd", "sgd_momentum", "adam"],
)
def test_optimizer_step_matches_autograd_and_torch_step(paper_robot, path, factory):
    losses, params = _sgd_steps(paper_robot, path, factory)
    ref_losses, ref_params = _autograd_sgd_steps(paper_robot, path, factory)
    torch.testing.assert_close(losses, ref_losses, atol=1e-14, rtol=1e-10)
    for p, q in zip(params, ref_params, strict=True):
        torch.testing.assert_close(p, q, atol=1e-12, rtol=1e-10)
    # a step hook makes the module call optimizer.step() itself: the same numbers
    hooked_losses, hooked_params = _sgd_steps(paper_robot, path, factory, hook=True)
    assert torch.equal(hooked_losses, losses)
    for p, q in zip(params, hooked_params, strict=True):
        assert torch.equal(p, q)


def _zero_grad_of(p):
    p.grad.zero_()


def _steps_with(robot, path, factory, change, n=4):
    """``n`` optimizer steps after ``change(net)`` (a hook, a frozen parameter), and the same
    by autograd through FKObjective.loss: ``((losses, params), (ref_losses, ref_params))``."""
    out = []
    for use_module in (True, False):
        mod, opt, x = _module(robot, path, factory)
        change(mod.net)
        b = mod.make_batch(x[1], path.lengths[1], path.wrenches[1])
        losses = []
        loss = mod.training_step(b)
        for _ in range(n):
            if use_module:
                loss = mod.optimizer_step(opt, b, loss)
            else:
                opt.zero_grad(set_to_none=True)
                y = mod.net(x[1])
                FKObjective(robot, 50.0).loss(
                    y[:6], y[6:], path.lengths[1], path.wrenches[1]
                ).backward()
                opt.step()
                with torch.no_grad():
                    y = mod.net(x[1])
                    loss = FKObjective(robot, 50.0).loss(
                        y[:6], y[6:], path.lengths[1], path.wrenches[1]
                    )
            losses.append(loss)
        out.append((torch.stack(losses), [p.detach().clone() for p in mod.net.parameters()]))
    return out


@pytest.mark.parametrize(
    "change",
    [
        lambda net: net.V.register_hook(lambda g: 0.5 * g),
        lambda net: net.register_forward_hook(lambda mod, inp, out: out * 1.01),
        lambda net: net.W.register_post_accumulate_grad_hook(_zero_grad_of),
    ],
    ids=["tensor_hook", "forward_hook", "post_accumulate_hook"],
)
def test_hooks_on_the_network_are_honoured(paper_robot, path, change):
    (losses, params), (ref_losses, ref_params) = _steps_with(paper_robot, path, SGD, change)
    torch.testing.assert_close(losses, ref_losses, atol=1e-14, rtol=1e-10)
    for p, q in zip(params, ref_params, strict=True):
        torch.testing.assert_close(p, q, atol=1e-12, rtol=1e-10)


def _reference_sgd(robot, net, lr, x, lengths, wrench, n):
    """``n`` plain-SGD steps by hand: ``torch.optim.SGD`` on autograd through
    ``FKObjective.loss`` at ``net(x)``; the losses after each step and the weights."""
    objective, opt, losses = FKObjective(robot, 50.0), torch.optim.SGD(net.parameters(), lr=lr), []
    for _ in range(n):
        opt.zero_grad(set_to_none=True)
        y = net(x)
        objective.loss(y[:6], y[6:], lengths, wrench).backward()
        opt.step()
        with torch.no_grad():
            y = net(x)
            losses.append(float(objective.loss(y[:6], y[6:], lengths, wrench)))
    return losses, [p.detach().clone() for p in net.parameters()], y


@pytest.mark.parametrize("with_wrench", [True, False], ids=["wrench", "gravity"])
def test_the_eager_sgd_solve_is_plain_sgd_by_autograd(
    paper_robot, path, with_wrench, monkeypatch, request
):
    """The solver's eager plain-SGD driver (kernels off) takes torch.optim.SGD's steps on
    autograd's gradient of L_hat: the same losses per step, weights, step count and status, to
    the cap and to a threshold, without the generic optimizer_step."""
    monkeypatch.setenv("CDPR_FK_KERNELS", "off")
    previous = set_kernel_policy("off")
    request.addfinalizer(lambda: set_kernel_policy(previous))
    monkeypatch.setattr(UFKNNModule, "optimizer_step", lambda *a: pytest.fail("generic step"))
    lr, cap = 1e-4, 8
    lengths, wrenches = path.lengths[:2], path.wrenches[:2] if with_wrench else None
    wrench = None if wrenches is None else wrenches[1]
    want = None
    for stop in (cap, 5):  # to the cap (threshold 0); to a threshold crossed at step 5
        solver = UFKNNSolver(
            paper_robot, functools.partial(torch.optim.SGD, lr=lr), threshold=0.0,
            max_steps=cap, warmup_max_steps=0,
        )  # fmt: skip
        solver.start_path(lengths, wrenches, path.poses[0], path.tensions[0])
        solver.solve_waypoint(0, lambda *a, **k: None)  # the closed-form fit alone
        net = solver.module.net
        if want is None:  # the reference from the same weights
            ref = UFKNN(paper_robot, net.hidden, mu=50.0)
            ref.load_state_dict(net.state_dict())
            x = ref.inputs(lengths[1], wrench)
            want = _reference_sgd(paper_robot, ref, lr, x, lengths[1], wrench, cap)
            assert all(b < a for a, b in zip(want[0], want[0][1:], strict=False)), want[0]
        want_losses, want_params, want_y = want
        if stop < cap:  # between the losses after steps stop - 1 and stop
            solver.threshold = 0.5 * (want_losses[stop - 2] + want_losses[stop - 1])
        steps = []
        res = solver.solve_waypoint(
            1, lambda step, value, index, out=steps: out.append((step, value, index))
        )
        assert get_kernel_policy() == "off" and not solver._kernels
        assert [s[0] for s in steps] == list(range(1, stop + 1)) and {s[2] for s in steps} == {1}
        torch.testing.assert_close(
            torch.tensor([s[1] for s in steps], dtype=torch.float64),
            torch.tensor(want_losses[:stop], dtype=torch.float64),
            atol=1e-14,
            rtol=1e-10,
        )
        assert int(res.iterations) == stop and float(res.loss) == steps[-1][1]
        status = Status.MAX_ITERATIONS if stop == cap else Status.THRESHOLD
        assert int(res.status) == int(status) and bool(res.converged) == (stop < cap)
        if stop == cap:
            for p, q in zip(net.parameters(), want_params, strict=True):
                torch.testing.assert_close(p.detach(), q, atol=1e-12, rtol=1e-10)
            torch.testing.assert_close(res.pose, want_y[:6], atol=1e-12, rtol=1e-10)
            torch.testing.assert_close(res.tensions, want_y[6:], atol=1e-9, rtol=1e-10)
        assert all(p.grad is None for p in net.parameters())
        assert torch.equal(solver.module.last_output, torch.cat([res.pose, res.tensions]))


def test_a_frozen_parameter_stays_frozen(paper_robot, path):
    mod, opt, x = _module(paper_robot, path, SGD)
    b = mod.make_batch(x[1], path.lengths[1], path.wrenches[1])
    loss = mod.training_step(b)
    for _ in range(2):
        loss = mod.optimizer_step(opt, b, loss)
    mod.net.W.requires_grad_(False)
    frozen = mod.net.W.detach().clone()
    for _ in range(2):
        loss = mod.optimizer_step(opt, b, loss)
    assert torch.equal(mod.net.W, frozen) and mod.net.W.grad is None


@pytest.mark.parametrize("name", ["sgd", "adam", "lbfgs", "gauss_newton"])
def test_one_step_lowers_the_loss(paper_robot, path, name):
    factory = {
        "sgd": SGD,
        "adam": functools.partial(
            torch.optim.Adam, lr=1e-5
        ),  # its first step moves every weight by lr
        "lbfgs": functools.partial(torch.optim.LBFGS, line_search_fn="strong_wolfe"),
        "gauss_newton": GaussNewton,
    }[name]
    mod, opt, x = _module(paper_robot, path, factory)
    b = mod.make_batch(x[1], path.lengths[1], path.wrenches[1])
    before = mod.training_step(b)
    assert float(before) > 1e-3
    after = mod.optimizer_step(opt, b, before)
    assert float(after) < float(before)
    y = mod.last_output
    torch.testing.assert_close(
        FKObjective(paper_robot).loss(y[:6], y[6:], path.lengths[1], path.wrenches[1]), after
    )


def test_gauss_newton_takes_only_the_output_layer(paper_robot, path):
    mod, opt, _ = _module(paper_robot, path, GaussNewton)
    assert [p for g in opt.param_groups for p in g["params"]] == [mod.net.V]
    _, opt_sgd, _ = _module(paper_robot, path, SGD)
    assert sum(len(g["params"]) for g in opt_sgd.param_groups) == 3
    with pytest.raises(ValueError, match="one 2-D parameter"):
        GaussNewton(list(mod.net.parameters()))
    with pytest.raises(ValueError, match="damping"):
        GaussNewton([mod.net.V], damping=0.0)


# ---------------------------------------------------------------------------- tracking targets
def test_gauss_newton_tight_threshold_exact_on_every_waypoint(paper_robot, path):
    tracker = cdpr_fk.UFKNNTracker(
        paper_robot, optimizer=GaussNewton, threshold=1e-12, max_steps=50
    )
    res = tracker.track(path.lengths, path.wrenches, path.poses[0], path.tensions[0])
    r = res.result
    assert res.solver == "ufknn" and r.pose.shape == (50, 6) and r.tensions.shape == (50, 4)
    assert bool(r.converged.all()) and set(r.status.tolist()) == {int(Status.THRESHOLD)}
    assert float(r.loss.max()) <= 1e-12
    pos = torch.linalg.vector_norm(r.pose[:, :3] - path.poses[:, :3], dim=-1)
    assert float(pos.max()) <= 1e-6
    # the tracker's results are raw; the physical flags are a post-step
    assert r.slack is None and r.stable is None and r.over_tension is None
    r = flag_result(paper_robot, r, path.lengths, path.wrenches)
    assert r.slack is not None and r.stable is not None and r.over_tension is not None


def test_gauss_newton_paper_threshold_meets_paper_accuracy(paper_robot, path):
    tracker = UFKNNTracker(paper_robot, optimizer=GaussNewton, threshold=0.0015)
    res = tracker.track(path.lengths, path.wrenches, path.poses[0], path.tensions[0])
    r = res.result
    met = waypoint_metrics(
        paper_robot, r.pose, r.tensions, path.lengths, path.wrenches, path.poses, path.tensions
    )
    assert bool(r.converged.all())
    assert float(met["position_error_m"].mean()) <= 5.7e-3  # paper: 5.7 mm mean
    assert float(met["length_error_max_m"].max()) <= 5e-3  # paper: 5 mm max


def test_sgd_paper_settings_on_a_shortened_spiral(paper_robot, path):
    """Algorithm 1 as printed (SGD, alpha = 1e-4, threshold 0.0015) on the first 6 waypoints.

    Every waypoint reaches the threshold, so its length error is bounded by what the
    threshold allows, ``|l_hat - xi| <= r sqrt(threshold)`` (~15 mm); the paper's 5 mm / 5.7 mm
    are not reached at this threshold with plain SGD (see the benchmark).
    """
    short = path[:6]
    tracker = UFKNNTracker(paper_robot, optimizer=SGD, threshold=0.0015, max_steps=2000)
    res = tracker.track(short.lengths, short.wrenches, short.poses[0], short.tensions[0])
    r = res.result
    assert bool(r.converged.all())
    assert float(r.loss.max()) <= 0.0015
    assert int(r.iterations[1:].min()) >= 1
    met = waypoint_metrics(
        paper_robot, r.pose, r.tensions, short.lengths, short.wrenches, short.poses, short.tensions
    )
    bound = paper_robot.characteristic_length * math.sqrt(0.0015)
    assert float(met["length_error_max_m"].max()) <= bound
    assert float(met["position_error_m"].max()) <= 0.03


def test_tracker_rejects_bad_input(paper_robot, path):
    tracker = UFKNNTracker(paper_robot)
    with pytest.raises(ValueError, match="lengths"):
        tracker.track(path.lengths[:, :3])
    bad = path.lengths.clone()
    bad[2, 1] = float("nan")
    with pytest.raises(ValueError, match="lengths"):
        tracker.track(bad)
    with pytest.raises(ValueError, match="wrenches"):
        tracker.track(path.lengths, path.wrenches[:3])
    with pytest.raises(ValueError, match="init_pose"):
        tracker.track(path.lengths, path.wrenches, init_pose=torch.zeros(5))
    message = (
        r"^a solver needs an FKObjective \(or a CableRobot for its default objective\), got str$"
    )
    with pytest.raises(ValueError, match=message):
        UFKNNTracker("craft4")


def test_tracker_without_init_or_wrench_uses_gravity(paper_robot):
    from cdpr_fk.model import least_squares_tensions

    poses = spiral(5, radius=0.1, z_start=1.0, z_end=1.1)
    t = least_squares_tensions(paper_robot, poses)
    lengths = paper_robot.unstrained_lengths(poses, t)
    tracker = UFKNNTracker(
        paper_robot, optimizer=GaussNewton, threshold=1e-14, warmup_max_steps=200
    )
    r = tracker.track(lengths).result
    assert bool(r.converged.all())
    met = waypoint_metrics(paper_robot, r.pose, r.tensions, lengths, None)
    assert float(met["length_error_max_m"].max()) <= 1e-6
    assert float(met["wrench_residual"].max()) <= 1e-5
