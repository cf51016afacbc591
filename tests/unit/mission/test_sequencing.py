"""Waypoint switching rules: the thesis's sphere, the horizontal radius, and passing the line."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mission.sequencing import advance_waypoint, reached

WPS = np.array([[400.0, 0.0, 100.0], [400.0, 400.0, 100.0], [0.0, 400.0, 100.0]])
INF = np.array([True])


def at(x: float, y: float, z: float = 100.0) -> np.ndarray:
    return np.array([[x, y, z]])


def test_sphere_counts_altitude_and_horizontal_does_not():
    p = at(400.0, 10.0, 130.0)  # 10 m off horizontally, 30 m high
    assert advance_waypoint(0, p, INF, WPS, 20.0, rule="sphere") == 0
    assert advance_waypoint(0, p, INF, WPS, 20.0, rule="horizontal") == 1


def test_pass_counts_a_waypoint_overflown_wide_of_the_radius():
    start = np.array([0.0, 0.0, 100.0])
    wide = at(399.0, 49.0)  # before the line, 49 m to the side: not yet
    assert advance_waypoint(0, wide, INF, WPS, 20.0, rule="pass", leg_start_m=start) == 0
    past = at(401.0, 49.0)  # 1 m past the line through the waypoint: counted
    assert advance_waypoint(0, past, INF, WPS, 20.0, rule="pass", leg_start_m=start) == 1
    assert advance_waypoint(0, past, INF, WPS, 20.0, rule="horizontal") == 0


def test_pass_uses_the_previous_waypoint_as_the_leg_start():
    # leg 2 runs north from (400, 0) to (400, 400): its line is y = 400
    assert advance_waypoint(1, at(300.0, 399.0), INF, WPS, 20.0, rule="pass") == 1
    assert advance_waypoint(1, at(300.0, 401.0), INF, WPS, 20.0, rule="pass") == 2
    # without a leg start the first waypoint falls back to the radius
    assert not reached(0, at(401.0, 49.0), INF, WPS, 20.0, rule="pass")


def test_only_informed_agents_count_and_unknown_rules_are_refused():
    R = np.array([[401.0, 0.0, 100.0], [0.0, 0.0, 100.0]])
    inf = np.array([False, True])
    assert advance_waypoint(0, R, inf, WPS, 20.0, rule="pass",
                            leg_start_m=np.zeros(3)) == 0  # fmt: skip
    with pytest.raises(ValueError, match="unknown switch rule"):
        advance_waypoint(0, R, inf, WPS, 20.0, rule="nearest")


@given(st.floats(-300, 300), st.floats(-300, 300), st.floats(5.0, 100.0))
def test_each_rule_counts_whatever_the_stricter_one_counts(x, y, radius):
    p = at(400.0 + x, y, 100.0 + y / 3)
    start = np.array([0.0, 0.0, 100.0])
    s = reached(0, p, INF, WPS, radius, rule="sphere")
    h = reached(0, p, INF, WPS, radius, rule="horizontal")
    q = reached(0, p, INF, WPS, radius, rule="pass", leg_start_m=start)
    assert (not s or h)
    assert (not h or q)
    assert q == (h or p[0, 0] > 400.0)
