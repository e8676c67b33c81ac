"""scripts/sag_effect.py: one tiny case end to end (config, robot_run path, table)."""

from __future__ import annotations

from conftest import ROOT, run_script

SCRIPT = ROOT / "scripts" / "sag_effect.py"


def test_the_sag_effect_table_of_one_case(tmp_path):
    out = run_script(
        SCRIPT,
        "num_waypoints=3",
        "only=[skycam4]",
        f"hydra.run.dir={tmp_path / 'run'}",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    lines = [x for x in out.stdout.splitlines() if x.startswith("|")]
    assert len(lines) == 3 and lines[2].startswith("| skycam4 | ")
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    mean_mm, max_mm = (float(x) for x in cells[1].split(" / "))
    assert 10.0 < mean_mm <= max_mm  # the straight model is off by centimetres on skycam4
    assert float(cells[4]) > 1.0  # metres of sag


def test_an_unknown_case_is_refused(tmp_path):
    out = run_script(SCRIPT, "only=[nope]", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert out.returncode == 1
    assert "only: no case ['nope']; ['craft4_sag', 'craft4_sag, solid steel" in out.stderr
