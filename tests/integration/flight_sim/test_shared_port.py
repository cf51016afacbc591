"""Several aircraft behind one UDP port (RunnerConfig.shared_port, flight-sim --shared-port),
over real sockets on 127.0.0.1 with real pymavlink: every aircraft answers, streams and signs
as its own, the port gives each message to the aircraft it is for, and packets of several
aircraft share a datagram."""

from __future__ import annotations

import itertools
import socket
import time
from typing import Any

import pytest

from flight_sim.mavlink_endpoint import MAX_DATAGRAM
from tests.integration.flight_sim.mavclient import Client, mav, swarm

pytestmark = pytest.mark.timeout(120)

CIRCLE, LOITER = 1, 12


class RawPeer:
    """A ground station on a plain UDP socket, to see the datagrams themselves."""

    def __init__(self, port: int, key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.to = ("127.0.0.1", port)
        self.mav = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.parser = mav.MAVLink(None, srcSystem=0, srcComponent=0)
        self.parser.robust_parsing = True

    def send(self, msg: Any) -> None:
        self.sock.sendto(bytes(msg.pack(self.mav)), self.to)

    def datagrams(self) -> list[bytes]:
        out = []
        while True:
            try:
                out.append(self.sock.recv(65535))
            except BlockingIOError:
                return out

    def decode(self, data: bytes) -> list[Any]:
        return [m for m in self.parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]

    def close(self) -> None:
        self.sock.close()


def test_one_port_carries_every_aircraft_several_in_a_datagram():
    with swarm(3, shared_port=True, stream_rate_hz=10.0) as runner:
        assert len(runner.ports) == 1
        port = runner.ports[0].address[1]
        assert {ep.address[1] for ep in runner.endpoints} == {port}
        peer = RawPeer(port)
        try:
            peer.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))  # a GCS, to all
            runner.run(0.1)
            peer.datagrams()
            runner.run(2.0)
            grams = peer.datagrams()
            decoded = [peer.decode(g) for g in grams]
        finally:
            peer.close()
    assert grams
    assert all(len(g) <= MAX_DATAGRAM for g in grams)
    msgs = [m for d in decoded for m in d]
    per_system = {s: [m for m in msgs if m.get_srcSystem() == s] for s in (1, 2, 3)}
    for s, got in per_system.items():
        pos = [m for m in got if m.get_type() == "GLOBAL_POSITION_INT"]
        assert 18 <= len(pos) <= 22, s  # each aircraft streams as its own endpoint would
        assert {m.get_srcComponent() for m in got} == {1}
    assert {m.get_srcSystem() for m in msgs} == {1, 2, 3}
    mixed = [d for d in decoded if len({m.get_srcSystem() for m in d}) > 1]
    assert mixed  # one datagram holds several aircraft's packets
    assert len(grams) * 3 <= len(msgs)  # far fewer datagrams than packets
    # each aircraft numbers its own packets
    seqs = [m.get_seq() for m in per_system[2]]
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs))


def test_a_command_reaches_only_the_aircraft_it_is_for():
    with swarm(3, shared_port=True) as runner:
        c = Client(runner, index=1)  # aircraft 2, through the one port
        ack = c.set_mode(CIRCLE)
        assert ack is not None
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        assert ack.get_srcSystem() == 2
        acks = c.of("COMMAND_ACK")
        assert {m.get_srcSystem() for m in acks} == {2}
        assert [ap.mode for ap in runner.autopilots] == [LOITER, CIRCLE, LOITER]
        c.close()


def test_what_no_aircraft_is_for_is_counted_and_the_aircraft_fly_on():
    with swarm(2, shared_port=True) as runner:
        c = Client(runner)
        before = runner.ignored()
        c.conn.mav.command_long_send(9, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, CIRCLE, 0, 0, 0, 0, 0)
        c.conn.port.sendto(b"garbage, not mavlink", c.conn.destination_addr)
        got = c.advance(1.0)
        after = runner.ignored()
        assert after["other_sysid"] == before["other_sysid"] + 1
        assert after["bad_bytes"] > before["bad_bytes"]
        assert [ap.mode for ap in runner.autopilots] == [LOITER, LOITER]
        assert {m.get_srcSystem() for m in c.of("GLOBAL_POSITION_INT", got)} == {1, 2}
        c.close()


def test_a_signed_port_takes_signed_commands_only_and_every_aircraft_signs():
    key = bytes(range(32))
    with swarm(2, key=key, shared_port=True) as runner:
        unsigned = RawPeer(runner.ports[0].address[1])
        try:
            cmd = mav.MAVLink_command_long_message(
                2, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, CIRCLE, 0, 0, 0, 0, 0
            )
            unsigned.send(cmd)
            runner.run(0.2)
            assert runner.ignored()["bad_signature"] >= 1
            assert runner.autopilots[1].mode == LOITER
        finally:
            unsigned.close()
        signed = RawPeer(runner.ports[0].address[1], key=key)
        try:
            signed.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
            signed.send(cmd)
            runner.run(0.5)
            grams = signed.datagrams()
        finally:
            signed.close()
        assert runner.autopilots[1].mode == CIRCLE
        assert runner.autopilots[0].mode == LOITER
        frames = []
        for g in grams:  # split by the length byte: v2 header 10, CRC 2, signature 13
            i = 0
            while i < len(g):
                assert g[i] == 0xFD
                n = 12 + g[i + 1] + (13 if g[i + 2] & 1 else 0)
                frames.append(g[i : i + n])
                i += n
        assert frames
        assert all(f[2] & 1 for f in frames)
        assert {f[5] for f in frames} == {1, 2}  # by both aircraft


def test_a_changed_system_id_is_reached_under_its_new_id():
    with swarm(2, shared_port=True) as runner:
        c = Client(runner)  # aircraft 1
        c.conn.mav.param_set_send(1, 1, b"SYSID_THISMAV", 7.0, mav.MAV_PARAM_TYPE_REAL32)
        c.advance(0.2)
        assert runner.autopilots[0].system_id == 7
        c.target = 7
        ack = c.set_mode(CIRCLE)
        assert ack is not None
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        assert ack.get_srcSystem() == 7
        assert [ap.mode for ap in runner.autopilots] == [CIRCLE, LOITER]
        before = runner.ignored()["other_sysid"]
        c.target = 1  # nobody is 1 any more
        assert c.set_mode(LOITER) is None
        assert runner.ignored()["other_sysid"] == before + 1
        c.close()


def _signed_peer(port: int, key: bytes, clock_s: float) -> RawPeer:
    """A signed ground station whose signing clock reads ``clock_s`` (s since the epoch)."""
    peer = RawPeer(port, key=key)
    peer.mav.signing.timestamp = int((clock_s - 1420070400) * 1e5)
    peer.parser.signing.secret_key = key
    peer.parser.signing.timestamp = peer.mav.signing.timestamp
    return peer


def test_each_aircraft_takes_up_a_signed_clients_clock_as_on_a_port_of_its_own():
    """A ground station whose clock is 70 s ahead of the aircraft's (started later, or a
    clock set differently): each aircraft's signatures move on to its clock, so the station
    takes their telemetry as new streams that are not old."""
    key = bytes(range(32))
    with swarm(2, key=key, shared_port=True) as runner:
        peer = _signed_peer(runner.ports[0].address[1], key, time.time() + 70.0)
        try:
            peer.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
            runner.run(0.1)
            peer.datagrams()
            runner.run(1.0)
            got = [m for g in peer.datagrams() for m in peer.parser.parse_buffer(g) or []]
        finally:
            peer.close()
    good = [m for m in got if m.get_type() != "BAD_DATA"]
    assert [m for m in got if m.get_type() == "BAD_DATA"] == []
    assert {m.get_srcSystem() for m in good if m.get_type() == "GLOBAL_POSITION_INT"} == {1, 2}


def test_each_aircraft_keeps_its_own_replay_record():
    """Two signed ground stations with the same ids and link id, the second's clock a second
    behind: each commands its own aircraft. Each aircraft has seen only its own station's
    stream, so both commands are taken (one record for the port would refuse the second)."""
    key = bytes(range(32))
    with swarm(2, key=key, shared_port=True) as runner:
        port = runner.ports[0].address[1]
        ahead = _signed_peer(port, key, time.time())
        behind = _signed_peer(port, key, time.time() - 1.0)
        try:
            ahead.send(mav.MAVLink_command_long_message(
                1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, CIRCLE, 0, 0, 0, 0, 0))  # fmt: skip
            runner.run(0.1)
            behind.send(mav.MAVLink_command_long_message(
                2, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, CIRCLE, 0, 0, 0, 0, 0))  # fmt: skip
            runner.run(0.1)
        finally:
            ahead.close()
            behind.close()
        assert [ap.mode for ap in runner.autopilots] == [CIRCLE, CIRCLE]
        assert runner.ignored()["bad_signature"] == 0


def test_a_second_client_gets_the_telemetry_too_and_takes_none_away():
    """The service and a ground station on one shared port, as behind a router: both get
    every aircraft's telemetry, whoever spoke last; an unsigned stranger on a signed port
    gets nothing."""
    key = bytes(range(32))
    with swarm(2, key=key, shared_port=True) as runner:
        port = runner.ports[0].address[1]
        service = _signed_peer(port, key, time.time())
        gcs = _signed_peer(port, key, time.time())
        stranger = RawPeer(port)  # unsigned
        try:
            service.send(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3))
            runner.run(0.1)
            gcs.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
            stranger.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
            runner.run(0.1)
            for p in (service, gcs, stranger):
                p.datagrams()
            runner.run(1.0)
            seen = {}
            for name, p in (("service", service), ("gcs", gcs), ("stranger", stranger)):
                msgs = [m for g in p.datagrams() for m in p.parser.parse_buffer(g) or []]
                seen[name] = {m.get_srcSystem() for m in msgs
                              if m.get_type() == "GLOBAL_POSITION_INT"}  # fmt: skip
        finally:
            for p in (service, gcs, stranger):
                p.close()
        assert seen == {"service": {1, 2}, "gcs": {1, 2}, "stranger": set()}
        assert runner.ignored()["bad_signature"] == 2  # its heartbeat, by each aircraft


def test_a_closed_link_leaves_its_port():
    with swarm(2, shared_port=True) as runner:
        port = runner.ports[0]
        runner.endpoints[0].close()
        assert port.endpoints == [runner.endpoints[1]]
        c = Client(runner, index=1)
        before = runner.ignored()["other_sysid"]
        c.conn.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, CIRCLE, 0, 0, 0, 0, 0)
        c.advance(0.2)
        assert runner.ignored()["other_sysid"] == before + 1
        assert runner.autopilots[0].mode == LOITER
        c.close()


def _unknown_frame(sysid: int) -> bytes:
    """An unsigned MAVLink 2 frame of a message id the dialect does not know (pymavlink
    returns such a frame before it looks at a signature)."""
    payload = bytes(8)
    msg_id = 0x0ABCDE
    head = bytes((0xFD, len(payload), 0, 0, 0, sysid, 190,
                  msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16))  # fmt: skip
    return head + payload + b"\x00\x00"


@pytest.mark.parametrize("shared", [True, False])
def test_an_unsigned_message_of_an_unknown_id_takes_nothing_on_a_signed_link(shared):
    key = bytes(range(32))
    with swarm(1, key=key, shared_port=shared) as runner:
        port = runner.endpoints[0].address[1]
        service = _signed_peer(port, key, time.time())
        stranger = RawPeer(port)
        try:
            service.send(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3))
            runner.run(0.2)
            stranger.sock.sendto(_unknown_frame(255), stranger.to)
            runner.run(0.1)
            service.datagrams()
            stranger.datagrams()
            runner.run(1.0)
            to_service = [m for g in service.datagrams() for m in service.parser.parse_buffer(g)
                          or [] if m.get_type() == "GLOBAL_POSITION_INT"]  # fmt: skip
            to_stranger = stranger.datagrams()
        finally:
            service.close()
            stranger.close()
        assert to_stranger == []
        assert 8 <= len(to_service) <= 12
        assert runner.ignored()["bad_signature"] == 1
