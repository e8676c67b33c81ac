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


def _run(after: str, scope: dict | None = None, edit=lambda code: code) -> dict:
    """Run the python blocks of a README section, in order, in one scope."""
    scope = {} if scope is None else scope
    for j, code in enumerate(_blocks("python", after)):
        exec(compile(edit(code), f"README.md: {after} [{j}]", "exec"), scope)
    return scope


def test_the_model_example_runs():
    scope = _run("The model")
    robot, rho, jac = scope["robot"], scope["rho"], scope["jac"]
    assert isinstance(robot, CableRobot) and robot.num_cables == 4
    assert rho.shape == (10,) and jac.shape == (10, 10)
    pose, t = scope["pose"], scope["t"]
    assert float(rho[:4].abs().max()) < 1e-15  # lengths = xi(s, t) at that pose
    # the equilibrium rows: sqrt(mu) (W t - w_gravity) / (m g), 20 N per cable does not balance
    w = robot.wrench_matrix(pose) @ t - robot.homogenize(robot.gravity_wrench(pose))
    torch.testing.assert_close(rho[4:], 50.0**0.5 * w / robot.weight, atol=1e-14, rtol=0)
    # the objective object gives the same residuals, cut into its named blocks
    assert scope["heavier"].mass == 10.0 and robot.mass == 7.515
    assert set(scope["parts"]) == {"lengths", "equilibrium"}
    torch.testing.assert_close(scope["force"], w / robot.weight, atol=1e-14, rtol=0)
    assert scope["d_force"].shape == (6, 10)


def test_the_lm_example_runs():
    scope = _run("The model")
    scope = _run("The Levenberg–Marquardt baseline", {"robot": scope["robot"]})
    res, batch, path, gt = scope["res"], scope["batch"], scope["path"], scope["gt"]
    assert bool(res.converged) and res.stable is not None and bool(res.stable)
    assert bool(batch.converged.all()) and len(path) == len(gt)
    torch.testing.assert_close(path.result.pose, gt.poses, atol=1e-9, rtol=0)


def test_the_ufknn_example_runs(tmp_path):
    scope = _run("The model")
    # five waypoints of the documented spiral keep the test fast; the code is otherwise as written
    scope = _run(
        "UFKNN: the unsupervised FK network",
        {"robot": scope["robot"], "log_dir": tmp_path},
        edit=lambda code: code.replace("spiral()", "spiral(5)"),
    )
    assert len(scope["res"]) == 5 and bool(scope["res"].result.converged.all())
    assert list(tmp_path.glob("events.out.tfevents.*"))


def test_the_own_robot_yaml_instantiates():
    (text,) = _blocks("yaml", "Describe your own robot")
    robot = instantiate(yaml.safe_load(text))
    assert isinstance(robot, CableRobot) and robot.name == "myrobot" and robot.num_cables == 4
    assert robot.mass == 5.0 and robot.tension_bounds == (1.0, 86.0)
