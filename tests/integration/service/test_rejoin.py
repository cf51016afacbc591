"""Rejoin in flight: a follower started out of reach of every neighbour comes back, within a
bound, and without the remedy it does not (flight_sim aircraft, real UDP loopback, lock-step)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.fly import ClosedLoop, FlyOptions
from swarm_guidance.service.rejoin import RejoinConfig, rejoin_controls
from swarm_guidance.state import SwarmState

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"


def _straggler_scenario():
    sc = load_scenario(THESIS / "2d-run1.toml")
    st = sc.initial
    R, T = st.R.copy(), st.T.copy()
    R[5] = [260.0, -60.0, 0.0]  # follower 6: beyond the 150 m sensing radius of everyone
    T[5] = [1.0, 0.0, 0.0]  # and flying away, east
    N = np.cross(np.array([0.0, 0.0, 1.0]), T)
    B = np.cross(T, N)
    return replace(sc, initial=SwarmState(R, T, N, B, st.u.copy()))


def _fly(port: int, rejoin: RejoinConfig, seconds: float):
    loop = ClosedLoop(_straggler_scenario(), FlyOptions(base_port=port, tlog=False,
                                                        rejoin=rejoin))  # fmt: skip
    degree = []
    try:
        loop.run(seconds, lambda lp, rec: degree.append((lp.sim.time_s, rec.degree[5], rec))
                 if rec is not None else None)  # fmt: skip
        return loop, degree
    finally:
        loop.links.close()
        loop.runner.close()


def test_a_follower_out_of_reach_comes_back_and_without_rejoin_it_does_not():
    loop, deg = _fly(40760, RejoinConfig(after_s=3.0), 45.0)
    t = np.array([d[0] for d in deg])
    d6 = np.array([d[1] for d in deg])
    assert (d6[t < 2.0] == 0).all()  # it starts alone
    back = t[d6 > 0]
    assert back.size > 0
    assert back[0] < 35.0, back[:1]  # it has neighbours again within 35 s
    assert (d6[t > back[0] + 5.0] > 0).all()  # and keeps them
    assert any(r.rejoining[5] for _, _, r in deg)
    kinds = [(e.system_id, e.text) for e in loop.service.control.events if e.kind == "rejoin"]
    assert kinds[0] == (6, "no neighbour for 3 s: steering back to the swarm")
    assert (6, "back among neighbours") in kinds
    # without the remedy it flies on alone: the thesis's law gives it nothing to steer by
    _, deg0 = _fly(40860, RejoinConfig(enabled=False), 45.0)
    assert all(d[1] == 0 for d in deg0)


@pytest.mark.parametrize("planar", [True, False])
def test_rejoin_steering_signs_and_limits(planar):
    T = np.array([[1.0, 0.0, 0.0]] * 3)
    N = np.array([[0.0, 1.0, 0.0]] * 3)
    B = np.array([[0.0, 0.0, 1.0]] * 3)
    R = np.zeros((3, 3))
    goal = np.array([[100.0, 100.0, 0.0],  # ahead on the left
                     [-100.0, -1.0, 0.0],  # behind, a little to the right
                     [100.0, 0.0, 100.0]])  # ahead and above  # fmt: skip
    a, r, q = rejoin_controls(R, T, N, B, np.full(3, 11.0), goal, (2.0, 0.5, 0.4), planar)
    assert a[0] > 0  # speed up for a goal ahead ...
    assert a[1] < 0  # ... slow down for one behind (a tighter turn)
    assert a[2] > 0
    assert r[0] == pytest.approx(0.5 / np.sqrt(2))  # left: positive yaw rate (N is left)
    assert r[1] == -0.5  # behind on the right: the full rate to the right
    assert np.all(np.abs(a) <= 2.0)
    assert np.all(np.abs(r) <= 0.5)
    assert np.all(np.abs(q) <= 0.4)
    if planar:
        assert (q == 0).all()
    else:
        assert q[2] == pytest.approx(0.4 / np.sqrt(2))


def test_a_follower_whose_nearest_neighbour_is_near_the_edge_holds_on_to_its_neighbours():
    from swarm_guidance.service.rejoin import RejoinMemory

    # 0 --130 m-- 1 --100 m-- 2; 3 is 140 m from 2 but informed; sensing range 150 m
    R = np.array([[0.0, 0, 0], [130.0, 0, 0], [230.0, 0, 0], [230.0, 140.0, 0]])
    V = np.tile([11.0, 0.0, 0.0], (4, 1))
    pairs = np.array([[0, 1], [1, 2], [2, 3]])
    informed = np.array([False, False, False, True])
    mem = RejoinMemory(RejoinConfig(hold_at=0.8))
    rows, goals = mem.update([1, 2, 3, 4], R, V, pairs, informed, 0.0, 150.0)
    assert rows.tolist() == [0]  # 130 m > 120 m; 1 and 2 have a neighbour within 120 m
    assert goals[0] == pytest.approx(R[1])  # towards the centroid of the neighbours it has
    assert not mem.alone_since  # it is not alone
    # 3 is informed: its waypoint leads it, it is never held
    # the same graph with holding off, or past a nearer threshold: nobody
    for cfg in (RejoinConfig(hold_at=None), RejoinConfig(hold_at=0.9), RejoinConfig(
            enabled=False, hold_at=0.8)):  # fmt: skip
        rows, _ = RejoinMemory(cfg).update([1, 2, 3, 4], R, V, pairs, informed, 0.0, 150.0)
        assert rows.size == 0, cfg
    with pytest.raises(ValueError, match="hold_at"):
        RejoinConfig(hold_at=1.5)
