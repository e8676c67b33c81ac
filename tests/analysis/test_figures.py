"""Figures stay readable: log axes are limited to the data that is not exactly zero."""

from __future__ import annotations

import pandas as pd
import pytest

from cdpr_fk.analysis.figures import fig_pose_track, fig_time_and_objective, moving_spans


def test_the_objective_axis_ignores_an_exact_zero():
    waypoints = pd.DataFrame(
        {
            "solver": ["lm"] * 3 + ["ufknn"] * 3,
            "waypoint": [0, 1, 2] * 2,
            "time_s": [1e-3, 2e-3, 3e-3, 1e-2, 2e-2, 3e-2],
            "loss": [0.0, 1e-28, 3e-27, 0.0, 1e-3, 1.4e-3],
        }
    )
    fig = fig_time_and_objective(waypoints)
    objective = fig.axes[1]
    low, high = objective.get_ylim()
    assert low == pytest.approx(1e-29, rel=1e-9) and high == pytest.approx(1.4e-2, rel=1e-9)
    # the zero rows are not drawn (nothing to put on a log axis)
    assert [len(line.get_xdata()) for line in objective.get_lines()] == [2, 2]


def test_moving_samples_are_shaded_in_contiguous_bands():
    flags = [False, True, True, False, True, False, False, True]
    waypoints = pd.DataFrame(
        {
            "solver": ["lm"] * 8 + ["ufknn"] * 8,
            "waypoint": list(range(8)) * 2,
            "moving": flags + [False] * 8,  # the first solver's flags are drawn
            "x": 0.0,
            "y": 0.0,
            "z": 1.0,
            "phi": 0.0,
            "theta": 0.0,
            "psi": 0.0,
        }
    )
    assert moving_spans(waypoints) == [(0.5, 2.5), (3.5, 4.5), (6.5, 7.5)]
    assert moving_spans(waypoints.drop(columns="moving")) == []
    fig = fig_pose_track(waypoints)
    bands = [p for p in fig.axes[0].patches]
    assert [(b.get_x(), b.get_x() + b.get_width()) for b in bands] == [
        (0.5, 2.5),
        (3.5, 4.5),
        (6.5, 7.5),
    ]
    assert all(len(a.patches) == 3 for a in fig.axes)
