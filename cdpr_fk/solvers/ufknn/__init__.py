"""UFKNN (paper §5): the network (eq. 18), its Lightning-style module, the output-layer
Gauss–Newton update and the waypoint solver (Algorithm 1)."""

from .module import UFKNNModule
from .network import UFKNN
from .optim import GaussNewton
from .solver import UFKNNSolver

__all__ = ["GaussNewton", "UFKNN", "UFKNNModule", "UFKNNSolver"]
