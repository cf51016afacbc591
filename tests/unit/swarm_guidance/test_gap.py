"""The gap report's pieces: the matched scenario, the targets and how a verdict difference is
explained (the columns themselves come from real runs in reproduce --flown)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from swarm_guidance.gap import (
    Column,
    flight_path_limit_deg,
    matched,
    targets,
    verdict_differences,
    wingspan_m,
)
from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.fly import x8_limits

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"


def _col(**kw) -> Column:
    base = dict(lambda2_min=1.0, lambda2_end=2.0, cohesion_pairs=1.2, cohesion_stats=0.7,
                min_distance_m=9.0, mean_pair_end_m=100.0, waypoint_times=[50.0, 100.0],
                heading_consensus_s=90.0, speed_consensus_s=40.0, heading_end=0.05,
                usage=(1.0, 1.0, 1.0),
                verdicts="PFPP", wall_s=10.0, sim_s=120.0,
                criteria=(("collision avoidance", 9.0, 2.0), ("cohesion", 1.2, 1.0),
                          ("speed consensus", 0.9, 1.0), ("heading consensus", 0.05, 0.1)))
    base.update(kw)
    return Column(**base)  # type: ignore[arg-type]


def test_the_x8_span_comes_from_its_jsbsim_model():
    assert wingspan_m("x8") == pytest.approx(2.1)


def test_matched_takes_the_aircrafts_limits_and_its_flight_path_in_3d_only():
    lim = x8_limits()
    s3 = matched(load_scenario(THESIS / "3d-run2.toml"), lim, 11.0)
    assert s3.params.saturation.scheme == "post"
    ua, ur, uq = lim.law_limits(s3.params.agent.cruise_speed)
    ag = s3.params.agent
    assert ag.max_accel <= ua + 1e-12
    assert ag.max_yaw_rate <= ur + 1e-12
    assert ag.max_pitch_rate <= uq + 1e-12
    # climb and sink 3 m/s at 11 m/s: asin(3 / 11) = 15.8°
    assert flight_path_limit_deg(lim, 11.0) == pytest.approx(math.degrees(math.asin(3 / 11)))
    assert s3.params.extensions.max_flight_path_deg == pytest.approx(15.83, abs=0.01)
    assert matched(load_scenario(THESIS / "3d-run2.toml"), lim, 11.0, flight_path=False) \
        .params.extensions.max_flight_path_deg == 0.0
    s2 = matched(load_scenario(THESIS / "2d-run1.toml"), lim, 11.0)
    assert s2.params.extensions.max_flight_path_deg == 0.0  # the plane has no flight path


def test_targets_of_the_whole_run_and_against_matched():
    fl, mt = _col(), _col(mean_pair_end_m=80.0, waypoint_times=[52.0, 110.0])
    got = {t: (m, ok) for t, m, ok in targets("3d-run2", {"matched": mt, "flown": fl}, 2.1)}
    assert got["λ2 > 0 at every sample (after 1 s)"][1]
    assert got["no pair closer than 2 wingspans (4.2 m)"][1]
    assert got["first waypoint within 10 % of matched"] == ("50.0 s vs 52.0 s (-3.8%)", True)
    # 100 against 80 m is 25 % over: not within 15 %
    assert got["final mean pair distance within 15 % of matched"] == (
        "100.0 vs 80.0 m (+25.0%)", False)
    assert got["criteria verdicts as matched"][1]
    # a split swarm, a near miss and a missed waypoint each fail their target
    bad = _col(lambda2_min=0.0, min_distance_m=4.0, waypoint_times=[50.0, math.nan])
    got = {t: ok for t, _m, ok in targets("3d-run2", {"matched": mt, "flown": bad}, 2.1)}
    assert not got["λ2 > 0 at every sample (after 1 s)"]
    assert not got["no pair closer than 2 wingspans (4.2 m)"]
    assert not got["every waypoint reached by the informed"]
    # other runs are held to matched only
    assert len(targets("2d-run1", {"matched": mt, "flown": fl}, 2.1)) == 3
    assert targets("2d-run3", {"matched": mt, "flown": fl}, 2.1) == []


def test_a_verdict_difference_names_the_criterion_its_values_and_limit():
    fl = _col(verdicts="PFFP", criteria=(("collision avoidance", 9.0, 2.0), ("cohesion", 1.2, 1.0),
                                         ("speed consensus", 1.1, 1.0),
                                         ("heading consensus", 0.05, 0.1)))  # fmt: skip
    mt = _col()
    why = verdict_differences(fl, mt)
    assert why == "; differs on 3 speed consensus: flown 1.1 (F), matched 0.9 (P), limit 1"
    assert verdict_differences(mt, replace(mt)) == ""
    tg = {t: (m, ok) for t, m, ok in targets("2d-run1", {"matched": mt, "flown": fl}, 2.1)}
    assert tg["criteria verdicts as matched"] == ("`PFFP` vs `PFPP`" + why, False)
