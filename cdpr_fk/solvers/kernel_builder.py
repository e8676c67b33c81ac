"""The background build of one compiled kernel: ``python -m cdpr_fk.solvers.kernel_builder JOB``.

Started by :mod:`cdpr_fk.solvers.kernels` (policy ``"auto"``) when a solver's kernel is missing:
the solver solves eagerly at once, and this process — at the lowest CPU priority, in its own
session, its ``.building`` marker locked while it lives, one build at a time per cache folder
(a file lock taken before torch is imported) — rebuilds the solver from the job file (its
robot, ``mu``, settings; for UFKNN the network width), compiles its kernel into the cache (its
SHA-256 recorded beside it, :mod:`cdpr_fk.solvers.kernels`) and removes the job and the marker; a failure leaves a ``.failed`` file with its reason. Its log
goes to ``build.log`` in the cache.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from pathlib import Path

import torch

from ..model import FKObjective
from . import igsp_fused, kernels, lm_fused
from .lm import LevenbergMarquardt
from .ufknn.module import UFKNNModule
from .ufknn.network import UFKNN

__all__ = ["build_job", "main"]

log = logging.getLogger(__name__)


def job_ref(job: dict) -> kernels.KernelRef | None:
    """The kernel handle that ``job`` (a :attr:`KernelPlan.job`) describes, on a rebuilt solver."""
    robot, mu, wrench = job["robot"], job["mu"], job["wrench"]
    if job["kind"] == "stiffness":
        return kernels.stiffness_kernel_for(robot, wrench)
    if job["kind"] == "igsp_fused":  # the IGSP's fused kernel (igsp_fused)
        return igsp_fused.igsp_kernel_for(robot, wrench)
    if job["kind"] in ("lm", "lm_fused"):
        objective = FKObjective(robot, mu)
        lm = LevenbergMarquardt(objective, damping=job["damping"], stopping=job["stopping"])
        if job["kind"] == "lm_fused":  # the batched LM's fused kernel (lm_fused)
            return lm_fused.fused_kernel_for(lm, wrench, job["slots"])
        return kernels.kernel_for(lm, wrench, job.get("sensors", ()))
    module = UFKNNModule(FKObjective(robot, mu), UFKNN(robot, job["hidden"], mu=mu))
    if job["kind"] == "sgd":
        return kernels.sgd_kernel_for(module, wrench)
    return kernels.gn_kernel_for(module, wrench, job["tries"])


def build_job(path: Path) -> int:
    """Build the kernel of the job file ``path``; 0 on success (or when it is on disk already).
    Any failure — a job that does not load or no longer matches this code, a solver that
    cannot be rebuilt, a compile error — leaves ``<name>.failed`` with the reason beside it,
    so that no process starts the same build again until the code changes."""
    name = path.name[: -len(".job")]
    try:
        job = torch.load(path, weights_only=False)
        ref = job_ref(job)
        if ref is None or ref.plan.name != job["name"]:
            raise RuntimeError("the job no longer matches this code (it changed since)")
    except Exception as exc:  # noqa: BLE001 - any failure is written down for the others
        reason = f"{type(exc).__name__}: {exc}"
        log.warning("background build of %s: %s; nothing built", name, reason)
        with contextlib.suppress(OSError):
            path.with_suffix(".failed").write_text(reason + "\n")
        return 1
    return 0 if kernels.build_kernel(ref) is not None else 1


def main(argv: list[str]) -> int:
    """Entry point, after the launcher of :mod:`cdpr_fk.solvers.kernels` (low priority, the
    job's marker locked, one build at a time per cache folder): build one job file, then
    remove it and its ``.building`` marker."""
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s: %(message)s")
    path = Path(argv[0])
    try:
        return build_job(path)
    finally:
        for leftover in (path, path.with_suffix(".building")):
            with contextlib.suppress(OSError):
                leftover.unlink()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
