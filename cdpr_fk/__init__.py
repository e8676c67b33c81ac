"""cdpr_fk: forward kinematics of suspended under-constrained CDPRs with elastic cables.

Implements Mishra et al., "Forward Kinematics for Suspended Under-Actuated Cable-Driven Parallel
Robots with Elastic Cables: A Neural Network Approach" (UFKNN), and a batched
Levenberg–Marquardt baseline, on one differentiable torch model.

Packages, bottom up, each with the packages it imports (the module graph is a DAG; within a
package anything goes; no import cycle; ``tests/test_architecture.py`` checks it):

- ``model`` (geometry, cables, statics, the objective, sensors, the IGSP): nothing
- ``core`` (results, statuses, callback and solver protocols): nothing
- ``solvers`` (LM, UFKNN, the compiled kernels): model, core
- ``loops`` (the one path loop, loggers): model, core, solvers
- ``analysis`` (metrics, flags, equilibria, a run's tables, figures): model, core, solvers
- ``data`` (paths, ground truth, recordings, their simulation): model
- ``calibration`` (self-calibration, identifiability): model, core, solvers, data
- ``experiment`` (the tracking run): model, core, loops, analysis, data
- ``cli`` (the scripts' toolbox, solver variants merged onto their base): model, solvers, data
- ``cdpr_fk`` itself (the public names below): model, core, solvers, loops, analysis
"""

from .analysis import Equilibria, enumerate_equilibria, flag_result, physical_flags
from .core import FKResult, PathResult, Status
from .loops import PathTracker, UFKNNTracker
from .model import CableRobot, ElasticCable, FKObjective, RigidCable, SaggingCable
from .solvers import UFKNN, LevenbergMarquardt, UFKNNSolver

__all__ = [
    "CableRobot",
    "ElasticCable",
    "Equilibria",
    "FKObjective",
    "FKResult",
    "LevenbergMarquardt",
    "PathResult",
    "PathTracker",
    "RigidCable",
    "SaggingCable",
    "Status",
    "UFKNN",
    "UFKNNSolver",
    "UFKNNTracker",
    "enumerate_equilibria",
    "flag_result",
    "physical_flags",
]
__version__ = "0.1.0"
