"""One aircraft's MAVLink 2 endpoint over UDP, speaking as ArduPlane does (or as PX4 does,
for a :class:`~flight_sim.autopilot.PX4Autopilot`: see :class:`MavlinkEndpoint`).

This module and :mod:`mission.protocol` (the mission-protocol state machine it uses) are the
only ones in the simulator that touch pymavlink. It owns a UDP socket bound to
``host:port``, decodes what arrives with a pymavlink MAVLink 2 parser, hands commands to the
aircraft's :class:`~flight_sim.autopilot.Autopilot` and streams telemetry to the address it
last heard from and to every extra ``outs`` address.

An aircraft may have several endpoints (ArduPlane's serial ports: the companion's link and a
ground station's), all on the one autopilot. Each has its own socket, peer, stream rates and
packet sequence; each sends every HEARTBEAT, status text and MISSION_ITEM_REACHED (it takes
its own notice queue from the autopilot); replies (COMMAND_ACK, PARAM_VALUE, mission
transfers) go back on the link the request came in on. They share one :class:`SharedMission`.

Ignored and counted, never raised: malformed bytes, unknown messages, messages addressed to
another system id, and (with a signing key) unsigned or badly signed messages.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import hashlib
import math
import socket
import time
from collections.abc import Callable, Container, Iterator, Sequence
from typing import Any, NamedTuple

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flight_sim.autopilot import (
    ACCEPTED,
    AUTO,
    CIRCLE,
    DENIED,
    GUIDED,
    LOITER,
    MANUAL,
    RTL,
    UNSUPPORTED,
    Autopilot,
    ItemReached,
    StatusText,
    as_int,
)
from flight_sim.streams import StreamSchedule
from mission import protocol as mission_protocol
from mission.frames import euler_to_quaternion
from mission.mavwire import (
    MAX_DATAGRAM,
    DatagramDecoder,
    Datagrams,
    FramePlan,
    accepts,
    frame_plan,
)

Address = tuple[str, int]
_Replies = list[mission_protocol.ProtocolMessage]

HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS
GPS_RAW_INT = mavlink.MAVLINK_MSG_ID_GPS_RAW_INT
GLOBAL_POSITION_INT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
VFR_HUD = mavlink.MAVLINK_MSG_ID_VFR_HUD
SYSTEM_TIME = mavlink.MAVLINK_MSG_ID_SYSTEM_TIME
ATTITUDE_TARGET = mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET
MISSION_CURRENT = mavlink.MAVLINK_MSG_ID_MISSION_CURRENT

STREAMED = (
    SYS_STATUS,
    GPS_RAW_INT,
    GLOBAL_POSITION_INT,
    ATTITUDE,
    VFR_HUD,
    SYSTEM_TIME,
    ATTITUDE_TARGET,
    MISSION_CURRENT,
)
"""Messages streamed (HEARTBEAT goes at 1 Hz besides)."""

ARDUPLANE_DEFAULT_RATE_HZ: dict[int, float] = {
    SYS_STATUS: 1.0,  # SRn_EXT_STAT
    GPS_RAW_INT: 1.0,
    MISSION_CURRENT: 1.0,
    GLOBAL_POSITION_INT: 1.0,  # SRn_POSITION
    ATTITUDE: 1.0,  # SRn_EXTRA1
    VFR_HUD: 1.0,  # SRn_EXTRA2
    SYSTEM_TIME: 1.0,  # SRn_EXTRA3
    ATTITUDE_TARGET: 0.0,  # in no stream of ArduPlane's: sent only when asked for
}
"""What each link streams until a client asks otherwise, as ArduPlane does on each serial
port: 1 Hz for every stream group (its SRn_* defaults; measured on ArduPlane SITL's serial0
and serial1, ``tests/fixtures/arduplane/``); 0 is off."""

PX4_ONBOARD_DEFAULT_RATE_HZ: dict[int, float] = {
    SYS_STATUS: 5.0,
    GPS_RAW_INT: 10.0,  # "unlimited" in PX4: each new fix
    MISSION_CURRENT: 0.0,
    GLOBAL_POSITION_INT: 50.0,
    ATTITUDE: 100.0,
    VFR_HUD: 10.0,
    SYSTEM_TIME: 1.0,
    ATTITUDE_TARGET: 10.0,
}
"""What PX4's offboard link (``mavlink start ... -m onboard``, UDP 14540 + i) streams by
default (``configure_streams_to_default``, MAVLINK_MODE_ONBOARD, PX4 main 2026-03). Sent at
most once per I/O step (60 Hz at the default rate)."""

#: The streams the service asks for fast, framed from their fields (mission.mavwire.FramePlan).
_FRAMES: dict[int, FramePlan] = {
    GLOBAL_POSITION_INT: frame_plan(mavlink.MAVLink_global_position_int_message),
    ATTITUDE: frame_plan(mavlink.MAVLink_attitude_message),
    VFR_HUD: frame_plan(mavlink.MAVLink_vfr_hud_message),
    ATTITUDE_TARGET: frame_plan(mavlink.MAVLink_attitude_target_message),
}

# REQUEST_DATA_STREAM groups as ArduPilot maps them (ATTITUDE_TARGET rides with EXTRA1 here).
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (SYS_STATUS, GPS_RAW_INT, MISSION_CURRENT),
    mavlink.MAV_DATA_STREAM_POSITION: (GLOBAL_POSITION_INT,),
    mavlink.MAV_DATA_STREAM_EXTRA1: (ATTITUDE, ATTITUDE_TARGET),
    mavlink.MAV_DATA_STREAM_EXTRA2: (VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (SYSTEM_TIME,),
}
DATA_STREAMS[mavlink.MAV_DATA_STREAM_ALL] = tuple(m for g in DATA_STREAMS.values() for m in g)

_MODE_BASE = {
    MANUAL: mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    CIRCLE: mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED,
    AUTO: mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED,
    RTL: mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED,
    LOITER: mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED,
    GUIDED: mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED,
}

_HANDLER_NAMES: dict[str, str] = {}
"""Each message type's handler method name (``_on_`` and the type in lower case)."""

# Messages a vehicle hears and ignores without counting them as unknown.
_QUIET = frozenset({"HEARTBEAT", "SYSTEM_TIME", "RADIO_STATUS", "MISSION_ACK_IGNORED"})

_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
)
"""Sensors reported present, enabled and healthy in SYS_STATUS (the geofence bit is also
reported healthy, as ArduPilot does while no fence is breached)."""


class _Telemetry(NamedTuple):
    """One aircraft's state in the units of the MAVLink fields (see :func:`_telemetry_rows`);
    ``east_mps``/``north_mps`` for the ground speed and course, which are taken per message
    with ``math`` (numpy's hypot and arctan2 differ from it in the last bit)."""

    lat: int
    lon: int
    alt_mm: int
    rel_mm: int
    vn_cms: int
    ve_cms: int
    vd_cms: int
    hdg_cdeg: int
    hdg_deg: int
    throttle_pct: int
    east_mps: float
    north_mps: float
    climb_mps: float
    yaw_rad: float
    roll_rad: float
    pitch_rad: float
    p_rps: float
    q_rps: float
    r_rps: float
    airspeed_mps: float
    alt_m: float
    throttle: float



SHARED_RCVBUF_BYTES = 4 << 20
"""Receive buffer asked for a :class:`SharedPort`'s socket, bytes (the kernel caps it at
net.core.rmem_max; 212 992 on a stock kernel hold some 250 small datagrams on loopback, some
90 of 1 200 bytes)."""

CLIENT_TIMEOUT_S = 30.0
"""A :class:`SharedPort` stops sending to a client it has not heard from for this long while
another spoke since, s (wall clock)."""

MAX_CLIENTS = 8
"""Clients a :class:`SharedPort` sends to at most (the ones heard last)."""

SIGNING_EPOCH = 1420070400
"""MAVLink 2 signing timestamps count 10 µs units from 2015-01-01."""


def signing_key(secret: str) -> bytes:
    """A 32-byte signing key: 64 hex digits as given, anything else hashed with SHA-256 (as
    MAVProxy's ``signing setup PASSPHRASE`` does)."""
    text = secret.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode()).digest()


_I32 = 2**31 - 1
# The integer fields of _Telemetry, as (lowest, highest) of their MAVLink field.
_INT_RANGE = np.array(
    [(-_I32 - 1, _I32)] * 4 + [(-32768, 32767)] * 3 + [(0, 35999), (0, 359), (0, 100)],
    dtype=np.float64,
).T.reshape(2, -1, 1)

# Per simulator: the state the table was made of, its first and last row + 1, the rows.
_TABLES: dict[int, tuple[Any, int, int, list[_Telemetry]]] = {}


def _ck(value: float, lo: int, hi: int) -> int:
    """Round to int and clamp into a MAVLink field's range; non-finite -> 0."""
    if not math.isfinite(value):
        return 0
    r = round(value)
    return lo if r < lo else hi if r > hi else r


def _telemetry_row(sim: Any, index: int) -> _Telemetry:
    """Aircraft ``index``'s state (``sim.state()``) in MAVLink units, from a table made once
    per simulated instant for the rows whose endpoints are serviced now
    (``sim.serviced_rows``, a block's while :meth:`FlightSim.step_blocks` services it; all
    rows if the simulator has none, or ``index`` is not among them)."""
    st = sim.state()
    cached = _TABLES.get(id(sim))
    if cached is not None and cached[0] is st and cached[1] <= index < cached[2]:
        return cached[3][index - cached[1]]
    n = len(st.lat_deg)
    rows = getattr(sim, "serviced_rows", None)
    lo, hi = (0, n) if rows is None else rows.indices(n)[:2]
    if not lo <= index < hi:
        lo, hi = 0, n
    table = _telemetry_rows(st, lo, hi)
    _TABLES[id(sim)] = (st, lo, hi, table)
    return table[index - lo]


def _telemetry_rows(st: Any, lo: int, hi: int) -> list[_Telemetry]:
    """Aircraft ``lo .. hi - 1`` of state ``st`` in MAVLink units: the integer fields for
    them all at once with numpy (rint rounds half to even as ``round`` does, and the
    products are those of :func:`_ck`'s arguments), the floats as Python floats. Each
    value is a function of its aircraft's alone, so a table of some rows holds the same
    values as the table of all."""
    rows = slice(lo, hi)
    e, n, u = st.vel_enu_mps[rows].T
    yaw, lat, lon, alt = st.yaw_rad[rows], st.lat_deg[rows], st.lon_deg[rows], st.alt_m[rows]
    thr = st.throttle[rows]
    with np.errstate(all="ignore"):  # a diverged aircraft's non-finite values give 0
        yaw_deg = np.degrees(yaw) % 360.0
        raw = np.rint(np.stack([
            lat * 1e7, lon * 1e7, alt * 1000.0, st.pos_enu_m[rows, 2] * 1000.0,
            n * 100, e * 100, -u * 100, yaw_deg * 100, yaw_deg, thr * 100.0,
        ]))  # fmt: skip
    ints = np.minimum(np.maximum(raw, _INT_RANGE[0]), _INT_RANGE[1])
    ints[~np.isfinite(raw)] = 0.0
    floats = np.stack([
        e, n, u, yaw, st.roll_rad[rows], st.pitch_rad[rows], st.p_rps[rows], st.q_rps[rows],
        st.r_rps[rows], st.airspeed_mps[rows], alt, thr,
    ])  # fmt: skip
    return list(map(_Telemetry, *ints.astype(np.int64).tolist(), *floats.tolist()))


class SharedMission:
    """The mission side of one aircraft, shared by all its links.

    One stored mission (``server.mission``) and one upload at a time (a new one, from either
    link, replaces an unfinished one); an upload's re-requests and its final cancel go out on
    the link it came in on (the link of the last mission message, ``link``). A newly stored
    mission is loaded into the autopilot once, whichever link brought it.
    """

    def __init__(self, autopilot: Autopilot) -> None:
        self.ap = autopilot
        self.server = mission_protocol.VehicleMissionServer(autopilot.system_id, 1)
        self.link: MavlinkEndpoint | None = None
        self._loaded_id = self.server.mission_id

    def handle(self, link: MavlinkEndpoint, msg: Any, now_s: float) -> _Replies:
        """Replies to a mission message that arrived on ``link``."""
        self.link = link
        self.server.system_id = self.ap.system_id  # SYSID_THISMAV may have changed
        return self._load(self.server.handle_mavlink(msg, now_s))

    def poll(self, link: MavlinkEndpoint, now_s: float) -> _Replies:
        """Timeout replies due on ``link`` (none unless it carries the transfer)."""
        if link is not self.link:
            return []
        return self._load(self.server.poll(now_s))

    def _load(self, replies: _Replies) -> _Replies:
        if self.server.mission_id != self._loaded_id:
            self._loaded_id = self.server.mission_id
            self.ap.load_mission([(it.command, it.frame, it.params) for it in self.server.mission])
        return replies


def _waiting(sock: socket.socket) -> Iterator[tuple[bytes, Address]]:
    """Every datagram waiting on a non-blocking ``sock``, with its sender."""
    while True:
        try:
            data, addr = sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return  # e.g. ICMP port unreachable reported on a later call
        yield data, addr


class SharedPort:
    """One UDP port for the first links of several aircraft, as a MAVLink router or a mesh
    radio puts many vehicles on one link: a ground service talks to all of them through one
    socket, and each aircraft's endpoint still answers, streams and signs as its own.

    :meth:`read` takes every datagram waiting, decodes it once and gives each message to the
    endpoint it is for (its ``target_system``; a message without one, or with 0, to every
    endpoint), which handles it at its next :meth:`MavlinkEndpoint.poll`. With a signing key
    each endpoint judges the signature of what it is given with its own signing state, as on
    a port of its own. An endpoint sends once it has taken a message, as on a port of its
    own, but to every client an endpoint took a message from (:meth:`live_clients`, as a
    router forwards to all its clients; a port of its own sends to the address heard last),
    gathered per address, and it leaves at :meth:`flush`, several endpoints' packets in one
    datagram of at most :data:`MAX_DATAGRAM` bytes.

    Messages are given out as they are read: a datagram that changes an aircraft's
    SYSID_THISMAV and then addresses it by its new id has the second message counted as for
    nobody (an endpoint handles its messages only at its next poll).

    What cannot be given to an endpoint is counted here: ``bad_bytes`` (undecodable input)
    and ``other_system`` (a target no endpoint of the port has).

    Args:
        port: UDP port to listen on.
        host: address to bind (127.0.0.1 by default).
    """

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setblocking(False)
            self.sock.bind((host, port))
        except OSError:
            self.sock.close()
            raise
        with contextlib.suppress(OSError):  # room for a burst (the kernel caps it)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SHARED_RCVBUF_BYTES)
        self.address: Address = self.sock.getsockname()
        # no key: each endpoint checks the signatures of its own messages
        self.mav = mavlink.MAVLink(None, srcSystem=0, srcComponent=0)
        self.mav.robust_parsing = True
        self._decoder = DatagramDecoder(self.mav)
        self.endpoints: list[MavlinkEndpoint] = []
        self._by_id: dict[int, MavlinkEndpoint] | None = None
        #: Each client heard (its address) and when, ``time.monotonic()``, the newest last.
        self.clients: dict[Address, float] = {}
        self._live: list[Address] = []
        self._out: dict[Address, Datagrams] = {}
        self.datagrams = 0
        """Datagrams read."""
        self.bad_bytes = 0
        self.other_system = 0

    def fileno(self) -> int:
        """The socket's file descriptor, for ``select``."""
        return self.sock.fileno()

    def attach(self, endpoint: MavlinkEndpoint) -> None:
        """Serve ``endpoint``'s link on this port (:class:`MavlinkEndpoint` does it)."""
        self.endpoints.append(endpoint)
        self._by_id = None

    def detach(self, endpoint: MavlinkEndpoint) -> None:
        """Stop serving ``endpoint`` (its :meth:`MavlinkEndpoint.close` does it)."""
        if endpoint in self.endpoints:
            self.endpoints.remove(endpoint)
        self._by_id = None

    def close(self) -> None:
        self.sock.close()

    def live_clients(self) -> list[Address]:
        """The clients the endpoints send to: every one heard in the last
        :data:`CLIENT_TIMEOUT_S` and the one heard last in any case (one that has gone quiet
        while nobody else spoke is kept, as a port of its own keeps its peer), oldest first,
        :data:`MAX_CLIENTS` at most."""
        return self._live

    def _heard(self, addr: Address) -> None:
        now = time.monotonic()
        clients = self.clients
        if addr in clients:
            del clients[addr]  # kept in the order last heard
        clients[addr] = now
        while len(clients) > MAX_CLIENTS:
            del clients[next(iter(clients))]
        old = now - CLIENT_TIMEOUT_S
        for a in [a for a, t in clients.items() if t < old]:
            del clients[a]
        self._live = list(clients)

    def read(self, cut: Container[MavlinkEndpoint] = ()) -> int:
        """Take every datagram waiting and hand its messages to their endpoints; returns how
        many datagrams. What is for an endpoint in ``cut`` (a link cut, in a test of link
        loss) is thrown away unread, as its own socket's datagrams would be."""
        n = 0
        by_id = self._by_id
        looked = False  # the id map looked at again in this read (a miss)
        for data, addr in _waiting(self.sock):
            n += 1
            self.datagrams += 1
            try:
                msgs = self._decoder.decode(data)
            except Exception:
                self.bad_bytes += len(data)
                continue
            heard = False  # an endpoint took a message from addr (signed well, with a key)
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    self.bad_bytes += len(msg.get_msgbuf())
                    continue
                target = getattr(msg, "target_system", 0)
                if not target:
                    for each in self.endpoints:
                        if each not in cut:
                            heard = self._give(each, msg, addr) or heard
                    continue
                ep = None if by_id is None else by_id.get(target)
                if (ep is None or ep.ap.system_id != target) and not looked:
                    # first use, or a SYSID_THISMAV changed: every endpoint's own id again
                    looked = True
                    by_id = self._by_id = {e.ap.system_id: e for e in self.endpoints}
                    ep = by_id.get(target)
                if ep is None or ep.ap.system_id != target:
                    self.other_system += 1
                elif ep not in cut:
                    heard = self._give(ep, msg, addr) or heard
            if heard:
                self._heard(addr)
        return n

    @staticmethod
    def _give(ep: MavlinkEndpoint, msg: Any, addr: Address) -> bool:
        """Put ``msg`` in ``ep``'s inbox if ``ep`` takes it (its signature); whether it did."""
        if ep.signed and not accepts(ep.mav, msg):
            ep.ap.counters.rejected_signature += 1
            return False
        ep.inbox.append((msg, addr))
        return True

    def queue(self, data: bytes, addr: Address) -> None:
        """Send ``data`` (one endpoint's packets) to ``addr`` at the next :meth:`flush`."""
        out = self._out.get(addr)
        if out is None:
            out = self._out[addr] = Datagrams(functools.partial(self._sendto, addr=addr))
        out.add(data)

    def _sendto(self, datagram: bytes, addr: Address) -> None:
        with contextlib.suppress(OSError):  # nobody listening there (yet)
            self.sock.sendto(datagram, addr)

    def flush(self) -> None:
        """Send what was queued, one datagram per address (or more, each of at most
        :data:`MAX_DATAGRAM` bytes)."""
        for out in self._out.values():
            out.flush()
        self._out = {}  # an address a client no longer has is not kept


class MavlinkEndpoint:
    """MAVLink endpoint of one aircraft on ``host:port`` (UDP).

    For a PX4 autopilot (``autopilot.personality == "px4"``) it speaks as PX4 does: the
    HEARTBEAT says MAV_AUTOPILOT_PX4 with PX4's custom mode, the COMMAND_ACK to DO_SET_MODE
    goes out twice (other commands are answered once), REQUEST_DATA_STREAM is ignored
    (SET_MESSAGE_INTERVAL works), a mode change brings no extra HEARTBEAT, and the default
    streams are PX4's offboard link's.

    Args:
        autopilot: the aircraft's autopilot.
        port: UDP port to listen on, or a :class:`SharedPort` this link is one of (whose
            :meth:`SharedPort.read` and :meth:`SharedPort.flush` its owner calls).
        host: address to bind (127.0.0.1 by default; not with a shared port).
        outs: extra addresses that always receive the telemetry (a ground station on 14550).
        key: MAVLink 2 signing key; with one, unsigned input is rejected and output signed.
        stream_rate_hz: default rate of every streamed message, Hz; None: ArduPlane's own
            defaults (:data:`ARDUPLANE_DEFAULT_RATE_HZ`, 1 Hz each), or PX4's offboard link's
            (:data:`PX4_ONBOARD_DEFAULT_RATE_HZ`) for a PX4 autopilot.
        wall_clock: wall time in s since the epoch, for SYSTEM_TIME (injected for tests).
        mission: the aircraft's mission side when this is a further link of an aircraft that
            has one already (its other endpoint's ``mission``); None: a new one.
        link_id: MAVLink 2 signing link id of this link (ArduPilot uses the channel number:
            0 for the first link, 1 for the second).
    """

    def __init__(
        self,
        autopilot: Autopilot,
        port: int | SharedPort,
        host: str = "127.0.0.1",
        outs: Sequence[Address] = (),
        key: bytes | None = None,
        stream_rate_hz: float | None = None,
        wall_clock: Callable[[], float] = time.time,
        mission: SharedMission | None = None,
        link_id: int = 0,
    ) -> None:
        self.ap = autopilot
        #: The port this link shares with other aircraft's (None: a socket of its own).
        self.shared: SharedPort | None = port if isinstance(port, SharedPort) else None
        if self.shared is not None:
            self.sock = self.shared.sock
            self.shared.attach(self)
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setblocking(False)
            self.sock.bind((host, port))
        self.address: Address = self.sock.getsockname()
        #: Messages its shared port read for it, not handled yet (:meth:`poll` handles them).
        self.inbox: collections.deque[tuple[Any, Address]] = collections.deque()
        self.outs = list(outs)
        self.peer: Address | None = None
        self.mav = mavlink.MAVLink(None, srcSystem=autopilot.system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self._decoder = DatagramDecoder(self.mav)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            now = max(wall_clock(), SIGNING_EPOCH)
            self.mav.signing.timestamp = int((now - SIGNING_EPOCH) * 1e5)
        self.signed = key is not None
        self.wall_start_s = wall_clock()
        defaults = (
            PX4_ONBOARD_DEFAULT_RATE_HZ
            if autopilot.personality == "px4"
            else ARDUPLANE_DEFAULT_RATE_HZ
        )
        rates = defaults if stream_rate_hz is None else dict.fromkeys(STREAMED, stream_rate_hz)
        intervals = {m: 1.0 / rates[m] if rates[m] > 0 else math.inf for m in STREAMED}
        intervals[HEARTBEAT] = 1.0
        self.default_interval_s = dict(intervals)
        self.schedule = StreamSchedule(intervals)
        self.interval_s = self.schedule.interval_s
        """Each stream's interval, s (``math.inf``: off); read only (see ``schedule``)."""
        self.mission = SharedMission(autopilot) if mission is None else mission
        self._notices = autopilot.subscribe()
        self.received = 0
        self.sent = 0
        self._beat_mode: int | None = None  # the mode the last HEARTBEAT carried
        self._out = bytearray()
        self.last_error = ""
        """The last exception a handler raised on some input (counted, never propagated)."""

    # ----------------------------------------------------------------------------- input
    def fileno(self) -> int:
        """The socket's file descriptor, for ``select``."""
        return self.sock.fileno()

    def close(self) -> None:
        """Close the socket (and stop taking the autopilot's notices)."""
        self.ap.unsubscribe(self._notices)
        if self.shared is None:
            self.sock.close()
        else:
            self.shared.detach(self)
            self.inbox.clear()

    def poll(self, now_s: float) -> int:
        """Read and handle every datagram waiting; returns how many. On a shared port: handle
        the messages the port read for this link (:attr:`inbox`); returns how many."""
        if self.shared is not None:
            inbox = self.inbox
            n = len(inbox)
            while inbox:
                msg, addr = inbox.popleft()
                self._take(msg, addr, now_s)
            if n:
                self.flush()  # replies go out with the port's next flush
            return n
        n = 0
        for data, addr in _waiting(self.sock):
            n += 1
            self.handle_datagram(data, addr, now_s)
        if n:
            self.flush()  # replies go out at once
        return n

    def handle_datagram(self, data: bytes, addr: Address, now_s: float) -> None:
        """Decode one datagram from ``addr`` and act on every message in it."""
        # A UDP datagram carries whole messages: whatever partial bytes one leaves are dropped.
        try:
            msgs = self._decoder.decode(data)
        except Exception:
            msgs = []
            self.ap.counters.bad_bytes += len(data)
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                reason = str(getattr(msg, "reason", ""))
                if "signature" in reason.lower():
                    self.ap.counters.rejected_signature += 1
                else:
                    self.ap.counters.bad_bytes += len(msg.get_msgbuf())
                continue
            self._take(msg, addr, now_s)

    def _take(self, msg: Any, addr: Address, now_s: float) -> None:
        self.received += 1
        self.peer = addr
        try:
            self.handle(msg, now_s)
        except Exception as exc:  # input from the network never stops the vehicle
            self.ap.counters.handler_errors += 1
            self.last_error = f"{msg.get_type()}: {exc!r}"

    def _for_me(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", None)
        if ts is None or ts in (0, self.ap.system_id):
            return True
        self.ap.counters.other_system += 1
        return False

    def handle(self, msg: Any, now_s: float) -> None:
        """Act on one decoded message."""
        kind = msg.get_type()
        if not self._for_me(msg):
            return
        name = _HANDLER_NAMES.get(kind)
        if name is None:
            name = _HANDLER_NAMES[kind] = f"_on_{kind.lower()}"
        handler = getattr(self, name, None)
        if handler is not None:
            handler(msg, now_s)
        elif kind.startswith("MISSION_"):
            self._mission(msg, now_s)
        elif kind not in _QUIET:
            self.ap.counters.unknown_messages += 1

    @property
    def px4(self) -> bool:
        """Whether this endpoint speaks as PX4 (its autopilot's personality)."""
        return self.ap.personality == "px4"

    def _ack(self, command: int, result: int, msg: Any) -> None:
        ack = self.mav.command_ack_encode(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self.send(ack)
        if self.px4 and command == mavlink.MAV_CMD_DO_SET_MODE:
            self.send(ack)  # PX4 SITL answered DO_SET_MODE twice, the other commands once

    def _on_command_long(self, msg: Any, now_s: float) -> None:
        cmd = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        result = self._special_command(cmd, p, now_s)
        if result is None:
            result = self.ap.command(cmd, p)
        self._ack(cmd, result, msg)
        self._after_command()

    def _on_command_int(self, msg: Any, now_s: float) -> None:
        cmd = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        result = self._special_command(cmd, [*p, 0.0, 0.0, 0.0], now_s)
        if result is None:
            result = self.ap.command(
                cmd, p, frame=int(msg.frame), x=msg.x / 1e7, y=msg.y / 1e7, z=msg.z, is_int=True
            )
        self._ack(cmd, result, msg)
        self._after_command()

    def _special_command(self, cmd: int, p: list[float], now_s: float) -> int | None:
        """Commands about the link itself rather than the aircraft; None if not one."""
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = as_int(p[0]), p[1]
            if msg_id not in self.interval_s or not math.isfinite(interval_us):
                return DENIED
            if interval_us < 0:
                interval = math.inf
            elif interval_us == 0:
                interval = self.default_interval_s.get(msg_id, 0.1)
            else:
                interval = max(interval_us / 1e6, 0.005)
            self.schedule.set_interval(msg_id, interval, now_s)
            return ACCEPTED
        if cmd == mavlink.MAV_CMD_GET_HOME_POSITION or (
            cmd == mavlink.MAV_CMD_REQUEST_MESSAGE
            and as_int(p[0]) == mavlink.MAVLINK_MSG_ID_HOME_POSITION
        ):
            self._send_home()
            return ACCEPTED
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            msg_id = as_int(p[0])
            if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self._send_autopilot_version()
                return ACCEPTED
            if msg_id in self.interval_s:
                self._send_stream(msg_id, now_s)
                return ACCEPTED
            return UNSUPPORTED
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_autopilot_version()
            return ACCEPTED
        return None

    def _after_command(self) -> None:
        self._flush_notices()  # a command's texts go out with its ACK

    def _on_mission_set_current(self, msg: Any, now_s: float) -> None:
        if self.ap.set_current(int(msg.seq)) == ACCEPTED:
            self.send(self.mav.mission_current_encode(self.ap.mission_seq))

    def _on_set_mode(self, msg: Any, now_s: float) -> None:
        if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = self.ap.set_custom_mode(int(msg.custom_mode))
        else:
            result = DENIED
        self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result, msg)

    def _on_set_attitude_target(self, msg: Any, now_s: float) -> None:
        self.ap.attitude_target(int(msg.type_mask), list(msg.q), float(msg.thrust), now_s)

    def _on_set_position_target_global_int(self, msg: Any, now_s: float) -> None:
        if not int(msg.type_mask) & mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE:
            self.ap.position_target_altitude(float(msg.alt), int(msg.coordinate_frame))

    def _on_request_data_stream(self, msg: Any, now_s: float) -> None:
        ids = DATA_STREAMS.get(int(msg.req_stream_id))
        if ids is None or self.px4:  # PX4 has no handler for it (SET_MESSAGE_INTERVAL works)
            return
        rate = float(msg.req_message_rate)
        for m in ids:
            off = not msg.start_stop or rate <= 0
            self.schedule.set_interval(m, math.inf if off else 1.0 / min(rate, 50.0), now_s)

    def _on_timesync(self, msg: Any, now_s: float) -> None:
        if msg.tc1 == 0:
            self.send(self.mav.timesync_encode(int(now_s * 1e9), int(msg.ts1)))

    def _on_param_request_list(self, msg: Any, now_s: float) -> None:
        for k in range(len(self.ap.params)):
            self._send_param(k)

    def _on_param_request_read(self, msg: Any, now_s: float) -> None:
        names = list(self.ap.params)
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        name = name.rstrip("\x00")
        if 0 <= msg.param_index < len(names):
            self._send_param(int(msg.param_index))
        elif name in self.ap.params:
            self._send_param(names.index(name))

    def _on_param_set(self, msg: Any, now_s: float) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        name = name.rstrip("\x00")
        if name not in self.ap.params:
            self.ap.counters.unknown_messages += 1
            return
        value = float(msg.param_value)
        if math.isfinite(value) and self._param_ok(name, value):
            self.ap.params[name] = value
            self.ap.reapply()
        else:
            self.ap.counters.refused_setpoints += 1
        self._send_param(list(self.ap.params).index(name))

    @staticmethod
    def _param_ok(name: str, value: float) -> bool:
        if name in ("SYSID_THISMAV", "SYSID_MYGCS"):
            return 1 <= value <= 255 and value == int(value)
        if name == "ROLL_LIMIT_DEG":
            return 0 < value <= 90
        if name.startswith("AIRSPEED_"):
            return value > 0
        return True

    def _mission(self, msg: Any, now_s: float) -> None:
        kind = msg.get_type()
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and msg.current in (2, 3):
            # A guided request: 2 moves the guided point, 3 changes only its altitude.
            frame = int(msg.frame)
            lat = msg.x / 1e7 if kind == "MISSION_ITEM_INT" else float(msg.x)
            lon = msg.y / 1e7 if kind == "MISSION_ITEM_INT" else float(msg.y)
            if self.ap.mode != GUIDED:
                result = mavlink.MAV_MISSION_ERROR
            elif msg.current == 2:
                ok = self.ap.reposition(lat, lon, float(msg.z), frame) == ACCEPTED
                result = mavlink.MAV_MISSION_ACCEPTED if ok else mavlink.MAV_MISSION_ERROR
            else:
                ok = self.ap.position_target_altitude(float(msg.z), frame)
                result = mavlink.MAV_MISSION_ACCEPTED if ok else mavlink.MAV_MISSION_ERROR
            self.send(
                self.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), result)
            )
            return
        self._send_mission(self.mission.handle(self, msg, now_s))

    def _send_mission(self, replies: Sequence[Any]) -> None:
        for r in replies:
            self.send(mission_protocol.encode(self.mav, r))

    def tick(self, now_s: float) -> None:
        """Mission-protocol timeouts, and the autopilot's notices (status texts, mission
        items reached) since the last tick."""
        if self.mission.link is self:  # only the link of the transfer has timeouts
            self._send_mission(self.mission.poll(self, now_s))
        if self._notices:
            self._flush_notices()

    def _flush_notices(self) -> None:
        while self._notices:
            notice = self._notices.popleft()
            if isinstance(notice, StatusText):
                text = notice.text[:50].encode()  # STATUSTEXT holds 50 characters
                self.send(self.mav.statustext_encode(notice.severity, text))
            elif isinstance(notice, ItemReached):
                self.send(self.mav.mission_item_reached_encode(notice.seq))

    # ----------------------------------------------------------------------------- output
    def send(self, msg: Any) -> None:
        """Pack ``msg`` and queue it for the peer and every out address (see :meth:`flush`)."""
        if self.peer is None and not self.outs:
            return
        self.mav.srcSystem = self.ap.system_id  # SYSID_THISMAV may be set over another link
        self._queue(msg.pack(self.mav))

    def _send_frame(self, plan: FramePlan, wire_values: tuple[Any, ...]) -> None:
        """:meth:`send` of a message given by its field values in wire order, framed without
        a message object (:class:`~mission.mavwire.FramePlan`: the same bytes)."""
        if self.peer is None and not self.outs:
            return
        self.mav.srcSystem = self.ap.system_id
        self._queue(plan.frame(self.mav, wire_values))

    def _queue(self, buf: bytes) -> None:
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sent += 1
        if len(self._out) + len(buf) > MAX_DATAGRAM:
            self.flush()
        self._out += buf

    def flush(self) -> None:
        """Send what :meth:`send` queued, as one datagram per address (several MAVLink
        packets in one UDP datagram, as ArduPilot's UDP links send them)."""
        if not self._out:
            return
        data = bytes(self._out)
        self._out.clear()
        if self.shared is not None:  # to every client of the port, as a router does
            for addr in self.shared.live_clients() + self.outs:
                self.shared.queue(data, addr)
            return
        for addr in ([self.peer] if self.peer else []) + self.outs:
            with contextlib.suppress(OSError):  # nobody listening there (yet)
                self.sock.sendto(data, addr)

    @property
    def listening(self) -> bool:
        """Whether anyone would receive telemetry."""
        return self.peer is not None or bool(self.outs)

    def send_due(self, now_s: float) -> None:
        """Send every stream whose interval has elapsed at simulated time ``now_s``, with
        whatever else was queued, as one datagram per address."""
        if self.peer is None and not self.outs:  # not listening
            return
        self._send_due(now_s)
        if self._out:
            self.flush()

    def _send_due(self, now_s: float) -> None:
        if self._beat_mode is not None and self.ap.mode != self._beat_mode and not self.px4:
            # ArduPlane sends a HEARTBEAT on every link as soon as its mode changes
            # (Plane::set_mode), whoever changed it; the 1 Hz schedule goes on.
            self._send_stream(HEARTBEAT, now_s)
        due = self.schedule.due(now_s)
        if due:
            t = _telemetry_row(self.ap.sim, self.ap.index)
            boot_ms = _ck(now_s * 1000.0, 0, 2**32 - 1)
            for msg_id in due:
                self._send_stream(msg_id, now_s, t, boot_ms)

    def _send_param(self, index: int) -> None:
        names = list(self.ap.params)
        name = names[index]
        self.send(
            self.mav.param_value_encode(
                name.encode(),
                float(self.ap.params[name]),
                mavlink.MAV_PARAM_TYPE_REAL32,
                len(names),
                index,
            )
        )

    def _send_home(self) -> None:
        lat, lon, alt = self.ap.sim.home
        self.send(
            self.mav.home_position_encode(
                round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
                0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            )
        )  # fmt: skip

    def _send_autopilot_version(self) -> None:
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        )
        self.send(
            self.mav.autopilot_version_encode(
                caps, 0, 0, 0, 0, 0, bytes(8), bytes(8), bytes(8), 0, 0, 0
            )
        )

    def heartbeat(self) -> Any:
        """The HEARTBEAT this aircraft sends now."""
        ap = self.ap
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _MODE_BASE.get(ap.mode, 0)
        if self.px4 and ap.mode != MANUAL:  # PX4 flags its auto modes and OFFBOARD alike
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if ap.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if ap.armed else mavlink.MAV_STATE_STANDBY
        if ap.sim.crashed[ap.index]:
            status = mavlink.MAV_STATE_EMERGENCY
        return self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_FIXED_WING,
            mavlink.MAV_AUTOPILOT_PX4 if self.px4 else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base,
            ap.custom_mode,
            status,
        )

    def _send_stream(
        self, msg_id: int, now_s: float, t: _Telemetry | None = None, boot_ms: int = -1
    ) -> None:
        """Send stream ``msg_id`` now; ``t`` and ``boot_ms``, when given, are this instant's
        telemetry row and boot time (looked up once for all the streams due together)."""
        if msg_id == HEARTBEAT:
            self._beat_mode = self.ap.mode
            self.send(self.heartbeat())
            return
        if t is None:
            t = _telemetry_row(self.ap.sim, self.ap.index)
        if boot_ms < 0:
            boot_ms = _ck(now_s * 1000.0, 0, 2**32 - 1)
        m = self.mav
        # the streams the service asks for fast: framed from their fields in wire order
        if msg_id == GLOBAL_POSITION_INT:
            self._send_frame(
                _FRAMES[GLOBAL_POSITION_INT],
                (boot_ms, t.lat, t.lon, t.alt_mm, t.rel_mm, t.vn_cms, t.ve_cms, t.vd_cms,
                 t.hdg_cdeg),
            )  # fmt: skip
        elif msg_id == ATTITUDE:
            self._send_frame(
                _FRAMES[ATTITUDE],
                (boot_ms, t.roll_rad, t.pitch_rad, t.yaw_rad, t.p_rps, t.q_rps, t.r_rps),
            )
        elif msg_id == VFR_HUD:
            self._send_frame(  # wire order: airspeed, groundspeed, alt, climb, heading, throttle
                _FRAMES[VFR_HUD],
                (t.airspeed_mps, math.hypot(t.east_mps, t.north_mps), t.alt_m, t.climb_mps,
                 t.hdg_deg, t.throttle_pct),
            )  # fmt: skip
        elif msg_id == ATTITUDE_TARGET:
            roll_c, pitch_c = self.ap.sim.attitude_command()
            i = self.ap.index
            q = euler_to_quaternion(float(roll_c[i]), float(pitch_c[i]), t.yaw_rad)
            # wire order: time, q, body rates, thrust, type_mask
            self._send_frame(
                _FRAMES[ATTITUDE_TARGET],
                (boot_ms, q[0], q[1], q[2], q[3], 0.0, 0.0, 0.0, t.throttle, 0b00000111),
            )
        elif msg_id == GPS_RAW_INT:
            gs = math.hypot(t.east_mps, t.north_mps)
            cog = math.degrees(math.atan2(t.east_mps, t.north_mps)) % 360.0 * 100
            self.send(
                m.gps_raw_int_encode(
                    int(now_s * 1e6), mavlink.GPS_FIX_TYPE_3D_FIX, t.lat, t.lon, t.alt_mm,
                    80, 120, _ck(gs * 100, 0, 65534), _ck(cog, 0, 35999), 14,
                )
            )  # fmt: skip
        elif msg_id == SYS_STATUS:
            self.send(
                m.sys_status_encode(
                    _SENSORS,
                    _SENSORS,
                    _SENSORS | mavlink.MAV_SYS_STATUS_GEOFENCE,
                    100,
                    14800,
                    -1,
                    -1,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
        elif msg_id == SYSTEM_TIME:
            unix_us = int((self.wall_start_s + now_s) * 1e6)
            self.send(m.system_time_encode(unix_us, boot_ms))
        elif msg_id == MISSION_CURRENT:
            self.send(m.mission_current_encode(max(self.ap.mission_seq, 0)))
