"""The guidance service flying JSBSim aircraft over real UDP loopback sockets.

Each test flies flight_sim aircraft behind their own MAVLink endpoints (as `flight-sim` serves
them) with the service talking to them through pymavlink, in lock-step on simulated time.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.fly import FlyOptions, fly

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"
GUIDED, MANUAL = 15, 0


def pair_distances(P):
    i, j = np.triu_indices(P.shape[0], k=1)
    return np.linalg.norm(P[i] - P[j], axis=1)


@pytest.mark.slow
def test_six_aircraft_fly_both_thesis_waypoints_and_end_cohesive():
    sc = load_scenario(THESIS / "2d-run1.toml")
    truth = []

    def on_tick(loop, rec):
        truth.append(loop.sim.state().pos_enu_m.copy())

    run = fly(sc, FlyOptions(duration_s=115.0, base_port=21760), on_tick=on_tick)
    P = np.stack(truth)
    tr = run.trajectory
    # the informed agents reached each waypoint, in order
    assert np.all(np.isfinite(tr.waypoint_times)), tr.waypoint_times
    assert tr.waypoint_times[0] < tr.waypoint_times[1]
    # no pair ever closer than the wingspan (true positions from the FDMs)
    d_min = min(pair_distances(p).min() for p in P)
    assert d_min > sc.agent.wingspan
    # cohesive: every pair ends closer than it started; speeds agree within 1 m/s
    assert np.all(pair_distances(P[-1]) < pair_distances(P[0]))
    assert np.ptp(tr.u[-1]) < 1.0
    assert run.active.all()  # every link stayed fresh
    assert run.real_time_factor > 1.0


def test_a_cut_link_leaves_the_graph_and_rejoins():
    sc = load_scenario(THESIS / "2d-run1.toml")
    log = []

    def on_tick(loop, rec):
        t = loop.sim.time_s
        if 6.0 <= t < 9.0:
            loop.cut.add(2)  # aircraft 3 (system id 3) goes silent both ways
        else:
            loop.cut.discard(2)
        if rec is not None:
            log.append((t, rec.active.copy(), rec.commanded.copy(), rec.degree.copy()))

    fly(sc, FlyOptions(duration_s=14.0, base_port=22760), on_tick=on_tick)
    t = np.array([x[0] for x in log])
    active = np.stack([x[1] for x in log])
    commanded = np.stack([x[2] for x in log])
    degree = np.stack([x[3] for x in log])
    before = (t > 3.0) & (t < 6.0)
    during = (t > 6.0 + 1.0 + 0.15) & (t < 9.0)  # the 1 s timeout plus a few ticks
    after = t > 9.5
    assert active[before].all()
    assert not active[during, 2].any()  # it left the graph ...
    assert not commanded[during, 2].any()  # ... and is not commanded
    others = [0, 1, 3, 4, 5]
    assert active[during][:, others].all()  # the others go on
    assert commanded[during][:, others].all()
    assert (degree[during][:, others] == 4).all()  # nobody reacts to the ghost
    assert (degree[before][:, others] == 5).all()
    assert active[after].all()  # it rejoined when fresh
    assert commanded[after].all()


def _service_address(loop):
    return [c.port.getsockname() for c in loop.links.conns]


def test_garbage_and_a_flood_of_unknown_systems_leave_the_service_running():
    sc = load_scenario(THESIS / "2d-run1.toml")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    enc = {}
    rng = np.random.default_rng(1)
    state = {"ticks_after": 0}

    def on_tick(loop, rec):
        t = loop.sim.time_s
        k = round((t - 3.0) * 20)  # 20 ticks from t = 3 s, a small burst each (no socket overflow)
        if 0 <= k < 20:
            for addr in _service_address(loop):
                for _ in range(20):  # garbage, and truncated MAVLink 2 frames
                    n = int(rng.integers(1, 300))
                    sock.sendto(bytes(rng.integers(0, 256, n, dtype=np.uint8)), addr)
                    sock.sendto(b"\xfd\x10\x00\x00" + bytes(5), addr)
                for sysid in range(100 + 5 * k, 105 + 5 * k):  # systems nobody asked for
                    m = enc.setdefault(sysid, mav.MAVLink(None, srcSystem=sysid, srcComponent=1))
                    sock.sendto(m.heartbeat_encode(1, 3, 128, GUIDED, 4).pack(m), addr)
                    pos = m.global_position_int_encode(1000, -353632610, 1491652300, 684000,
                                                       100000, 0, 0, 0, 0)  # fmt: skip
                    sock.sendto(pos.pack(m), addr)
        if t > 4.1 and rec is not None and rec.active.all():
            state["ticks_after"] += 1

    run = fly(sc, FlyOptions(duration_s=8.0, base_port=23760), on_tick=on_tick)
    svc = run.service
    assert state["ticks_after"] > 50  # it kept flying the whole swarm afterwards
    assert sorted(svc.tracks) == [1, 2, 3, 4, 5, 6]  # no ghost joined the swarm
    n_links = len(run.service.links.conns)
    assert svc.counters.unknown_system == 2 * 100 * n_links  # every one dropped and counted
    assert svc.links.counters.dropped["bad data"] >= 20 * 20 * n_links
    assert run.active[-1].all()


def test_with_signing_unsigned_commands_and_telemetry_are_refused(tmp_path):
    sc = load_scenario(THESIS / "2d-run1.toml")
    key = bytes(range(32))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rogue = mav.MAVLink(None, srcSystem=255, srcComponent=190)  # unsigned
    fake_vehicle = mav.MAVLink(None, srcSystem=2, srcComponent=1)  # unsigned
    seen = {}

    def on_tick(loop, rec):
        t = loop.sim.time_s
        if 4.0 <= t < 4.05:
            # an unsigned mode change to aircraft 1, straight to its endpoint
            cmd = rogue.command_long_encode(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, MANUAL, 0, 0,
                                            0, 0, 0)  # fmt: skip
            sock.sendto(cmd.pack(rogue), ("127.0.0.1", 24760))
            # unsigned telemetry claiming aircraft 2 is 5 km away, to the service
            pos = fake_vehicle.global_position_int_encode(10**7, -353000000, 1491000000,
                                                          684000, 100000, 0, 0, 0, 0)  # fmt: skip
            for addr in _service_address(loop):
                sock.sendto(pos.pack(fake_vehicle), addr)
        if t > 5.0 and "mode" not in seen:
            seen["mode"] = loop.runner.autopilots[0].mode
            seen["rejected"] = loop.runner.ignored()["bad_signature"]  # its port counts it
            seen["track2"] = loop.service.tracks[2].fix.position_m.copy()
            seen["truth2"] = loop.sim.state().pos_enu_m[1].copy()

    run = fly(sc, FlyOptions(duration_s=6.0, base_port=24760, signing_key=key), on_tick=on_tick)
    assert seen["mode"] == GUIDED  # the unsigned command was refused
    assert seen["rejected"] >= 1
    assert run.service.links.counters.dropped["bad signature"] >= 1
    assert np.linalg.norm(seen["track2"] - seen["truth2"]) < 5.0  # the fake fix was dropped
    assert run.active[-1].all()  # and the signed links flew the swarm
    assert run.trajectory.t[-1] > 5.0


def test_attitude_strategy_holds_altitude_and_speed_with_the_companions_energy_law():
    # roll + pitch + throttle forced (mask 132): the autopilot holds neither speed nor
    # altitude, so the service's own energy law must
    sc = load_scenario(THESIS / "2d-run1.toml")
    alts, speeds = [], []

    def on_tick(loop, rec):
        st = loop.sim.state()
        alts.append(st.pos_enu_m[:, 2].copy())
        speeds.append(st.airspeed_mps.copy())

    run = fly(sc, FlyOptions(duration_s=25.0, strategy="attitude", base_port=25760),
              on_tick=on_tick)  # fmt: skip
    A, S = np.stack(alts), np.stack(speeds)
    assert np.all(np.abs(A - 100.0) < 8.0)
    assert S[-100:].min() > 9.5  # never near the 8.8 m/s stall
    assert S[-100:].max() < 14.0
    assert run.trajectory.min_distance_step > sc.agent.wingspan
    assert run.service.counters.ticks > 400


def test_companion_mode_commands_only_its_own_vehicle_and_hears_the_others():
    sc = load_scenario(THESIS / "2d-run1.toml")
    modes = {}

    def on_tick(loop, rec):
        if loop.sim.time_s < 0.1:  # vehicles 1 and 2 are guided by companions of their own
            loop.runner.autopilots[0].set_mode(GUIDED)
            loop.runner.autopilots[1].set_mode(GUIDED)
        modes["last"] = [ap.mode for ap in loop.runner.autopilots]

    run = fly(sc, FlyOptions(duration_s=6.0, base_port=27760, vehicle=3), on_tick=on_tick)
    LOITER = 12
    assert modes["last"] == [GUIDED, GUIDED, GUIDED, LOITER, LOITER, LOITER]
    assert run.active[-20:].all()  # every vehicle's telemetry is heard
    rec = run.service.last_record
    assert rec.commanded.tolist() == [False, False, True, False, False, False]
    # the guided ones fly the law together; the loitering ones are obstacles to them
    assert rec.member.tolist() == [True, True, True, False, False, False]
    assert rec.obstacle.tolist() == [False, False, False, True, True, True]
    assert (rec.degree[:3] == 2).all()
