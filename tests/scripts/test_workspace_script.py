"""scripts/workspace.py as a user runs it: a small map, resume=true on its run dir, a split map
as a Hydra multirun merged, bad input on one line."""

from __future__ import annotations

import pyarrow.parquet as pq
from conftest import ROOT, run_script

SCRIPT = ROOT / "scripts" / "workspace.py"
SMALL = ["workspace.num_points=60", "workspace.chunk_size=30", "workspace.equilibria_points=1"]
SMALL += ["workspace.equilibria_starts=8", "tensorboard=false"]


def test_a_map_then_resume_then_a_split_map_merged(tmp_path):
    run = tmp_path / "run"
    done = run_script(SCRIPT, *SMALL, f"hydra.run.dir={run}", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "feasible and stable (valid)" in done.stdout
    table = pq.read_table(run / "workspace.parquet")
    assert table.num_rows == 60 and "pos_std_sensors" in table.column_names
    again = run_script(SCRIPT, *SMALL, f"hydra.run.dir={run}", "resume=true", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    refused = run_script(SCRIPT, *SMALL, f"hydra.run.dir={run}", cwd=tmp_path)
    assert refused.returncode == 1 and "already holds a run" in refused.stderr
    sweep = tmp_path / "sweep"
    split = ["workspace.num_parts=2", "workspace.part=0,1", f"hydra.sweep.dir={sweep}"]
    parts = run_script(SCRIPT, "-m", *SMALL, *split, cwd=tmp_path)
    assert parts.returncode == 0, parts.stderr
    assert parts.stdout.count("merge the sweep dir after") == 2
    merged = tmp_path / "merged"
    out = run_script(SCRIPT, f"workspace.merge={sweep}", f"hydra.run.dir={merged}", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    x = pq.read_table(merged / "workspace.parquet").to_pandas()
    y = table.to_pandas()
    assert list(x.columns) == list(y.columns) and x[["x", "feasible", "stable"]].equals(
        y[["x", "feasible", "stable"]]
    )


def test_bad_input_exits_1_with_one_line(tmp_path):
    out = run_script(SCRIPT, "workspace.num_points=0", f"hydra.run.dir={tmp_path}/r", cwd=tmp_path)
    assert out.returncode == 1
    assert out.stderr.strip() == (
        "workspace.py: error: workspace.num_points must be an integer >= 1, got 0"
    )
