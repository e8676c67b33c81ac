"""Lightning-style module of UFKNN: the network, its loss (eq. 10) and its optimizer hooks.

The UFKNN solver (:class:`cdpr_fk.solvers.ufknn.solver.UFKNNSolver`) drives it through four
hooks, in the spirit of Lightning's "build your own trainer": :meth:`UFKNNModule.configure_optimizers`,
:meth:`~UFKNNModule.fit_output` (the supervised warm-up fit), :meth:`~UFKNNModule.training_step`
(``L_hat`` at ``NN(x)``) and :meth:`~UFKNNModule.optimizer_step` (one weight update). Plain SGD
(Algorithm 1's ``p -= lr * dL_hat/dp``) has one step function, :meth:`~UFKNNModule.sgd_block`,
which the solver calls eagerly one step at a time or runs as a compiled kernel.

Shapes below are written for straight cables, whose force unknowns are the ``m`` tensions: for a
robot with sagging cables read ``6+2m`` for ``6+m`` in the output ``y`` and the Jacobian's columns
(the forces ``(H, V)``, :attr:`cdpr_fk.model.FKObjective.num_forces`); the input stays ``(m+6,)``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import torch
import torch.optim.optimizer as _optim_globals
from torch import nn

from ...model import FKObjective
from ...model.linalg import matmul
from ..damping import LAMBDA_MAX, NielsenDamping
from .network import UFKNN, eq18_features, eq18_gradients
from .optim import damped_trial

__all__ = ["UFKNNModule", "Batch"]

OptimizerFactory = Callable[[Iterable[torch.nn.Parameter]], torch.optim.Optimizer]


@dataclass
class Batch:
    """One waypoint as the module sees it.

    Attributes:
        x: network input ``(m+6,)`` ``(l_hat_a [m], w_e [N])``.
        lengths: ``(m,)`` unstrained lengths [m] (the loss's ``l_hat_a``).
        wrench: ``(6,)`` physical wrench [N, N·m], or ``None`` (gravity from the pose).
        sensors: the other sensors' readings by block name (``(k,)`` each), for a multi-sensor
            objective (:mod:`cdpr_fk.model.sensors`); empty for lengths alone.
    """

    x: torch.Tensor
    lengths: torch.Tensor
    wrench: torch.Tensor | None
    sensors: dict = field(default_factory=dict)


def _default_optimizer(params):
    return torch.optim.SGD(params, lr=1e-4)


_NIELSEN = NielsenDamping()  # GaussNewton's damping rule (optim.py), for gn_block


class _Pending:
    """A plain slot (``nn.Module.__setattr__`` is slow on the per-step path)."""

    __slots__ = ("value",)

    def __init__(self) -> None:
        self.value = None

    def set(self, value) -> None:
        self.value = value


def closed_form_applies(net) -> bool:
    """Whether the network's gradient may be computed in closed form
    (:meth:`UFKNN.parameter_gradients`): exactly the :class:`UFKNN` with its three parameters
    and no hooks (module forward hooks, global ones, tensor hooks on the parameters), which the
    closed form would skip; otherwise the gradient goes through autograd."""
    if type(net) is not UFKNN or net._modules or len(net._parameters) != 3:
        return False
    if net._forward_hooks or net._forward_pre_hooks:
        return False
    hooks = torch.nn.modules.module
    if hooks._global_forward_hooks or hooks._global_forward_pre_hooks:
        return False
    return not any(
        p._backward_hooks or getattr(p, "_post_accumulate_grad_hooks", None)
        for p in (net.W, net.B, net.V)
    )


def _plain_sgd_rates(opt: torch.optim.Optimizer) -> list[float] | None:
    """The learning rates of ``opt`` when its step is exactly ``p -= lr * p.grad`` on CPU
    tensors (``torch.optim.SGD`` with no momentum, weight decay, maximize, fused / foreach
    kernel, grad scaling, hooks or patched ``step``), else ``None``."""
    if (
        type(opt) is not torch.optim.SGD
        or "step" in opt.__dict__
        or opt._optimizer_step_pre_hooks
        or opt._optimizer_step_post_hooks
        or _optim_globals._global_optimizer_pre_hooks
        or _optim_globals._global_optimizer_post_hooks
        or getattr(opt, "grad_scale", None) is not None
        or getattr(opt, "found_inf", None) is not None
    ):
        return None
    lrs = []
    for g in opt.param_groups:
        lr = g["lr"]
        if (
            g["momentum"] != 0
            or g["weight_decay"] != 0
            or g["maximize"]
            or g["foreach"]
            or g["fused"]
            or g["differentiable"]
            or isinstance(lr, torch.Tensor)
            or any(p.device.type != "cpu" for p in g["params"])
        ):
            return None
        lrs.append(lr)
    return lrs


class UFKNNModule(nn.Module):
    """The UFKNN network plus its objective: ``L_hat(NN(x))`` of eq. 10.

    Args:
        objective: the :class:`~cdpr_fk.model.FKObjective` minimised (robot and ``mu``).
        net: the :class:`~cdpr_fk.UFKNN` network.
        optimizer: a factory ``params -> torch.optim.Optimizer`` (a Hydra ``_partial_``), e.g.
            ``functools.partial(torch.optim.SGD, lr=1e-4)`` (the paper, the default), Adam,
            LBFGS, or :class:`~cdpr_fk.solvers.ufknn.optim.GaussNewton` (given ``[net.V]`` only).

    Attributes:
        last_output: ``(6+m,)`` detached ``y = NN(x)`` of the last :meth:`training_step`.
    """

    def __init__(
        self, objective: FKObjective, net: UFKNN, optimizer: OptimizerFactory | None = None
    ) -> None:
        super().__init__()
        robot = objective.robot
        if net.num_cables != robot.num_cables:
            raise ValueError(
                f"net has {net.num_cables} cables but the robot has {robot.num_cables}"
            )
        forces = getattr(net, "num_forces", net.num_cables)
        if forces != objective.num_forces:
            raise ValueError(
                f"net outputs {forces} force unknowns but the objective has"
                f" {objective.num_forces} (a sagging robot's are the 2m forces (H, V))"
            )
        self.objective = objective
        self.robot = robot
        self.net = net
        self.optimizer_factory = optimizer if optimizer is not None else _default_optimizer
        self.last_output: torch.Tensor | None = None
        self._second_order = False
        self._closure_based = False
        # (x_n, h, dL/dy) of the last first-order training_step, for backward()
        self._pending = _Pending()

    # ------------------------------------------------------------------ hooks
    def configure_optimizers(self) -> torch.optim.Optimizer:
        """Build the optimizer: over ``[net.V]`` for an output-layer (second-order) optimizer,
        over all of ``W, B, V`` otherwise."""
        factory = self.optimizer_factory
        cls = getattr(factory, "func", factory)
        if getattr(cls, "output_layer_only", False):
            opt = factory([self.net.V])
        else:
            opt = factory(self.net.parameters())
        if not isinstance(opt, torch.optim.Optimizer):
            raise ValueError(f"optimizer factory must build a torch.optim.Optimizer, got {opt!r}")
        self._second_order = bool(getattr(opt, "output_layer_only", False))
        self._closure_based = isinstance(opt, torch.optim.LBFGS)
        return opt

    def make_batch(self, x: torch.Tensor, lengths: torch.Tensor, wrench, sensors=None) -> Batch:
        """Wrap one waypoint's tensors (see :class:`Batch`)."""
        return Batch(x, lengths, wrench, dict(sensors or {}))

    def training_step(self, batch: Batch) -> torch.Tensor:
        """``L_hat(NN(x))`` (eq. 10) as a detached 0-dim tensor, ready for :meth:`backward`.

        The objective is the model's: ``|rho|^2`` with ``rho, J`` from
        :meth:`FKObjective.residuals_and_jacobian`. No autograd graph is built: for first-order
        optimizers the model's analytic Jacobian gives ``dL/dy = 2 J^T rho``, and
        :meth:`backward` pushes it through the network in closed form
        (:meth:`UFKNN.parameter_gradients`) — the same gradient as autograd through
        ``FKObjective.loss``, without a graph of the physics or of the network at every step.
        """
        if self._second_order:
            with torch.no_grad():
                y = self.net(batch.x)
                rho = self.objective.residuals(
                    y[:6], y[6:], batch.lengths, batch.wrench, **batch.sensors
                )
            self._pending.set(None)
        elif closed_form_applies(self.net):
            with torch.no_grad():
                y, xn, h = self.net.forward_features(batch.x)
                rho, jac = self.objective.residuals_and_jacobian(
                    y[:6], y[6:], batch.lengths, batch.wrench, **batch.sensors
                )
                self._pending.set(("closed_form", xn, h, 2.0 * (rho @ jac)))
        else:  # hooks or a subclass: through the network's graph, as autograd sees it
            with torch.enable_grad():
                y_graph = self.net(batch.x)
            y = y_graph.detach()
            with torch.no_grad():
                rho, jac = self.objective.residuals_and_jacobian(
                    y[:6], y[6:], batch.lengths, batch.wrench, **batch.sensors
                )
            self._pending.set(("autograd", y_graph, 2.0 * (rho @ jac)))
        self.last_output = y
        return rho @ rho

    def backward(self) -> None:
        """Accumulate ``dL_hat / d(W, B, V)`` of the last :meth:`training_step` into ``.grad``
        (of the parameters that require it)."""
        pending = self._pending.value
        if pending is None:
            raise RuntimeError("backward() needs a first-order training_step() before it")
        self._pending.set(None)
        if pending[0] == "autograd":
            _, y, grad_y = pending
            y.backward(grad_y)
            return
        net = self.net
        grads = net.parameter_gradients(*pending[1:])
        for p, g in zip((net.W, net.B, net.V), grads, strict=True):
            if not p.requires_grad:
                continue
            if p.grad is None:
                p.grad = g
            else:
                p.grad.add_(g)

    def optimizer_step(
        self, optimizer: torch.optim.Optimizer, batch: Batch, loss: torch.Tensor
    ) -> torch.Tensor:
        """One weight update from ``loss`` (the last :meth:`training_step`, ``L_hat`` of eq. 10,
        0-dim); returns ``L_hat`` at the updated weights (and refreshes :attr:`last_output`).

        The generic step, for any optimizer: ``optimizer.step()`` after :meth:`backward` (for
        plain SGD ``p -= lr * dL_hat/dp``, Algorithm 1), a closure for L-BFGS and
        :class:`~.optim.GaussNewton`. The solver runs plain SGD through :meth:`sgd_block`
        instead (the same step) when :meth:`sgd_rates` applies."""
        if self._second_order:

            def closure(jacobian: bool):
                return self.linearize(batch) if jacobian else self.residuals(batch)

            new_loss = optimizer.step(closure)
            with torch.no_grad():
                self.last_output = self.net(batch.x)
            return new_loss
        if self._closure_based:

            def closure():
                optimizer.zero_grad(set_to_none=True)
                value = self.training_step(batch)
                self.backward()
                return value

            optimizer.step(closure)
            new_loss = self.training_step(batch)
            if not bool(new_loss < loss):
                # L-BFGS keeps curvature pairs across waypoints (a different objective each
                # time); when a step makes no progress, drop them and restart from the gradient.
                optimizer.state.clear()
            return new_loss
        for group in optimizer.param_groups:  # zero_grad(set_to_none=True), then backward()
            for p in group["params"]:
                p.grad = None
        self.backward()
        optimizer.step()
        return self.training_step(batch)

    def sgd_state(self, weights, scales, x, lengths, wrench, sensors=None):
        """What a plain-SGD step of Algorithm 1 needs at ``weights = (W, B, V)``: the network's
        output (eq. 18) and the objective's residuals and Jacobian there (eq. 10).

        Args:
            weights: ``(W (h, m+6), B (h,), V (6+m, h))``; scales: the network's ``(in_scale
            (m+6,), out_scale (6+m,), out_offset (6+m,))``; x: network input (m+6,)
            ``(l_hat_a [m], w_e [N])``; lengths: (m,) [m]; wrench: (6,) [N, N·m] or ``None``
            (gravity); sensors: the other sensors' readings by block name, or ``None``.

        Returns:
            ``(y (6+m,) [m, rad, N], x_n (m+6,), h (h,), rho (n,), J (n, 6+m), L_hat (1,))``:
            ``x_n``, ``h`` as in :func:`~.network.eq18_features`, ``L_hat = |rho|^2``.
        """
        y, xn, h = eq18_features(weights, scales, x)
        rho, jac = self.objective.residuals_and_jacobian(
            y[:6], y[6:], lengths, wrench, **(sensors or {})
        )
        return y, xn, h, rho, jac, (rho * rho).sum(-1, keepdim=True)

    def sgd_block(
        self,
        weights,
        scales,
        x,
        lengths,
        lrs,
        threshold,
        left,
        wrench,
        steps: int,
        sensors=None,
        carry=None,
    ):
        """``steps`` plain-SGD steps of Algorithm 1 from ``weights = (W, B, V)``: ``p -= lr *
        dL_hat/dp`` with ``L_hat = |rho|^2`` (eq. 10) at ``y = NN(x)`` (eq. 18), the gradient in
        closed form (:func:`~.network.eq18_gradients` of ``dL_hat/dy = 2 J^T rho``). The one
        SGD step of the solver: run eagerly by its driver
        (:class:`~cdpr_fk.solvers.ufknn.solver.UFKNNSolver`, ``steps=1`` with ``carry``) or as
        the body of a compiled kernel (:func:`cdpr_fk.solvers.kernels.sgd_kernel_for`). A step
        is taken while ``L_hat > threshold``, ``L_hat`` is finite and fewer than ``left`` (1,)
        steps were taken; then the state is frozen.

        Args:
            weights: ``(W, B, V)``; scales: the network's ``(in_scale, out_scale, out_offset)``;
            x: network input (m+6,); lengths: (m,) [m]; lrs: (3,) the learning rates of
            ``W, B, V``; threshold: (1,); left: (1,) int64; wrench: (6,) [N, N·m] or ``None``;
            sensors: the other sensors' readings by block name (eager only); carry: the
            :meth:`sgd_state` at ``weights`` from the previous call (eager only), else computed
            here. With ``carry`` the caller has checked Algorithm 1's test on the host: the
            first step is taken without it (no freezing).

        Returns:
            ``(W, B, V, y (6+m,), L_hat (1,), steps taken (1,), L_hat after each step
            (steps,))``, and with ``carry`` the :meth:`sgd_state` at the returned weights last
            (the next call's ``carry``).
        """
        eager = carry is not None
        state = carry if eager else self.sgd_state(weights, scales, x, lengths, wrench, sensors)
        taken = torch.zeros(1, dtype=torch.int64, device=x.device)
        history = []
        for k in range(steps):
            y, xn, h, rho, jac, loss = state
            grads = eq18_gradients(weights[2], scales[1], xn, h, 2.0 * matmul(rho, jac))
            moved = tuple(p - lr * g for p, lr, g in zip(weights, lrs.unbind(), grads, strict=True))
            new = self.sgd_state(moved, scales, x, lengths, wrench, sensors)
            if eager and k == 0:  # the step the caller found to run
                weights, state, taken = moved, new, taken + 1
            else:
                go = (loss > threshold) & (taken < left) & torch.isfinite(loss)
                weights = tuple(torch.where(go, a, b) for a, b in zip(moved, weights, strict=True))
                state = tuple(torch.where(go, a, b) for a, b in zip(new, state, strict=True))
                taken = taken + go.to(torch.int64)
            history.append(state[5])
        out = (*weights, state[0], state[5], taken, torch.cat(history))
        return (*out, state) if eager else out

    def gn_block(self, weights, scales, x, lengths, lam, nu, threshold, left, wrench, steps, tries):
        """``steps`` output-layer Gauss–Newton steps (:class:`~.optim.GaussNewton`) from
        ``weights = (W, B, V)``, each with up to ``tries`` damped trials: the body of a compiled
        kernel (:func:`cdpr_fk.solvers.kernels.gn_kernel_for`). A step is taken while
        ``L_hat > threshold``, finite, and fewer than ``left`` (1,) were taken. A step that no
        trial of the kernel's accepts (or whose damping reaches its bound) is handed back:
        ``stuck`` is set, ``V`` and the damping ``(lam, nu)`` (1,) are those before it, and the
        caller takes it with :meth:`GaussNewton.step`'s full number of trials.

        Returns:
            ``(V, y (6+m,), L_hat (1,), lam, nu, steps taken (1,), stuck (1,) bool,
            L_hat after each step (steps,))``.
        """
        objective = self.objective
        _, _, h = eq18_features(weights, scales, x)
        out_scale, out_offset = scales[1], scales[2]
        v = weights[2]
        direction = h / (h * h).sum()

        def evaluate(v):
            y = out_offset + out_scale * matmul(v, h)
            rho, jac = objective.residuals_and_jacobian(y[:6], y[6:], lengths, wrench)
            return y, rho, jac * out_scale, (rho * rho).sum(-1, keepdim=True)

        state = evaluate(v)
        taken = torch.zeros(1, dtype=torch.int64, device=x.device)
        stuck = torch.zeros(1, dtype=torch.bool, device=x.device)
        history = []
        for _ in range(steps):
            go = (state[3] > threshold) & (taken < left) & torch.isfinite(state[3]) & ~stuck
            _, rho, a, loss = state
            ata, g = matmul(a.t(), a), matmul(a.t(), rho)
            diag = _NIELSEN.scaling(ata)
            start, done = (lam, nu), torch.zeros_like(stuck)
            for _ in range(tries):
                active = go & ~done

                def trial_at(z, ok, v=v):
                    out = evaluate(v + torch.outer(z, direction))
                    return out, out[3]

                z, trial, _, gain = damped_trial(ata, g, diag, lam, loss, trial_at)
                accept = gain > 0
                lam_k, nu_k = _NIELSEN.update(lam, nu, accept, gain)
                lam, nu = torch.where(active, lam_k, lam), torch.where(active, nu_k, nu)
                take = active & accept
                v = torch.where(take, v + torch.outer(z, direction), v)
                state = tuple(torch.where(take, a, b) for a, b in zip(trial, state, strict=True))
                done = done | take
                go = go & ~(active & ~accept & (lam >= LAMBDA_MAX))  # the eager step gives up
            handed = (state[3] > threshold) & (taken < left) & ~stuck & ~done
            handed = handed & torch.isfinite(state[3])
            lam, nu = torch.where(handed, start[0], lam), torch.where(handed, start[1], nu)
            stuck = stuck | handed
            taken = taken + done.to(torch.int64)
            history.append(state[3])
        return v, state[0], state[3], lam, nu, taken, stuck, torch.cat(history)

    def sgd_rates(self, optimizer: torch.optim.Optimizer) -> list[float] | None:
        """The learning rates of ``W, B, V`` when the optimizer is plain SGD over all three,
        the closed-form gradient applies and every weight is trained; else ``None``."""
        lrs = None if self._second_order or self._closure_based else _plain_sgd_rates(optimizer)
        if lrs is None or not closed_form_applies(self.net):
            return None
        net = self.net
        rate = {}
        for group, lr in zip(optimizer.param_groups, lrs, strict=True):
            for p in group["params"]:
                rate[id(p)] = lr
        params = (net.W, net.B, net.V)
        if not all(p.requires_grad and id(p) in rate for p in params):
            return None
        return [rate[id(p)] for p in params]

    # ------------------------------------------------------------------ warm-up fit
    @torch.no_grad()
    def fit_output(self, x: torch.Tensor, pose, tensions) -> None:
        """Supervised warm-up: make ``NN(x) = (pose, tensions)`` exactly.

        The output is linear in ``V`` (eq. 18), so the least-squares fit is closed-form: the
        minimum-norm change ``dV = (v* - V h) h^T / |h|^2`` with ``h`` the hidden features at
        ``x`` and ``v*`` the de-scaled target.

        Args:
            x: ``(m+6,)`` input; pose: ``(6,)`` [m, rad]; tensions: ``(m,)`` [N], or for
                sagging cables the forces ``(H_1..H_m, V_1..V_m)`` ``(2m,)`` [N].
        """
        net = self.net
        target = torch.cat(
            [self.robot.as_tensor(pose, "pose"), self.robot.as_tensor(tensions, "tensions")]
        )
        h = net.hidden_features(x)
        v_target = (target - net.out_offset) / net.out_scale
        net.V.add_(torch.outer(v_target - net.V @ h, h / (h @ h)))

    # ------------------------------------------------------------------ second order
    @torch.no_grad()
    def residuals(self, batch: Batch) -> torch.Tensor:
        """Residual vector ``rho`` (m+6,) of eq. 10 at ``NN(x)`` (``|rho|^2 = L_hat``)."""
        y = self.net(batch.x)
        return self.objective.residuals(y[:6], y[6:], batch.lengths, batch.wrench, **batch.sensors)

    @torch.no_grad()
    def linearize(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(rho, d rho / d v, h)`` at ``NN(x)``: residuals (n,), their Jacobian with respect to
        the raw output ``v = V h`` (n, 6+m) — the model's analytic Jacobian times the output
        scale — and the hidden features (h,)."""
        net = self.net
        h = net.hidden_features(batch.x)
        y = net.out_offset + net.out_scale * (net.V @ h)
        rho, jac = self.objective.residuals_and_jacobian(
            y[:6], y[6:], batch.lengths, batch.wrench, **batch.sensors
        )
        return rho, jac * net.out_scale, h
