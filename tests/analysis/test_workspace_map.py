"""The workspace map on disk: chunked = unchunked, an interrupted map resumed = uninterrupted,
split jobs merged = one job, and its spec checked."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import load_robot

from cdpr_fk.analysis import workspace_map as wm
from cdpr_fk.analysis.workspace import workspace_columns

N = 90


@pytest.fixture(scope="module")
def robot():
    return load_robot("craft4")


def _spec(robot, chunk_size, **kw):
    kw.setdefault("equilibria_points", 0)
    return wm.workspace_spec(robot, N, seed=1, chunk_size=chunk_size, **kw)


@pytest.fixture(scope="module")
def whole(robot, tmp_path_factory):
    out = tmp_path_factory.mktemp("whole")
    summary = wm.map_workspace(robot, _spec(robot, 30), out, tensorboard=False, progress=False)
    return out, summary


def _table(directory):
    return pq.read_table(directory / wm.MAP_FILE)


def _same_file(a, b, atol: float = 1e-12) -> bool:
    """The same columns and rows: flags and counts exactly, numbers to ``atol`` (NaN where
    NaN). Not bit for bit: the LM's answers vary in their last bits from run to run (the
    cold-start error of ~1e-14 m by ~3e-16 m), whatever the chunks."""
    x, y = _table(a).to_pandas(), _table(b).to_pandas()
    if list(x.columns) != list(y.columns) or len(x) != len(y):
        return False
    floats = x.select_dtypes("float").columns
    if not x.drop(columns=floats).equals(y.drop(columns=floats)):
        return False
    return bool(np.allclose(x[floats], y[floats], rtol=0.0, atol=atol, equal_nan=True))


def test_a_map_has_its_columns_summary_and_figures(whole, robot):
    out, summary = whole
    table = _table(out)
    assert table.column_names == workspace_columns(robot.num_cables) and table.num_rows == N
    assert table.to_pandas()["other_equilibria"].eq(-1).all()  # equilibria_points=0
    assert summary["points"] == N and 0 < summary["valid"] <= summary["feasible"] <= 1
    text = (out / "summary.txt").read_text()
    assert "feasible and stable (valid)" in text and "pos_std [mm]" in text
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "basin.png",
        "regions.png",
        "sensitivity.png",
    ]
    assert not (out / wm.PARTS).exists()  # merged, the chunks removed


def test_chunked_and_unchunked_maps_are_equal(whole, robot, tmp_path):
    wm.map_workspace(robot, _spec(robot, N), tmp_path, tensorboard=False, progress=False)
    assert _same_file(tmp_path, whole[0], atol=1e-9)  # roundoff of a batch of another size


def test_an_interrupted_map_resumed_is_the_uninterrupted_one(whole, robot, tmp_path, monkeypatch):
    spec = _spec(robot, 30)
    real = wm._chunk_frame
    calls = []

    def stop_at_the_second(*args):
        calls.append(args[2])
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(wm, "_chunk_frame", stop_at_the_second)
    with pytest.raises(KeyboardInterrupt):
        wm.map_workspace(robot, spec, tmp_path, tensorboard=False, progress=False)
    assert [p.name for p in (tmp_path / wm.PARTS).iterdir()] == ["chunk_000000.parquet"]
    assert not (tmp_path / wm.MAP_FILE).exists()
    with pytest.raises(ValueError, match="already holds a workspace map: resume=true continues it"):
        wm.map_workspace(robot, spec, tmp_path, tensorboard=False, progress=False)
    wm.map_workspace(robot, spec, tmp_path, resume=True, tensorboard=False, progress=False)
    assert calls == [0, 30, 30, 60]  # the finished chunk was not computed again
    assert _same_file(tmp_path, whole[0])


def test_resume_with_other_settings_is_refused(whole, robot):
    with pytest.raises(ValueError, match=r"other settings \(num_points: num_points=90\)"):
        wm.map_workspace(
            robot, wm.workspace_spec(robot, 60, 1, 30, equilibria_points=0), whole[0], resume=True
        )


def test_split_jobs_merged_are_one_map(whole, robot, tmp_path):
    spec = _spec(robot, 30)
    for part in (0, 1):
        job = tmp_path / "sweep" / str(part)
        assert (
            wm.map_workspace(robot, spec, job, part, 2, tensorboard=False, progress=False) is None
        )
    assert sorted(p.name for p in (tmp_path / "sweep/1" / wm.PARTS).glob("*.parquet")) == [
        "chunk_000001.parquet"
    ]
    wm.merge_workspace(tmp_path / "sweep", tmp_path / "merged", tensorboard=False)
    assert _same_file(tmp_path / "merged", whole[0])
    assert json.loads((tmp_path / "merged" / wm.SPEC_FILE).read_text()) == spec
    (tmp_path / "sweep/1" / wm.PARTS / "chunk_000001.parquet").unlink()
    with pytest.raises(ValueError, match="chunk 1 of the map is missing"):
        wm.merge_workspace(tmp_path / "sweep", tmp_path / "merged2", tensorboard=False)
    with pytest.raises(ValueError, match="workspace.merge: no workspace_spec.json under"):
        wm.merge_workspace(tmp_path / "nothing", tmp_path / "merged3")


def test_the_equilibria_subsample_counts_other_equilibria(robot, tmp_path):
    spec = wm.workspace_spec(
        robot, 40, seed=1, chunk_size=40, equilibria_points=2, equilibria_starts=8
    )
    wm.map_workspace(robot, spec, tmp_path, tensorboard=True, progress=False)
    other = _table(tmp_path).to_pandas()["other_equilibria"]
    assert (other >= 0).sum() == 2 and (other >= -1).all()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "tensorboard"))
    events.Reload()
    names = ("basin", "regions", "sensitivity")
    assert sorted(events.Tags()["images"]) == [f"workspace/{n}" for n in names]
    image = events.Images("workspace/regions")[0]  # the PNG of figures/, drawn once
    assert image.encoded_image_string[:4] == b"\x89PNG" and image.width > 100
    assert "workspace/valid" in events.Tags()["scalars"]


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"num_points": 0}, r"workspace.num_points must be an integer >= 1, got 0"),
        ({"chunk_size": 2.5}, r"workspace.chunk_size must be an integer >= 1, got 2.5"),
        ({"bounds": {"z": [1.0, 0.0]}}, r"workspace.bounds.z must be null or \[low, high\]"),
        ({"bounds": {"w": [0, 1]}}, r"workspace.bounds: unknown key\(s\) \['w'\]"),
        ({"sensors": ["swivels"]}, "swivels: this robot has no swivel pulleys"),
    ],
)
def test_bad_specs_name_their_key(robot, kw, match):
    args = {"num_points": 10} | kw
    with pytest.raises(ValueError, match=match):
        wm.workspace_spec(robot, **args)


def test_a_bad_part_is_refused(robot, tmp_path):
    with pytest.raises(ValueError, match=r"workspace.part must be an integer in \[0, 2\), got 2"):
        wm.map_workspace(robot, _spec(robot, 30), tmp_path, part=2, num_parts=2)


def test_glibc_is_told_to_keep_freed_memory():
    import platform

    assert wm._reuse_freed_memory() == (platform.libc_ver()[0] == "glibc")
