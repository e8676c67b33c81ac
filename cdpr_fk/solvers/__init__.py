"""The solvers of the one objective (eq. 10): the batched Levenberg–Marquardt and UFKNN.

Both are waypoint solvers of the path loop (:class:`cdpr_fk.loops.PathTracker`); both return
raw typed results (:class:`~cdpr_fk.core.FKResult`), flagged afterwards by the analysis layer.
Their CPU solves choose their own intra-op threads (:mod:`~cdpr_fk.solvers.threads`: one for
small batches, the free cores for large ones; :func:`set_thread_policy` changes the rule). On the
CPU the LM runs its trial steps in ahead-of-time compiled kernels (:mod:`~cdpr_fk.solvers.kernels`,
:func:`set_kernel_policy`); so do the batched LM's iterations of a large batch
(:mod:`~cdpr_fk.solvers.lm_fused`) and the IGSP's Newton iterations of a large batch
(:class:`FusedNewton`, :mod:`~cdpr_fk.solvers.igsp_fused`).
"""

from .damping import DampingStrategy, FactorDamping, NielsenDamping
from .igsp_fused import FusedNewton
from .kernels import get_kernel_policy, set_kernel_policy
from .lm import LevenbergMarquardt
from .stopping import StoppingRule
from .threads import get_thread_policy, set_thread_policy, thread_policy
from .ufknn import UFKNN, GaussNewton, UFKNNModule, UFKNNSolver

__all__ = [
    "DampingStrategy",
    "FactorDamping",
    "FusedNewton",
    "GaussNewton",
    "LevenbergMarquardt",
    "NielsenDamping",
    "StoppingRule",
    "UFKNN",
    "UFKNNModule",
    "UFKNNSolver",
    "get_kernel_policy",
    "get_thread_policy",
    "set_kernel_policy",
    "set_thread_policy",
    "thread_policy",
]
