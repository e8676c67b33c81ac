"""UFKNN: the unsupervised forward-kinematics network of the paper (§5) and its tracker."""

from .module import UFKNNModule
from .network import UFKNN
from .optim import GaussNewton
from .tracker import UFKNNTracker

__all__ = ["GaussNewton", "UFKNN", "UFKNNModule", "UFKNNTracker"]
