"""How the service asks a vehicle for its telemetry, over real UDP on loopback: the message
intervals first (exactly the messages it uses), and the REQUEST_DATA_STREAM groups (which
bring every message in them) only when the intervals are refused or bring no position rate.

The vehicle is a scripted peer that answers the requests by a policy and sends its position
at 1 Hz until one of them works, then at 25 Hz. ArduPlane and PX4 both honour the intervals
(docs/service.md); the two other policies stand in for autopilots that know only the groups,
which cannot run here.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarm_guidance.service.service import GuidanceService
from tests.integration.service.scripted_vehicle import scripted_vehicle

pytestmark = pytest.mark.timeout(120)

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"
ORIGIN = (-35.363261, 149.165230, 584.0)
STEP_S = 0.01  # the service clock per round: position at 25 Hz is every fourth round
SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL


def _fly(policy: str, seconds: float = 6.0) -> tuple[list[tuple[float, str]], GuidanceService]:
    """The service's requests to one vehicle (service time, "interval" or "group") under a
    vehicle ``policy``: "intervals" (accepted), "refused" (UNSUPPORTED, groups work) or
    "silent" (no answer, groups work)."""
    v = scripted_vehicle()
    service, links, clock, sock, to, tx = v.service, v.links, v.clock, v.sock, v.to, v.tx
    fast, requests, k = False, [], 0
    try:
        while clock[0] < 100.0 + seconds:
            clock[0] += STEP_S
            k += 1
            if k % (4 if fast else 100) == 0:
                boot = round(clock[0] * 1000)
                data = b"".join(bytes(m.pack(tx)) for m in (
                    tx.heartbeat_encode(1, 3, 1 | 128, 15, 4),
                    tx.global_position_int_encode(boot, -353632610, 1491652300, 684000,
                                                  100000, 1500, 0, 0, 0),
                ))  # fmt: skip
                seen = links.counters.received["GLOBAL_POSITION_INT"]
                sock.sendto(data, to)
                deadline = time.monotonic() + 5.0
                while links.counters.received["GLOBAL_POSITION_INT"] == seen:
                    assert time.monotonic() < deadline, "telemetry never arrived"
                    service.poll()
                    time.sleep(0.0002)
            service.tick()
            while True:
                try:
                    got = sock.recv(65535)
                except BlockingIOError:
                    break
                parser = mavlink2.MAVLink(None)
                for m in parser.parse_buffer(got) or []:
                    if m.get_type() == "REQUEST_DATA_STREAM":
                        requests.append((clock[0], "group"))
                        fast = fast or m.req_stream_id == mavlink2.MAV_DATA_STREAM_POSITION
                    elif m.get_type() == "COMMAND_LONG" and m.command == SET_MESSAGE_INTERVAL:
                        requests.append((clock[0], "interval"))
                        if policy == "intervals":
                            fast = True
                        if policy != "silent":
                            result = 0 if policy == "intervals" else 3  # ACCEPTED, UNSUPPORTED
                            sock.sendto(bytes(tx.command_ack_encode(m.command, result).pack(tx)),
                                        to)  # fmt: skip
    finally:
        v.close()
    return requests, service


def test_intervals_alone_when_they_work():
    requests, service = _fly("intervals")
    assert [kind for _, kind in requests] == ["interval"] * 3  # one request, no group
    assert service._streams[1].confirmed


def test_the_groups_at_once_when_the_intervals_are_refused():
    requests, service = _fly("refused")
    first = requests[0][0]
    groups = [t for t, kind in requests if kind == "group"]
    assert len(groups) >= 3
    assert groups[0] - first <= 0.05  # the refusal answered within a tick or two
    assert service._streams[1].confirmed


def test_the_groups_from_the_second_try_when_nothing_answers():
    requests, service = _fly("silent")
    first = requests[0][0]
    firsts = [kind for t, kind in requests if t == first]
    assert firsts == ["interval"] * 3
    later = [kind for t, kind in requests if t > first]
    assert later[:6].count("group") == 3  # the next try asks for both
    assert service._streams[1].confirmed
