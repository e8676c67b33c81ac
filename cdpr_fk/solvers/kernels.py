"""Ahead-of-time compiled kernels: the fast path of one-problem solves (the LM, UFKNN's steps).

An eager LM iteration is a hundred-odd small torch operations, each costing microseconds of
dispatch for a few flops: at ``B = 1`` (tracking a path waypoint by waypoint) the eager solver is
slower than scipy. A *kernel* is the same algorithm — :meth:`LevenbergMarquardt._block` (its
:meth:`~LevenbergMarquardt._begin` and :data:`STEPS` calls of its
:meth:`~LevenbergMarquardt._iterate`), the same model evaluation
(:func:`cdpr_fk.model.evaluation.evaluate`, or for sagging cables
:func:`cdpr_fk.model.sag_evaluation.evaluate_sag` with its ``2m`` force unknowns) — traced once
by :func:`torch.export.export` and compiled by AOTInductor into a shared library whose C++ loops
fuse the operations
(:mod:`cdpr_fk.model.linalg` writes the small matrix products, the Cholesky solve and the
product by the model's constant table element-wise there). Results equal the eager loop's to
roundoff (tested). Batches (``B > 1``) run the eager loop. The stiffness matrix of one answer,
for its stability flag, has a kernel too (:func:`stiffness_kernel_for`; not for sagging cables,
whose stiffness and sensor blocks run eagerly, nor UFKNN, which has no sag model).

**One kernel per structure.** A kernel is specialised only on what changes its code
(:func:`cdpr_fk.model.structure.robot_spec`: the number of cables, each cable's routing, the
cable law — rigid, elastic or sagging: a sagging robot never runs a straight robot's kernel nor
the other way round —, dtype; the damping strategy's class; whether an external wrench is
given; for the LM the sensor blocks of a multi-sensor FK; for UFKNN the network width and, for
Gauss–Newton, the trials per step). The robot's numbers (points, pulleys, mass, centre of mass,
cable constants, its evaluation table, a sagging cable's density and ``g``, the sensors'
deviations), ``mu``, the stopping rule's tolerances and cap, the damping's factors, and UFKNN's weights, scales, learning rates
and threshold are its *inputs*: a sweep over ``mu``, a robot's geometry, a tolerance or a
learning rate, and a freshly calibrated robot, reuse the one kernel file. Files live under
:func:`cache_dir` (``$CDPR_FK_KERNEL_CACHE``, else ``$XDG_CACHE_HOME/cdpr_fk/kernels``, else
``~/.cache/cdpr_fk/kernels``), named by a hash of that structure and of the code they are
traced from (this package's model, core and solver sources, torch's version, the CPU).

**Nobody waits for a compiler.** Policy (process-wide, :func:`set_kernel_policy`; the default
from ``$CDPR_FK_KERNELS``):

``"auto"`` (default)
    use the kernel on disk; when there is none, solve eagerly *now* and start its build in a
    separate low-priority background process (``nice 19``; one build at a time per cache;
    logged, with its log file), which writes it to the cache; a later solve (a later run, the
    next ``solve``, the next path) uses it once it is there.
``"cached"``
    use the kernel on disk; when there is none, solve eagerly (logged once), build nothing.
``"build"``
    build a missing kernel in this process before solving (what ``scripts/build_kernels.py``
    and ``make kernels`` do, ahead of a run).
``"off"``
    always solve eagerly.

A path loop looks for its kernel when the path starts (before any waypoint is timed), never in
the middle of a path: no waypoint time, warm-up time or sweep metric includes a kernel build or
load. A build that fails leaves a ``.failed`` file with the error beside the kernel's name, so
later processes solve eagerly without trying again until the code changes (delete it to
retry). A solver with a part a kernel does not know (a user's own damping, stopping rule or
cable law) solves eagerly.

**A damaged file is never loaded.** A kernel file holds a shared library that is loaded into
the process: a damaged one can crash it (a segmentation fault, which no ``try`` catches). So a
build records the file's SHA-256 beside it (``<name>.sha256``, ``sha256sum``'s format, written
before the file appears), and a file is loaded only if its SHA-256 is the one recorded; one
that is not (``.damaged``), one without a recorded SHA-256 (``.unverified``: copied by hand,
or its record deleted), one that is not a file or does not load (``.broken``) is moved aside
with a warning naming it and why, the solve runs eagerly, and the kernel is built again as a
missing one (policy ``"auto"``: in the background). A build loads its file once before it
records it. Files of older versions of this package are never read (their names differ).
"""

from __future__ import annotations

import contextlib
import copy
import fcntl
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from ..model.objective import FKObjective
from ..model.sensors import SENSOR_BLOCKS
from ..model.stiffness import stiffness_matrix
from ..model.structure import (
    objective_from_numbers,
    objective_numbers,
    robot_numbers,
    robot_spec,
)
from .damping import FactorDamping, NielsenDamping
from .stopping import StoppingRule

__all__ = [
    "GN_STEPS",
    "GN_TRIES",
    "SGD_STEPS",
    "STEPS",
    "BoundKernel",
    "Kernel",
    "KernelPlan",
    "KernelRef",
    "build_kernel",
    "cache_dir",
    "get_kernel_policy",
    "gn_kernel_for",
    "kernel_for",
    "kernel_key",
    "ref_states",
    "set_kernel_policy",
    "sgd_kernel_for",
    "stiffness_kernel_for",
    "wait_for_builds",
    "with_fields",
]

log = logging.getLogger(__name__)

STEPS = 1
"""LM trial steps per kernel call (a warm-started waypoint needs 3–5; one step per call halves
the build of two, at 26 µs a call)."""
SGD_STEPS = 4
"""UFKNN SGD steps per kernel call (the paper's SGD takes tens to hundreds per waypoint)."""
GN_STEPS = 1
"""UFKNN Gauss–Newton steps per kernel call (it takes one to three per waypoint)."""
GN_TRIES = 2
"""Damped trials per Gauss–Newton step inside a kernel (a step needing more is handed back)."""

_POLICIES = ("auto", "build", "cached", "off")
# Inductor settings of a kernel (measured at B = 1 on craft4). Concatenations of up to 16 pieces
# become fused element-wise loops instead of one sliced buffer and tensor handle per piece; the
# static-shape buffers live on the stack instead of the heap (190 -> 80 us per call of 4 steps);
# scalar C++ loops (simdlen 1): the loops run over 3 to 10 entries, where vector code with its
# tails cost twice the time (one LM step per call: 64 -> 33 us for two steps).
_INDUCTOR = {
    "max_pointwise_cat_inputs": 16,
    "aot_inductor.allow_stack_allocation": True,
    "cpp.simdlen": 1,
}
_PACKAGE = Path(__file__).resolve().parents[1]
_SOURCES = ("model", "solvers", "core")  # the code a kernel is traced from
_RECHECK_S = 1.0  # a missing kernel is looked for on disk again after this long
_WRENCH = {True: ", wrench given", False: ""}  # in a kernel's description


def _check_policy(policy) -> str:
    if policy not in _POLICIES:
        raise ValueError(f"kernel policy must be one of {list(_POLICIES)}, got {policy!r}")
    return policy


def _env_policy() -> str:
    """The policy ``$CDPR_FK_KERNELS`` names (unset or empty: ``"auto"``; case and surrounding
    blanks do not matter). Raises ``ValueError`` naming the variable, its value and the
    policies for any other value."""
    value = os.environ.get("CDPR_FK_KERNELS", "")
    policy = value.strip().lower() or "auto"
    if policy not in _POLICIES:
        raise ValueError(
            f"CDPR_FK_KERNELS must be one of {', '.join(_POLICIES)} (or unset: auto), got {value!r}"
        )
    return policy


# None: not chosen yet, $CDPR_FK_KERNELS is read at the first kernel lookup (a bad value then
# refuses that lookup by name, and never the import of the package)
_policy: str | None = None
_loaded: dict = {}  # (folder, name) -> Kernel, or the time a miss was last looked at
_children: list = []  # (process, marker, job) of the background builds this process started
_exit_codes: list[int] = []  # of those that ended
_spawned: set = set()  # (folder, name) whose background build this process started
_activity: dict[str, str] = {}  # kernel name -> why it is not loaded ("missing", "building ...")
_lock = threading.Lock()


def set_kernel_policy(policy: str | None = "auto") -> str | None:
    """Set when solvers use their compiled kernels (module docstring; ``None``: the one
    ``$CDPR_FK_KERNELS`` names, read at the next lookup); returns the previous one (``None``
    while ``$CDPR_FK_KERNELS`` was not read yet or holds no policy)."""
    global _policy
    previous = _policy
    if previous is None:
        with contextlib.suppress(ValueError):
            previous = _env_policy()
    _policy = None if policy is None else _check_policy(policy)
    return previous


def get_kernel_policy() -> str:
    """The current kernel policy: ``"auto"``, ``"build"``, ``"cached"`` or ``"off"`` (until
    :func:`set_kernel_policy` sets one, ``$CDPR_FK_KERNELS``'s).

    Raises:
        ValueError: ``$CDPR_FK_KERNELS`` holds no policy (it names the variable, its value and
            the policies).
    """
    global _policy
    if _policy is None:
        _policy = _env_policy()
    return _policy


def cache_dir() -> Path:
    """Where kernels are kept: ``$CDPR_FK_KERNEL_CACHE``, else ``$XDG_CACHE_HOME/cdpr_fk/kernels``,
    else ``~/.cache/cdpr_fk/kernels``."""
    if os.environ.get("CDPR_FK_KERNEL_CACHE"):
        return Path(os.environ["CDPR_FK_KERNEL_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "cdpr_fk" / "kernels"


def with_fields(obj, fields: dict):
    """A shallow copy of ``obj`` with ``fields`` set, bypassing its validation and immutability
    (frozen dataclasses, :class:`~cdpr_fk.CableRobot`): a solver part whose numbers are a
    kernel's input tensors while it is traced."""
    clone = copy.copy(obj)
    for key, value in fields.items():
        object.__setattr__(clone, key, value)
    return clone


# ---------------------------------------------------------------------------- loaded kernels
class Kernel:
    """A loaded kernel file: ``kernel(state, numbers)`` runs its block (:data:`STEPS` LM trial
    steps, :data:`SGD_STEPS` SGD steps ...) on the state tensors with the solver's numbers and
    returns the block's outputs. ``path`` is its file, ``steps`` the steps per call."""

    def __init__(self, path: Path, steps: int) -> None:
        self.path = Path(path)
        self.steps = int(steps)
        self._loader = torch._C._aoti.AOTIModelPackageLoader(str(self.path), "model", False, 1, -1)

    def __call__(self, state, numbers):
        # the outputs live in the kernel's own buffers, which its next call overwrites: copies
        return [x.clone() for x in self.raw(state, numbers)]

    def raw(self, state, numbers):
        """The outputs in the kernel's own buffers, valid until its next call (copy what is
        kept or fed back)."""
        inputs = [x.contiguous() for x in state]
        inputs.extend(numbers)  # contiguous already (KernelPlan)
        return self._loader.boxed_run(inputs)

    def __repr__(self) -> str:
        return f"Kernel({self.path.name}, steps={self.steps})"


class BoundKernel:
    """A :class:`Kernel` with one solver's numbers: ``bound(*state)``."""

    def __init__(self, kernel: Kernel, numbers) -> None:
        self.kernel, self.numbers = kernel, list(numbers)
        self.steps, self.path = kernel.steps, kernel.path

    def __call__(self, *state):
        return self.kernel(state, self.numbers)

    def raw(self, *state):
        """:meth:`Kernel.raw` with this solver's numbers."""
        return self.kernel.raw(state, self.numbers)

    def __repr__(self) -> str:
        return f"BoundKernel({self.kernel!r})"


# ---------------------------------------------------------------------------- plans and keys
@dataclass
class KernelPlan:
    """Everything about one solver's kernel: ``prefix`` and ``spec`` (its structure: the file
    name's hash), ``numbers`` (name -> tensor, the solver's number inputs, passed after the
    state), ``example`` (example state inputs of one problem), ``bind(numbers) -> method`` (the
    solver's block on a copy whose numbers are ``numbers``), ``pack`` (state inputs -> the
    block's arguments), ``steps`` per call, ``what`` (for logs) and ``job`` (a function giving
    the picklable recipe that rebuilds the solver in another process: called only when a
    background build starts)."""

    prefix: str
    spec: tuple
    numbers: dict
    example: list
    bind: Callable
    pack: Callable
    steps: int
    what: str
    job: Callable[[], dict] = dict
    outputs: int | None = None  # the block's first outputs a kernel returns (None: all)
    inductor: dict | None = None  # inductor settings over _INDUCTOR's (a batch kernel's)
    batch_axes: tuple | None = None  # per state input, its batch axis (None: none): dynamic

    @property
    def name(self) -> str:
        return f"{self.prefix}_{kernel_key(self.spec)}"


class _Block(torch.nn.Module):
    """What a kernel computes: ``plan.bind(numbers)(*plan.pack(*state), steps)``."""

    def __init__(self, plan: KernelPlan) -> None:
        super().__init__()
        self.plan, self.n_state = plan, len(plan.example)

    def forward(self, *inputs):
        plan = self.plan
        numbers = dict(zip(plan.numbers, inputs[self.n_state :], strict=True))
        out = plan.bind(numbers)(*plan.pack(*inputs[: self.n_state]), plan.steps)
        return out if plan.outputs is None else out[: plan.outputs]


def _code_digest() -> str:
    digest = hashlib.sha256(torch.__version__.encode())
    digest.update(platform.machine().encode())
    digest.update(torch.backends.cpu.get_cpu_capability().encode())
    with contextlib.suppress(OSError):
        model = [ln for ln in Path("/proc/cpuinfo").read_text().splitlines() if "model name" in ln]
        digest.update(model[0].encode() if model else b"")
    for sub in _SOURCES:
        for path in sorted((_PACKAGE / sub).rglob("*.py")):
            digest.update(path.relative_to(_PACKAGE).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


_CODE = _code_digest()


def kernel_key(spec: tuple) -> str:
    """The hash naming a kernel file: its structure ``spec`` (a tuple of strings, numbers and
    tuples) and the code it is traced from."""
    return hashlib.sha256((_CODE + repr(spec)).encode()).hexdigest()[:32]


def _part_spec(part, known: tuple) -> str:
    """The class name of a solver part (damping strategy, stopping rule) of one of the ``known``
    classes; ``TypeError`` otherwise (a user's class: its code is unknown to a kernel)."""
    if type(part) not in known:
        raise TypeError(f"no kernel for a {type(part).__qualname__}")
    return type(part).__qualname__


def _floats(prefix: str, values: dict, like: torch.Tensor) -> dict:
    return {
        f"{prefix}{k}": torch.tensor(float(v), dtype=like.dtype, device=like.device)
        for k, v in values.items()
    }


def _straight_spec(robot) -> tuple:
    """:func:`robot_spec` of a robot with straight cables; ``TypeError`` for sagging ones (the
    stiffness and UFKNN kernels have no sag model: its stiffness is computed eagerly)."""
    spec = robot_spec(robot)
    if spec[2] == "sagging":
        raise TypeError("no kernel for a SaggingCable here (only the LM kernel has sag)")
    return spec


def _robot_inputs(objective, wrench: bool) -> dict:
    """A kernel's robot and ``mu`` numbers (without a wrench: the gravity table)."""
    return {**robot_numbers(objective.robot, not wrench), **objective_numbers(objective)}


def _objective_from(objective, numbers: dict, wrench: bool):
    return objective_from_numbers(objective, numbers, not wrench)


def kernel_for(lm, wrench: bool, sensors: tuple = ()) -> KernelRef | None:
    """The kernel handle of ``lm`` (a :class:`LevenbergMarquardt`) for solves with
    (``wrench=True``) or without an external wrench, with the residual blocks of ``sensors``
    (names, :meth:`LevenbergMarquardt.objective_for`: a multi-sensor FK) or none; ``None`` if a
    part of ``lm`` has no kernel (logged). Inputs: state ``(y (1, 6+m) (sag: 6+2m, no sensors),
    lhat (1, m), lam (1,), nu (1,), it0 (1,) int64[, wrench (1, 6)], the readings (1, k) of each
    sensor block in the objective's order)``, then the numbers (the sensors' deviations too)."""
    objective, stopping = lm.objective_for(tuple(sensors))
    names = tuple(b.name for b in objective.extra_blocks)
    try:
        for block in objective.extra_blocks:  # a user's block: its code is unknown to a kernel
            if type(block) is not SENSOR_BLOCKS.get(block.name):
                raise TypeError(f"no kernel for the residual block {block.name!r}")
        if objective.sagging and names:
            raise TypeError(f"no kernel for a sagging robot with sensor blocks {list(names)}")
        spec = (
            "lm",
            robot_spec(lm.robot),
            _part_spec(lm.damping, (NielsenDamping, FactorDamping)),
            _part_spec(stopping, (StoppingRule,)),
            bool(wrench),
            STEPS,
            *((("sensors", names),) if names else ()),
        )
    except TypeError as exc:
        log.info("no compiled kernel for %s: %s; solving eagerly", lm.name, exc)
        return None
    robot, m, n_forces = lm.robot, lm.robot.num_cables, objective.num_forces
    kw = {"dtype": robot.dtype, "device": robot.device}
    like = torch.ones((), **kw)
    numbers = _robot_inputs(objective, wrench)
    numbers.update(_floats("damping.", lm.damping.kernel_numbers(), like))
    numbers.update(_floats("stopping.", stopping.kernel_numbers(), like))
    n_state = 6 if wrench else 5
    example = [
        torch.ones(1, 6 + n_forces, **kw),
        torch.ones(1, m, **kw),
        torch.ones(1, **kw),
        torch.ones(1, **kw),
        torch.zeros(1, dtype=torch.int64, device=robot.device),
        *((torch.zeros(1, 6, **kw),) if wrench else ()),
        *(torch.zeros(1, b.size(robot), **kw) for b in objective.extra_blocks),
    ]

    def bind(n):
        bound = _objective_from(objective, n, wrench)
        damping = with_fields(lm.damping, _prefixed(n, "damping."))
        rule = with_fields(stopping, _prefixed(n, "stopping."))
        block = lm.with_parts(bound, damping, rule)._block
        return lambda y, lhat, w, lam, nu, it0, meas, steps: block(
            y, lhat, w, lam, nu, it0, steps, meas
        )

    def pack(y, lhat, lam, nu, it0, *rest):
        w = rest[0] if wrench else None
        return y, lhat, w, lam, nu, it0, dict(zip(names, rest[n_state - 5 :], strict=True))

    with_sensors = f", sensors {', '.join(names)}" if names else ""
    return KernelRef(
        KernelPlan(
            "lm",
            spec,
            numbers,
            example,
            bind,
            pack,
            STEPS,
            f"LM kernel for {lm.name} (robot {robot.name}{_WRENCH[bool(wrench)]}{with_sensors})",
            lambda: {
                "kind": "lm",
                "robot": robot.replace(),
                "mu": lm.mu,
                "wrench": bool(wrench),
                "damping": lm.damping,
                "stopping": lm.stopping,
                "sensors": names,
            },
            outputs=7,  # (y, loss, lam, nu, status, iters, history): not the normal matrix
        )
    )


def _prefixed(numbers: dict, prefix: str) -> dict:
    return {k[len(prefix) :]: v for k, v in numbers.items() if k.startswith(prefix)}


def _ufknn_plan(kind, module, wrench: bool, steps: int, middle, pack, extra=()) -> KernelRef:
    """The kernel handle of a UFKNN block (``kind`` ``"sgd"`` | ``"gn"``); state inputs ``(W,
    B, V, in_scale, out_scale, out_offset, x, lengths, *middle, threshold, left[, wrench])``."""
    net, robot = module.net, module.robot
    m, kw = net.num_cables, {"dtype": net.W.dtype, "device": net.W.device}
    spec = ("ufknn", kind, _straight_spec(robot), net.hidden, bool(wrench), steps, *extra)
    example = [
        *(p.detach().clone() for p in (net.W, net.B, net.V)),
        *(b.clone() for b in net.scales()),
        torch.ones(m + 6, **kw),
        torch.ones(m, **kw),
        *middle,
        torch.full((1,), 1e-3, **kw),
        torch.ones(1, dtype=torch.int64, device=net.W.device),
        *((torch.zeros(6, **kw),) if wrench else ()),
    ]

    def bind(n):
        objective = _objective_from(module.objective, n, wrench)
        method = getattr(
            with_fields(module, {"objective": objective, "robot": objective.robot}), f"{kind}_block"
        )
        return method if kind == "sgd" else (lambda *a: method(*a, extra[0]))

    title = "SGD" if kind == "sgd" else "Gauss-Newton"

    def job():
        return {
            "kind": kind,
            "robot": robot.replace(),
            "mu": module.objective.mu,
            "hidden": net.hidden,
            "wrench": bool(wrench),
            "tries": extra[0] if extra else 0,
        }

    what = f"UFKNN {title} kernel (robot {robot.name}, {net.hidden} hidden{_WRENCH[bool(wrench)]})"
    numbers = _robot_inputs(module.objective, wrench)
    return KernelRef(KernelPlan(kind, spec, numbers, example, bind, pack, steps, what, job))


def sgd_kernel_for(module, wrench: bool) -> KernelRef | None:
    """The kernel handle of :meth:`UFKNNModule.sgd_block` (:data:`SGD_STEPS` plain-SGD steps of
    Algorithm 1 per call) for waypoints with or without an external wrench. State inputs
    ``(W, B, V, in_scale, out_scale, out_offset, x, lengths, lrs (3,), threshold, left[,
    wrench])``."""
    like = {"dtype": module.net.W.dtype, "device": module.net.W.device}

    def pack(w, b, v, s_in, s_out, offset, x, lengths, lrs, thr, left, wr=None):
        return (w, b, v), (s_in, s_out, offset), x, lengths, lrs, thr, left, wr

    try:
        return _ufknn_plan("sgd", module, wrench, SGD_STEPS, [torch.full((3,), 1e-4, **like)], pack)
    except TypeError as exc:
        log.info("no compiled UFKNN kernel: %s; stepping eagerly", exc)
        return None


def gn_kernel_for(module, wrench: bool, tries: int) -> KernelRef | None:
    """The kernel handle of :meth:`UFKNNModule.gn_block` (:data:`GN_STEPS` output-layer
    Gauss–Newton steps per call, ``tries`` trials each). State inputs ``(W, B, V, in_scale,
    out_scale, out_offset, x, lengths, lam, nu, threshold, left[, wrench])``."""
    like = {"dtype": module.net.W.dtype, "device": module.net.W.device}

    def pack(w, b, v, s_in, s_out, offset, x, lengths, lam, nu, thr, left, wr=None):
        return (w, b, v), (s_in, s_out, offset), x, lengths, lam, nu, thr, left, wr

    middle = [torch.full((1,), 1e-6, **like), torch.full((1,), 2.0, **like)]
    try:
        return _ufknn_plan("gn", module, wrench, GN_STEPS, middle, pack, (int(tries),))
    except TypeError as exc:
        log.info("no compiled UFKNN kernel: %s; stepping eagerly", exc)
        return None


def stiffness_kernel_for(robot, wrench: bool) -> KernelRef | None:
    """The kernel handle of :func:`cdpr_fk.model.stiffness.stiffness_matrix` at one
    equilibrium, with (``wrench=True``) or without an external wrench (the stability flag of
    one answer, :func:`cdpr_fk.analysis.physical_flags`); ``None`` for a robot a kernel does not
    know. State inputs ``(pose (1, 6), tensions (1, m), lengths (1, m)[, wrench (1, 6)])``;
    outputs ``(K_fixed, K, A)`` (``A`` zeros for elastic cables)."""
    try:
        spec = ("stiffness", _straight_spec(robot), bool(wrench))
    except TypeError as exc:
        log.info("no compiled stiffness kernel: %s; computed eagerly", exc)
        return None
    m, kw = robot.num_cables, {"dtype": robot.dtype, "device": robot.device}
    example = [
        torch.tensor([[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]], **kw),
        torch.ones(1, m, **kw),
        torch.ones(1, m, **kw),
        *((torch.zeros(1, 6, **kw),) if wrench else ()),
    ]

    # the structure (a copy: the plan keeps no reference to robot)
    template = FKObjective(robot.replace())

    def bind(n):
        objective = objective_from_numbers(template, {**n, "mu": template.mu}, not wrench)
        clone = objective.robot

        def block(s, t, lengths, w, steps):
            k_fixed, k_full, a = stiffness_matrix(clone, s, t, lengths, w, objective)
            return (
                k_fixed,
                k_full,
                torch.zeros_like(t)[..., None].expand(1, m, 6) if a is None else a,
            )

        return block

    def job():
        return {"kind": "stiffness", "robot": template.robot, "mu": 1.0, "wrench": bool(wrench)}

    plan = KernelPlan(
        "stiffness",
        spec,
        robot_numbers(robot, not wrench),
        example,
        bind,
        lambda s, t, lengths, w=None: (s, t, lengths, w),
        1,
        f"stiffness kernel (robot {robot.name}{_WRENCH[bool(wrench)]})",
        job,
    )
    return KernelRef(plan)


# ---------------------------------------------------------------------------- finding kernels
class KernelRef:
    """One solver's handle on its kernel: :meth:`get` finds it on disk (loads it once per
    process), or, by the policy, starts its background build or builds it here."""

    def __init__(self, plan: KernelPlan) -> None:
        self.plan = plan
        self._bound: BoundKernel | None = None

    def get(self, look: bool = True, build: bool | None = None) -> BoundKernel | None:
        """The kernel with this solver's numbers, or ``None`` (the eager loop). ``look=False``:
        only one found before (inside a path: no load or build is timed); ``build=True``: build
        a missing kernel here whatever the policy (unless a ``.failed`` file says that its
        build failed before: delete it to retry)."""
        if self._bound is None and look:
            kernel = find_kernel(self.plan, build)
            if kernel is not None:
                self._bound = BoundKernel(kernel, self.plan.numbers.values())
        return self._bound

    @property
    def path(self) -> Path:
        """The kernel's file in :func:`cache_dir`."""
        return cache_dir() / f"{self.plan.name}.pt2"

    def state(self) -> str:
        """``"used"`` once the kernel was found (loaded or built), else why not: ``"missing"``,
        ``"building in the background (...)"``, ``"failed before (...)"``, ... (for run
        summaries)."""
        if self._bound is not None:
            return "used"
        return _activity.get(self.plan.name, "missing")


def ref_states(refs) -> dict[str, str]:
    """What became of the kernels of ``refs`` (a solver's :class:`KernelRef` objects, ``None``
    where a part has no kernel), by description: :meth:`KernelRef.state`."""
    return {ref.plan.what: ref.state() for ref in refs if ref is not None}


def find_kernel(plan: KernelPlan, build: bool | None = None) -> Kernel | None:
    """The kernel of ``plan`` from :func:`cache_dir`, loaded once per process; when it is
    missing: built here (``build=True`` or the policy ``"build"``), its background build
    started (policy ``"auto"``), or nothing (``"cached"``). ``None`` means the eager loop."""
    policy = get_kernel_policy()
    if policy == "off" and not build:
        return None
    build = policy == "build" if build is None else bool(build)
    folder, name = cache_dir(), plan.name
    path, failed = folder / f"{name}.pt2", folder / f"{name}.failed"
    with _lock:
        seen = _loaded.get((folder, name))
        if isinstance(seen, Kernel):
            return seen
        if seen is not None and not build and time.monotonic() - seen < _RECHECK_S:
            return None  # looked a moment ago
        kernel = _load(path, plan.steps, plan.what)
        if kernel is None and failed.is_file():
            _note(plan, f"failed before ({failed})", logging.INFO)
        elif kernel is None and build:
            error = compile_package(
                _Block(plan),
                plan.example,
                plan.numbers,
                path,
                plan.what,
                plan.inductor,
                plan.batch_axes,
            )
            if error is None:
                kernel = _load(path, plan.steps, plan.what)
            else:
                with contextlib.suppress(OSError):
                    failed.write_text(error + "\n")
                _activity[name] = f"build failed ({error})"
        elif kernel is None and policy == "auto":
            _reap()
            if (folder, name) not in _spawned:  # one background build per kernel and process
                _spawned.add((folder, name))
                _spawn(plan, folder, name)
        elif kernel is None:
            _note(plan, "missing", logging.INFO, f"(policy {policy!r}; {path})")
        _loaded[(folder, name)] = kernel if kernel is not None else time.monotonic()
        return kernel


def build_kernel(ref: KernelRef) -> Path | None:
    """Build (or find on disk) the kernel of ``ref`` in this process; its file, or ``None`` if
    it could not be built."""
    return None if ref.get(build=True) is None else ref.path


def _note(plan: KernelPlan, state: str, level, detail: str = "") -> None:
    """Why ``plan``'s kernel is not there (logged once per state)."""
    if _activity.get(plan.name) != state:
        why = f"{state} {detail}" if detail else state
        log.log(level, "no compiled %s: %s; solving eagerly", plan.what, why)
    _activity[plan.name] = state


def _digest_path(path: Path) -> Path:
    """The file beside the kernel file ``path`` (``<name>.pt2``) that records its SHA-256,
    written when its build finished (``<name>.sha256``, in ``sha256sum``'s format)."""
    return path.with_suffix(".sha256")


def _file_digest(path: Path) -> str:
    """The SHA-256 of the file at ``path`` (hex)."""
    digest = hashlib.sha256()  # in chunks (hashlib.file_digest is Python >= 3.11 only)
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            digest.update(chunk)
    return digest.hexdigest()


def _recorded_digest(path: Path) -> str | None:
    """The SHA-256 recorded for the kernel file ``path``, ``None`` if none is (no
    :func:`_digest_path`, unreadable, or not a digest of that file)."""
    record = _digest_path(path)
    try:
        fields = record.read_text().split() if record.is_file() else []
    except (OSError, UnicodeDecodeError):
        return None
    ok = len(fields) == 2 and fields[1] == path.name and len(fields[0]) == 64
    return fields[0].lower() if ok else None


def _write_digest(package: Path, path: Path) -> None:
    """Record (atomically) the SHA-256 of ``package``, the build to be published as ``path``
    (before it is: a reader finds no file without its record; two builds of one kernel at once
    can make a reader set the first one aside as damaged, then the second one is used)."""
    partial = _digest_path(path).with_suffix(f".{os.getpid()}.partial.sha256")
    try:
        partial.write_text(f"{_file_digest(package)}  {path.name}\n")
        os.replace(partial, _digest_path(path))
    finally:
        with contextlib.suppress(OSError):
            partial.unlink()


def _set_aside(path: Path, suffix: str, what: str, why: str) -> None:
    """Move the kernel file ``path`` to ``<name><suffix>`` (replacing an earlier one), with a
    warning naming it and ``why``."""
    aside = path.with_suffix(suffix)
    try:
        if aside.is_dir() and not aside.is_symlink():
            shutil.rmtree(aside)
        elif os.path.lexists(aside):
            aside.unlink()
        os.replace(path, aside)
        where = f"moved aside to {aside.name}"
    except OSError as exc:
        where = f"not used (it could not be moved aside: {exc})"
    log.warning("the compiled %s at %s %s; %s; solving eagerly", what, path, why, where)


def _load(path: Path, steps: int, what: str) -> Kernel | None:
    """The kernel at ``path``; ``None`` if there is none, or if it is not a file, its SHA-256 is
    not the one recorded when it was built (a damaged file: a damaged library inside would crash
    the process that loads it; moved aside, ``.damaged``), none is recorded (unverified,
    ``.unverified``) or it does not load (``.broken``): each logged, naming the file."""
    if not os.path.lexists(path):
        return None
    if not path.is_file():
        _set_aside(path, ".broken", what, "is not a file")
        return None
    expected = _recorded_digest(path)
    if expected is None:
        why = f"is unverified (no SHA-256 of it recorded in {_digest_path(path).name})"
        _set_aside(path, ".unverified", what, why)
        return None
    try:
        actual = _file_digest(path)
        if actual != expected:  # once more: a build of the same kernel may just have replaced
            expected = _recorded_digest(path) or expected  # both the file and its record
            actual = _file_digest(path)
    except OSError as exc:
        _set_aside(path, ".broken", what, f"cannot be read ({exc})")
        return None
    if actual != expected:
        why = (
            f"is damaged (its SHA-256 is {actual[:12]}..., not the {expected[:12]}... recorded"
            " when it was built)"
        )
        _set_aside(path, ".damaged", what, why)
        return None
    try:
        return Kernel(path, steps)
    except Exception as exc:  # noqa: BLE001 - a broken file: set it aside, rebuild or go eager
        _set_aside(path, ".broken", what, f"does not load ({' '.join(str(exc).split())})")
        return None


def _building(marker: Path) -> bool:
    """Whether a background build holds ``marker`` (its builder keeps an exclusive lock on it
    for its whole life; a marker younger than a minute that nobody locks yet is being
    started). A marker left by a build that died is not locked: not building."""
    try:
        fd = os.open(marker, os.O_RDONLY | os.O_NONBLOCK)  # never waits (a FIFO there)
    except OSError:
        return False
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(fd, fcntl.LOCK_UN)
        return time.time() - os.fstat(fd).st_mtime < 60.0
    finally:
        os.close(fd)


# The background build's first lines, before any heavy import: lowest priority, its marker
# locked (it is building, or queued), then one build at a time per cache folder, then the
# builder module (python -m cdpr_fk.solvers.kernel_builder JOB).
_LAUNCHER = """
import fcntl, os, runpy, sys
os.nice(19)
job = sys.argv[1]
marker = open(job[: -len(".job")] + ".building", "a")
fcntl.flock(marker, fcntl.LOCK_EX)
try:
    queue = open(os.path.join(os.path.dirname(job), ".build.lock"), "w")
    fcntl.flock(queue, fcntl.LOCK_EX)
    sys.argv = ["kernel_builder", job]
    runpy.run_module("cdpr_fk.solvers.kernel_builder", run_name="__main__", alter_sys=True)
except SystemExit:
    raise
except BaseException as exc:  # the builder did not even start: say why, for every process
    with open(job[: -len(".job")] + ".failed", "w") as failed:
        failed.write(f"{type(exc).__name__}: {exc}\\n")
    for leftover in (job, job[: -len(".job")] + ".building"):
        try:
            os.remove(leftover)
        except OSError:
            pass
    raise
"""


def _cache_problem(folder: Path) -> str | None:
    """Why kernels cannot be written to ``folder`` (made if missing), or ``None``."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        if folder.exists() and not folder.is_dir():
            return f"cache {folder} is not a folder (CDPR_FK_KERNEL_CACHE names a file?)"
        return f"cache {folder} cannot be made ({exc})"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"cache {folder} is not writable"
    return None


def _remove_leftovers(folder: Path, name: str) -> None:
    """Remove the partial files of ``name``'s builds whose process is gone (killed)."""
    for partial in folder.glob(f"{name}.*.partial.*"):
        pid = partial.name[len(name) + 1 :].split(".", 1)[0]
        if not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            partial.unlink(missing_ok=True)
        except OSError:
            pass  # another user's live process


def _spawn(plan: KernelPlan, folder: Path, name: str) -> None:
    """Start the background build of ``plan`` (one per kernel across processes: its
    ``.building`` marker), or note that one runs. The build (:data:`_LAUNCHER`, then
    :mod:`cdpr_fk.solvers.kernel_builder`) runs at low priority in its own session (it outlives
    this process), logging to ``build.log`` in the cache."""
    marker, job = folder / f"{name}.building", folder / f"{name}.job"
    problem = _cache_problem(folder)
    if problem is not None:
        _note(plan, problem, logging.WARNING)
        return
    try:
        if os.path.lexists(marker) and not _building(marker):
            marker.unlink(missing_ok=True)  # a build that died
            _remove_leftovers(folder, name)
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        if not _activity.get(name, "").startswith("building in the background"):
            state = f"building in the background (started by another process; {folder})"
            _note(plan, state, logging.INFO)
        return
    except OSError as exc:
        _note(plan, f"cache not writable ({exc})", logging.WARNING)
        return
    os.close(fd)
    try:
        job.unlink(missing_ok=True)  # a killed build's (the marker is this process's now)
        torch.save({**plan.job(), "name": name}, job)
        env = {**os.environ, "CDPR_FK_KERNEL_CACHE": str(folder), "CDPR_FK_KERNELS": "build"}
        with open(folder / "build.log", "ab") as logfile:
            child = subprocess.Popen(
                [sys.executable, "-c", _LAUNCHER, str(job)],
                stdin=subprocess.DEVNULL,
                stdout=logfile,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
            )
    except Exception as exc:  # noqa: BLE001 - no background build: the eager loop, logged
        for leftover in (marker, job):
            leftover.unlink(missing_ok=True)
        _note(plan, f"background build could not start ({exc})", logging.WARNING)
        return
    _children.append((child, marker, job))
    state = f"building in the background (pid {child.pid}, log {folder / 'build.log'})"
    log.warning("no compiled %s on disk: solving eagerly; %s", plan.what, state)
    _activity[name] = state


def _reap() -> None:
    """Collect the exit codes of this process's background builds that ended."""
    for entry in list(_children):
        code = entry[0].poll()
        if code is not None:
            _exit_codes.append(code)
            _children.remove(entry)


def wait_for_builds(timeout: float | None = None) -> list[int]:
    """Wait for the background builds this process started; the exit codes of all of them
    (in the order they ended). On ``timeout`` [s] the ones still running are stopped and
    their marker and job files removed (``TimeoutError``)."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while _children:
        child, marker, job = _children[0]
        left = None if deadline is None else max(0.0, deadline - time.monotonic())
        try:
            _exit_codes.append(child.wait(left))
        except subprocess.TimeoutExpired:
            for c, m, j in _children:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(c.pid, 9)
                c.wait()
                for leftover in (m, j):
                    leftover.unlink(missing_ok=True)
            _children.clear()
            raise TimeoutError(
                f"background kernel builds still running after {timeout} s"
            ) from None
        _children.pop(0)
    with _lock:  # look on disk again at the next solve
        for key, value in list(_loaded.items()):
            if not isinstance(value, Kernel):
                del _loaded[key]
    return list(_exit_codes)


MIN_DYNAMIC_BATCH = 8
"""The smallest batch of a kernel of dynamic batch size (a working set is padded to it)."""


def _dynamic_shapes(batch_axes, n_numbers: int):
    """``torch.export``'s ``dynamic_shapes`` of a kernel's inputs (state, then numbers): one
    symbolic batch size on each state input's batch axis; ``None`` (static) without axes."""
    if batch_axes is None:
        return None
    batch = torch.export.Dim("batch", min=MIN_DYNAMIC_BATCH, max=1 << 24)
    state = [None if axis is None else {axis: batch} for axis in batch_axes]
    return ((*state, *([None] * n_numbers)),)


def compile_package(
    module: torch.nn.Module,
    example,
    numbers: dict,
    path: Path,
    what: str,
    inductor=None,
    batch_axes=None,
):
    """Trace ``module`` on ``example`` (one problem's state) and ``numbers`` with
    :func:`torch.export.export`, compile it with AOTInductor (settings ``_INDUCTOR``, updated
    by ``inductor``; one thread) and save it at ``path`` (atomically); ``None`` on success,
    else the error (logged). ``batch_axes``: per state input its batch axis or ``None``; the
    kernel then takes any batch size from :data:`MIN_DYNAMIC_BATCH` on along those axes (one
    symbolic size), else only the example's shapes."""
    previous = torch.get_num_threads()
    partial = path.with_suffix(f".{os.getpid()}.partial.pt2")
    inputs = (*example, *numbers.values())
    try:
        problem = _cache_problem(path.parent)  # an unwritable cache fails here, early
        if problem is not None:
            raise OSError(problem)
        log.warning("building the compiled %s, kept in %s", what, path.parent)
        started = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # export's deprecation notes meant for torch's devs
            torch.set_num_threads(1)  # one-thread C++ loops: no parallel region at B = 1
            module(*inputs)  # eagerly first: every lazily built table holds real tensors
            dynamic = _dynamic_shapes(batch_axes, len(numbers))
            program = torch.export.export(module, inputs, strict=False, dynamic_shapes=dynamic)
            with torch._inductor.config.patch({**_INDUCTOR, **(inductor or {})}):
                torch._inductor.aoti_compile_and_package(program, package_path=str(partial))
            Kernel(partial, 1)  # it loads (one that crashes kills its background build)
            _write_digest(partial, path)  # first: no reader finds the file without its digest
            os.replace(partial, path)  # atomic: a concurrent reader sees no half-written file
    except Exception as exc:  # noqa: BLE001 - any failure falls back to the eager loop
        error = f"{type(exc).__name__}: {exc}"
        log.warning("could not compile the %s (%s): solving eagerly", what, error)
        return error
    finally:
        torch.set_num_threads(previous)
        with contextlib.suppress(OSError):
            partial.unlink()  # also after an interrupt
    log.warning("built %s in %.0f s", path.name, time.perf_counter() - started)
    return None
