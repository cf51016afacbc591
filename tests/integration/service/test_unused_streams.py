"""The service asks each vehicle to stop, on its own link, the streams it does not use
(SET_MESSAGE_INTERVAL -1), over real UDP on loopback.

ArduPlane SITL streams some 27 unused messages at 1 Hz on a companion's link after the
service's requests, PX4 SITL's onboard link some 270 a second; both stop each on that link
only when asked (docs/design/flight.md). Here the vehicle is first a scripted peer (real
sockets, pymavlink) that accepts, refuses or ignores the requests as an autopilot may, then
``flight_sim``'s aircraft flown by ``fly``, with a ground-station link beside the service's.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flight_sim.mavlink_endpoint import (
    ATTITUDE_TARGET,
    GLOBAL_POSITION_INT,
    GPS_RAW_INT,
    MISSION_CURRENT,
    SYS_STATUS,
    SYSTEM_TIME,
)
from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.fly import ClosedLoop, FlyOptions
from swarm_guidance.service.service import UNUSED_TRIES, GuidanceService, ServiceConfig
from tests.integration.service.scripted_vehicle import ORIGIN, THESIS, scripted_vehicle

pytestmark = pytest.mark.timeout(180)

STEP_S = 0.01  # the service clock per round
SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
WIND = mavlink2.MAVLINK_MSG_ID_WIND
AHRS = mavlink2.MAVLINK_MSG_ID_AHRS
TIMESYNC = mavlink2.MAVLINK_MSG_ID_TIMESYNC
SYS = mavlink2.MAVLINK_MSG_ID_SYS_STATUS
PRESSURE = mavlink2.MAVLINK_MSG_ID_SCALED_PRESSURE
VIBRATION = mavlink2.MAVLINK_MSG_ID_VIBRATION
LATE_S = 1.5  # the vehicle's answer to a request to stop VIBRATION comes this late


def _peer_messages(tx: mavlink2.MAVLink, boot: int, k: int, on: set[int]) -> list[object]:
    """What the scripted vehicle sends at round ``k``: HEARTBEAT at 1 Hz, its position at
    25 Hz, and each stream still ``on`` (WIND at 1 Hz, SYS_STATUS at 5 Hz, AHRS at 2 Hz,
    SCALED_PRESSURE at 25 Hz, VIBRATION at 2 Hz, TIMESYNC at 1 Hz: a time-sync request, no
    stream)."""
    out: list[object] = []
    if k % 100 == 0:
        out.append(tx.heartbeat_encode(1, 3, 1 | 128, 15, 4))
        if WIND in on:
            out.append(tx.wind_encode(90.0, 3.0, 0.0))
        if TIMESYNC in on:
            out.append(tx.timesync_encode(0, boot * 1000))
    if k % 4 == 0 and PRESSURE in on:
        out.append(tx.scaled_pressure_encode(boot, 1000.0, 0.0, 2000))
    if k % 4 == 0:
        out.append(tx.global_position_int_encode(boot, -353632610, 1491652300, 684000,
                                                 100000, 1500, 0, 0, 0))  # fmt: skip
    if k % 20 == 0 and SYS in on:
        out.append(tx.sys_status_encode(0, 0, 0, 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0))
    if k % 50 == 0 and AHRS in on:
        out.append(tx.ahrs_encode(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    if k % 50 == 25 and VIBRATION in on:
        out.append(tx.vibration_encode(boot * 1000, 0.1, 0.1, 0.1, 0, 0, 0))
    return out


_Stops = list[tuple[float, int, float]]


def _fly_peer(seconds: float = 12.0, vehicle: int | None = None,
              ) -> tuple[_Stops, list[str], GuidanceService, set[int]]:  # fmt: skip
    """One scripted vehicle that accepts every interval it is asked for, stops WIND when
    asked, stops SCALED_PRESSURE with two of them still on their way before its answer,
    refuses (DENIED) to stop SYS_STATUS, accepts the request for AHRS but goes on sending
    it, and refuses to stop VIBRATION LATE_S after each request. Returns the stop requests
    (service time, message id, interval), every other request kind seen, the service, and
    the streams still on at the end; the service releases the vehicle at the end."""
    v = scripted_vehicle(stop_unused_streams=True, vehicle=vehicle)
    service, links, clock, sock, to, tx = v.service, v.links, v.clock, v.sock, v.to, v.tx
    gimbal = mavlink2.MAVLink(None, srcSystem=1, srcComponent=154)
    on = {WIND, SYS, AHRS, PRESSURE, VIBRATION, TIMESYNC}
    stops: list[tuple[float, int]] = []
    others: list[str] = []
    late: list[tuple[float, bytes]] = []  # answers still to send: (service time, frame)
    k = 0
    try:
        while clock[0] < 100.0 + seconds:
            clock[0] += STEP_S
            k += 1
            msgs = [bytes(m.pack(tx)) for m in _peer_messages(tx, round(clock[0] * 1000), k, on)]
            if k % 10 == 0:  # the same vehicle's gimbal, and the streams the service uses
                msgs.append(bytes(gimbal.mount_status_encode(1, 1, 0, 0, 0).pack(gimbal)))
                msgs.append(bytes(tx.attitude_encode(round(clock[0] * 1000), 0.1, 0.0, 1.0,
                                                     0.0, 0.0, 0.0).pack(tx)))  # fmt: skip
                msgs.append(bytes(tx.vfr_hud_encode(15.0, 15.0, 90, 50, 100.0, 0.0).pack(tx)))
            msgs += [frame for t, frame in late if t <= clock[0]]
            late = [(t, frame) for t, frame in late if t > clock[0]]
            if msgs:  # sent, and polled until the service has taken every one
                want = sum(links.counters.received.values()) + len(msgs)
                sock.sendto(b"".join(msgs), to)
                deadline = time.monotonic() + 5.0
                while sum(links.counters.received.values()) < want:
                    assert time.monotonic() < deadline, "telemetry never arrived"
                    service.poll()
                    time.sleep(0.0002)
            service.tick()
            if clock[0] >= 100.0 + seconds:
                service.release()  # sets what it stopped back to the defaults
            while True:
                try:
                    got = sock.recv(65535)
                except BlockingIOError:
                    break
                for m in mavlink2.MAVLink(None).parse_buffer(got) or []:
                    if m.get_type() == "COMMAND_LONG" and m.command == SET_MESSAGE_INTERVAL:
                        msg_id, interval = int(m.param1), m.param2
                        result, before = 0, b""
                        if interval <= 0:
                            stops.append((clock[0], msg_id, interval))
                        if interval < 0:
                            if msg_id == SYS:
                                result = 2  # DENIED
                            elif msg_id in (WIND, PRESSURE):
                                on.discard(msg_id)
                            if msg_id == PRESSURE:  # sent before the request was taken
                                boot = round(clock[0] * 1000)
                                before = 2 * bytes(tx.scaled_pressure_encode(
                                    boot, 1000.0, 0.0, 2000).pack(tx))  # fmt: skip
                        ack = bytes(tx.command_ack_encode(m.command, result).pack(tx))
                        if interval < 0 and msg_id == VIBRATION:
                            late.append((clock[0] + LATE_S, bytes(
                                tx.command_ack_encode(m.command, 2).pack(tx))))  # fmt: skip
                            continue
                        want = sum(links.counters.received.values()) + 1 + (len(before) > 0) * 2
                        sock.sendto(before + ack, to)
                        deadline = time.monotonic() + 5.0
                        while sum(links.counters.received.values()) < want:
                            assert time.monotonic() < deadline, "the answer never arrived"
                            service.poll()
                            time.sleep(0.0002)
                    elif m.get_type() != "HEARTBEAT":
                        others.append(m.get_type())
    finally:
        v.close()
    return stops, others, service, on


def test_unused_streams_are_asked_to_stop_once_each_and_a_refusal_leaves_one_on():
    stops, others, service, on = _fly_peer()
    st = service._streams[1]
    asked = [msg_id for _, msg_id, interval in stops if interval < 0]
    # only the autopilot's streams the service does not use: never its own (ATTITUDE,
    # VFR_HUD, the position, HEARTBEAT), TIMESYNC or the gimbal's MOUNT_STATUS
    assert set(asked) == {WIND, SYS, AHRS, PRESSURE, VIBRATION}
    assert asked.count(WIND) == 1  # accepted, and it stopped
    assert asked.count(PRESSURE) == 1  # what came before the answer is no sign it goes on
    assert asked.count(SYS) == 1  # refused: left on, not asked again
    assert asked.count(AHRS) == UNUSED_TRIES  # accepted, but it kept coming
    # answered too late to be told from any other answer: asked again, then left on
    assert asked.count(VIBRATION) == UNUSED_TRIES
    assert on == {SYS, AHRS, VIBRATION, TIMESYNC}
    assert st.kept == {SYS, AHRS, VIBRATION}
    # one request at a time, each after the telemetry was confirmed
    times = [t for t, _, interval in stops if interval < 0]
    assert st.confirmed
    assert times[0] >= st.confirmed_s
    assert len(set(times)) == len(times)
    # a refused stop, even one answered late, is not a refused interval: no groups
    assert not st.groups
    assert "REQUEST_DATA_STREAM" not in others
    notes = [e.text for e in service.control.events if e.kind == "streams"]
    assert any("SYS_STATUS not stopped: DENIED" in t for t in notes)
    assert any(t.startswith(f"AHRS still comes after {UNUSED_TRIES} requests") for t in notes)
    # at release, every stream asked to stop and not refused goes back to its default
    restored = sorted(msg_id for _, msg_id, interval in stops if interval == 0)
    assert restored == sorted({WIND, PRESSURE, AHRS, VIBRATION})


PORTS = {"ardupilot": (35760, 35765), "px4": (36760, 36765)}


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_flown_aircraft_stop_the_unused_streams_on_the_service_link_only(autopilot):
    """``fly`` against flight_sim's aircraft, each with a ground-station link: after 8 s the
    service's link of every aircraft streams only what the service uses, at its rates, and
    nothing unused arrives any more; the ground-station links keep their own defaults."""
    unused = {SYS_STATUS, GPS_RAW_INT, SYSTEM_TIME} | (
        {MISSION_CURRENT} if autopilot == "ardupilot" else {ATTITUDE_TARGET})
    base, gcs_base = PORTS[autopilot]
    opts = FlyOptions(autopilot=autopilot, strategy="tecs" if autopilot == "ardupilot" else
                      "attitude", base_port=base, gcs_base_port=gcs_base, tlog=False)  # fmt: skip
    loop = ClosedLoop(load_scenario(THESIS / "3d-run1.toml"), opts)
    try:
        loop.run(8.0)
        for ep, gcs in zip(loop.runner.endpoints, loop.runner.gcs_endpoints, strict=True):
            for m in unused:
                assert ep.interval_s[m] == math.inf, m
                assert gcs.interval_s[m] == gcs.default_interval_s[m], m
            assert ep.interval_s[GLOBAL_POSITION_INT] == pytest.approx(1 / 25)
        got = dict(loop.service.links.counters.received)
        loop.run(3.0)
        later = loop.service.links.counters.received
        for m in unused:
            name = mavlink2.mavlink_map[m].msgname
            assert later[name] == got.get(name, 0), name
        assert later["GLOBAL_POSITION_INT"] > got["GLOBAL_POSITION_INT"]
        assert loop.service.counters.refusals == 0
        assert not any(st.groups for st in loop.service._streams.values())
    finally:
        loop.close()


def test_flown_aircraft_keep_their_streams_when_told_to():
    """``stop_unused_streams=False``: no stop request, every default stream still on."""
    opts = FlyOptions(base_port=40760, tlog=False, stop_unused_streams=False)
    loop = ClosedLoop(load_scenario(THESIS / "3d-run1.toml"), opts)
    try:
        loop.run(6.0)
        for ep in loop.runner.endpoints:
            for m in (SYS_STATUS, GPS_RAW_INT, SYSTEM_TIME, MISSION_CURRENT):
                assert ep.interval_s[m] == ep.default_interval_s[m] == 1.0, m
        assert all(not st.stop_asked for st in loop.service._streams.values())
    finally:
        loop.close()


def test_no_stop_request_to_a_vehicle_the_service_may_not_command():
    stops, _, _, on = _fly_peer(seconds=6.0, vehicle=2)
    assert stops == []
    assert WIND in on


def test_no_stop_requests_with_an_uplink_budget():
    sc = load_scenario(THESIS / "3d-run1.toml")
    with pytest.raises(ValueError, match="unbudgeted uplink"):
        ServiceConfig(params=sc.params, waypoints_m=np.array([[0.0, 600.0, 120.0]]),
                      origin=ORIGIN, informed=frozenset({1}), stop_unused_streams=True,
                      uplink_bytes_per_s=5700.0)  # fmt: skip
