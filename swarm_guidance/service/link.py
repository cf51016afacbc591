"""MAVLink links of the service: pymavlink connections, signing, counters and a .tlog.

This module and :mod:`swarm_guidance.service.adapters` are the only ones that import
pymavlink. Connection strings are pymavlink's (``udpin:``, ``udpout:``, ``tcp:``, serial).
Malformed bytes, badly signed or unsigned messages (when signing is on) and messages the
service does not use are dropped and counted, never raised.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import select
import socket
import struct
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2 framing, needed for signing

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from mission import mavwire
from mission.mavwire import DatagramDecoder
from swarm_guidance.errors import SwarmGuidanceError

#: Receive buffer asked for on UDP links (the kernel may cap it at net.core.rmem_max).
RECV_BUFFER_BYTES = 4 * 1024 * 1024
#: Bytes of MAVLink packets :meth:`MavLinks.batched` gathers into one UDP datagram at most.
MAX_DATAGRAM_BYTES = mavwire.MAX_DATAGRAM


class LinkError(SwarmGuidanceError, ConnectionError):
    """A link cannot be opened or a signing key cannot be read."""


def read_signing_key(path: str | Path) -> bytes:
    """A 32-byte MAVLink 2 signing key from a file.

    The file holds either 64 hexadecimal digits (the key itself) or a passphrase, whose
    SHA-256 is the key (as MAVProxy's ``signing setup PASSPHRASE`` derives it).
    """
    try:
        text = Path(path).read_text(encoding="utf-8").strip()
    except OSError as e:
        raise LinkError(f"{path}: cannot read signing key: {e.strerror}") from e
    if not text:
        raise LinkError(f"{path}: the signing key file is empty")
    try:
        key = bytes.fromhex(text)
        if len(key) == 32:
            return key
    except ValueError:
        pass
    return hashlib.sha256(text.encode("utf-8")).digest()


#: A new signing stream may start at most this far (10 µs units: one minute) behind the
#: newest timestamp known, as the MAVLink 2 signing specification allows.
NEW_STREAM_SLACK = 6_000_000


def check_signature(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """MAVLink 2 signature check with the signature verified *before* the stream timestamp is
    taken: a forged frame (bad signature) carrying a timestamp far ahead can then never make
    the genuine frames of that stream look old and lock the vehicle out.

    msgbuf: the whole frame, its last 13 bytes the signature block (link id, 48-bit
    timestamp, 48-bit signature).
    """
    sig = mav.signing
    h = hashlib.sha256()
    h.update(sig.secret_key)
    h.update(msgbuf[:-6])
    if h.digest()[:6] != bytes(msgbuf[-6:]):
        return False
    link_id = msgbuf[-13]
    timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
    key = (link_id, src_system, src_component)
    last = sig.stream_timestamps.get(key)
    if last is not None:
        if timestamp <= last:
            return False  # replayed, or older than what this stream already sent
    elif timestamp + NEW_STREAM_SLACK < sig.timestamp:
        return False  # a "new" stream far older than the clock: a replay of an old capture
    sig.stream_timestamps[key] = timestamp
    sig.timestamp = max(sig.timestamp, timestamp)
    return True


@dataclass
class LinkCounters:
    """Counts of what arrived, per kind; ``dropped`` counts bad input by reason; ``sent``
    each message sent (on one link or more), ``unsent`` each link a message could not go out
    on, by reason (a udpin link whose peer has not been heard yet, a socket error): not
    input, and not bad."""

    received: Counter[str] = field(default_factory=Counter)
    dropped: Counter[str] = field(default_factory=Counter)
    sent: Counter[str] = field(default_factory=Counter)
    unsent: Counter[str] = field(default_factory=Counter)
    sent_bytes: int = 0

    @property
    def bad_total(self) -> int:
        """Input dropped as bad, all reasons."""
        return sum(self.dropped.values())

    @property
    def unsent_total(self) -> int:
        return sum(self.unsent.values())


class TlogWriter:
    """A telemetry log: each record is a big-endian uint64 of microseconds then the frame."""

    def __init__(self, path: str | Path, clock: Callable[[], float]):
        self._f: BinaryIO = open(path, "wb")  # noqa: SIM115 - closed by close()
        self._clock = clock

    def write(self, data: bytes) -> None:
        self._f.write(struct.pack(">Q", int(self._clock() * 1e6)) + data)

    def close(self) -> None:
        self._f.close()


class MavLinks:
    """One or more pymavlink connections used as one network.

    Messages to a system go out on the link that last heard from it (or every link before it
    was heard). ``poll`` returns every message waiting on every link, never blocking.
    """

    def __init__(
        self,
        connections: list[str],
        *,
        source_system: int = 255,
        source_component: int = 191,
        signing_key: bytes | None = None,
        tlog: TlogWriter | None = None,
    ):
        if not connections:
            raise LinkError("no connection given")
        self.conns: list[Any] = []
        self._stream_timestamps: dict[tuple[int, int, int], int] = {}
        for c in connections:
            try:
                conn = mavutil.mavlink_connection(
                    c, source_system=source_system, source_component=source_component,
                    dialect="ardupilotmega", autoreconnect=True,
                )  # fmt: skip
            except Exception as e:  # pymavlink raises many kinds; report them as one
                raise LinkError(f"cannot open link {c!r}: {e}") from e
            host = c.split(":")[1] if c.count(":") >= 2 else ""
            if c.startswith("udpout:") and host.startswith("127."):
                # a client of a loopback peer listens on loopback only
                conn.port.bind(("127.0.0.1", 0))
            if isinstance(conn, mavutil.mavudp):
                # room for several seconds of a swarm's telemetry: after a stall the backlog
                # (with the HEARTBEATs and STATUSTEXTs it holds) is read, not lost
                with contextlib.suppress(OSError):
                    conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUFFER_BYTES)
            if signing_key is not None:
                # no allow_unsigned_callback: unsigned and badly signed input is rejected
                conn.setup_signing(signing_key, sign_outgoing=True)
                # one record of stream timestamps for the whole network: a frame taken on one
                # link and replayed into another is as old there as here
                conn.mav.signing.stream_timestamps = self._stream_timestamps
                conn.mav.check_signature = functools.partial(check_signature, conn.mav)
            self.conns.append(conn)
        # a datagram's frames in one pass (pymavlink's parser for anything unusual)
        self._decoders = [DatagramDecoder(c.mav) for c in self.conns]
        #: Per link, messages :meth:`prefetch` decoded that :meth:`poll` has not taken yet.
        self._early: list[list[Any]] = [[] for _ in self.conns]
        #: Per link, how many of those the prefetch's handler has handled, and whether it
        #: stopped short (then it is given nothing more until the poll).
        self._handled: list[int] = [0 for _ in self.conns]
        self._stopped: list[bool] = [False for _ in self.conns]
        # One readiness check of every datagram link's socket per poll, so only links with
        # something waiting are read: reading an empty socket costs a failed call each.
        self._poller: Any = None
        self._fds = [c.port.fileno() if isinstance(c, mavutil.mavudp) else -1
                     for c in self.conns]  # fmt: skip
        if hasattr(select, "poll") and any(fd >= 0 for fd in self._fds):
            self._poller = select.poll()
            for fd in self._fds:
                if fd >= 0:
                    self._poller.register(fd, select.POLLIN)
        self.names = list(connections)
        self.route: dict[int, int] = {}
        self.counters = LinkCounters()
        self.tlog = tlog
        self.source_system = source_system
        self.signed = signing_key is not None
        self.source_component = source_component
        #: Per UDP link, the packets :meth:`batched` holds back (None: not batching).
        self._batch: dict[int, mavwire.Datagrams] | None = None

    @contextlib.contextmanager
    def batched(self) -> Iterator[None]:
        """Within it, what :meth:`send` sends on a UDP link waits and goes out when it ends,
        the packets of each link gathered into datagrams of at most
        :data:`MAX_DATAGRAM_BYTES`: a tick's setpoints in one datagram a link instead of one
        a message (a MAVLink UDP peer parses every packet of a datagram, as ArduPilot and
        PX4 send theirs). Within another, it is part of that one."""
        if self._batch is not None:
            yield
            return
        self._batch = {}
        try:
            yield
        finally:
            batch, self._batch = self._batch, None
            for held in batch.values():
                held.flush()

    def _batch_writer(self, k: int) -> Callable[[bytes], None] | None:
        """What :meth:`send` gives link ``k``'s packet to while batching (None: the link)."""
        batch = self._batch
        if batch is None:
            return None
        held = batch.get(k)
        if held is None:
            conn = self.conns[k]
            if not isinstance(conn, mavutil.mavudp):
                return None
            held = batch[k] = mavwire.Datagrams(conn.write)
        return held.add

    def poll(self) -> list[Any]:
        """All messages waiting on every link (decoded, good ones only), link by link, each
        link's in the order they arrived (those :meth:`prefetch` decoded first)."""
        out: list[Any] = []
        ready = None if self._poller is None else {fd for fd, _ in self._poller.poll(0)}
        for k, conn in enumerate(self.conns):
            if isinstance(conn, mavutil.mavudp):
                early = self._early[k]
                if early:
                    self._early[k] = []
                    done = self._handled[k]
                    self._handled[k], self._stopped[k] = 0, False
                    for msg in early[:done]:  # handled already: counted and logged only
                        self._take(k, msg, [])
                    for msg in early[done:]:
                        self._take(k, msg, out)
                if ready is None or self._fds[k] in ready:
                    self._poll_datagrams(k, conn, out)
            else:
                self._poll_stream(k, conn, out)
        return out

    def datagram_sockets(self) -> dict[int, int]:
        """File descriptor of each datagram link's socket, to the link's index (for
        :meth:`prefetch` when the socket is readable)."""
        return {conn.port.fileno(): k for k, conn in enumerate(self.conns)
                if isinstance(conn, mavutil.mavudp)}  # fmt: skip

    def prefetch(self, k: int, handle: Callable[[list[Any]], int] | None = None) -> None:
        """Read and decode what waits on datagram link ``k`` now, to be taken by the next
        :meth:`poll` in the same order: decoding is the bulk of a poll, and this does it while
        the caller would wait anyway (``fly``'s parent while its aircraft step). Socket and
        decode errors are counted here, at once; everything else when :meth:`poll` takes them.

        ``handle(msgs)`` may handle the link's messages not yet handled, in order: it returns
        how many of the first it did, and once it stops short nothing more of this link is
        given to it until the next :meth:`poll`, which returns only the messages not handled
        (:meth:`GuidanceService.prefetch`)."""
        early = self._early[k]
        self._poll_datagrams(k, self.conns[k], early, take=False)
        done = self._handled[k]
        if handle is not None and not self._stopped[k] and done < len(early):
            n = handle(early[done:])
            self._handled[k] = done + n
            self._stopped[k] = done + n < len(early)

    def _poll_datagrams(self, k: int, conn: Any, out: list[Any], take: bool = True) -> None:
        # A datagram holds whole frames: parse each one alone and forget its leftovers, so a
        # truncated or garbage datagram can never swallow the start of the next good one.
        dec = self._decoders[k]
        while True:
            try:
                data = conn.recv()
            except OSError as e:
                self.counters.dropped[f"socket error: {e.errno}"] += 1
                return
            if not data:
                return
            try:
                msgs = dec.decode(data)
            except Exception as e:  # pymavlink raises assorted errors on hostile bytes
                self.counters.dropped[f"decode error: {type(e).__name__}"] += 1
                msgs = []
            if dec.leftover:
                # the parser still waits on the rest of a frame the datagram cut short
                self.counters.dropped["truncated frame"] += 1
            if take:
                for msg in msgs:
                    self._take(k, msg, out)
            else:
                out.extend(msgs)

    def _poll_stream(self, k: int, conn: Any, out: list[Any]) -> None:
        while True:
            try:
                msg = conn.recv_msg()
            except (OSError, ValueError, struct.error, IndexError, TypeError) as e:
                self.counters.dropped[f"decode error: {type(e).__name__}"] += 1
                continue
            if msg is None:
                return
            self._take(k, msg, out)

    def _take(self, k: int, msg: Any, out: list[Any]) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            reason = str(getattr(msg, "reason", "bad data"))
            key = "bad signature" if "signature" in reason.lower() else "bad data"
            self.counters.dropped[key] += 1
            return
        if self.tlog is not None:
            self.tlog.write(bytes(msg.get_msgbuf()))
        self.counters.received[mtype] += 1
        self.route[msg.get_srcSystem()] = k
        out.append(msg)

    def send(self, msg: Any, target_system: int | None = None) -> None:
        """Pack (and sign, if signing is on) and send ``msg`` towards ``target_system``."""
        idx = self.route.get(target_system) if target_system is not None else None
        ks = [idx] if idx is not None else range(len(self.conns))
        sent = False
        for k in ks:
            conn = self.conns[k]
            if isinstance(conn, mavutil.mavudp) and conn.udp_server and not (
                getattr(conn, "clients", None) or conn.last_address
            ):
                # a udpin link that has not heard its peer yet has nowhere to send: not sent
                self.counters.unsent["no peer yet"] += 1
                continue
            try:
                # pymavlink's send, packed in one pass
                buf = mavwire.send(conn.mav, msg, self._batch_writer(k))
            except OSError as e:  # e.g. nobody listening yet on a udpout port
                self.counters.unsent[f"send error: {e.errno}"] += 1
                continue
            sent = True
            self.counters.sent_bytes += len(buf)
            if self.tlog is not None:  # only what was sent goes into the log
                self.tlog.write(buf)
        if sent:
            self.counters.sent[msg.get_type()] += 1

    def heartbeat(self) -> None:
        """The service's heartbeat: an onboard controller, no autopilot."""
        self.send(mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0,
            mav.MAV_STATE_ACTIVE, 3))  # fmt: skip

    def request_streams(self, target_system: int, rate_hz: float, groups: bool = True) -> None:
        """Ask a vehicle for the telemetry the service uses and nothing else: position at
        ``rate_hz``, airspeed and attitude at up to 10 Hz, by SET_MESSAGE_INTERVAL, and
        (``groups``) by the matching REQUEST_DATA_STREAM groups for autopilots that only know
        those. A group brings every message in it (ArduPlane's EXTRA1 is attitude and seven
        others), so the service asks for groups only when the intervals did not do."""
        slow = min(rate_hz, 10.0)
        for msg_id, hz in ((mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, rate_hz),
                           (mav.MAVLINK_MSG_ID_VFR_HUD, slow),
                           (mav.MAVLINK_MSG_ID_ATTITUDE, slow)):  # fmt: skip
            self.set_message_interval(target_system, msg_id, float(int(1e6 / hz)))
        if groups:
            self.request_stream_groups(target_system, rate_hz)

    def set_message_interval(self, target_system: int, msg_id: int, interval_us: float) -> None:
        """SET_MESSAGE_INTERVAL of message ``msg_id`` on this link: ``interval_us`` between
        two, -1 to stop it, 0 for the vehicle's default rate (rates are per link on ArduPlane
        and PX4)."""
        self.send(mav.MAVLink_command_long_message(
            target_system, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(msg_id), interval_us,
            0, 0, 0, 0, 0), target_system)  # fmt: skip

    def request_stream_groups(self, target_system: int, rate_hz: float) -> None:
        """The REQUEST_DATA_STREAM groups of :meth:`request_streams`."""
        slow = min(rate_hz, 10.0)
        for stream, hz in ((mav.MAV_DATA_STREAM_POSITION, rate_hz),
                           (mav.MAV_DATA_STREAM_EXTRA1, slow),
                           (mav.MAV_DATA_STREAM_EXTRA2, slow)):  # fmt: skip
            self.send(mav.MAVLink_request_data_stream_message(
                target_system, 1, stream, max(1, round(hz)), 1), target_system)  # fmt: skip

    def request_heartbeat(self, target_system: int) -> None:
        """Ask a vehicle for a HEARTBEAT now (MAV_CMD_REQUEST_MESSAGE), to learn its mode."""
        self.send(mav.MAVLink_command_long_message(
            target_system, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0,
            float(mav.MAVLINK_MSG_ID_HEARTBEAT), 0, 0, 0, 0, 0, 0), target_system)  # fmt: skip

    def close(self) -> None:
        for conn in self.conns:
            with contextlib.suppress(OSError):
                conn.close()
        if self.tlog is not None:
            self.tlog.close()
