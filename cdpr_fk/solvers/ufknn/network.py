"""The UFKNN network (paper §5.1, eq. 18): one sigmoid hidden layer, a bias-free output layer.

.. math::
    y = V \\, \\sigma(W x + B), \\qquad x = (\\hat\\ell_a, w_e) \\in R^{m+6},
    \\quad y = (s, t) \\in R^{6+m}

For a robot with sagging cables (:class:`~cdpr_fk.model.SaggingCable`) the output holds the
objective's force unknowns instead of the tensions: ``y = (s, H, V) in R^{6+2m}``, the horizontal
and vertical force of each catenary on the platform (:mod:`cdpr_fk.model.sag_evaluation`); the
input is the same ``(l_hat_a, w_e)``.

The only departure from eq. 18 is an optional fixed (non-trainable) affine scaling around it,
``x -> x * in_scale`` and ``y = out_offset + out_scale * (V sigma(W x_n + B))``, so that the
trainable weights see numbers of order one whatever the robot's units: lengths in units of the
characteristic length ``r``, forces in units of the platform weight ``m_E g``, positions in
units of ``r`` around a reference pose, tensions in units of ``m_E g / sqrt(mu)`` (the scale at
which the equilibrium term of eq. 10 weighs as much as the length term) around reference
tensions. ``normalize=False`` gives the literal network of eq. 18.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ...model import CableRobot
from ...model.checks import checked_tensor
from ...model.evaluation import DEFAULT_MU
from ...model.linalg import matmul
from ...model.objective import check_mu
from ...model.sag_evaluation import is_sagging
from ...model.shapes import broadcast_shapes

__all__ = ["UFKNN", "eq18_features", "eq18_gradients", "eq18_hidden"]


class UFKNN(nn.Module):
    """Unsupervised forward-kinematics network, eq. 18: ``y = V sigma(W x + B)``.

    Args:
        robot: the :class:`~cdpr_fk.CableRobot` (gives ``m``, ``r``, ``m_E g``, dtype, device).
        hidden: number of sigmoid hidden units ``h`` (Table 1: 160).
        normalize: ``True`` wraps eq. 18 in the fixed input scaling and output de-scaling of
            the module docstring; ``False`` is the literal eq. 18 (all scales 1, offsets 0).
        mu: penalty weight of eq. 10, used only to set the tension scale ``m_E g / sqrt(mu)``.
        seed: seed of the weight initialisation (a private ``torch.Generator``; the global
            RNG is not touched).
        init_scale: the entries of ``W``, ``B`` and ``V`` are drawn uniformly from
            ``±init_scale / sqrt(fan_in)`` (PyTorch's ``nn.Linear`` rule for ``init_scale=1``).

    Attributes (trainable): ``W`` (h, m+6), ``B`` (h,), ``V`` (6+k, h), with ``k`` =
    :attr:`num_forces` (``m`` tensions, or ``2m`` forces ``(H, V)`` for sagging cables).
    Buffers (fixed): ``in_scale`` (m+6,), ``out_offset`` (6+k,), ``out_scale`` (6+k,).

    Shapes: :meth:`forward` maps ``x`` (..., m+6) to ``y`` (..., 6+k); the input is
    ``(l_hat_a [m], w_e [N])`` with ``w_e`` the *homogenized* wrench ``(f, tau / r)`` of
    eq. 5 (:meth:`inputs` builds it from a physical wrench); the output is
    ``(x, y, z [m], phi, theta, psi [rad], t_1..t_m [N])``, or for sagging cables
    ``(x, y, z, phi, theta, psi, H_1..H_m, V_1..V_m [N])`` (the objective's unknowns,
    :meth:`cdpr_fk.model.FKObjective.answer` reads them), the forces on the tension scale.

    Example:
        >>> net = UFKNN(robot, hidden=160, seed=0)            # doctest: +SKIP
        >>> pose, tensions = net.split(net(net.inputs(lengths, wrench)))  # doctest: +SKIP
    """

    def __init__(
        self,
        robot: CableRobot,
        hidden: int = 160,
        normalize: bool = True,
        mu: float = DEFAULT_MU,
        seed: int = 0,
        init_scale: float = 1.0,
    ) -> None:
        super().__init__()
        if int(hidden) != hidden or hidden < 1:
            raise ValueError(f"hidden must be a positive integer, got {hidden!r}")
        mu = check_mu(mu)
        if not (math.isfinite(init_scale) and init_scale >= 0):
            raise ValueError(f"init_scale must be finite and >= 0, got {init_scale!r}")
        m = robot.num_cables
        self.num_forces = 2 * m if is_sagging(robot) else m
        n_in, n_out = m + 6, 6 + self.num_forces
        self.robot = robot
        self.num_cables = m
        self.hidden = int(hidden)
        self.normalize = bool(normalize)
        dt, dev = robot.dtype, robot.device
        gen = torch.Generator(device="cpu").manual_seed(int(seed))

        def uniform(shape, fan_in):
            bound = init_scale / math.sqrt(fan_in)
            return ((torch.rand(shape, generator=gen, dtype=dt) * 2 - 1) * bound).to(dev)

        self.W = nn.Parameter(uniform((self.hidden, n_in), n_in))
        self.B = nn.Parameter(uniform((self.hidden,), n_in))
        self.V = nn.Parameter(uniform((n_out, self.hidden), self.hidden))

        r, weight = robot.characteristic_length, robot.weight
        f64 = dict(dtype=dt, device=dev)
        if self.normalize:
            in_scale = torch.tensor([1.0 / r] * m + [1.0 / weight] * 6, **f64)
            out_scale = torch.tensor(
                [r] * 3 + [1.0] * 3 + [weight / math.sqrt(mu)] * self.num_forces, **f64
            )
        else:
            in_scale = torch.ones(n_in, **f64)
            out_scale = torch.ones(n_out, **f64)
        self.register_buffer("in_scale", in_scale)
        self.register_buffer("out_scale", out_scale)
        self.register_buffer("out_offset", torch.zeros(n_out, dtype=dt, device=dev))

    # ------------------------------------------------------------------ io helpers
    def inputs(self, lengths, wrench=None) -> torch.Tensor:
        """Network input ``x = (l_hat_a, w_e)`` (..., m+6) from lengths and a physical wrench.

        Args:
            lengths: unstrained cable lengths ``(..., m)`` [m].
            wrench: physical external wrench ``(..., 6)`` [N, N·m]; ``None`` is gravity at the
                reference pose (``out_offset``; exact when the centre of mass is at ``P``).
        """
        robot = self.robot
        lhat = checked_tensor(lengths, "lengths", robot.dtype, robot.device, self.num_cables)
        if wrench is None:
            wrench = robot.gravity_wrench(self.out_offset[:6])
        w_e = robot.homogenize(wrench)
        batch = broadcast_shapes(lhat.shape[:-1], w_e.shape[:-1])
        return torch.cat([lhat.expand(batch + lhat.shape[-1:]), w_e.expand(batch + (6,))], -1)

    def split(self, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(pose (..., 6) [m, rad], tensions (..., m) [N])`` from an output ``y`` (for sagging
        cables the forces ``(H, V)`` (..., 2m) [N] for the tensions)."""
        return y[..., :6], y[..., 6:]

    def set_reference(self, pose=None, tensions=None) -> None:
        """Set the output offset to a reference pose / tensions (no effect if not normalized).

        The paper feeds the first waypoint's pose and tensions to the algorithm; centring the
        output de-scaling on them keeps the trainable part of ``y`` of order one. ``pose``
        (6,) [m, rad]; ``tensions`` (:attr:`num_forces`,) [N]: the tensions, or for sagging
        cables the forces ``(H_1..H_m, V_1..V_m)``.
        """
        if not self.normalize:
            return
        with torch.no_grad():
            if pose is not None:
                self.out_offset[:6] = self.robot.as_tensor(pose, "pose").reshape(6)
            if tensions is not None:
                self.out_offset[6:] = self.robot.as_tensor(tensions, "tensions").reshape(
                    self.num_forces
                )

    # ------------------------------------------------------------------ eq. 18
    def hidden_features(self, x: torch.Tensor) -> torch.Tensor:
        """Hidden layer ``sigma(W x_n + B)`` (..., h), ``x_n = x * in_scale`` (eq. 18), of an
        input ``x`` (..., m+6) (:func:`eq18_hidden`)."""
        self._check_input(x)
        return eq18_hidden(self.W, self.B, self.in_scale, x)[1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``y = out_offset + out_scale * (V sigma(W x_n + B))`` (eq. 18 when not normalized).

        Args:
            x: ``(..., m+6)`` input ``(l_hat_a [m], w_e [N])``.

        Returns:
            ``(..., 6+k)`` output ``(s, t)`` [m, rad, N] (``k`` = :attr:`num_forces`; ``t`` the
            forces ``(H, V)`` for sagging cables).
        """
        self._check_input(x)
        return eq18_features((self.W, self.B, self.V), self.scales(), x)[0]

    def forward_features(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(y, x_n, h)``: :meth:`forward`'s output (the same operations, so the same numbers)
        with the scaled input ``x_n = x * in_scale`` and the hidden features ``h`` that
        :meth:`parameter_gradients` needs. Call it under ``torch.no_grad()`` when the gradient
        is to come from :meth:`parameter_gradients` rather than autograd."""
        self._check_input(x)
        return eq18_features((self.W, self.B, self.V), self.scales(), x)

    def scales(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The fixed buffers ``(in_scale, out_scale, out_offset)`` of the scaling."""
        return self.in_scale, self.out_scale, self.out_offset

    @torch.no_grad()
    def parameter_gradients(
        self, xn: torch.Tensor, h: torch.Tensor, grad_y: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(dW, dB, dV)``: the gradient of ``<grad_y, y>`` with respect to ``W, B, V``, in
        closed form for eq. 18 (the backward pass autograd would take, without its graph).

        With ``g = grad_y * out_scale`` (the gradient with respect to ``V h``):
        ``dV = g h^T``, ``dz = (V^T g) * h * (1 - h)`` (the sigmoid's derivative at
        ``z = W x_n + B``), ``dW = dz x_n^T``, ``dB = dz``; a batch of inputs sums over it.

        Args:
            xn, h: the scaled input (..., m+6) and hidden features (..., h) of
                :meth:`forward_features`; grad_y: ``dL/dy`` (..., 6+k), ``k`` = :attr:`num_forces`.
        """
        return eq18_gradients(self.V, self.out_scale, xn, h, grad_y)

    def _check_input(self, x: torch.Tensor) -> None:
        if x.shape[-1] != self.num_cables + 6:
            raise ValueError(
                f"x must have shape (..., {self.num_cables + 6}) = (lengths, homogenized wrench),"
                f" got {tuple(x.shape)}"
            )

    def extra_repr(self) -> str:
        forces = "" if self.num_forces == self.num_cables else f", forces={self.num_forces}"
        return f"m={self.num_cables}{forces}, hidden={self.hidden}, normalize={self.normalize}"


def eq18_hidden(w: torch.Tensor, b: torch.Tensor, in_scale: torch.Tensor, x: torch.Tensor):
    """The hidden layer of eq. 18 as a function of ``W`` (h, m+6), ``B`` (h,) and ``in_scale``
    (m+6,): ``(x_n, h)`` with ``x_n = x * in_scale`` (..., m+6) and ``h = sigma(W x_n + B)``
    (..., h), for an input ``x`` (..., m+6) ``(l_hat_a [m], w_e [N])``."""
    xn = x * in_scale
    return xn, torch.sigmoid(matmul(xn, w.t()) + b)


def eq18_features(weights, scales, x: torch.Tensor):
    """:meth:`UFKNN.forward_features` as a function of the weights ``(W, B, V)`` and the scales
    ``(in_scale, out_scale, out_offset)`` (what a compiled kernel takes as inputs): ``(y, x_n,
    h)`` with ``y = out_offset + out_scale * (V sigma(W x_n + B))`` (..., 6+m) [m, rad, N],
    ``x_n = x * in_scale``, ``h`` the hidden layer (:func:`eq18_hidden`), eq. 18; the one
    place eq. 18 is written (:meth:`UFKNN.forward` and :meth:`~UFKNN.hidden_features` call
    it). Autograd goes through it."""
    w, b, v = weights
    in_scale, out_scale, out_offset = scales
    xn, h = eq18_hidden(w, b, in_scale, x)
    return out_offset + out_scale * matmul(h, v.t()), xn, h


def eq18_gradients(v: torch.Tensor, out_scale: torch.Tensor, xn, h, grad_y):
    """:meth:`UFKNN.parameter_gradients` as a function of ``V`` and ``out_scale``:
    ``(dW, dB, dV)`` of ``<grad_y, y>`` (eq. 18's backward pass in closed form)."""
    g = grad_y * out_scale
    if g.ndim == 1:
        # the operations of autograd's backward through forward() (1-D input)
        dz = torch.ops.aten.sigmoid_backward(matmul(g[None], v)[0], h)
        return torch.outer(dz, xn), dz, torch.outer(g, h)
    g2, h2 = g.reshape(-1, g.shape[-1]), h.reshape(-1, h.shape[-1])
    dz = torch.ops.aten.sigmoid_backward(g2 @ v, h2)
    return dz.t() @ xn.reshape(-1, xn.shape[-1]), dz.sum(0), g2.t() @ h2
