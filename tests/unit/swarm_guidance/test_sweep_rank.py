"""The best set of a sweep: most criteria passed first, then the widest margin to a limit."""

from __future__ import annotations

import math

import pytest

from swarm_guidance.sweep import criterion_slack, rank


def test_slack_signs_and_magnitudes():
    # collision avoidance must stay above its limit (the wingspan): 3 m against 2 m is +50 %
    assert criterion_slack("c1_collision_avoidance", 3.0, 2.0) == pytest.approx(0.5)
    assert criterion_slack("c1_collision_avoidance", 1.0, 2.0) == pytest.approx(-0.5)
    # every other criterion below its limit: 0.8 against 1.0 is +20 %, 1.1 is -10 %
    assert criterion_slack("c2_cohesion", 0.8, 1.0) == pytest.approx(0.2)
    assert criterion_slack("c6_separation_error", 1.1, 1.0) == pytest.approx(-0.1)
    assert math.isnan(criterion_slack("c2_cohesion", math.nan, 1.0))
    assert math.isnan(criterion_slack("c2_cohesion", 0.5, 0.0))


def _row(c1: float, c2: float, c3: float | None) -> dict:
    r = {"c1_collision_avoidance_value": c1, "c1_collision_avoidance_limit": 2.0,
         "c1_collision_avoidance_passed": c1 > 2.0,
         "c2_cohesion_value": c2, "c2_cohesion_limit": 1.0, "c2_cohesion_passed": c2 < 1.0}
    r["c3_speed_consensus_passed"] = None if c3 is None else c3 < 0.1
    r["c3_speed_consensus_value"] = math.nan if c3 is None else c3
    r["c3_speed_consensus_limit"] = 0.1
    return r


def test_rank_by_criteria_passed_then_margin():
    crit = ["c1_collision_avoidance", "c2_cohesion", "c3_speed_consensus"]
    rows = [
        _row(2.2, 0.5, 0.05),  # all pass; tightest: c1 at +10 %
        _row(4.0, 0.85, 0.02),  # all pass; tightest: c2 at +15 % (c1 +100 %, c3 +80 %)
        _row(6.0, 0.1, 0.5),   # c3 fails: 2 passed, the nearer of them c2 at +90 %
        _row(3.0, 0.4, None),  # c3 does not apply: 2 of 2 passed, tightest c1 at +50 %
    ]  # fmt: skip
    ranked = rank(rows, crit)
    assert [k for *_, k in ranked] == [1, 0, 2, 3]
    by = {k: (p, m, t) for p, m, t, k in ranked}
    assert by[0][0] == 3
    assert by[0][1] == pytest.approx(0.1)
    assert by[0][2] == "c1_collision_avoidance"
    assert by[1][1] == pytest.approx(0.15)
    assert by[1][2] == "c2_cohesion"
    assert by[2][0] == 2
    assert by[2][1] == pytest.approx(0.9)  # its failure is not its margin
    assert by[2][2] == "c2_cohesion"
    assert by[3][0] == 2
    assert by[3][1] == pytest.approx(0.5)
    # a row where a criterion does not apply is ranked on those that do: 2 passed of 2 is
    # behind 3 of 3, level with 2 of 3 and then by margin (+90 % before +50 %)
