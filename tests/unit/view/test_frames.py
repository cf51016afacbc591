"""The view's frames: hand-worked edges, degrees, distances, headings; valid JSON."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from swarm_guidance.state import SwarmState
from swarm_guidance.view.frames import column, frame, frame_from_record, min_pair_distance
from swarm_guidance.view.server import ViewError, parse_address

# three aircraft: 1 and 2 are 100 m apart, 3 is 400 m from both; 1 flies north, 2 east
R = np.array([[0.0, 0.0, 100.0], [100.0, 0.0, 100.0], [50.0, 400.0, 100.0]])
T = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
U = np.array([11.0, 12.0, 13.0])


def _frame(**kw):
    base = dict(t=1.25, ids=[1, 2, 3], R=R, T=T, u=U, informed=np.array([True, False, False]),
                waypoint=0, lambda2=0.5, V=10.0, sensing_range_m=150.0)  # fmt: skip
    return frame(**{**base, **kw})


def test_edges_degree_distance_and_heading():
    f = _frame()
    assert f["edges"] == [[0, 1]]  # only 1-2 within 150 m
    assert f["degree"] == [1, 1, 0]
    assert f["dmin"] == pytest.approx(100.0)
    assert f["course"] == [0.0, 90.0, 270.0]  # degrees from north, clockwise
    assert f["ids"] == [1, 2, 3]
    assert f["informed"] == [True, False, False]
    assert f["fresh"] == [True] * 3
    assert f["member"] == [True] * 3
    assert f["commanded"] is None
    assert f["mode"] is None


def test_only_members_are_nodes_of_the_graph():
    # vehicle 2 is not flying the law (an obstacle): no edge, though it is within range
    f = _frame(member=np.array([True, False, True]), obstacle=np.array([False, True, False]))
    assert f["edges"] == []
    f = _frame(sensing_range_m=500.0)
    assert f["edges"] == [[0, 1], [0, 2], [1, 2]]
    assert _frame(sensing_range_m=None)["edges"] == []


def test_stale_vehicles_do_not_count_for_the_distance_and_nan_is_null():
    f = _frame(fresh=np.array([True, False, True]), lambda2=math.nan,
               link_age_s=np.array([0.1, math.inf, 0.2]))  # fmt: skip
    assert f["dmin"] == pytest.approx(math.hypot(50.0, 400.0), abs=0.01)
    assert f["lambda2"] is None
    assert f["link_age_s"] == [0.1, None, 0.2]
    json.dumps(f, allow_nan=False)  # what the server sends: strict JSON


def test_min_pair_distance_small_and_large():
    assert math.isnan(min_pair_distance(R[:1]))
    rng = np.random.default_rng(3)
    P = rng.uniform(0, 5000, (400, 3))  # the KD-tree path
    d = P[:, None] - P[None]
    dist = np.sqrt((d**2).sum(-1))
    np.fill_diagonal(dist, np.inf)
    assert min_pair_distance(P) == pytest.approx(dist.min())


def test_frame_of_a_tick_record():
    st = SwarmState(R, T, np.zeros((3, 3)), np.zeros((3, 3)), U)
    rec = SimpleNamespace(
        run_s=3.0, ids=(4, 5, 6), state=st, waypoint_index=1, lambda2=1.0, V=2.0,
        active=np.array([True, True, False]), member=np.array([True, True, False]),
        commanded=np.array([True, False, False]), obstacle=np.array([False, False, False]),
        rejoining=np.zeros(3, dtype=bool), modes=["GUIDED", "LOITER", "-"],
        control=["commanded", "candidate", "candidate"], why=["", "not armed", "never heard"],
        link_age_s=np.array([0.0, 0.05, 2.0]), input_hz=np.array([25.0, 25.0, 0.0]),
        bank_rad=np.array([0.1, math.nan, math.nan]), airspeed_cmd_mps=np.array([11.0, 12.0,
                                                                                 math.nan]),
    )  # fmt: skip
    f = frame_from_record(rec, 150.0, frozenset({5}), ["0.1 s  4: taken"])
    assert f["ids"] == [4, 5, 6]
    assert f["informed"] == [False, True, False]
    assert f["edges"] == [[0, 1]]
    assert f["waypoint"] == 1
    assert f["bank_deg"] == [round(math.degrees(0.1), 1), None, None]
    assert f["why"][1] == "not armed"
    assert f["events"] == ["0.1 s  4: taken"]
    json.dumps(f, allow_nan=False)


def test_column_rounds():
    assert column([1.234, math.nan], 1) == [1.2, None]


@pytest.mark.parametrize(
    ("text", "want"),
    [("8765", ("127.0.0.1", 8765)), ("0.0.0.0:80", ("0.0.0.0", 80)), ("[::1]:0", ("::1", 0)),
     ("localhost:9000", ("localhost", 9000))],
)  # fmt: skip
def test_parse_address(text, want):
    assert parse_address(text) == want


@pytest.mark.parametrize("text", ["x", "1:70000", "host:"])
def test_parse_address_rejects(text):
    with pytest.raises(ViewError):
        parse_address(text)
