"""The README's examples run as written (documentation that users copy must not rot)."""

from __future__ import annotations

import re

import torch
import yaml
from conftest import ROOT
from hydra.utils import instantiate

from cdpr_fk import CableRobot

README = (ROOT / "README.md").read_text()


def _blocks(language: str, after: str) -> list[str]:
    """The fenced ``language`` blocks of the README section whose heading is ``after``."""
    section = README.split(f"## {after}", 1)[1].split("\n## ", 1)[0]
    return re.findall(rf"```{language}\n(.*?)```", section, flags=re.S)


def test_the_model_example_runs():
    (code,) = _blocks("python", "The model")
    scope: dict = {}
    exec(compile(code, "README.md: The model", "exec"), scope)
    robot, rho, jac = scope["robot"], scope["rho"], scope["jac"]
    assert isinstance(robot, CableRobot) and robot.num_cables == 4
    assert rho.shape == (10,) and jac.shape == (10, 10)
    pose, t = scope["pose"], scope["t"]
    assert float(rho[:4].abs().max()) < 1e-15  # lengths = xi(s, t) at that pose
    # the equilibrium rows: sqrt(mu) (W t - w_gravity) / (m g), 20 N per cable does not balance
    w = robot.wrench_matrix(pose) @ t - robot.homogenize(robot.gravity_wrench(pose))
    torch.testing.assert_close(rho[4:], 50.0**0.5 * w / robot.weight, atol=1e-14, rtol=0)


def test_the_own_robot_yaml_instantiates():
    (text,) = _blocks("yaml", "Describe your own robot")
    robot = instantiate(yaml.safe_load(text))
    assert isinstance(robot, CableRobot) and robot.name == "myrobot" and robot.num_cables == 4
    assert robot.mass == 5.0 and robot.tension_bounds == (1.0, 86.0)
