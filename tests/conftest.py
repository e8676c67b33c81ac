"""Shared fixtures: robots built from the real configs, seeded generators, tolerances."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from cdpr_fk.loops import Callback

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
ROBOT_CONFIGS = sorted(p.stem for p in (CONF / "robot").glob("*.yaml"))

# Tolerances per dtype (kornia style): one table for the whole suite.
TOL = {torch.float64: dict(atol=1e-10, rtol=1e-10), torch.float32: dict(atol=1e-4, rtol=1e-4)}


def load_robot(name: str, *overrides: str):
    """Compose ``conf/track.yaml`` with ``robot=name`` and instantiate the robot."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="track", overrides=[f"robot={name}", *overrides])
    return instantiate(cfg.robot)


@pytest.fixture(scope="session")
def craft4():
    return load_robot("craft4")


@pytest.fixture(scope="session")
def craft4_paper():
    """craft4 with the paper's r = 0.396 m (Table 1)."""
    return load_robot("craft4_paper")


@pytest.fixture(scope="session")
def craft8():
    return load_robot("craft8_measured")


@pytest.fixture
def gen():
    return torch.Generator().manual_seed(1234)


class Recorder(Callback):
    """Records every loop hook call as a tuple, in order (shared by the solver tests)."""

    def __init__(self):
        self.events = []

    def on_fit_start(self, loop, solver, num_waypoints):
        self.events.append(("fit_start", solver, num_waypoints))

    def on_waypoint_start(self, loop, solver, index):
        self.events.append(("waypoint_start", index))

    def on_step_end(self, loop, solver, index, step, loss):
        self.events.append(("step", index, step, loss))

    def on_waypoint_end(self, loop, record):
        self.events.append(("waypoint_end", record.index, record))

    def on_fit_end(self, loop, result):
        self.events.append(("fit_end", result))
