"""track.py on a sagging robot without extra settings: conf/robot_run/ (gravity mode, path size,
UFKNN with Gauss-Newton only) and cli.active_solvers."""

from __future__ import annotations

import pandas as pd
import pytest
from conftest import ROOT, compose_config, load_robot, run_script

from cdpr_fk import LevenbergMarquardt, cli
from cdpr_fk.data import spiral_ground_truth
from cdpr_fk.experiment import run_tracking

SCRIPT = ROOT / "scripts" / "track.py"


@pytest.mark.parametrize(
    ("robot", "radius", "z"), [("skycam4", 10.0, (10.0, 25.0)), ("expo2015", 0.5, (2.5, 3.5))]
)
def test_a_sagging_robot_brings_its_path_and_leaves_out_ufknns_sgd(robot, radius, z):
    cfg = compose_config(f"robot={robot}")
    assert cfg.path.mode == "gravity" and cfg.path.radius == radius
    assert (cfg.path.z_start, cfg.path.z_end) == z
    assert list(cli.active_solvers(cfg)) == ["lm_paper_regime", "lm", "ufknn_gn"]
    # the command line still wins
    cfg = compose_config(f"robot={robot}", "path.radius=3.0", "solvers=[lm]")
    assert cfg.path.radius == 3.0 and list(cli.active_solvers(cfg)) == ["lm"]


def test_a_straight_robot_is_unchanged():
    cfg = compose_config()
    assert cfg.path.mode == "fixed_tension" and cfg.path.radius == 0.5
    assert list(cli.active_solvers(cfg)) == list(cfg.solvers)


def test_nothing_left_to_run_is_refused():
    cfg = compose_config("robot=skycam4", "solvers=[ufknn]")
    with pytest.raises(ValueError, match=r"no solver left to run: \['ufknn', 'ufknn_closed_form'"):
        cli.active_solvers(cfg)


def test_track_runs_on_skycam4_as_it_is(tmp_path):
    run = tmp_path / "run"
    args = ["robot=skycam4", "path.num_waypoints=4", "figures=false", "tensorboard=false"]
    out = run_script(SCRIPT, *args, f"hydra.run.dir={run}", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "solvers left out (set to null for robot skycam4): ufknn" in out.stderr + out.stdout
    summary = pd.read_csv(run / "summary.csv")
    assert list(summary["solver"]) == ["lm_paper_regime", "lm", "ufknn_gn"]
    rows = summary.set_index("solver")
    assert rows.loc["lm", "position_error_mean_m"] < 1e-9
    # UFKNN stops at the paper's threshold (0.0015): millimetres on a 120 m field
    assert rows.loc["ufknn_gn", "position_error_mean_m"] < 0.02
    # the paper's figures are of the CRAFT robot: not printed beside skycam4's numbers
    assert "lsqnonlin" not in out.stdout and "position error, mean [mm]" in out.stdout


def test_a_sagging_runs_cable_table_has_the_catenary_forces(tmp_path):
    robot = load_robot("skycam4")
    gt = spiral_ground_truth(
        robot, num_waypoints=3, radius=10.0, z_start=10.0, z_end=12.0, mode="gravity"
    )
    lm = LevenbergMarquardt(robot, compile=False)
    run = run_tracking(robot, gt, {"lm": lm}, tmp_path, figures=False)
    cables = pd.read_csv(tmp_path / "cables.csv")
    forces = run.results["lm"].result.cable_forces  # (3, 4, 2)
    assert len(cables) == 12
    assert cables["horizontal_force_n"].to_numpy() == pytest.approx(
        forces[..., 0].reshape(-1).numpy(), rel=1e-12
    )
    assert cables["vertical_force_n"].to_numpy() == pytest.approx(
        forces[..., 1].reshape(-1).numpy(), rel=1e-12
    )
    # the tension at the platform end is |(H, V)|; at the exit it carries the cable's weight
    assert cables["tension_n"].to_numpy() == pytest.approx(
        forces.norm(dim=-1).reshape(-1).numpy(), rel=1e-12
    )
    assert bool((cables["exit_tension_n"] > cables["tension_n"]).all())
    assert cables["length_error_m"].abs().max() < 1e-9
