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
