"""Ahead-of-time compiled kernels: the fast path of one-problem solves (the LM, UFKNN's steps).

An eager LM iteration is a hundred-odd small torch operations, each costing microseconds of
dispatch for a few flops: at ``B = 1`` (tracking a path waypoint by waypoint) the eager solver is
slower than scipy. A *kernel* is the same algorithm — :meth:`LevenbergMarquardt._begin` and
:data:`STEPS` calls of :meth:`LevenbergMarquardt._iterate`, the same model evaluation
(:func:`cdpr_fk.model.evaluate`) — traced once by :func:`torch.export.export` for one problem and
compiled by AOTInductor into a shared library whose C++ loops fuse the operations
(:mod:`cdpr_fk.model.linalg` writes the small matrix products, the Cholesky solve and the
product by the model's constant table element-wise there). One call runs ``STEPS`` trial steps;
once the problem has a status its state is frozen (masked), and the solver calls the kernel again
until it has one. Results equal the eager loop's to roundoff (tested). Batches (``B > 1``) run
the eager loop, whose batched operations already amortise the dispatch.

A kernel is specific to one robot, objective weight ``mu``, damping and stopping rule, dtype and
whether an external wrench is given (everything the trace reads is baked in; a user's own
damping, stopping or cable class enters the fingerprint with its source). UFKNN's kernels
(:func:`sgd_kernel_for`, :func:`gn_kernel_for`) take the weights, scales, learning rates and
threshold as inputs: one per robot, ``mu`` and network size. It is built once
— a minute or two on two cores, logged — and kept on disk under :func:`cache_dir`
(``$CDPR_FK_KERNEL_CACHE``, else ``$XDG_CACHE_HOME/cdpr_fk/kernels``, else
``~/.cache/cdpr_fk/kernels``), named by a fingerprint of all of that and of the code it is traced
from (this package's model, core and solver sources, torch's version, the CPU): a later process
loads it in milliseconds. ``scripts/build_kernels.py`` (``make kernels``, run by ``make track``)
builds the kernels of a tracking run ahead of it.

Policy (process-wide, :func:`set_kernel_policy`; the default from ``$CDPR_FK_KERNELS``):

``"build"`` (default)
    use the kernel on disk; when there is none, build it on first use (logged).
``"cached"``
    use the kernel on disk; when there is none, solve eagerly (logged once per kernel).
``"off"``
    always solve eagerly.

A build that fails (no C++ compiler, an unwritable cache) logs why and leaves a ``.failed`` file
with the error beside the kernel's name, so later processes solve eagerly without trying again
until the code changes (delete it to retry); a kernel file that does not load is moved aside
(``.broken``) and rebuilt. A solver with a part the fingerprint cannot read (an attribute of an
unknown type, a subclass whose source is not available) solves eagerly. The LM's time limit is
checked between kernel calls (every :data:`STEPS` trial steps).

Kernels run on the CPU, on the calling thread (no intra-op threads, whatever the load), for the
LM's core objective; a solve they do not apply to (a batch, another device, sensor readings, a
solver built with ``compile=False`` or ``True``) runs the eager loop, the reference.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import inspect
import logging
import os
import platform
import threading
import time
import warnings
from pathlib import Path

import torch

__all__ = [
    "GN_STEPS",
    "GN_TRIES",
    "SGD_STEPS",
    "STEPS",
    "Kernel",
    "cache_dir",
    "get_kernel_policy",
    "gn_kernel_for",
    "kernel_for",
    "set_kernel_policy",
    "sgd_kernel_for",
]

log = logging.getLogger(__name__)

STEPS = 4
"""LM trial steps per kernel call (a warm-started waypoint needs 3–5)."""

_POLICIES = ("build", "cached", "off")
# Inductor settings of a kernel (measured at B = 1 on craft4: 190 -> 80 us per call of 4 steps).
# Concatenations of up to 16 pieces become fused element-wise loops instead of one sliced buffer
# and tensor handle per piece; the static-shape buffers live on the stack instead of the heap
# (the whole call is one fused C++ function and ~190 small buffers, whose allocation cost more
# than the arithmetic).
_INDUCTOR = {"max_pointwise_cat_inputs": 16, "aot_inductor.allow_stack_allocation": True}
_PACKAGE = Path(__file__).resolve().parents[1]
_SOURCES = ("model", "solvers", "core")  # the code a kernel is traced from


def _check_policy(policy) -> str:
    if policy not in _POLICIES:
        raise ValueError(f"kernel policy must be one of {list(_POLICIES)}, got {policy!r}")
    return policy


def _env_policy() -> str:
    value = os.environ.get("CDPR_FK_KERNELS", "build")
    if value not in _POLICIES:
        raise ValueError(f"CDPR_FK_KERNELS must be one of {list(_POLICIES)}, got {value!r}")
    return value


_policy = _env_policy()
_loaded: dict[str, Kernel | None] = {}
_lock = threading.Lock()


def set_kernel_policy(policy: str = "build") -> str:
    """Set when the LM uses its compiled kernels (module docstring); returns the previous policy."""
    global _policy
    previous, _policy = _policy, _check_policy(policy)
    return previous


def get_kernel_policy() -> str:
    """The current kernel policy: ``"build"``, ``"cached"`` or ``"off"``."""
    return _policy


def cache_dir() -> Path:
    """Where kernels are kept: ``$CDPR_FK_KERNEL_CACHE``, else ``$XDG_CACHE_HOME/cdpr_fk/kernels``,
    else ``~/.cache/cdpr_fk/kernels``."""
    if os.environ.get("CDPR_FK_KERNEL_CACHE"):
        return Path(os.environ["CDPR_FK_KERNEL_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "cdpr_fk" / "kernels"


class Kernel:
    """A loaded kernel: ``kernel(y, lhat, lam, nu, it0[, wrench])`` runs :data:`STEPS` LM trial
    steps (:meth:`LevenbergMarquardt._block`) and returns ``(y, loss, lam, nu, status, iters,
    history)``. ``path`` is its file, ``steps`` the trial steps per call."""

    def __init__(self, path: Path, steps: int) -> None:
        self.path = Path(path)
        self.steps = int(steps)
        self._loader = torch._C._aoti.AOTIModelPackageLoader(str(self.path), "model", False, 1, -1)

    def __call__(self, *inputs: torch.Tensor):
        # the outputs live in the kernel's own buffers, which its next call overwrites: copies
        return [x.clone() for x in self._loader.boxed_run([x.contiguous() for x in inputs])]

    def __repr__(self) -> str:
        return f"Kernel({self.path.name}, steps={self.steps})"


class _Block(torch.nn.Module):
    """What a kernel computes: ``method(*inputs, steps)`` of one solver object (its
    :meth:`LevenbergMarquardt._block`, :meth:`UFKNNModule.sgd_block`), traced as a module."""

    def __init__(self, method, steps: int, pack=None) -> None:
        super().__init__()
        self.method, self.steps, self.pack = method, steps, pack

    def forward(self, *inputs):
        args = inputs if self.pack is None else self.pack(*inputs)
        return self.method(*args, self.steps)


def _fingerprint(value, digest) -> None:
    """Feed ``value`` (tensors, numbers, strings, containers, plain objects) into ``digest``."""
    if isinstance(value, torch.Tensor):
        x = value.detach().cpu().contiguous()
        digest.update(f"T{x.dtype}{tuple(x.shape)}".encode())
        digest.update(x.reshape(-1).view(torch.uint8).numpy().tobytes() if x.numel() else b"")
    elif value is None or isinstance(value, (bool, int, float, str, torch.dtype, torch.device)):
        digest.update(f"{type(value).__name__}:{value!r};".encode())
    elif isinstance(value, dict):
        for k in sorted(value, key=str):
            if k == "evaluation_cache":
                continue
            digest.update(f"K{k}".encode())
            _fingerprint(value[k], digest)
    elif isinstance(value, (list, tuple)):
        digest.update(f"L{len(value)}".encode())
        for v in value:
            _fingerprint(v, digest)
    elif hasattr(value, "__dict__") or hasattr(value, "__slots__"):
        cls = type(value)
        digest.update(f"{cls.__module__}.{cls.__qualname__}".encode())
        if not cls.__module__.startswith(("cdpr_fk.", "builtins", "torch.")):
            digest.update(_class_source(cls))  # a user's subclass: its methods get traced
        fields = (
            vars(value)
            if hasattr(value, "__dict__")
            else {k: getattr(value, k) for k in value.__slots__}
        )
        _fingerprint(fields, digest)
    else:
        raise TypeError(f"cannot fingerprint {type(value).__name__}")


def _class_source(cls) -> bytes:
    """The source of ``cls`` and its bases outside this package (whose methods a trace bakes
    in); ``TypeError`` where it cannot be read (then no kernel: the eager loop)."""
    out = []
    for klass in cls.__mro__:
        if klass.__module__.startswith(("cdpr_fk.", "builtins", "torch.", "typing", "abc")):
            continue
        try:
            out.append(inspect.getsource(klass).encode())
        except (OSError, TypeError) as exc:
            raise TypeError(f"cannot read the source of {klass.__qualname__}: {exc}") from None
    return b"".join(out)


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


def kernel_key(lm, wrench: bool) -> str:
    """The fingerprint of the kernel of ``lm`` (a :class:`LevenbergMarquardt`): its robot, ``mu``,
    damping and stopping rule (but its time limit, checked between calls), whether a wrench is
    given, :data:`STEPS` and the code."""
    digest = hashlib.sha256(_CODE.encode())
    stopping = dataclasses.replace(lm.stopping, time_limit_s=None)  # checked between calls
    _fingerprint((lm.robot, lm.mu, lm.damping, stopping, bool(wrench), STEPS), digest)
    return digest.hexdigest()[:32]


def kernel_for(lm, wrench: bool, build: bool | None = None) -> Kernel | None:
    """The kernel of ``lm`` for solves with (``wrench=True``) or without an external wrench.

    Loaded from :func:`cache_dir`, or built there when it is missing and ``build`` is true
    (default: the policy is ``"build"``). ``None`` when the policy is ``"off"``, or the kernel is
    missing and not built, or the objective cannot be compiled (logged once).
    """
    robot, m = lm.robot, lm.robot.num_cables
    kw = {"dtype": robot.dtype, "device": robot.device}
    example = [
        torch.ones(1, 6 + m, **kw),
        torch.ones(1, m, **kw),
        torch.ones(1, **kw),
        torch.ones(1, **kw),
        torch.zeros(1, dtype=torch.int64, device=robot.device),
    ]
    if wrench:
        example.append(torch.zeros(1, 6, **kw))
    what = f"LM kernel for {lm.name} (robot {robot.name})"
    wrap = lambda y, lhat, lam, nu, it0, w=None: (y, lhat, w, lam, nu, it0)  # noqa: E731
    make = lambda: _Block(lm._block, STEPS, wrap)  # noqa: E731
    return cached_kernel(lambda: kernel_key(lm, wrench), "lm", make, example, what, build)


SGD_STEPS = 8
"""UFKNN SGD steps per kernel call (the paper's SGD takes tens to hundreds per waypoint)."""


def _ufknn_key(kind: str, module, wrench: bool, *extra) -> str:
    """The fingerprint of a UFKNN kernel: its kind, the robot, ``mu``, the network size,
    whether a wrench is given, ``extra`` (steps per call, trials) and the code (weights, scales,
    learning rates and threshold are the kernel's inputs)."""
    digest = hashlib.sha256(_CODE.encode())
    net = module.net
    shape = (net.hidden, net.num_cables, str(net.W.dtype))
    _fingerprint((kind, module.robot, module.objective.mu, shape, bool(wrench), *extra), digest)
    return digest.hexdigest()[:32]


def _ufknn_example(net, wrench: bool, *middle: float) -> list[torch.Tensor]:
    """Example inputs of a UFKNN kernel: ``(W, B, V, in_scale, out_scale, out_offset, x,
    lengths, *middle (1,) each, threshold, left[, wrench])``."""
    m, kw = net.num_cables, {"dtype": net.W.dtype, "device": net.W.device}
    return [
        *(p.detach().clone() for p in (net.W, net.B, net.V)),
        *(b.clone() for b in net.scales()),
        torch.ones(m + 6, **kw),
        torch.ones(m, **kw),
        *(torch.full((1,), value, **kw) for value in middle),
        torch.full((1,), 1e-3, **kw),
        torch.ones(1, dtype=torch.int64, device=net.W.device),
        *((torch.zeros(6, **kw),) if wrench else ()),
    ]


def sgd_kernel_for(module, wrench: bool, build: bool | None = None) -> Kernel | None:
    """The kernel of :meth:`UFKNNModule.sgd_block` (:data:`SGD_STEPS` plain-SGD steps of
    Algorithm 1 per call) for waypoints with or without an external wrench; as
    :func:`kernel_for`. Inputs ``(W, B, V, in_scale, out_scale, out_offset, x, lengths, lrs
    (3,), threshold, left[, wrench])``."""
    net = module.net
    example = _ufknn_example(net, wrench)
    example.insert(8, torch.full((3,), 1e-4, dtype=net.W.dtype, device=net.W.device))

    def pack(w, b, v, s_in, s_out, offset, x, lengths, lrs, thr, left, wr=None):
        return (w, b, v), (s_in, s_out, offset), x, lengths, lrs, thr, left, wr

    what = f"UFKNN SGD kernel (robot {module.robot.name}, {net.hidden} hidden)"
    make = lambda: _Block(module.sgd_block, SGD_STEPS, pack)  # noqa: E731
    key = lambda: _ufknn_key("sgd", module, wrench, SGD_STEPS)  # noqa: E731
    return cached_kernel(key, "sgd", make, example, what, build, SGD_STEPS)


GN_STEPS = 3
"""UFKNN Gauss–Newton steps per kernel call (it takes one to three per waypoint)."""
GN_TRIES = 2
"""Damped trials per Gauss–Newton step inside a kernel (a step needing more is handed back)."""


def gn_kernel_for(module, wrench: bool, tries: int, build: bool | None = None) -> Kernel | None:
    """The kernel of :meth:`UFKNNModule.gn_block` (:data:`GN_STEPS` output-layer Gauss–Newton
    steps per call, ``tries`` trials each) for waypoints with or without an external wrench;
    as :func:`kernel_for`. Inputs ``(W, B, V, in_scale, out_scale, out_offset, x, lengths, lam,
    nu, threshold, left[, wrench])``."""
    net = module.net
    example = _ufknn_example(net, wrench, 1e-6, 2.0)

    def pack(w, b, v, s_in, s_out, offset, x, lengths, lam, nu, thr, left, wr=None):
        return (w, b, v), (s_in, s_out, offset), x, lengths, lam, nu, thr, left, wr, GN_STEPS

    what = f"UFKNN Gauss-Newton kernel (robot {module.robot.name}, {net.hidden} hidden)"
    make = lambda: _Block(module.gn_block, tries, pack)  # noqa: E731
    key = lambda: _ufknn_key("gn", module, wrench, GN_STEPS, tries)  # noqa: E731
    return cached_kernel(key, "gn", make, example, what, build, GN_STEPS)


def cached_kernel(
    key, prefix: str, make, example, what: str, build=None, steps: int | None = None
) -> Kernel | None:
    """The kernel ``<prefix>_<key()>.pt2`` of :func:`cache_dir`: loaded once per process, or
    built from the module ``make()`` traced on ``example`` when missing and ``build`` (default:
    the policy is ``"build"``). ``None`` (the eager loop) if the policy is ``"off"``, the kernel
    is missing and not built, the solver cannot be fingerprinted, or it cannot be compiled (then
    a ``.failed`` file beside it, with the error, keeps later processes from trying again until
    the code changes). A file that does not load (truncated, from another machine) is moved
    aside to ``.broken`` and rebuilt."""
    if _policy == "off" and build is None:
        return None
    build = _policy == "build" if build is None else bool(build)
    steps = STEPS if steps is None else steps
    try:
        name = f"{prefix}_{key()}"
    except TypeError as exc:  # an attribute the fingerprint does not know
        log.info("no compiled %s: %s; solving eagerly", what, exc)
        return None
    folder = cache_dir()
    path, failed = folder / f"{name}.pt2", folder / f"{name}.failed"
    with _lock:
        if (folder, name) in _loaded:
            return _loaded[(folder, name)]
        kernel = _load(path, steps, what)
        if kernel is None and build and not failed.is_file():
            error = compile_package(make(), example, path, what)
            if error is None:
                kernel = _load(path, steps, what)
            else:
                with contextlib.suppress(OSError):
                    failed.write_text(error + "\n")
        if kernel is None and build and failed.is_file():
            log.info("no compiled %s: building it failed before (%s)", what, failed)
        elif kernel is None and not build:
            log.info(
                "no compiled %s on disk (%s): solving eagerly; set_kernel_policy('build') or "
                "scripts/build_kernels.py builds it",
                what,
                path,
            )
        if kernel is not None or build:  # a miss under "cached" is asked again later
            _loaded[(folder, name)] = kernel
        return kernel


def _load(path: Path, steps: int, what: str) -> Kernel | None:
    """The kernel at ``path``, ``None`` if there is none or it does not load (moved aside)."""
    if not path.is_file():
        return None
    try:
        return Kernel(path, steps)
    except Exception as exc:  # noqa: BLE001 - a broken file: set it aside, rebuild or go eager
        log.warning("the compiled %s at %s does not load (%s): moved aside", what, path, exc)
        with contextlib.suppress(OSError):
            os.replace(path, path.with_suffix(".broken"))
        return None


def compile_package(module: torch.nn.Module, example, path: Path, what: str) -> str | None:
    """Trace ``module`` on ``example`` (one problem's inputs) with :func:`torch.export.export`,
    compile it with AOTInductor (settings ``_INDUCTOR``, one thread) and save it at ``path``
    (atomically); ``None`` on success, else the error (logged)."""
    previous = torch.get_num_threads()
    partial = path.with_suffix(f".{os.getpid()}.partial.pt2")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)  # an unwritable cache fails here, early
        log.warning(
            "building the compiled %s (once: about a minute), kept in %s", what, path.parent
        )
        started = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # export's deprecation notes meant for torch's devs
            torch.set_num_threads(1)  # one-thread C++ loops: no parallel region at B = 1
            module(*example)  # eagerly first: every lazily built table holds real tensors
            program = torch.export.export(module, tuple(example), strict=False)
            with torch._inductor.config.patch(_INDUCTOR):
                torch._inductor.aoti_compile_and_package(program, package_path=str(partial))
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
