"""Figures stay readable: log axes are limited to the data that is not exactly zero."""

from __future__ import annotations

import pandas as pd
import pytest

from cdpr_fk.analysis.figures import fig_time_and_objective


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
