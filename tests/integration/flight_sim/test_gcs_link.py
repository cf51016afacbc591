"""Each aircraft's ground-station link: a second MAVLink endpoint on the same autopilot, as
ArduPlane SITL's second serial port, over real UDP sockets on 127.0.0.1.

``fc`` is a client on the first link (where the guidance service flies the aircraft), ``gcs``
one on the ground-station link of the same aircraft, playing the pilot. Both use the same
system and component ids, so whatever reaches only one of them was routed by link.
"""

from __future__ import annotations

import math
import os
import random
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pymap3d
import pytest

from flight_sim import cli
from flight_sim.autopilot import SEVERITY_CRITICAL, SEVERITY_INFO
from flight_sim.errors import ConfigError
from flight_sim.runner import RunnerConfig, SwarmRunner
from flight_sim.sim import FlightSim
from mission import protocol
from mission.frames import euler_to_quaternion
from mission.model import MissionItem
from tests.integration.flight_sim.mavclient import Client, free_base_port, mav, mavutil, swarm

pytestmark = pytest.mark.timeout(120)

GUIDED, LOITER, AUTO, RTL = 15, 12, 10, 11
ROOT = Path(__file__).resolve().parents[3]


def free_gcs_base_port(n: int) -> int:
    """A base port ending in 2 (SITL's SERIAL1 is 5762 + 10 i) whose ``n`` ports ``base +
    10 i`` are free: never one of the first links' ports, which end in 0."""
    for _ in range(50):
        base = random.randrange(30000, 60000, 10) + 2
        socks = []
        try:
            for i in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + 10 * i))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free UDP ports on 127.0.0.1")


@contextmanager
def gcs_swarm(n: int = 1, key: bytes | None = None, **config: Any) -> Iterator[SwarmRunner]:
    with swarm(n, key=key, gcs_base_port=free_gcs_base_port(n), **config) as runner:
        yield runner


class GcsClient(Client):
    """The lock-step client of ``mavclient``, on aircraft ``index``'s ground-station link."""

    def __init__(self, runner: SwarmRunner, index: int = 0, key: bytes | None = None) -> None:
        super().__init__(runner, index, key, gcs=True)


def acks(msgs: list[Any], command: int) -> list[Any]:
    return [m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == command]


def roll_of(q: list[float]) -> float:
    w, x, y, z = q
    return math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))


def test_runner_has_one_gcs_endpoint_per_aircraft_on_gcs_base_port_plus_10_i() -> None:
    with gcs_swarm(3) as runner:
        base = runner.config.gcs_base_port
        assert base is not None
        assert [ep.address for ep in runner.gcs_endpoints] == [
            ("127.0.0.1", base + 10 * i) for i in range(3)
        ]
        for ep, gcs, ap in zip(runner.endpoints, runner.gcs_endpoints, runner.autopilots,
                               strict=True):  # fmt: skip
            assert ep.ap is ap
            assert gcs.ap is ap
            assert gcs.mission is ep.mission  # one mission per aircraft
    with swarm(1) as runner:
        assert runner.gcs_endpoints == []


def test_gcs_ports_that_overlap_the_first_links_are_refused_and_nothing_stays_bound() -> None:
    base = free_base_port(2)
    sim = FlightSim(2)
    with pytest.raises(ConfigError, match="overlap"):
        SwarmRunner(sim, RunnerConfig(base_port=base, gcs_base_port=base + 10))
    with pytest.raises(ConfigError):
        SwarmRunner(sim, RunnerConfig(base_port=base, gcs_base_port=65530))
    runner = SwarmRunner(sim, RunnerConfig(base_port=base))  # the ports were released
    assert len(runner.open_gcs_links(free_gcs_base_port(2))) == 2
    with pytest.raises(ConfigError, match="open already"):
        runner.open_gcs_links(free_gcs_base_port(2))
    runner.close()


def test_a_mode_set_on_the_gcs_link_is_acked_there_only_and_seen_on_both_links() -> None:
    with gcs_swarm() as runner:
        fc, gcs = Client(runner), GcsClient(runner)
        ack = gcs.set_mode(RTL)
        assert ack is not None
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        got = fc.advance(1.5)  # also drains what reached fc while gcs waited for its ACK
        assert acks(got, mav.MAV_CMD_DO_SET_MODE) == []
        assert RTL in [m.custom_mode for m in fc.of("HEARTBEAT", got)]
        assert runner.autopilots[0].mode == RTL
        # SET_MODE, as older ground stations send it: the ACK names the message id.
        gcs.conn.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LOITER)
        got_gcs = gcs.advance(1.2)
        assert acks(got_gcs, mav.MAVLINK_MSG_ID_SET_MODE)[-1].result == mav.MAV_RESULT_ACCEPTED
        got = fc.advance(0.0)
        assert acks(got, mav.MAVLINK_MSG_ID_SET_MODE) == []
        assert fc.of("HEARTBEAT", got)[-1].custom_mode == LOITER
        assert gcs.of("HEARTBEAT", got_gcs)[-1].custom_mode == LOITER
        # And the other way round: the first link's commands are acked on the first link.
        assert fc.set_mode(GUIDED).result == mav.MAV_RESULT_ACCEPTED
        assert acks(gcs.advance(0.0), mav.MAV_CMD_DO_SET_MODE) == []
        fc.close()
        gcs.close()


def test_the_first_links_guided_setpoints_stop_being_honoured_after_a_gcs_mode_change() -> None:
    with gcs_swarm() as runner:
        fc, gcs = Client(runner), GcsClient(runner)
        ap = runner.autopilots[0]
        fc.set_mode(GUIDED)
        # Bank against the loiter direction, so that RTL's orbit cannot look like it.
        bank = -ap.loiter_direction * math.radians(35.0)
        q = euler_to_quaternion(bank, 0.0, 0.0)

        def fly_setpoints(seconds: float) -> list[Any]:
            got: list[Any] = []
            for _ in range(round(seconds / 0.1)):
                fc.conn.mav.set_attitude_target_send(0, 1, 1, 198, q, 0, 0, 0, 0.5)
                got += fc.advance(0.1)
            return got

        got = fly_setpoints(3.0)
        assert ap.roll.active(runner.sim.time_s)
        assert roll_of(fc.of("ATTITUDE_TARGET", got)[-1].q) == pytest.approx(bank, abs=0.01)
        assert math.degrees(runner.sim.state().roll_rad[0]) == pytest.approx(
            math.degrees(bank), abs=4.0
        )
        assert gcs.set_mode(RTL).result == mav.MAV_RESULT_ACCEPTED
        got = fly_setpoints(3.0)  # the companion goes on sending its setpoints
        assert ap.mode == RTL
        assert not ap.roll.active(runner.sim.time_s)
        assert runner.sim.lateral_mode[0] == 2  # orbiting ...
        assert ap.loiter_en_m == (0.0, 0.0)  # ... home
        targets = [roll_of(m.q) for m in fc.of("ATTITUDE_TARGET", got)[-10:]]
        assert all(abs(t - bank) > math.radians(20.0) for t in targets)
        assert [m.custom_mode for m in fc.of("HEARTBEAT", got)][-1] == RTL
        fc.close()
        gcs.close()


def test_a_failsafe_reaches_both_links_as_a_critical_statustext() -> None:
    with gcs_swarm() as runner:
        fc, gcs = Client(runner), GcsClient(runner)
        ap = runner.autopilots[0]
        assert ap.failsafe(RTL, "GCS") == mav.MAV_RESULT_ACCEPTED
        assert ap.mode == RTL
        got_fc = fc.advance(1.2)
        got_gcs = gcs.advance(0.0)
        for got in (got_fc, got_gcs):
            texts = [m for m in got if m.get_type() == "STATUSTEXT"]
            assert [(m.severity, m.text) for m in texts] == [
                (mav.MAV_SEVERITY_CRITICAL, "Failsafe: GCS, changing mode to RTL")
            ]
            assert [m.custom_mode for m in got if m.get_type() == "HEARTBEAT"][-1] == RTL
        assert SEVERITY_CRITICAL == mav.MAV_SEVERITY_CRITICAL
        # AUTO without a mission cannot be entered: the text says so; unknown modes raise.
        assert ap.failsafe(AUTO, "battery") == mav.MAV_RESULT_FAILED
        fc.advance(0.1)
        assert fc.last("STATUSTEXT").text == "Failsafe: battery, cannot change mode to AUTO"
        with pytest.raises(ConfigError):
            ap.failsafe(99, "nothing")
        fc.close()
        gcs.close()


def test_ordinary_texts_stay_info_and_mission_items_reached_reach_both_links() -> None:
    with gcs_swarm() as runner:
        fc, gcs = Client(runner), GcsClient(runner)
        ap, sim = runner.autopilots[0], runner.sim
        st = sim.state()
        ahead = st.pos_enu_m[0, :2] + 5.0 * st.vel_enu_mps[0, :2] / st.airspeed_mps[0]
        lat, lon, _ = pymap3d.enu2geodetic(ahead[0], ahead[1], 0.0, *sim.home)
        home = (16, 0, (0, 0, 0, 0, *sim.home))
        ap.load_mission([home, (16, 3, (0, 0, 0, 0, lat, lon, 100.0))])  # one waypoint, 5 m on
        assert ap.set_mode(AUTO) == mav.MAV_RESULT_ACCEPTED
        got_fc = fc.advance(2.0)
        got_gcs = gcs.advance(0.0)
        for got in (got_fc, got_gcs):
            assert [m.seq for m in got if m.get_type() == "MISSION_ITEM_REACHED"] == [1]
            texts = [(m.severity, m.text) for m in got if m.get_type() == "STATUSTEXT"]
            assert texts == [(SEVERITY_INFO, "Mission complete, changing mode to RTL")]
        fc.close()
        gcs.close()


def test_a_mode_change_goes_out_in_a_heartbeat_on_both_links_at_once() -> None:
    with gcs_swarm() as runner:
        fc, gcs = Client(runner), GcsClient(runner)
        for _ in range(100):  # just after a scheduled beat: the next is ~1 s away
            if fc.of("HEARTBEAT", fc.advance(0.02)):
                break
        gcs.advance(0.0)
        assert gcs.set_mode(RTL).result == mav.MAV_RESULT_ACCEPTED  # 0.05 s
        assert [m.custom_mode for m in fc.of("HEARTBEAT", fc.advance(0.0))] == [RTL]
        assert RTL in [m.custom_mode for m in gcs.of("HEARTBEAT", gcs.inbox[-10:])]
        fc.close()
        gcs.close()


def test_stream_rates_and_packet_sequences_are_each_links_own() -> None:
    with gcs_swarm() as runner:
        fc, gcs = Client(runner), GcsClient(runner)
        att, pos = mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
        cmd = mav.MAV_CMD_SET_MESSAGE_INTERVAL
        assert gcs.command_long(cmd, att, 20000).result == mav.MAV_RESULT_ACCEPTED  # 50 Hz
        gcs.conn.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_POSITION, 0, 0)  # off
        fc.command_long(cmd, mav.MAVLINK_MSG_ID_VFR_HUD, -1)  # off on the first link only
        fc.advance(0.1)
        gcs.advance(0.0)
        got_fc = fc.advance(2.0)
        got_gcs = gcs.advance(0.0)
        assert 18 <= len(fc.of("ATTITUDE", got_fc)) <= 22
        assert 95 <= len(gcs.of("ATTITUDE", got_gcs)) <= 105
        assert 18 <= len(fc.of("GLOBAL_POSITION_INT", got_fc)) <= 22
        assert gcs.of("GLOBAL_POSITION_INT", got_gcs) == []
        assert fc.of("VFR_HUD", got_fc) == []
        assert 18 <= len(gcs.of("VFR_HUD", got_gcs)) <= 22
        assert 1 <= len(fc.of("HEARTBEAT", got_fc)) <= 3
        assert 1 <= len(gcs.of("HEARTBEAT", got_gcs)) <= 3
        ep, gep = runner.endpoints[0], runner.gcs_endpoints[0]
        assert ep.interval_s[att] == pytest.approx(0.1)
        assert gep.interval_s[att] == pytest.approx(0.02)
        assert ep.interval_s[pos] == pytest.approx(0.1)
        assert gep.interval_s[pos] == math.inf
        # Each link numbers its own packets: neither client sees a gap.
        assert fc.conn.mav_loss == 0
        assert gcs.conn.mav_loss == 0
        fc.close()
        gcs.close()


def test_gcs_stream_rate_sets_the_gcs_links_default_rate() -> None:
    with gcs_swarm(gcs_stream_rate_hz=4.0) as runner:
        fc, gcs = Client(runner), GcsClient(runner)
        got_fc = fc.advance(2.0)
        got_gcs = gcs.advance(0.0)
        assert 18 <= len(fc.of("ATTITUDE", got_fc)) <= 22
        assert 7 <= len(gcs.of("ATTITUDE", got_gcs)) <= 9
        # SET_MESSAGE_INTERVAL 0 restores the link's own default.
        assert gcs.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE,
                                0).result == 0  # fmt: skip
        assert runner.gcs_endpoints[0].interval_s[mav.MAVLINK_MSG_ID_ATTITUDE] == 0.25
        fc.close()
        gcs.close()


def test_a_sysid_set_over_one_link_is_used_on_both() -> None:
    with gcs_swarm() as runner:
        fc, gcs = Client(runner), GcsClient(runner)
        gcs.conn.mav.param_set_send(1, 1, b"SYSID_THISMAV", 7.0, mav.MAV_PARAM_TYPE_REAL32)
        gcs.advance(0.2)
        got_fc = fc.advance(1.2)
        got_gcs = gcs.advance(0.0)
        assert {m.get_srcSystem() for m in fc.of("HEARTBEAT", got_fc)[-1:]} == {7}
        assert {m.get_srcSystem() for m in gcs.of("HEARTBEAT", got_gcs)[-1:]} == {7}
        fc.target = 7
        assert fc.set_mode(GUIDED).result == mav.MAV_RESULT_ACCEPTED
        fc.close()
        gcs.close()


def test_signing_holds_on_the_gcs_link_with_its_own_link_id() -> None:
    key = os.urandom(32)
    with gcs_swarm(key=key) as runner:
        ap = runner.autopilots[0]
        plain = GcsClient(runner)
        assert plain.set_mode(RTL) is None
        assert ap.mode == LOITER
        assert ap.counters.rejected_signature >= 1
        plain.close()
        gcs, fc = GcsClient(runner, key=key), Client(runner, key=key)
        assert gcs.set_mode(RTL).result == mav.MAV_RESULT_ACCEPTED
        assert ap.mode == RTL
        got_gcs = gcs.advance(0.5)
        got_fc = fc.advance(0.0)
        assert got_gcs
        assert got_fc
        assert all(m._signed and m.get_link_id() == 1 for m in got_gcs)
        assert all(m._signed and m.get_link_id() == 0 for m in got_fc)
        gcs.close()
        fc.close()


def test_a_mission_uploaded_on_the_gcs_link_is_the_one_downloaded_on_the_first() -> None:
    home = (47.397742, 8.545594, 488.0)

    def waypoint(east: float, north: float) -> MissionItem:
        lat, lon, _ = pymap3d.enu2geodetic(east, north, 0.0, *home)
        return MissionItem(16, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, (0, 0, 0, 0, lat, lon, 100.0))

    items = [MissionItem(16, mav.MAV_FRAME_GLOBAL, (0, 0, 0, 0, *home)), waypoint(250.0, 0.0),
             waypoint(250.0, 250.0)]  # fmt: skip
    with gcs_swarm(speedup=5.0) as runner:
        thread = threading.Thread(target=runner.run, kwargs={"duration_s": 200.0}, daemon=True)
        thread.start()
        conns = [
            mavutil.mavlink_connection(f"udpout:127.0.0.1:{ep.address[1]}", source_system=255,
                                       source_component=190)
            for ep in (runner.gcs_endpoints[0], runner.endpoints[0])
        ]  # fmt: skip
        try:
            for c in conns:
                c.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            protocol.upload(conns[0], 1, items)
            assert protocol.download(conns[1], 1) == [protocol.wire_item(it) for it in items]
            assert len(runner.autopilots[0].mission) == 3
        finally:
            runner.stop()
            thread.join(10.0)
            for c in conns:
                c.close()


def test_cli_gcs_option() -> None:
    args = cli.build_parser().parse_args(["--gcs", "5762"])
    assert args.gcs == 5762
    assert cli.build_parser().parse_args([]).gcs is None
    assert "PORT + 10 i" in cli.build_parser().format_help()
    base = free_base_port(2)
    assert cli.main(["--count", "2", "--base-port", str(base), "--gcs", str(base + 10),
                     "--duration", "0", "--quiet"]) == 2  # fmt: skip


def test_cli_serves_a_gcs_link_per_aircraft() -> None:
    base, gcs_base = free_base_port(2), free_gcs_base_port(2)
    proc = subprocess.Popen(
        [sys.executable, "-m", "flight_sim.cli", "--count", "2", "--base-port", str(base),
         "--gcs", str(gcs_base), "--speedup", "4", "--duration", "20", "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
    )  # fmt: skip
    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{gcs_base + 10}", source_system=255, source_component=190
    )
    heartbeat, ack = None, None
    deadline = time.monotonic() + 30.0
    try:
        while proc.poll() is None and time.monotonic() < deadline and ack is None:
            if heartbeat is None:
                conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = conn.recv_match(type=["HEARTBEAT", "COMMAND_ACK"], blocking=True, timeout=0.2)
            if m is not None and m.get_type() == "HEARTBEAT" and heartbeat is None:
                heartbeat = m
                conn.mav.command_long_send(2, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, RTL,
                                           0, 0, 0, 0, 0)  # fmt: skip
            elif m is not None and m.get_type() == "COMMAND_ACK":
                ack = m
        proc.terminate()
        stdout, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
        conn.close()
    assert heartbeat is not None, stdout
    assert heartbeat.get_srcSystem() == 2  # aircraft 2 on gcs_base + 10
    assert ack is not None, stdout
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert f"ground-station links on {gcs_base}..{gcs_base + 10}" in stdout


def test_closed_loop_serves_the_gcs_links_and_a_cut_leaves_them_up() -> None:
    from swarm_guidance.scenario import load_scenario
    from swarm_guidance.service.fly import ClosedLoop, FlyOptions

    sc = load_scenario(ROOT / "scenarios" / "thesis" / "2d-run1.toml")
    n = sc.n_agents
    loop = ClosedLoop(sc, FlyOptions(base_port=free_base_port(n), tlog=False))
    conn = None
    try:
        links = loop.runner.open_gcs_links(free_gcs_base_port(n))
        conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{links[0].address[1]}", source_system=255, source_component=190
        )
        conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)

        def drain() -> list[Any]:
            got = []
            while (m := conn.recv_match(blocking=True, timeout=0.05)) is not None:
                got.append(m)
            return got

        conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        loop.run(0.5)
        # the pilot's own rate (the link streams at ArduPlane's 1 Hz until asked)
        conn.mav.command_long_send(
            1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
            1e5, 0, 0, 0, 0, 0,
        )  # fmt: skip
        loop.run(1.5)
        assert [m for m in drain() if m.get_type() == "HEARTBEAT"]
        loop.cut.add(0)  # the service loses aircraft 1; its pilot does not
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, RTL, 0, 0, 0, 0, 0)
        loop.run(2.0)
        got = drain()
        assert [m.result for m in acks(got, mav.MAV_CMD_DO_SET_MODE)] == [0]
        assert [m.custom_mode for m in got if m.get_type() == "HEARTBEAT"][-1] == RTL
        assert len([m for m in got if m.get_type() == "GLOBAL_POSITION_INT"]) >= 15
        assert loop.runner.autopilots[0].mode == RTL
    finally:
        if conn is not None:
            conn.close()
        loop.close()
