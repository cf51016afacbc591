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

import contextlib
import hashlib
import math
import socket
import time
from collections.abc import Callable, Sequence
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
from mission import protocol as mission_protocol
from mission.frames import euler_to_quaternion
from mission.mavwire import DatagramDecoder, frame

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
    """One aircraft's state in the units of the MAVLink fields (see ``_telemetry``)."""

    now_s: float
    boot_ms: int
    lat: int
    lon: int
    alt_mm: int
    rel_mm: int
    vn_cms: int
    ve_cms: int
    vd_cms: int
    climb_mps: float
    gs_mps: float
    cog_cdeg: int
    yaw_rad: float
    hdg_cdeg: int
    hdg_deg: int
    roll_rad: float
    pitch_rad: float
    p_rps: float
    q_rps: float
    r_rps: float
    airspeed_mps: float
    alt_m: float
    throttle: float


MAX_DATAGRAM = 1200
"""Bytes of MAVLink packets gathered into one UDP datagram at most (below common MTUs)."""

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


_ROWS: dict[int, tuple[Any, list[list[float]]]] = {}


def _state_rows(sim: Any) -> list[list[float]]:
    """Every aircraft's state as one row of Python floats (ENU velocity, yaw, lat, lon, alt,
    ENU up, roll, pitch, p, q, r, airspeed, throttle), taken from ``sim.state()`` once per
    simulated instant for all the aircraft's endpoints."""
    st = sim.state()
    cached = _ROWS.get(id(sim))
    if cached is not None and cached[0] is st:
        return cached[1]
    rows: list[list[float]] = np.column_stack([
        st.vel_enu_mps, st.yaw_rad, st.lat_deg, st.lon_deg, st.alt_m, st.pos_enu_m[:, 2],
        st.roll_rad, st.pitch_rad, st.p_rps, st.q_rps, st.r_rps, st.airspeed_mps, st.throttle,
    ]).tolist()  # fmt: skip
    _ROWS[id(sim)] = (st, rows)
    return rows


def _ck(value: float, lo: int, hi: int) -> int:
    """Round to int and clamp into a MAVLink field's range; non-finite -> 0."""
    if not math.isfinite(value):
        return 0
    r = round(value)
    return lo if r < lo else hi if r > hi else r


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


class MavlinkEndpoint:
    """MAVLink endpoint of one aircraft on ``host:port`` (UDP).

    For a PX4 autopilot (``autopilot.personality == "px4"``) it speaks as PX4 does: the
    HEARTBEAT says MAV_AUTOPILOT_PX4 with PX4's custom mode, every COMMAND_ACK goes out twice,
    REQUEST_DATA_STREAM is ignored (SET_MESSAGE_INTERVAL works), a mode change brings no extra
    HEARTBEAT, and the default streams are PX4's offboard link's.

    Args:
        autopilot: the aircraft's autopilot.
        port: UDP port to listen on.
        host: address to bind (127.0.0.1 by default).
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
        port: int,
        host: str = "127.0.0.1",
        outs: Sequence[Address] = (),
        key: bytes | None = None,
        stream_rate_hz: float | None = None,
        wall_clock: Callable[[], float] = time.time,
        mission: SharedMission | None = None,
        link_id: int = 0,
    ) -> None:
        self.ap = autopilot
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.bind((host, port))
        self.address: Address = self.sock.getsockname()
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
        self.interval_s: dict[int, float] = {
            m: 1.0 / rates[m] if rates[m] > 0 else math.inf for m in STREAMED
        }
        self.interval_s[HEARTBEAT] = 1.0
        self.default_interval_s = dict(self.interval_s)
        self._due_s: dict[int, float] = {m: 0.0 for m in self.interval_s}
        self.mission = SharedMission(autopilot) if mission is None else mission
        self._notices = autopilot.subscribe()
        self.received = 0
        self.sent = 0
        self._beat_mode: int | None = None  # the mode the last HEARTBEAT carried
        self._tele: _Telemetry | None = None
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
        self.sock.close()

    def poll(self, now_s: float) -> int:
        """Read and handle every datagram waiting; returns how many."""
        n = 0
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # e.g. ICMP port unreachable reported on a later call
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
        handler = getattr(self, f"_on_{kind.lower()}", None)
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
        if self.px4:  # PX4 answers every command twice
            self.send(ack)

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
                self.interval_s[msg_id] = math.inf
            elif interval_us == 0:
                self.interval_s[msg_id] = self.default_interval_s.get(msg_id, 0.1)
            else:
                self.interval_s[msg_id] = max(interval_us / 1e6, 0.005)
            self._due_s[msg_id] = now_s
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
            if not msg.start_stop or rate <= 0:
                self.interval_s[m] = math.inf
            else:
                self.interval_s[m] = 1.0 / min(rate, 50.0)
            self._due_s[m] = now_s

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
        self._send_mission(self.mission.poll(self, now_s))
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

    def _send_fields(self, cls: Any, wire_values: tuple[Any, ...]) -> None:
        """:meth:`send` of a ``cls`` message given by its field values in wire order, packed
        without a message object (:func:`mission.mavwire.frame`: the same bytes)."""
        if self.peer is None and not self.outs:
            return
        self.mav.srcSystem = self.ap.system_id
        self._queue(frame(self.mav, cls, wire_values))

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
        if not self.listening:
            return
        self._send_due(now_s)
        self.flush()

    def _send_due(self, now_s: float) -> None:
        if self._beat_mode is not None and self.ap.mode != self._beat_mode and not self.px4:
            # ArduPlane sends a HEARTBEAT on every link as soon as its mode changes
            # (Plane::set_mode), whoever changed it; the 1 Hz schedule goes on.
            self._send_stream(HEARTBEAT, now_s)
        for msg_id, interval in self.interval_s.items():
            if interval == math.inf or now_s < self._due_s[msg_id]:
                continue
            # Keep the mean rate though ticks fall between due times; skip if far behind.
            due = self._due_s[msg_id] + interval
            self._due_s[msg_id] = due if due > now_s - interval else now_s + interval
            self._send_stream(msg_id, now_s)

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

    def _telemetry(self, now_s: float) -> _Telemetry:
        """This aircraft's state in MAVLink units, computed once per simulated instant."""
        if self._tele is not None and self._tele.now_s == now_s:
            return self._tele
        (e, n, u, yaw, lat, lon, alt, up, roll, pitch, p, q, r, air, thr) = _state_rows(
            self.ap.sim
        )[self.ap.index]
        gs = math.hypot(e, n)
        yaw_deg = math.degrees(yaw) % 360.0
        i32 = 2**31 - 1
        self._tele = _Telemetry(
            now_s=now_s,
            boot_ms=_ck(now_s * 1000.0, 0, 2**32 - 1),
            lat=_ck(lat * 1e7, -i32 - 1, i32),
            lon=_ck(lon * 1e7, -i32 - 1, i32),
            alt_mm=_ck(alt * 1000.0, -i32 - 1, i32),
            rel_mm=_ck(up * 1000.0, -i32 - 1, i32),
            vn_cms=_ck(n * 100, -32768, 32767),
            ve_cms=_ck(e * 100, -32768, 32767),
            vd_cms=_ck(-u * 100, -32768, 32767),
            climb_mps=u,
            gs_mps=gs,
            cog_cdeg=_ck(math.degrees(math.atan2(e, n)) % 360.0 * 100, 0, 35999),
            yaw_rad=yaw,
            hdg_cdeg=_ck(yaw_deg * 100, 0, 35999),
            hdg_deg=_ck(yaw_deg, 0, 359),
            roll_rad=roll,
            pitch_rad=pitch,
            p_rps=p,
            q_rps=q,
            r_rps=r,
            airspeed_mps=air,
            alt_m=alt,
            throttle=thr,
        )
        return self._tele

    def _send_stream(self, msg_id: int, now_s: float) -> None:
        if msg_id == HEARTBEAT:
            self._beat_mode = self.ap.mode
            self.send(self.heartbeat())
            return
        t = self._telemetry(now_s)
        m = self.mav
        # the three streams the service asks for fast: packed from their fields in wire order
        if msg_id == GLOBAL_POSITION_INT:
            self._send_fields(
                mavlink.MAVLink_global_position_int_message,
                (t.boot_ms, t.lat, t.lon, t.alt_mm, t.rel_mm, t.vn_cms, t.ve_cms, t.vd_cms,
                 t.hdg_cdeg),
            )  # fmt: skip
        elif msg_id == ATTITUDE:
            self._send_fields(
                mavlink.MAVLink_attitude_message,
                (t.boot_ms, t.roll_rad, t.pitch_rad, t.yaw_rad, t.p_rps, t.q_rps, t.r_rps),
            )
        elif msg_id == VFR_HUD:
            self._send_fields(  # wire order: airspeed, groundspeed, alt, climb, heading, throttle
                mavlink.MAVLink_vfr_hud_message,
                (t.airspeed_mps, t.gs_mps, t.alt_m, t.climb_mps, t.hdg_deg,
                 _ck(t.throttle * 100.0, 0, 100)),
            )  # fmt: skip
        elif msg_id == GPS_RAW_INT:
            self.send(
                m.gps_raw_int_encode(
                    int(now_s * 1e6), mavlink.GPS_FIX_TYPE_3D_FIX, t.lat, t.lon, t.alt_mm,
                    80, 120, _ck(t.gs_mps * 100, 0, 65534), t.cog_cdeg, 14,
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
            self.send(m.system_time_encode(unix_us, t.boot_ms))
        elif msg_id == ATTITUDE_TARGET:
            roll_c, pitch_c = self.ap.sim.attitude_command()
            i = self.ap.index
            q = euler_to_quaternion(float(roll_c[i]), float(pitch_c[i]), t.yaw_rad)
            self.send(m.attitude_target_encode(t.boot_ms, 0b00000111, q, 0.0, 0.0, 0.0, t.throttle))
        elif msg_id == MISSION_CURRENT:
            self.send(m.mission_current_encode(max(self.ap.mission_seq, 0)))
