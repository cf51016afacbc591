"""MavLinks.batched over real UDP on loopback: what is sent within it reaches each link's peer
as the same packets in the same order, gathered into datagrams of at most MAX_DATAGRAM_BYTES;
outside it each message is a datagram of its own. The service's tick sends its setpoints so."""

from __future__ import annotations

import os
import socket
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
import itertools

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarm_guidance.service.link import MAX_DATAGRAM_BYTES, MavLinks

pytestmark = pytest.mark.timeout(120)


def _peers(n: int) -> list[socket.socket]:
    out = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        out.append(s)
    return out


def _received(sock: socket.socket, settle_s: float = 0.05) -> list[bytes]:
    out, deadline = [], time.monotonic() + settle_s
    while True:
        try:
            out.append(sock.recv(65535))
        except BlockingIOError:
            if time.monotonic() > deadline:
                return out
            time.sleep(0.005)


def _message(kind: int, target: int, x: float) -> object:
    if kind == 0:
        return mavlink2.MAVLink_set_attitude_target_message(
            1000, target, 1, 0b10111110, [1.0, 0.0, 0.0, x], 0.0, 0.0, 0.0, 0.3
        )
    if kind == 1:
        return mavlink2.MAVLink_command_int_message(
            target, 1, 0, mavlink2.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 0.0, x, 0.0, 0.0, 0, 0, 0
        )
    return mavlink2.MAVLink_statustext_message(6, b"x" * 50, 0, 0)  # a long one, untargeted


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    msgs=st.lists(
        st.tuples(st.integers(0, 2), st.integers(1, 2), st.floats(-1e6, 1e6)),
        min_size=1, max_size=60,
    ),
    key=st.sampled_from([None, bytes(range(32))]),
)
def test_batched_packets_reach_each_peer_in_order_in_few_datagrams(msgs, key):
    peers = _peers(2)
    links = MavLinks([f"udpout:127.0.0.1:{p.getsockname()[1]}" for p in peers], signing_key=key)
    try:
        links.route = {1: 0, 2: 1}  # system 1 heard on the first link, 2 on the second
        frames: list[list[bytes]] = [[], []]
        with links.batched():
            for kind, target, x in msgs:
                m = _message(kind, target, x)
                if kind == 2:
                    links.send(m)  # untargeted: every link
                    for k in (0, 1):
                        frames[k].append(None)  # type: ignore[arg-type]
                else:
                    links.send(m, target)
                    frames[target - 1].append(bytes(m.get_msgbuf()))
                with links.batched():  # nested: part of the outer one
                    pass
        for k, p in enumerate(peers):
            grams = _received(p)
            if not frames[k]:
                assert grams == []
                continue
            assert all(len(g) <= MAX_DATAGRAM_BYTES for g in grams)
            data = b"".join(grams)
            # the packets, whole and in order (an untargeted one is the same on both links
            # but for its sequence number and signature: compared by length)
            i = 0
            for f in frames[k]:
                n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
                if f is not None:
                    assert data[i : i + n] == f
                assert bool(data[i + 2] & 1) == (key is not None)
                i += n
            assert i == len(data)
            # datagrams are filled: the first packet of each did not fit into the one before
            for a, b in itertools.pairwise(grams):
                assert len(a) + 12 + b[1] + (13 if b[2] & 1 else 0) > MAX_DATAGRAM_BYTES
        # outside a batch, a datagram a message
        for _ in range(3):
            links.send(_message(0, 1, 0.5), 1)
        assert len(_received(peers[0])) == 3
    finally:
        links.close()
        for p in peers:
            p.close()


def test_the_tick_sends_what_it_sends_on_a_link_in_one_datagram():
    """A flown swarm of six on one port: everything a tick sends the six (attitude, speed
    and altitude setpoints, the heartbeat, stream requests) reaches it in one datagram, not
    one a message."""
    from pathlib import Path

    from swarm_guidance.scenario import load_scenario
    from swarm_guidance.service.fly import ClosedLoop, FlyOptions
    from tests.integration.flight_sim.mavclient import free_base_port

    sc = load_scenario(Path(__file__).resolve().parents[3] / "scenarios/thesis/2d-run1.toml")
    loop = ClosedLoop(sc, FlyOptions(base_port=free_base_port(sc.n_agents), tlog=False))
    try:
        port = loop.runner.ports[0]
        loop.run(0.5)
        # a datagram a tick, the first with the stream requests; the last tick's waits in
        # the socket for the next period
        assert port.datagrams == loop.ticks - 1
        loop.run(3.5)  # taken; the streams asked for and the unused ones stopped
        d0, ticks0 = port.datagrams, loop.ticks
        sent0 = dict(loop.links.counters.sent)
        loop.run(2.0)
        ticks = loop.ticks - ticks0
        sent = {k: v - sent0.get(k, 0) for k, v in loop.links.counters.sent.items()}
        assert all(loop.service.control.commanded(s) for s in range(1, sc.n_agents + 1))
        assert sent["SET_ATTITUDE_TARGET"] == ticks * sc.n_agents
        assert sent["COMMAND_INT"] > 0
        assert sent["SET_POSITION_TARGET_GLOBAL_INT"] > 0
        assert 1 <= sent["HEARTBEAT"] <= 3
        assert port.datagrams - d0 == ticks
    finally:
        loop.close()
