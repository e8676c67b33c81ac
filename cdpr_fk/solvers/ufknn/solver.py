"""UFKNN as a waypoint solver (paper §5–§6, Algorithm 1): warm-up, then online adaptation.

Per path (driven by the path loop, :class:`cdpr_fk.loops.PathTracker`)::

    start_path: a fresh, seeded network; input / output scaling centred on the first guess
    waypoint 0 (warm-up): warmup="algorithm1": from the random initial weights, minimise
                          L_hat(NN(x_0)) until L_hat <= threshold or the warm-up cap
                          -> on_step(j, L, index=-1)*           (the paper's Algorithm 1)
                          warmup="closed_form" (ours): first a closed-form fit of NN(x_0) to the
                          first pose / tensions -> on_step(0, L, index=-1), then the same loop
    waypoint k >= 1:      continue from the current weights, minimise L_hat(NN(x_k))
                          -> on_step(j, L)*
    commit / rollback:    keep the weights of a converged waypoint; after a failed one go back
                          to the last kept weights (optimizer state reset; before any waypoint
                          converged the weights are kept as they are)

A waypoint that reaches the step cap above the threshold is ``Status.MAX_ITERATIONS``, one whose
loss is not finite ``Status.NOT_FINITE``; a converged one ``Status.THRESHOLD``.
"""

from __future__ import annotations

import math

import torch

from ...core.results import FKResult, Status
from ...model import (
    CableRobot,
    FKObjective,
    as_objective,
    cold_start_pose,
    least_squares_tensions,
    sensor_blocks,
)
from ..kernels import GN_TRIES, get_kernel_policy, gn_kernel_for, ref_states, sgd_kernel_for
from ..threads import solver_threads
from .module import OptimizerFactory, UFKNNModule, closed_form_applies
from .network import UFKNN
from .optim import GaussNewton

__all__ = ["WARMUPS", "UFKNNSolver"]

WARMUPS = ("closed_form", "algorithm1")


class UFKNNSolver:
    """Forward kinematics along a path with the unsupervised network of the paper (UFKNN).

    For each path a fresh, seeded :class:`~cdpr_fk.UFKNN` is fitted to the first waypoint
    (warm-up) and adapted online, waypoint by waypoint, minimising the objective ``L_hat``
    (eq. 10, :class:`~cdpr_fk.model.FKObjective`) until ``L_hat <= threshold``.

    Args:
        objective: the :class:`~cdpr_fk.model.FKObjective` to minimise (its robot and ``mu``,
            which also sets the network's tension scale), or a :class:`~cdpr_fk.CableRobot` for
            its default objective (``mu`` = 50, Table 1): ``UFKNNSolver(robot)``.
        optimizer: ``params -> torch.optim.Optimizer`` factory (Hydra ``_partial_``); default
            SGD with ``lr = 1e-4`` (the paper's alpha).
        hidden: hidden units ``h`` (Table 1: 160).
        threshold: ``L_hat`` threshold (Table 1: 0.0015).
        max_steps: step cap per waypoint ``k >= 1``; warmup_max_steps: step cap at waypoint 0.
        seed: weight-initialisation seed.
        normalize: fixed input scaling / output de-scaling around eq. 18 (see
            :class:`~cdpr_fk.UFKNN`); ``False`` is the literal network.
        warmup: ``"closed_form"`` (ours: the output layer fitted in closed form to the first
            pose and tensions, then Algorithm 1's loop) or ``"algorithm1"`` (the paper: the loop
            alone, from the random initial weights).
        name: solver name in results and logs.
        compile: ``"auto"`` (default): with plain SGD (the paper's optimizer) or
            :class:`GaussNewton` on the CPU and no sensor readings, the steps run in a compiled
            kernel (:func:`cdpr_fk.solvers.kernels.sgd_kernel_for`,
            :func:`~cdpr_fk.solvers.kernels.gn_kernel_for`: the same steps, four SGD or one
            Gauss–Newton step per call; one per robot structure and network width — weights,
            rates, ``mu`` and the robot's numbers are its inputs — kept on disk; a missing one
            means eager steps now and its build in the background, by
            :func:`~cdpr_fk.solvers.set_kernel_policy`); ``False``: always eagerly.

    Attributes:
        module: the :class:`~cdpr_fk.solvers.ufknn.module.UFKNNModule` of the current path.
    """

    def __init__(
        self,
        objective: FKObjective | CableRobot,
        optimizer: OptimizerFactory | None = None,
        *,
        hidden: int = 160,
        threshold: float = 0.0015,
        max_steps: int = 5000,
        warmup_max_steps: int = 20000,
        seed: int = 0,
        normalize: bool = True,
        warmup: str = "closed_form",
        name: str = "ufknn",
        compile: bool | str = "auto",
    ) -> None:
        self.objective = as_objective(objective)
        robot = self.objective.robot
        for name_, value in (("hidden", hidden), ("seed", seed)):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{name_} must be an integer, got {value!r}")
        if hidden < 1:
            raise ValueError(f"hidden must be >= 1 (sigmoid units), got {hidden!r}")
        if not (math.isfinite(threshold) and threshold >= 0):
            raise ValueError(f"threshold must be finite and >= 0, got {threshold!r}")
        if warmup not in WARMUPS:
            raise ValueError(f"warmup must be one of {WARMUPS}, got {warmup!r}")
        for name_, v in (("max_steps", max_steps), ("warmup_max_steps", warmup_max_steps)):
            if int(v) != v or v < 0:
                raise ValueError(f"{name_} must be an integer >= 0, got {v!r}")
        self.robot = robot
        self.mu = self.objective.mu
        self.optimizer = optimizer
        self.hidden = int(hidden)
        self.threshold = float(threshold)
        self.max_steps = int(max_steps)
        self.warmup_max_steps = int(warmup_max_steps)
        self.seed = int(seed)
        self.normalize = bool(normalize)
        self.warmup = warmup
        self.name = name
        if compile not in (True, False, "auto"):
            raise ValueError(f"compile must be 'auto' or False, got {compile!r}")
        if compile is True:
            raise ValueError("compile=True (torch.compile) is the LM's; UFKNN has 'auto' or False")
        self.compile = compile
        self.module: UFKNNModule | None = None
        self._kernels: dict = {}

    def __repr__(self) -> str:
        return (
            f"UFKNNSolver(hidden={self.hidden}, threshold={self.threshold:g}, "
            f"mu={self.mu:g}, seed={self.seed}, normalize={self.normalize}, warmup={self.warmup!r})"
        )

    # ------------------------------------------------------------------ waypoint solver
    def start_path(self, lengths, wrenches, init_pose, init_tensions, sensors=None) -> None:
        """A fresh network for a path (see :class:`cdpr_fk.core.WaypointSolver`).

        ``init_pose`` ``None`` takes the LM's cold start (:func:`cdpr_fk.model.cold_start_pose`);
        ``init_tensions`` ``None`` the least-squares tensions at the first pose (for sagging
        cables the first guess of the forces ``(H, V)`` is these tensions along the chords,
        :meth:`~cdpr_fk.model.FKObjective.start`, as the LM's). Without
        ``wrenches`` the network input holds gravity at the first pose. ``sensors``: the other
        sensors' readings by name, each ``(N, k)``: their blocks join the objective (the
        network's input stays the lengths and the wrench; with more residuals than unknowns the
        threshold bounds the whole misfit, sensors included).
        """
        self._new_path(lengths, wrenches, init_pose, init_tensions, sensors)
        self._find_kernel()  # loaded (or its build started) now, before any waypoint is timed

    def _new_path(self, lengths, wrenches, init_pose, init_tensions, sensors) -> None:
        """:meth:`start_path` without looking for the kernel: the network, its optimizer and
        the path's inputs."""
        robot = self.robot
        w0 = None if wrenches is None else wrenches[0]
        pose0 = cold_start_pose(robot, lengths[0]) if init_pose is None else init_pose
        t0 = least_squares_tensions(robot, pose0, w0) if init_tensions is None else init_tensions
        pose0 = robot.as_tensor(pose0, "init_pose")
        t0 = self.objective.start(pose0, robot.as_tensor(t0, "init_tensions"))[6:]  # sag: (H, V)
        net = UFKNN(robot, self.hidden, normalize=self.normalize, mu=self.mu, seed=self.seed)
        net.set_reference(pose0, t0)
        n_way = lengths.shape[0]
        w_in = robot.gravity_wrench(pose0).expand(n_way, 6) if wrenches is None else wrenches
        readings = dict(sensors or {})
        objective = self.objective
        if readings:
            objective = objective.with_blocks(sensor_blocks(tuple(readings)))
            readings = {
                b.name: b.measurement(robot, readings[b.name]) for b in objective.extra_blocks
            }
            for name, value in readings.items():  # (N, k): k checked by the block itself
                if value.ndim != 2 or value.shape[0] != lengths.shape[0]:
                    raise ValueError(
                        f"{name} readings must have one row per waypoint ({lengths.shape[0]}),"
                        f" got shape {tuple(value.shape)}"
                    )
        self.module = UFKNNModule(objective, net, self.optimizer)
        self._optimizer = self.module.configure_optimizers()
        self._path = (net.inputs(lengths, w_in), lengths, wrenches, pose0, t0, readings)
        self._params = list(net.parameters())
        self._good: list[torch.Tensor] | None = None

    def _find_kernel(self, build: bool | None = None):
        """Look for the kernel the path's waypoints will use (or, ``build``, build it here);
        ``(applies, kernel or None)``."""
        inputs, lengths, wrenches = self._path[:3]
        wrench = None if wrenches is None else wrenches[0]
        readings = {k: v[0] for k, v in self._path[5].items()}
        batch = self.module.make_batch(inputs[0], lengths[0], wrench, readings)
        if self._kernel_rates(batch) is not None:
            return True, self._kernel("sgd", wrench is not None, look=True, build=build)
        tries = self._gn_tries(batch)
        if tries is not None:
            return True, self._kernel("gn", wrench is not None, tries, look=True, build=build)
        return False, None

    def solve_waypoint(self, index: int, on_step) -> FKResult:
        """Algorithm 1 at waypoint ``index`` (the warm-up at ``index = 0``), a ``B = 1`` problem:
        on the CPU with the one intra-op thread of :func:`~cdpr_fk.solvers.threads.solver_threads`
        (the caller's ``torch.get_num_threads()`` restored afterwards)."""
        if self.module is None:
            raise RuntimeError("solve_waypoint() needs start_path() first")
        with solver_threads(1, self.robot.device):
            inputs, lengths, wrenches, pose0, t0, readings = self._path
            module = self.module
            batch = module.make_batch(
                inputs[index],
                lengths[index],
                None if wrenches is None else wrenches[index],
                {k: v[index] for k, v in readings.items()},
            )
            if index == 0:
                if self.warmup == "closed_form":
                    module.fit_output(inputs[0], pose0, t0)
                    on_step(0, module.training_step(batch).item(), index=-1)
                value, steps = self._minimise(batch, self.warmup_max_steps, -1, on_step)
            else:
                value, steps = self._minimise(batch, self.max_steps, index, on_step)
            return self._result(module.last_output, value, steps, lengths[index])

    def _result(self, y, value: float, steps: int, lengths) -> FKResult:
        """The :class:`~cdpr_fk.core.FKResult` of one waypoint from the network's output ``y``
        (6 + num_forces,): pose and tensions, and for sagging cables the forces ``(H, V)`` and
        the tensions at the exits (at the waypoint's ``lengths`` (m,) [m]), as the LM gives."""
        status = self._status(value)
        dev = y.device
        res = FKResult(
            **self.objective.answer(y),
            loss=torch.tensor(value, dtype=y.dtype, device=dev),
            iterations=torch.tensor(steps, dtype=torch.int64, device=dev),
            converged=torch.tensor(status is Status.THRESHOLD, device=dev),
            status=torch.tensor(int(status), dtype=torch.int64, device=dev),
        )
        if self.objective.sagging:
            res.exit_tensions = self.objective.exit_tensions(res, lengths)
        return res

    def commit(self) -> None:
        """Keep the current weights as the last good state."""
        self._good = [p.detach().clone() for p in self._params]

    def rollback(self) -> None:
        """Back to the last good weights (if any) with a fresh optimizer state."""
        if self._good is not None:
            with torch.no_grad():
                for p, g in zip(self._params, self._good, strict=True):
                    p.copy_(g)
        self._optimizer.state.clear()

    # ------------------------------------------------------------------ Algorithm 1
    def _minimise(self, batch, cap: int, index: int, on_step) -> tuple[float, int]:
        """Evaluate, stop at the threshold, else update: ``(L_hat, steps)``. Plain SGD takes
        :meth:`_minimise_sgd`, Gauss–Newton with its kernel :meth:`_minimise_gn_kernel`; any
        other optimizer (or the network with hooks) :meth:`UFKNNModule.optimizer_step`."""
        module, optimizer = self.module, self._optimizer
        lrs = module.sgd_rates(optimizer)
        if lrs is not None:  # plain SGD: its one driver, through the kernel or eagerly
            applies = self._kernel_applies(batch)
            kernel = self._kernel("sgd", batch.wrench is not None) if applies else None
            return self._minimise_sgd(kernel, lrs, batch, cap, index, on_step)
        tries = self._gn_tries(batch)
        if tries is not None:
            kernel = self._kernel("gn", batch.wrench is not None, tries)
            if kernel is not None:
                return self._minimise_gn_kernel(kernel, batch, cap, index, on_step)
        loss = module.training_step(batch)
        value = loss.item()
        steps = 0
        while self._going_on(value, steps, cap):
            loss = module.optimizer_step(optimizer, batch, loss)
            steps += 1
            value = loss.item()
            on_step(steps, value, index=index)
        return value, steps

    def build_kernel(self, lengths, wrenches=None) -> tuple[bool, object]:
        """Build (or load) the SGD or Gauss–Newton kernel that tracking ``lengths`` (N, m) / ``wrenches`` will use
        (see ``compile``), ahead of the run. Returns ``(applies, kernel)``: ``applies`` is false
        for an optimizer without a kernel (only plain SGD and :class:`GaussNewton` have one),
        ``compile=False`` or the policy ``"off"``; ``kernel`` is ``None`` when none applies or it
        could not be built."""
        self._new_path(lengths[:1], None if wrenches is None else wrenches[:1], None, None, None)
        return self._find_kernel(build=True)

    def _kernel_applies(self, batch) -> bool:
        """Whether a kernel may run this waypoint: ``compile="auto"``, the policy not ``"off"``,
        one CPU input without sensor readings."""
        if self.compile != "auto" or batch.sensors or batch.x.ndim != 1:
            return False
        return batch.x.device.type == "cpu" and get_kernel_policy() != "off"

    def _kernel_rates(self, batch) -> list[float] | None:
        """The learning rates of ``W, B, V`` when the SGD kernel applies to this waypoint."""
        return self.module.sgd_rates(self._optimizer) if self._kernel_applies(batch) else None

    def _gn_tries(self, batch) -> int | None:
        """The trials per step of the Gauss–Newton kernel when it applies to this waypoint."""
        opt = self._optimizer
        if not self._kernel_applies(batch) or type(opt) is not GaussNewton:
            return None
        if opt.param_groups[0]["params"][0] is not self.module.net.V:
            return None
        if not closed_form_applies(self.module.net):  # hooks would be skipped by the kernel
            return None
        return min(GN_TRIES, opt.param_groups[0]["max_tries"])

    def _kernel(self, kind: str, wrench: bool, tries: int = 0, look=False, build=None):
        """The ``"sgd"`` or ``"gn"`` kernel (:class:`~cdpr_fk.solvers.kernels.KernelRef`: its
        plan made once per solver and variant); ``look`` on disk (at the path's start), else
        only one found before."""
        key = (kind, wrench, self.module.net.hidden, tries)
        if key not in self._kernels:
            module = self.module
            self._kernels[key] = (
                sgd_kernel_for(module, wrench)
                if kind == "sgd"
                else gn_kernel_for(module, wrench, tries)
            )
        ref = self._kernels[key]
        return None if ref is None else ref.get(look, build)

    def kernel_states(self) -> dict[str, str]:
        """What became of the kernels this solver looked for, by kernel (``"used"``, or why it
        stepped eagerly: :meth:`~cdpr_fk.solvers.kernels.KernelRef.state`)."""
        return ref_states(self._kernels.values())

    def _going_on(self, value: float, steps: int, cap: int) -> bool:
        """Algorithm 1's loop test: above the threshold, under the cap, finite."""
        return value > self.threshold and steps < cap and math.isfinite(value)

    @staticmethod
    def _replay(on_step, steps: int, history, n: int, index: int) -> int:
        """The per-step callbacks of ``n`` steps a kernel took after ``steps``; the new count."""
        values = history[:n].tolist() if torch.is_tensor(history) else history[:n]
        for k, value in enumerate(values):
            on_step(steps + k + 1, value, index=index)
        return steps + n

    def _minimise_gn_kernel(self, kernel, batch, cap, index, on_step) -> tuple[float, int]:
        """:meth:`_minimise` with :class:`GaussNewton` by kernel calls of ``kernel.steps`` steps;
        a step the kernel hands back is taken by :meth:`GaussNewton.step` itself."""
        module, opt = self.module, self._optimizer
        net = module.net
        group = opt.param_groups[0]
        state = opt.state[net.V]
        like = {"dtype": net.W.dtype, "device": net.W.device}
        fixed = (*net.scales(), batch.x, batch.lengths)
        thr = torch.tensor([self.threshold], **like)
        extra = () if batch.wrench is None else (batch.wrench,)
        steps = 0
        while True:
            lam = state.get("damping", torch.tensor(group["damping"], **like)).reshape(1)
            nu = state.get("nu", torch.tensor(2.0, **like)).reshape(1)
            left = torch.tensor([cap - steps], dtype=torch.int64)
            weights = (net.W.detach(), net.B.detach(), net.V.detach())
            out = kernel(*weights, *fixed, lam, nu, thr, left, *extra)
            v, y, loss, lam, nu, taken, stuck, history = out
            n = int(taken)
            steps = self._replay(on_step, steps, history, n, index)
            with torch.no_grad():
                net.V.copy_(v)
            state["damping"], state["nu"] = lam.reshape(()), nu.reshape(())
            value = float(loss)
            module.last_output = y
            if bool(stuck):  # the step the kernel handed back, with every trial of the optimizer
                value = float(module.optimizer_step(opt, batch, loss.reshape(())))
                steps += 1
                on_step(steps, value, index=index)
            elif n < kernel.steps:
                break
            if not self._going_on(value, steps, cap):
                break
        return value, steps

    def _minimise_sgd(self, kernel, lrs, batch, cap, index, on_step) -> tuple[float, int]:
        """:meth:`_minimise` with plain SGD: blocks of :meth:`UFKNNModule.sgd_block`, the one SGD
        step, through the compiled ``kernel`` (``kernel.steps`` steps a call) or, ``kernel``
        ``None``, eagerly one step at a time (with the sensor readings, and the evaluation at the
        current weights carried from one call to the next); the per-step callbacks replayed
        after each block."""
        module = self.module
        net = module.net
        params = (net.W, net.B, net.V)
        like = {"dtype": net.W.dtype, "device": net.W.device}
        scales, rates = net.scales(), torch.tensor(lrs, **like)
        data, sensors = (batch.x, batch.lengths), batch.sensors
        fixed = (*scales, *data, rates)
        thr = torch.tensor([self.threshold], **like)
        extra = () if batch.wrench is None else (batch.wrench,)
        steps, left = 0, torch.zeros(1, dtype=torch.int64)
        weights = [p.detach() for p in params]
        if kernel is None:  # the evaluation at the current weights, carried from call to call
            with torch.no_grad():
                carry = module.sgd_state(weights, scales, *data, batch.wrench, sensors)
            y, value = carry[0], float(carry[5].item())
        # a kernel call tests each step itself; an eager step is taken once the test holds here
        going = kernel is not None or self._going_on(value, steps, cap)
        while going:
            left.fill_(cap - steps)
            if kernel is not None:
                # the outputs are the kernel's own buffers until its next call: copied into the
                # weights, read, or (the output) copied
                w, b, v, y, loss, taken, history = kernel.raw(*weights, *fixed, thr, left, *extra)
                y, size = y.clone(), kernel.steps
            else:
                with torch.no_grad():
                    *out, carry = module.sgd_block(
                        weights, scales, *data, rates, thr, left, batch.wrench, 1, sensors, carry
                    )
                w, b, v, y, loss, taken, history = out
                size = 1
            n, value = int(taken.item()), float(loss.item())
            with torch.no_grad():
                for p, new in zip(weights, (w, b, v), strict=True):
                    p.copy_(new)
            values = history[:n].tolist()  # all read before any callback
            steps = self._replay(on_step, steps, values, n, index)
            going = n == size and self._going_on(value, steps, cap)
        for p in params:  # no .grad computed here: none left from an earlier generic step
            p.grad = None
        module.last_output = y
        return value, steps

    def _status(self, value: float) -> Status:
        if not math.isfinite(value):
            return Status.NOT_FINITE
        return Status.THRESHOLD if value <= self.threshold else Status.MAX_ITERATIONS
