"""UFKNN path tracker (paper §6, Algorithm 1) implementing the team's tracker protocol."""

from __future__ import annotations

import logging
import math

import torch

from ..loops.trainer import Trainer
from ..model import CableRobot
from ..solvers.result import PathResult
from .module import OptimizerFactory, UFKNNModule
from .network import UFKNN

__all__ = ["UFKNNTracker"]

log = logging.getLogger(__name__)


class UFKNNTracker:
    """Forward kinematics along a path with the unsupervised network of the paper (UFKNN).

    Builds a fresh, seeded :class:`~cdpr_fk.UFKNN` for every :meth:`track` call, fits it to the
    first waypoint (warm-up) and adapts its weights online, waypoint by waypoint, minimising the
    model's homogenized objective ``robot.loss`` (eq. 10) until ``L_hat <= threshold``.

    Args:
        robot: the :class:`~cdpr_fk.CableRobot`.
        optimizer: ``params -> torch.optim.Optimizer`` factory (Hydra ``_partial_``); default
            SGD with ``lr = 1e-4`` (the paper's alpha).
        hidden: hidden units ``h`` (Table 1: 160).
        threshold: ``L_hat`` threshold (Table 1: 0.0015).
        max_steps: step cap per waypoint; warmup_max_steps: step cap at waypoint 0.
        mu: penalty weight of eq. 10 (Table 1: 50).
        seed: weight-initialisation seed.
        normalize: fixed input scaling / output de-scaling around eq. 18 (see
            :class:`~cdpr_fk.UFKNN`); ``False`` is the literal network.
        progress: tqdm bar over waypoints (``None``: only on a TTY).
        name: solver name in results and logs.

    Attributes:
        module: the :class:`~cdpr_fk.ufknn.module.UFKNNModule` of the last :meth:`track`.
    """

    def __init__(
        self,
        robot: CableRobot,
        optimizer: OptimizerFactory | None = None,
        hidden: int = 160,
        threshold: float = 0.0015,
        max_steps: int = 5000,
        warmup_max_steps: int = 20000,
        mu: float = 50.0,
        seed: int = 0,
        normalize: bool = True,
        progress: bool | None = None,
        name: str = "ufknn",
    ) -> None:
        if not isinstance(robot, CableRobot):
            raise ValueError(f"robot must be a CableRobot, got {robot!r}")
        if not (math.isfinite(mu) and mu > 0):
            raise ValueError(f"mu must be a finite number > 0, got {mu!r}")
        for name_, value in (("hidden", hidden), ("seed", seed)):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{name_} must be an integer, got {value!r}")
        if hidden < 1:
            raise ValueError(f"hidden must be >= 1 (sigmoid units), got {hidden!r}")
        self.robot = robot
        self.optimizer = optimizer
        self.hidden = int(hidden)
        self.mu = float(mu)
        self.seed = int(seed)
        self.normalize = bool(normalize)
        self.name = name
        self.trainer = Trainer(
            threshold=threshold,
            max_steps=max_steps,
            warmup_max_steps=warmup_max_steps,
            progress=progress,
            solver=name,
        )
        self.module: UFKNNModule | None = None

    def _vector(self, value, name: str, size: int) -> torch.Tensor:
        t = self.robot.as_tensor(value, name)
        if t.shape != (size,):
            raise ValueError(f"{name} must have shape ({size},), got {tuple(t.shape)}")
        if not torch.isfinite(t).all():
            raise ValueError(f"{name} must be finite, got {t.tolist()}")
        return t

    def _guess(self, lengths: torch.Tensor):
        """A starting pose when none is given: the LM's documented cold start
        (:func:`cdpr_fk.solvers.lm.cold_start_pose`), tensions balancing gravity there."""
        from ..data.paths import least_squares_tensions
        from ..solvers.lm import cold_start_pose

        pose = cold_start_pose(self.robot, lengths)
        return pose, least_squares_tensions(self.robot, pose)

    def track(
        self, lengths, wrenches=None, init_pose=None, init_tensions=None, callbacks=()
    ) -> PathResult:
        """Track a path: warm-up on waypoint 0, then online adaptation (Algorithm 1).

        Args:
            lengths: ``(N, m)`` unstrained lengths ``l_hat_a`` [m].
            wrenches: ``(N, 6)`` physical external wrenches [N, N·m], base frame, about P, or
                ``None`` (gravity alone; the network input then holds gravity at the first pose).
            init_pose: ``(6,)`` first pose [m, rad] (the paper feeds the ground truth); ``None``
                takes the LM's cold start, a level pose below the frame centre (see :meth:`_guess`).
            init_tensions: ``(m,)`` [N]; ``None`` takes the least-squares tensions at the first
                pose.
            callbacks: :class:`~cdpr_fk.loops.callbacks.Callback` objects.

        Returns:
            :class:`~cdpr_fk.PathResult` with ``solver = name``; ``result`` has ``N`` rows
            (``iterations`` = optimizer steps, ``status`` ``THRESHOLD`` or ``MAX_ITERATIONS``
            / ``NOT_FINITE``) and the physical flags filled.
        """
        robot = self.robot
        m = robot.num_cables
        lhat = robot.as_tensor(lengths, "lengths")
        if lhat.ndim != 2 or lhat.shape[-1] != m or lhat.shape[0] < 1:
            raise ValueError(f"lengths must have shape (N, {m}), got {tuple(lhat.shape)}")
        if not torch.isfinite(lhat).all() or (lhat <= 0).any():
            raise ValueError("lengths must be finite and > 0 [m]")
        n_way = lhat.shape[0]
        w_all = None
        if wrenches is not None:
            w_all = robot.as_tensor(wrenches, "wrenches")
            if w_all.shape != (n_way, 6):
                raise ValueError(f"wrenches must have shape ({n_way}, 6), got {tuple(w_all.shape)}")
            if not torch.isfinite(w_all).all():
                raise ValueError("wrenches must be finite")
        if init_pose is None:
            pose0, t_guess = self._guess(lhat[0])
        else:
            pose0, t_guess = self._vector(init_pose, "init_pose", 6), None
        if init_tensions is not None:
            t0 = self._vector(init_tensions, "init_tensions", m)
        elif t_guess is not None:
            t0 = t_guess
        else:
            from ..data.paths import least_squares_tensions

            t0 = least_squares_tensions(robot, pose0, None if w_all is None else w_all[0])

        net = UFKNN(robot, self.hidden, normalize=self.normalize, mu=self.mu, seed=self.seed)
        net.set_reference(pose0, t0)
        w_in = robot.gravity_wrench(pose0).expand(n_way, 6) if w_all is None else w_all
        inputs = net.inputs(lhat, w_in)
        self.module = UFKNNModule(robot, net, self.optimizer, mu=self.mu)
        return self.trainer.fit(
            self.module,
            inputs,
            lhat,
            w_all,
            pose0,
            t0,
            callbacks=callbacks,
            postprocess=lambda res: _flag(robot, res, lhat, w_all),
        )


def _flag(robot, result, lengths, wrenches):
    """Fill the physical flags (slack, over-tension, stability) on the returned result."""
    from ..analysis.validity import flag_result

    return flag_result(robot, result, lengths, wrenches)
