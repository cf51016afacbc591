"""MavLinks.prefetch decodes early what poll would decode at once, over real UDP on loopback:
the messages poll then returns, their order, and every counter are the same as a poll of
the same datagrams alone, bad ones included."""

from __future__ import annotations

import os
import socket
import time
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarm_guidance.service.link import MavLinks

pytestmark = pytest.mark.timeout(60)


def _datagrams(sysid: int, burst: int) -> list[bytes]:
    """Telemetry of one aircraft as it arrives: frames alone and several to a datagram,
    a datagram of garbage and one cut short."""
    tx = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    out = []
    for k in range(4):
        t = 1000 * burst + 50 * k
        gpi = tx.global_position_int_encode(t, -353632610 + k, 1491652300, 684000, 100000,
                                            1500, -20, 5, 9000).pack(tx)  # fmt: skip
        tx.seq = (tx.seq + 1) % 256
        att = tx.attitude_encode(t, 0.1 * k, 0.0, 1.0, 0.0, 0.0, 0.0).pack(tx)
        tx.seq = (tx.seq + 1) % 256
        out += [gpi + att, tx.vfr_hud_encode(15.0 + k, 15.0, 90, 40, 684.0, 0.1).pack(tx)]
        tx.seq = (tx.seq + 1) % 256
    out += [b"\xfd\x09not a frame at all", gpi[:-4]]
    return out


def _links(n: int) -> tuple[MavLinks, list[tuple[str, int]]]:
    links = MavLinks(["udpin:127.0.0.1:0"] * n)
    return links, [c.port.getsockname() for c in links.conns]


def _send_and_settle(tx: socket.socket, to: list[tuple[str, int]], burst: int,
                     links: list[MavLinks]) -> None:  # fmt: skip
    total = 0
    for k, addr in enumerate(to):
        for d in _datagrams(k + 1, burst):
            for a in addr:
                tx.sendto(d, a)
            total += 1
    # loopback delivers at once; wait until every socket holds its datagrams
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        if all(_queued(lk) for lk in links):
            return
        time.sleep(0.01)


def _queued(lk: MavLinks) -> bool:
    return all(c.port.recv(65535, socket.MSG_PEEK | socket.MSG_DONTWAIT) for c in lk.conns)


def _seen(msgs: list[Any]) -> list[tuple[Any, ...]]:
    return [(m.get_type(), m.get_srcSystem(), m.get_seq(), tuple(sorted(m.to_dict().items())))
            for m in msgs]  # fmt: skip


def test_prefetched_messages_are_polled_as_if_read_at_once() -> None:
    early, late = _links(2), _links(2)
    try:
        to = [[early[1][k], late[1][k]] for k in range(2)]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.bind(("127.0.0.1", 0))
            _send_and_settle(tx, to, 1, [early[0], late[0]])
            # link 1 first, then link 0, then more arrives before the poll
            early[0].prefetch(1)
            early[0].prefetch(0)
            assert early[0].counters.received == {}  # taken only at the poll
            _send_and_settle(tx, to, 2, [early[0], late[0]])
            a, b = early[0].poll(), late[0].poll()
        assert _seen(a) == _seen(b)
        assert len(a) == 2 * 2 * 12  # the garbage and the frames cut short are dropped
        assert [m.get_srcSystem() for m in a] == [1] * 24 + [2] * 24  # link by link
        ca, cb = early[0].counters, late[0].counters
        assert (ca.received, ca.dropped) == (cb.received, cb.dropped)
        assert ca.dropped["truncated frame"] == 8  # each garbage datagram looks cut short too
        assert early[0].poll() == []  # nothing left behind
    finally:
        early[0].close()
        late[0].close()


def _service():
    from pathlib import Path

    import numpy as np

    from swarm_guidance.scenario import load_scenario
    from swarm_guidance.service.adapters import make_adapter
    from swarm_guidance.service.service import GuidanceService, ServiceConfig

    thesis = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"
    sc = load_scenario(thesis / "3d-run1.toml")
    cfg = ServiceConfig(params=sc.params, waypoints_m=np.array([[0.0, 600.0, 120.0]]),
                        origin=(-35.363261, 149.165230, 584.0), informed=frozenset({1}),
                        vehicles=(1, 2))  # fmt: skip
    links = MavLinks(["udpin:127.0.0.1:0"])
    return GuidanceService(cfg, links, make_adapter("ardupilot", "tecs"), lambda: 100.0), links


def _msgs(sid: int, boot_ms: int, *kinds: str) -> list[Any]:
    tx = mavlink2.MAVLink(None, srcSystem=sid, srcComponent=1)
    out = []
    for kind in kinds:
        m = {"gpi": lambda: tx.global_position_int_encode(boot_ms, -353632610, 1491652300,
                                                          684000, 100000, 1500, 0, 0, 0),
             "att": lambda: tx.attitude_encode(boot_ms, 0.2, 0.0, 1.0, 0.0, 0.0, 0.0),
             "hb": lambda: tx.heartbeat_encode(1, 3, 1 | 128, 15, 4)}[kind]()  # fmt: skip
        m.pack(tx)  # the header, as a received message has it
        out.append(m)
    return out


def test_early_handling_stops_where_the_tick_must_handle_the_rest():
    """GuidanceService.prefetch's handler takes position and attitude of a tracked vehicle,
    and stops at a HEARTBEAT, at a vehicle not tracked yet and at a fix that means a reboot."""
    service, links = _service()
    try:
        for m in _msgs(1, 60_000, "hb", "gpi"):  # vehicle 1 tracked, its clock at 60 s
            service.handle(m, 100.0)
        tr = service.tracks[1]
        assert tr.fix is not None
        msgs = _msgs(1, 60_100, "gpi", "att", "hb", "gpi")
        assert service._handle_early(msgs, 100.1) == 2
        assert tr.fix.vehicle_time_s == 60.1
        assert tr.roll_rad == pytest.approx(0.2)
        assert service._handle_early(_msgs(2, 1_000, "gpi"), 100.1) == 0  # not tracked
        assert 2 not in service.tracks
        assert service._handle_early(_msgs(1, 50_000, "gpi"), 100.1) == 0  # 10 s back: reboot
        assert tr.fix.vehicle_time_s == 60.1
        assert tr.counters.reboots == 0
        # within one call: a fix 10 s behind one handled before it also stops
        two = _msgs(1, 70_000, "gpi") + _msgs(1, 60_200, "gpi")
        assert service._handle_early(two, 100.2) == 1
    finally:
        links.close()


def test_a_message_a_link_cannot_send_yet_is_counted_unsent_not_bad_input():
    """A udpin link knows where to send only once it has heard its peer: what the service
    sends before that (its heartbeat) is counted as not sent, and is not bad input; once the
    peer is heard, the same message goes out to it over real UDP."""
    links = MavLinks(["udpin:127.0.0.1:0"])
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(5.0)
    try:
        links.heartbeat()
        assert links.counters.unsent == {"no peer yet": 1}
        assert links.counters.bad_total == 0
        port = links.conns[0].port.getsockname()[1]
        peer.sendto(_datagrams(7, 0)[0], ("127.0.0.1", port))
        deadline = time.monotonic() + 5.0
        while not links.poll() and time.monotonic() < deadline:
            time.sleep(0.01)
        links.heartbeat()
        data, _ = peer.recvfrom(2048)
        assert mavlink2.MAVLink(None).parse_buffer(data)[0].get_type() == "HEARTBEAT"
        assert links.counters.unsent_total == 1
        assert links.counters.bad_total == 0
    finally:
        peer.close()
        links.close()
