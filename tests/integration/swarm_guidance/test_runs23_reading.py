"""2D runs 2-3 as docs/design/law.md reads the thesis (§8-§9): the Table 4 initial λ2, the
target gains one decimal place over, and cohesion on the statistics reading."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm_guidance.evaluation import cohesion_statistics
from swarm_guidance.runner import run
from swarm_guidance.scenario import load_scenario

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"


@pytest.mark.parametrize(("name", "lambda2_0"), [("2d-run2", 9 - 5**0.5), ("2d-run3", 0.885)])
def test_the_reading_gives_table_4_and_agrees_with_what_the_thesis_reports(name, lambda2_0):
    res = run(load_scenario(THESIS / f"{name}.toml"), progress=False, engine="kernel")
    tr = res.trajectory
    assert tr.lambda2[0] == pytest.approx(lambda2_0, abs=1e-3)
    assert tr.lambda2.min() > 0.0  # connected throughout: the reading does not split
    crit = {c.id: c for c in res.criteria}
    assert crit[8].passed  # max acceleration PASS, as the thesis reports
    assert np.isfinite(tr.waypoint_times[0])
    assert np.isnan(tr.waypoint_times[1])  # the second waypoint not reached in 80 s
    assert res.summary["cohesion_statistics"]["passed"]


def test_the_printed_gains_ask_far_beyond_the_limits():
    res = run(load_scenario(THESIS / "2d-run3-as-printed.toml"), progress=False, engine="kernel")
    crit = {c.id: c for c in res.criteria}
    assert crit[8].value > 30.0  # tens of m/s^2 asked at the start
    assert res.trajectory.lambda2[-1] < 1e-9  # and the weakly connected swarm splits


def test_cohesion_statistics_by_hand():
    from swarm_guidance.simulate import Trajectory

    R = np.zeros((2, 3, 3))
    R[0] = [[0, 0, 0], [10, 0, 0], [0, 30, 0]]  # widest pair 31.6 m
    R[1] = [[0, 0, 0], [20, 0, 0], [0, 15, 0]]  # widest pair 25 m; one pair grew (10 -> 20)
    tr = Trajectory.__new__(Trajectory)
    tr.R = R
    ok, ratio = cohesion_statistics(tr)
    assert ok
    assert ratio == pytest.approx(25.0 / 1000**0.5)
