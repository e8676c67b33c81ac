"""notebooks/analysis.ipynb: stored without outputs, and runs on a tiny tracking run."""

from __future__ import annotations

import nbformat
import pytest
from conftest import ROOT, load_robot
from nbclient import NotebookClient

from cdpr_fk.analysis import latest_run
from cdpr_fk.data import spiral_ground_truth
from cdpr_fk.experiment import run_tracking
from cdpr_fk.solvers import LevenbergMarquardt

NOTEBOOK = ROOT / "notebooks" / "analysis.ipynb"


def test_notebook_is_stored_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(not c.outputs and c.execution_count is None for c in code)


def test_latest_run_finds_the_newest_run_dir(tmp_path):
    with pytest.raises(ValueError, match="no tracking run"):
        latest_run(tmp_path)


@pytest.mark.slow
def test_notebook_runs_on_a_tiny_run(tmp_path, monkeypatch):
    robot = load_robot("craft4")
    gt = spiral_ground_truth(robot, num_waypoints=4)
    run_tracking(robot, gt, {"lm": LevenbergMarquardt(robot)}, tmp_path / "run")
    assert latest_run(tmp_path) == tmp_path / "run"
    monkeypatch.setenv("CDPR_FK_RUN_DIR", str(tmp_path / "run"))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(
        nb, timeout=120, resources={"metadata": {"path": str(NOTEBOOK.parent)}}
    ).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "lsqnonlin" in text and "position error, mean [mm]" in text
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) == 7  # the seven saved figures of the run
