"""Launch a swarm of ArduPlane SITL instances: ``swarm-guidance sitl --count N ...``.

What a user would otherwise write by hand to fly the guidance service against real ArduPlane
software in the loop: one SITL process per vehicle, each in its own working directory with its
own system id (``i + 1``), homes spread on a line or a ring about one geodetic point, three
independent MAVLink links per vehicle at a fixed port layout, a take-off of every vehicle to its
own altitude over the launcher's own link, and the exact ``swarm-guidance serve`` command line
that guides them. See ``docs/sitl.md``.

Port layout, vehicle ``i`` (0-based, system id ``i + 1``), base port ``P`` (default 14550)::

    serial0  udpclient:127.0.0.1:P + 10 i        the guidance service's link (serve: udpin)
    serial1  udpclient:127.0.0.1:P + 10 i + 1    a ground station's link
    serial2  udpclient:127.0.0.1:P + 10 i + 2    the launcher's own link (take-off, watching)

SITL also binds UDP ``5501 + 10 i`` on every interface (simulated RC input): on a shared
machine run the launcher inside a network namespace of its own (``unshare -n``).

The layout (:func:`home_offsets_enu`, :func:`instance_homes`, :func:`port_layout`), the
command lines (:func:`instance_command`, :func:`serve_command`) and the take-off sequence
(:class:`Takeoff`, fed plain :class:`Telemetry`, answering plain actions) are pure; the
processes and pymavlink live in :class:`SitlSwarm` and its control links.
"""

from __future__ import annotations

import argparse
import contextlib
import enum
import math
import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import numpy as np

from swarm_guidance.errors import SwarmGuidanceError

#: Environment variable naming the ArduPlane SITL binary when ``--binary`` is not given.
BINARY_ENV = "ARDUPLANE_SITL"
#: The defaults file of the SITL plane, relative to the root of the ArduPilot tree.
DEFAULTS_IN_TREE = Path("Tools/autotest/models/plane.parm")
DEFAULT_BASE_PORT = 14550
DEFAULT_WORKDIR = Path("runs/sitl")
#: Ports per vehicle in the layout: serial0, serial1, serial2 at P + 10 i + {0, 1, 2}.
PORT_STRIDE = 10
#: UDP port SITL instance ``i`` binds on every interface for simulated RC input (+ 10 i).
SITL_RCIN_PORT = 5501
#: System and component id of the launcher on its own links (distinct from a ground
#: station's and the service's 255, so nothing it sends is mistaken for theirs).
CONTROL_SYSTEM_ID = 250
CONTROL_COMPONENT_ID = 190
MAX_COUNT = CONTROL_SYSTEM_ID - 1

# ArduPlane custom modes (ArduPlane/mode.h)
MODE_NAMES = {
    0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO", 5: "FBWA", 6: "FBWB",
    7: "CRUISE", 8: "AUTOTUNE", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF",
    14: "AVOID_ADSB", 15: "GUIDED", 16: "INITIALISING",
}  # fmt: skip
MODE_LOITER = 12
MODE_TAKEOFF = 13

# MAVLink numbers the take-off uses (common.xml)
CMD_DO_SET_MODE = 176
CMD_COMPONENT_ARM_DISARM = 400
CMD_SET_MESSAGE_INTERVAL = 511
MSG_GPS_RAW_INT = 24
MSG_GLOBAL_POSITION_INT = 33
MAV_RESULT_ACCEPTED = 0
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

#: Rates asked for on the launcher's own link only (ArduPilot keeps stream rates per link).
CONTROL_STREAM_HZ = {MSG_GLOBAL_POSITION_INT: 4.0, MSG_GPS_RAW_INT: 1.0}
#: LOITER is entered once the vehicle is this close below its take-off altitude (ArduPlane
#: ends its own take-off climb 2 m below TKOFF_ALT; LOITER holds the altitude it starts at).
ALTITUDE_TOLERANCE_M = 2.0


class SitlError(SwarmGuidanceError):
    """Root of the launcher's errors."""


class SitlSetupError(SitlError, OSError):
    """The swarm cannot be started: a missing binary or defaults file, a port in use, a bad
    option. Nothing has been started (the command exits with status 2)."""


class SitlRunError(SitlError, RuntimeError):
    """Something went wrong once the instances were started: one exited, or one did not
    answer. The message names the vehicles and where their output is."""


class TakeoffTimeout(SitlRunError, TimeoutError):
    """Not every vehicle got airborne in time; ``system_ids`` are the ones that did not."""

    def __init__(self, message: str, system_ids: Sequence[int]):
        super().__init__(message)
        self.system_ids = tuple(system_ids)


# --------------------------------------------------------------------------- layout (pure)


@dataclass(frozen=True)
class InstancePorts:
    """The UDP ports of vehicle ``instance`` (0-based; system id ``instance + 1``)."""

    instance: int
    system_id: int
    service: int  # serial0: the guidance service listens here
    gcs: int  # serial1: a ground station listens here
    control: int  # serial2: the launcher listens here
    rcin: int  # SITL binds this one itself, on every interface


def port_layout(count: int, base_port: int = DEFAULT_BASE_PORT) -> tuple[InstancePorts, ...]:
    """Ports of ``count`` vehicles: vehicle ``i`` uses ``base_port + 10 i + {0, 1, 2}``.

    Raises :class:`SitlSetupError` when the layout leaves 1024..65535 or overlaps the ports
    SITL binds itself (UDP 5501 + 10 i).
    """
    if not 1 <= count <= MAX_COUNT:
        raise SitlSetupError(f"--count: expected 1..{MAX_COUNT} vehicles, got {count}")
    out = tuple(
        InstancePorts(i, i + 1, base_port + PORT_STRIDE * i, base_port + PORT_STRIDE * i + 1,
                      base_port + PORT_STRIDE * i + 2, SITL_RCIN_PORT + PORT_STRIDE * i)
        for i in range(count)
    )  # fmt: skip
    if base_port < 1024 or out[-1].control > 65535:
        raise SitlSetupError(f"--base-port {base_port}: the layout needs ports {base_port}.."
                             f"{out[-1].control}, within 1024..65535")  # fmt: skip
    ours = {p for q in out for p in (q.service, q.gcs, q.control)}
    clash = sorted(ours & {q.rcin for q in out})
    if clash:
        raise SitlSetupError(f"--base-port {base_port}: port(s) {clash} are also bound by "
                             f"SITL itself (UDP {SITL_RCIN_PORT} + 10 i); choose another "
                             "base port")  # fmt: skip
    return out


def ring_radius_m(count: int, spacing_m: float) -> float:
    """Radius of a ring of ``count`` points whose neighbours are ``spacing_m`` apart (chord)."""
    return 0.0 if count < 2 else spacing_m / (2.0 * math.sin(math.pi / count))


def home_offsets_enu(count: int, layout: str = "line", spacing_m: float = 60.0,
                     heading_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Home positions about the centre, ENU metres ``(count, 3)`` (z = 0), and headings,
    compass degrees ``(count,)``.

    ``line``: every vehicle faces ``heading_deg``; they stand on the line perpendicular to it,
    ``spacing_m`` apart, centred, vehicle 0 on the left (take-off tracks are parallel).
    ``ring``: on a circle whose neighbours are ``spacing_m`` apart, each facing along the
    circle counter-clockwise (seen from above); vehicle 0 sits at bearing ``heading_deg + 90``
    from the centre and so faces ``heading_deg``. Tangent take-off tracks never cross.
    """
    h = math.radians(heading_deg)
    idx = np.arange(count, dtype=float)
    pos = np.zeros((count, 3))
    if layout == "line":
        s = (idx - (count - 1) / 2.0) * spacing_m  # along the right of the heading
        pos[:, 0] = s * math.cos(h)  # right of compass bearing h is (cos h, -sin h) in EN
        pos[:, 1] = -s * math.sin(h)
        hdg = np.full(count, heading_deg % 360.0)
    elif layout == "ring":
        bearing = np.radians(heading_deg + 90.0) + 2.0 * np.pi * idx / count
        r = ring_radius_m(count, spacing_m)
        pos[:, 0] = r * np.sin(bearing)
        pos[:, 1] = r * np.cos(bearing)
        hdg = (np.degrees(bearing) - 90.0) % 360.0  # counter-clockwise tangent
    else:
        raise SitlSetupError(f"--layout: expected line or ring, got {layout!r}")
    return pos, hdg


def instance_homes(home: tuple[float, float, float], count: int, layout: str = "line",
                   spacing_m: float = 60.0, heading_deg: float = 0.0) -> np.ndarray:  # fmt: skip
    """SITL ``--home`` of every vehicle, ``(count, 4)``: latitude, longitude (deg), altitude
    (m AMSL, the centre's for all: SITL's ground is flat) and heading (deg).

    The ENU offsets of :func:`home_offsets_enu` about ``home`` are converted with pymap3d.
    """
    import pymap3d

    pos, hdg = home_offsets_enu(count, layout, spacing_m, heading_deg)
    lat, lon, _ = pymap3d.enu2geodetic(pos[:, 0], pos[:, 1], pos[:, 2], *home)
    return np.column_stack([np.atleast_1d(lat), np.atleast_1d(lon),
                            np.full(count, float(home[2])), hdg])  # fmt: skip


def takeoff_altitudes(count: int, base_m: float = 80.0, step_m: float = 10.0) -> np.ndarray:
    """Take-off altitude above home of every vehicle, m ``(count,)``: ``base + step i``."""
    alt = base_m + step_m * np.arange(count, dtype=float)
    if np.any(alt <= 0.0):
        raise SitlSetupError(f"--altitudes {base_m:g}:{step_m:g}: every take-off altitude "
                             f"must be above 0 m, got {alt.min():g} m")  # fmt: skip
    return alt


def identity_parm(system_id: int) -> str:
    """The per-instance defaults file that sets the system id. ``MAV_SYSID`` is the name in
    ArduPilot master (2025); older trees call it ``SYSID_THISMAV``. A defaults file's unknown
    names are ignored, so both are written and the tree takes the one it knows."""
    return f"MAV_SYSID {system_id}\nSYSID_THISMAV {system_id}\n"


def instance_command(binary: str | Path, defaults: str | Path, identity: str | Path,
                     ports: InstancePorts, home: Sequence[float],
                     speedup: float = 1.0) -> list[str]:  # fmt: skip
    """The SITL command line of one instance (run it in its own working directory).

    ``home`` is one row of :func:`instance_homes`.
    """
    lat, lon, alt, hdg = (float(x) for x in home)
    return [
        str(binary), "-I", str(ports.instance), "-w", "--model", "plane",
        "--speedup", f"{speedup:g}",
        "--defaults", f"{defaults},{identity}",
        "--home", f"{lat:.8f},{lon:.8f},{alt:.2f},{hdg:.1f}",
        "--serial0", f"udpclient:127.0.0.1:{ports.service}",
        "--serial1", f"udpclient:127.0.0.1:{ports.gcs}",
        "--serial2", f"udpclient:127.0.0.1:{ports.control}",
    ]  # fmt: skip


def _id_range(ids: Sequence[int]) -> str:
    ids = sorted(ids)
    if len(ids) > 1 and ids == list(range(ids[0], ids[-1] + 1)):
        return f"{ids[0]}-{ids[-1]}"
    return ",".join(str(i) for i in ids)


def serve_command(ports: Sequence[InstancePorts], mission: str = "MISSION_FILE",
                  informed: str = "INFORMED_IDS") -> list[str]:  # fmt: skip
    """The ``swarm-guidance serve`` command line that guides the swarm over its serial0 links.

    ``mission`` and ``informed`` are placeholders for the user to fill in.
    """
    cmd = ["swarm-guidance", "serve"]
    for p in ports:
        cmd += ["--connect", f"udpin:127.0.0.1:{p.service}"]
    # the service has serial0 of each plane to itself (the ground station is on serial1),
    # so it may stop the streams it does not use there
    cmd += ["--vehicles", _id_range([p.system_id for p in ports]), "--autopilot", "ardupilot",
            "--take-control", "--stop-unused-streams", "--mission", mission,
            "--informed", informed]  # fmt: skip
    return cmd


def find_defaults(binary: Path) -> Path | None:
    """``Tools/autotest/models/plane.parm`` of the ArduPilot tree the binary was built in
    (``TREE/build/sitl/bin/arduplane``), looked for in each folder above the binary."""
    for parent in binary.resolve().parents:
        cand = parent / DEFAULTS_IN_TREE
        if cand.is_file():
            return cand
    return None


def ports_in_use(ports: Sequence[InstancePorts]) -> list[str]:
    """The ports the launcher and SITL would bind that something else holds already."""
    busy = []
    for p in ports:
        for host, port, what in (("127.0.0.1", p.control, "launcher"),
                                 ("0.0.0.0", p.rcin, "SITL RC input")):  # fmt: skip
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                try:
                    s.bind((host, port))
                except OSError:
                    busy.append(f"UDP {port} ({what}, vehicle {p.system_id})")
    return busy


def only_loopback() -> bool:
    """Whether this process sees no network interface but ``lo`` (a namespace of its own)."""
    try:
        return all(name == "lo" for _, name in socket.if_nameindex())
    except OSError:
        return False


# ------------------------------------------------------------------ configuration


@dataclass(frozen=True)
class SitlConfig:
    """What the launcher starts. ``binary`` defaults to ``$ARDUPLANE_SITL``; ``defaults`` to
    ``Tools/autotest/models/plane.parm`` of the binary's tree."""

    count: int
    home: tuple[float, float, float]  # lat, lon (deg), alt (m AMSL)
    binary: Path | None = None
    defaults: Path | None = None
    layout: str = "line"
    spacing_m: float = 60.0
    heading_deg: float = 0.0
    altitude_base_m: float = 80.0
    altitude_step_m: float = 10.0
    speedup: float = 1.0
    base_port: int = DEFAULT_BASE_PORT
    workdir: Path = DEFAULT_WORKDIR

    def resolved(self, environ: dict[str, str] | None = None) -> SitlConfig:
        """This configuration with the binary and defaults file found and checked.

        Raises :class:`SitlSetupError` naming what is missing.
        """
        env = os.environ if environ is None else environ
        binary = self.binary or (Path(env[BINARY_ENV]) if env.get(BINARY_ENV) else None)
        if binary is None:
            raise SitlSetupError(f"no SITL binary: give --binary PATH or set {BINARY_ENV} "
                                 "(build it as docs/sitl.md says)")  # fmt: skip
        binary = binary.expanduser().absolute()
        if not binary.is_file():
            raise SitlSetupError(f"{binary}: no such SITL binary (--binary or {BINARY_ENV})")
        if not os.access(binary, os.X_OK):
            raise SitlSetupError(f"{binary}: the SITL binary is not executable")
        defaults = self.defaults
        if defaults is None:
            defaults = find_defaults(binary)
            if defaults is None:
                raise SitlSetupError(f"no {DEFAULTS_IN_TREE} in any folder above {binary}: "
                                     "give --defaults PARMFILE")  # fmt: skip
        defaults = defaults.expanduser().absolute()
        if not defaults.is_file():
            raise SitlSetupError(f"{defaults}: no such defaults file (--defaults)")
        workdir = self.workdir.expanduser().absolute()
        for what, path in (("defaults file", defaults), ("--workdir", workdir)):
            if "," in str(path):  # SITL splits --defaults at commas
                raise SitlSetupError(f"{path}: the {what} path must not contain a comma")
        if not (self.speedup > 0.0 and math.isfinite(self.speedup)):
            raise SitlSetupError(f"--speedup: expected a number > 0, got {self.speedup:g}")
        if not (self.spacing_m > 0.0 and math.isfinite(self.spacing_m)):
            raise SitlSetupError(f"--spacing: expected metres > 0, got {self.spacing_m:g}")
        lat, lon, _ = self.home
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise SitlSetupError(f"--home: latitude / longitude out of range: {lat}, {lon}")
        port_layout(self.count, self.base_port)
        takeoff_altitudes(self.count, self.altitude_base_m, self.altitude_step_m)
        home_offsets_enu(self.count, self.layout, self.spacing_m, self.heading_deg)
        return replace(self, binary=binary, defaults=defaults, workdir=workdir)


# ------------------------------------------------------------------ take-off (pure)


@dataclass
class Telemetry:
    """What the launcher knows of one vehicle, from its own link. Times are clock seconds."""

    heartbeat_s: float | None = None
    system_id: int | None = None  # the id its heartbeats carry
    mode: int | None = None
    armed: bool = False
    gps_fix: int = 0
    position_valid: bool = False  # GLOBAL_POSITION_INT lat / lon non-zero
    rel_alt_m: float = math.nan
    params: dict[str, float] = field(default_factory=dict)
    acks: list[tuple[int, int]] = field(default_factory=list)  # (command, result), unread
    text: str = ""  # the last STATUSTEXT


@dataclass(frozen=True)
class SetParam:
    name: str
    value: float


@dataclass(frozen=True)
class SetMode:
    mode: int


@dataclass(frozen=True)
class Arm:
    pass


@dataclass(frozen=True)
class MessageInterval:
    message_id: int
    hz: float


Action = SetParam | SetMode | Arm | MessageInterval


class Phase(enum.Enum):
    STARTING = "starting"
    GPS = "waiting for GPS"
    ALTITUDE = "setting TKOFF_ALT"
    MODE = "mode TAKEOFF"
    ARMING = "arming"
    CLIMBING = "climbing"
    LOITER = "mode LOITER"
    AIRBORNE = "airborne"
    HANDED_OVER = "handed over"
    FAILED = "failed"


DONE = (Phase.AIRBORNE, Phase.HANDED_OVER)


class Takeoff:
    """The take-off of one vehicle: wait for a GPS position, set ``TKOFF_ALT``, mode TAKEOFF,
    arm (retried with a growing back-off while the pre-arm checks fail), LOITER once within
    :data:`ALTITUDE_TOLERANCE_M` of the take-off altitude.

    :meth:`step` reads the vehicle's :class:`Telemetry` (and consumes its ACKs) and returns
    the actions to send now. Every request is repeated until the telemetry shows it took
    effect. Once armed, a mode nobody here asked for means someone else (a pilot, the
    guidance service) has the vehicle: it is handed over and never commanded again.
    """

    RETRY_S = 1.5
    ARM_BACKOFF_S = (1.0, 1.5, 3.0)  # first, growth factor, cap
    MAX_ARM_ATTEMPTS = 60

    def __init__(self, system_id: int, altitude_m: float):
        self.system_id = system_id
        self.altitude_m = float(altitude_m)
        self.phase = Phase.STARTING
        self.arm_attempts = 0
        self.reason = ""  # why the last request was refused, or why it failed
        self.times: dict[str, float] = {}  # when each phase was first reached
        self._next_s = -math.inf
        self._streams_ok = False
        self._next_stream_s = -math.inf

    @property
    def done(self) -> bool:
        return self.phase in DONE

    def _enter(self, phase: Phase, now: float) -> None:
        self.phase = phase
        self.reason = ""  # a refusal of the phase before no longer applies
        self.times.setdefault(phase.name.lower(), now)
        self._next_s = -math.inf

    def _due(self, now: float, period: float) -> bool:
        if now < self._next_s:
            return False
        self._next_s = now + period
        return True

    def _arm_backoff(self) -> float:
        first, growth, cap = self.ARM_BACKOFF_S
        return min(first * growth ** max(self.arm_attempts - 1, 0), cap)

    def step(self, tel: Telemetry, now: float) -> list[Action]:
        acts: list[Action] = []
        for command, result in tel.acks:
            if command == CMD_SET_MESSAGE_INTERVAL and result == MAV_RESULT_ACCEPTED:
                self._streams_ok = True
            elif command == CMD_COMPONENT_ARM_DISARM and result == MAV_RESULT_ACCEPTED:
                if self.phase is Phase.ARMING:  # armed: the heartbeat that says so is coming
                    self._next_s = max(self._next_s, now + 3.0)
            elif command in (CMD_COMPONENT_ARM_DISARM, CMD_DO_SET_MODE) and result:
                what = "arm" if command == CMD_COMPONENT_ARM_DISARM else "mode change"
                self.reason = f"{what} refused (result {result})" + (
                    f": {tel.text}" if tel.text else "")
        tel.acks.clear()
        if tel.heartbeat_s is None or self.phase in (*DONE, Phase.FAILED):
            return acts
        if not self._streams_ok and now >= self._next_stream_s:
            self._next_stream_s = now + 5.0
            acts += [MessageInterval(m, hz) for m, hz in CONTROL_STREAM_HZ.items()]
        if self.phase is Phase.STARTING:
            self._enter(Phase.GPS, now)
        # both: SITL reports a non-zero position (drifting about 0 N 0 E) ~6 s before its fix
        if self.phase is Phase.GPS and tel.gps_fix >= 3 and tel.position_valid:
            self._enter(Phase.ALTITUDE, now)
        if self.phase is Phase.ALTITUDE:
            if abs(tel.params.get("TKOFF_ALT", math.nan) - self.altitude_m) < 0.01:
                self._enter(Phase.MODE, now)
            elif self._due(now, self.RETRY_S):
                acts.append(SetParam("TKOFF_ALT", self.altitude_m))
        if self.phase is Phase.MODE:
            if tel.mode == MODE_TAKEOFF:
                self._enter(Phase.ARMING, now)
            elif tel.armed:  # armed by someone else in another mode
                self._enter(Phase.HANDED_OVER, now)
            elif self._due(now, self.RETRY_S):
                acts.append(SetMode(MODE_TAKEOFF))
        if self.phase is Phase.ARMING:
            if tel.armed and tel.mode == MODE_TAKEOFF:
                self._enter(Phase.CLIMBING, now)
            elif tel.armed:
                self._enter(Phase.HANDED_OVER, now)
            elif tel.mode != MODE_TAKEOFF:
                self._enter(Phase.MODE, now)  # someone changed the mode before arming
            elif now >= self._next_s:
                if self.arm_attempts >= self.MAX_ARM_ATTEMPTS:
                    self.phase = Phase.FAILED
                    self.reason = (f"not armed after {self.arm_attempts} attempts"
                                   + (f"; last: {self.reason}" if self.reason else ""))  # fmt: skip
                    return acts
                self.arm_attempts += 1
                self._next_s = now + self._arm_backoff()
                acts.append(Arm())
        if self.phase is Phase.CLIMBING:
            if not tel.armed:
                self._enter(Phase.MODE, now)
                self.reason = "disarmed during the climb"
            elif tel.mode != MODE_TAKEOFF:
                self._enter(Phase.HANDED_OVER, now)
            elif tel.rel_alt_m >= self.altitude_m - ALTITUDE_TOLERANCE_M:
                self._enter(Phase.LOITER, now)
        if self.phase is Phase.LOITER:
            if tel.mode == MODE_LOITER and tel.armed:
                self._enter(Phase.AIRBORNE, now)
            elif tel.mode != MODE_TAKEOFF:
                self._enter(Phase.HANDED_OVER, now)
            elif self._due(now, self.RETRY_S):
                acts.append(SetMode(MODE_LOITER))
        return acts

    def status(self, tel: Telemetry) -> str:
        """A few words on where this vehicle is, for the one-line status."""
        alt = f"{tel.rel_alt_m:.0f}" if math.isfinite(tel.rel_alt_m) else "?"
        ph = self.phase
        if ph is Phase.ARMING:
            return f"{self.system_id} arming (try {self.arm_attempts})"
        if ph in (Phase.CLIMBING, Phase.LOITER):
            return f"{self.system_id} climbing {alt}/{self.altitude_m:.0f} m"
        if ph in DONE:
            return f"{self.system_id} {mode_name(tel.mode)} {alt} m"
        return f"{self.system_id} {ph.value}"


def mode_name(mode: int | None) -> str:
    return "no heartbeat" if mode is None else MODE_NAMES.get(mode, f"mode {mode}")


# ------------------------------------------------------------------ MAVLink and processes


class _ControlLink:
    """The launcher's own link to one vehicle (its serial2): ``udpin:127.0.0.1:PORT``."""

    def __init__(self, port: int, system_id: int, clock: Callable[[], float]):
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        self.system_id = system_id
        self.clock = clock
        self.tel = Telemetry()
        self.modes: list[tuple[float, int]] = []  # (time, mode) at every change
        self.texts: list[tuple[float, str]] = []
        try:
            self.conn: Any = mavutil.mavlink_connection(
                f"udpin:127.0.0.1:{port}", source_system=CONTROL_SYSTEM_ID,
                source_component=CONTROL_COMPONENT_ID, dialect="ardupilotmega")  # fmt: skip
        except OSError as e:
            raise SitlSetupError(f"UDP {port} (launcher, vehicle {system_id}): {e}") from e
        self._mav = self.conn.mav

    def poll(self) -> None:
        tel = self.tel
        while True:
            try:
                m = self.conn.recv_msg()
            except (OSError, ValueError):  # a malformed datagram: drop it
                continue
            if m is None:
                return
            t = m.get_type()
            if t == "BAD_DATA" or m.get_srcComponent() != 1:
                continue
            if t == "HEARTBEAT":
                if m.type in (6, 18):  # a ground station or onboard computer, routed here
                    continue
                now = self.clock()
                tel.heartbeat_s, tel.system_id = now, m.get_srcSystem()
                if tel.mode != m.custom_mode:
                    self.modes.append((now, int(m.custom_mode)))
                tel.mode = int(m.custom_mode)
                tel.armed = bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            elif m.get_srcSystem() != self.system_id:
                continue
            elif t == "GLOBAL_POSITION_INT":
                tel.position_valid = m.lat != 0 or m.lon != 0
                tel.rel_alt_m = m.relative_alt / 1000.0
            elif t == "GPS_RAW_INT":
                tel.gps_fix = int(m.fix_type)
            elif t == "PARAM_VALUE":
                tel.params[str(m.param_id).rstrip("\x00")] = float(m.param_value)
            elif t == "COMMAND_ACK":
                tel.acks.append((int(m.command), int(m.result)))
            elif t == "STATUSTEXT":
                tel.text = str(m.text).rstrip("\x00")
                self.texts.append((self.clock(), tel.text))

    def send(self, act: Action) -> None:
        # Takeoff sends nothing before a heartbeat, so the udpin socket knows its peer
        mav, sid = self._mav, self.system_id
        if isinstance(act, SetParam):
            mav.param_set_send(sid, 1, act.name.encode(), act.value, 9)  # MAV_PARAM_TYPE_REAL32
        elif isinstance(act, SetMode):
            mav.command_long_send(sid, 1, CMD_DO_SET_MODE, 0, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                  act.mode, 0, 0, 0, 0, 0)  # fmt: skip
        elif isinstance(act, Arm):
            mav.command_long_send(sid, 1, CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        elif isinstance(act, MessageInterval):
            mav.command_long_send(sid, 1, CMD_SET_MESSAGE_INTERVAL, 0, act.message_id,
                                  1e6 / act.hz, 0, 0, 0, 0, 0)  # fmt: skip

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()


@dataclass
class _Instance:
    ports: InstancePorts
    home: np.ndarray  # (4,) lat, lon, alt, hdg
    altitude_m: float
    dir: Path
    command: list[str]
    proc: subprocess.Popen[bytes] | None = None
    link: _ControlLink | None = None
    takeoff: Takeoff | None = None
    logs: list[IO[bytes]] = field(default_factory=list)


class SitlSwarm:
    """ArduPlane SITL instances, one per vehicle, with the launcher's own links to them.

    ``with SitlSwarm(config) as swarm:`` starts them (:meth:`start`) and stops everything it
    started on the way out (:meth:`stop`); :meth:`wait_ready` waits for every vehicle's
    heartbeat and :meth:`wait_airborne` flies them to their take-off altitudes. Each instance
    runs in ``WORKDIR/vehicle-<sysid>/`` (``eeprom.bin``, ``identity.parm``, ``stdout.log``,
    ``stderr.log``); ``WORKDIR/launcher.log`` records mode changes and status texts.

    SITL exits when its parent exits: keep this object (its process) alive while flying.
    """

    def __init__(self, config: SitlConfig, *, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 environ: dict[str, str] | None = None):  # fmt: skip
        self.config = config.resolved(environ)
        self.clock, self.sleep = clock, sleep
        c = self.config
        self.ports = port_layout(c.count, c.base_port)
        self.homes = instance_homes(c.home, c.count, c.layout, c.spacing_m, c.heading_deg)
        self.altitudes_m = takeoff_altitudes(c.count, c.altitude_base_m, c.altitude_step_m)
        self.instances = [
            _Instance(p, self.homes[k], float(self.altitudes_m[k]),
                      c.workdir / f"vehicle-{p.system_id}",
                      instance_command(c.binary or "", c.defaults or "",
                                       c.workdir / f"vehicle-{p.system_id}" / "identity.parm",
                                       p, self.homes[k], c.speedup))
            for k, p in enumerate(self.ports)
        ]  # fmt: skip
        self.started_s = math.nan
        self._log: IO[str] | None = None
        self._logged: dict[int, tuple[int, int]] = {}

    # -- life cycle

    def __enter__(self) -> SitlSwarm:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Check the ports, then start every instance and open the launcher's links.

        Raises :class:`SitlSetupError` (nothing started) when a port is held already.
        """
        busy = ports_in_use(self.ports)
        if busy:
            raise SitlSetupError("port(s) in use: " + ", ".join(busy) + " (another swarm "
                                 "running? choose --base-port, or stop it)")  # fmt: skip
        self.config.workdir.mkdir(parents=True, exist_ok=True)
        self._log = open(self.config.workdir / "launcher.log", "w", encoding="utf-8")  # noqa: SIM115
        self.started_s = self.clock()
        try:
            for inst in self.instances:
                inst.dir.mkdir(parents=True, exist_ok=True)
                (inst.dir / "identity.parm").write_text(identity_parm(inst.ports.system_id))
                inst.link = _ControlLink(inst.ports.control, inst.ports.system_id, self.clock)
                inst.takeoff = Takeoff(inst.ports.system_id, inst.altitude_m)
            for inst in self.instances:
                out = open(inst.dir / "stdout.log", "wb")  # noqa: SIM115
                err = open(inst.dir / "stderr.log", "wb")  # noqa: SIM115
                inst.logs = [out, err]
                (inst.dir / "command.txt").write_text(shlex.join(inst.command) + "\n")
                # its own process group: a Ctrl-C at the terminal reaches the launcher, which
                # stops the instances itself; stop() signals the whole group
                inst.proc = subprocess.Popen(inst.command, cwd=inst.dir, stdin=subprocess.DEVNULL,
                                             stdout=out, stderr=err, process_group=0)  # fmt: skip
                self._note(f"vehicle {inst.ports.system_id}: started, pid {inst.proc.pid}")
        except BaseException:
            self.stop()
            raise

    def stop(self, grace_s: float = 5.0) -> None:
        """Stop every instance (SIGTERM to its process group, SIGKILL after ``grace_s``),
        close the links and the log files. Safe to call more than once."""
        procs = [i.proc for i in self.instances if i.proc is not None]
        for p in procs:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for p in procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        for inst in self.instances:
            inst.proc = None
            if inst.link is not None:
                inst.link.close()
                inst.link = None
            for f in inst.logs:
                f.close()
            inst.logs = []
        if self._log is not None:
            self._note("stopped")
            self._log.close()
            self._log = None

    # -- watching

    def elapsed_s(self) -> float:
        return self.clock() - self.started_s

    def _note(self, text: str) -> None:
        if self._log is not None:
            t = self.elapsed_s() if math.isfinite(self.started_s) else 0.0
            self._log.write(f"{t:9.2f} s  {text}\n")
            self._log.flush()

    def _links(self) -> list[tuple[_Instance, _ControlLink, Takeoff]]:
        out = []
        for inst in self.instances:
            if inst.link is None or inst.takeoff is None:
                raise SitlRunError("the swarm is not started")
            out.append((inst, inst.link, inst.takeoff))
        return out

    def poll(self) -> None:
        """Read every link; raise :class:`SitlRunError` if an instance has exited or answers
        with the wrong system id."""
        for inst, link, _ in self._links():
            link.poll()
            sid = inst.ports.system_id
            modes, texts = len(link.modes), len(link.texts)
            seen_m, seen_t = self._logged.get(sid, (0, 0))
            for _, m in link.modes[seen_m:]:
                self._note(f"vehicle {sid}: mode {m} {mode_name(m)}"
                           f"{' (armed)' if link.tel.armed else ''}")  # fmt: skip
            for _, text in link.texts[seen_t:]:
                self._note(f"vehicle {sid}: {text}")
            self._logged[sid] = (modes, texts)
            if link.tel.system_id not in (None, sid):
                raise SitlRunError(
                    f"vehicle {sid} (instance {inst.ports.instance}) answers as system "
                    f"{link.tel.system_id}: its ArduPilot tree ignored the id in "
                    f"{inst.dir / 'identity.parm'}")  # fmt: skip
            assert inst.proc is not None
            rc = inst.proc.poll()
            if rc is not None:
                raise SitlRunError(f"vehicle {sid}: SITL exited with status {rc}; see "
                                   f"{inst.dir / 'stderr.log'} and stdout.log")  # fmt: skip

    def telemetry(self, system_id: int) -> Telemetry:
        """The launcher's latest knowledge of one vehicle."""
        link = self.instances[system_id - 1].link
        if link is None:
            raise SitlRunError("the swarm is not started")
        return link.tel

    def status_line(self) -> str:
        """One line: each vehicle's take-off phase, or mode and altitude."""
        parts = [tk.status(link.tel) for _, link, tk in self._links()]
        return f"{self.elapsed_s():6.1f} s | " + " | ".join(parts)

    def wait_ready(self, timeout: float = 60.0,
                   on_status: Callable[[str], None] | None = None) -> None:  # fmt: skip
        """Wait until every vehicle's heartbeat has arrived on the launcher's link."""
        deadline = self.clock() + timeout
        while True:
            self.poll()
            missing = [i.ports.system_id for i, link, _ in self._links()
                       if link.tel.heartbeat_s is None]  # fmt: skip
            if not missing:
                return
            if self.clock() >= deadline:
                raise SitlRunError(f"no heartbeat after {timeout:g} s from vehicle(s) "
                                   f"{_id_range(missing)}; see their stdout.log / stderr.log "
                                   f"under {self.config.workdir}")  # fmt: skip
            if on_status is not None:
                on_status(f"{self.elapsed_s():6.1f} s | waiting for heartbeats from "
                          f"{_id_range(missing)}")  # fmt: skip
            self.sleep(0.05)

    def wait_airborne(self, timeout: float = 300.0,
                      on_status: Callable[[str], None] | None = None,
                      status_period_s: float = 1.0) -> dict[int, float]:  # fmt: skip
        """Take every vehicle off (see :class:`Takeoff`) and wait until each is in LOITER
        (or was handed over). Returns the seconds since :meth:`start` at which each vehicle
        was airborne, by system id.

        Raises :class:`TakeoffTimeout` naming the vehicles that did not get airborne within
        ``timeout`` seconds, and :class:`SitlRunError` if one failed for good.
        """
        t0 = self.clock()
        next_status = t0
        while True:
            self.poll()
            now = self.clock()
            for _, link, tk in self._links():
                before = tk.phase
                for act in tk.step(link.tel, now):
                    link.send(act)
                if tk.phase is not before:
                    self._note(f"vehicle {tk.system_id}: {tk.phase.value}"
                               f"{' (' + tk.reason + ')' if tk.reason else ''}")  # fmt: skip
            rows = self._links()
            failed = [tk for _, _, tk in rows if tk.phase is Phase.FAILED]
            if failed:
                raise SitlRunError("take-off failed: " + "; ".join(
                    f"vehicle {tk.system_id}: {tk.reason}" for tk in failed))  # fmt: skip
            if all(tk.done for _, _, tk in rows):
                if on_status is not None:
                    on_status(self.status_line())
                return {tk.system_id: tk.times.get(tk.phase.name.lower(), now) - self.started_s
                        for _, _, tk in rows}  # fmt: skip
            if now - t0 >= timeout:
                late = [tk for _, _, tk in rows if not tk.done]
                raise TakeoffTimeout(
                    f"not airborne after {timeout:g} s: " + "; ".join(
                        f"vehicle {tk.system_id} ({tk.status(link.tel)}"
                        f"{', ' + tk.reason if tk.reason else ''})"
                        for _, link, tk in rows if not tk.done),
                    [tk.system_id for tk in late])  # fmt: skip
            if on_status is not None and now >= next_status:
                on_status(self.status_line())
                next_status = now + status_period_s
            self.sleep(0.02)

    def hold(self, duration: float | None = None,
             on_status: Callable[[str], None] | None = None,
             status_period_s: float = 5.0) -> None:  # fmt: skip
        """Keep the instances alive (this process is their parent) and watch them, for
        ``duration`` seconds or until interrupted. Sends nothing."""
        t0 = self.clock()
        next_status = t0 + status_period_s
        while duration is None or self.clock() - t0 < duration:
            self.poll()
            if on_status is not None and self.clock() >= next_status:
                on_status(f"{self.elapsed_s():6.1f} s | " + " | ".join(
                    f"{sid} {mode_name(t.mode)}{' armed' if t.armed else ''} "
                    f"{t.rel_alt_m:.0f} m" for sid, t in
                    ((i.ports.system_id, self.telemetry(i.ports.system_id))
                     for i in self.instances)))  # fmt: skip
                next_status += status_period_s
            self.sleep(0.1)


# ------------------------------------------------------------------ command line


def port_table(swarm: SitlSwarm) -> str:
    """The layout as printed at start: one row per vehicle."""
    rows = ["vehicle  instance  home lat, lon, alt, hdg                take-off  service  "
            "GCS     launcher  folder"]  # fmt: skip
    for inst in swarm.instances:
        p, h = inst.ports, inst.home
        rows.append(f"{p.system_id:7d}  {p.instance:8d}  {h[0]:12.7f}, {h[1]:12.7f}, "
                    f"{h[2]:6.1f}, {h[3]:5.1f}  {inst.altitude_m:6.0f} m  {p.service:7d}  "
                    f"{p.gcs:6d}  {p.control:8d}  {inst.dir}")  # fmt: skip
    return "\n".join(rows)


def _home(text: str) -> tuple[float, float, float]:
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise SitlSetupError(f"--home: expected LAT,LON,ALT (degrees, degrees, m AMSL), "
                             f"got {text!r}")  # fmt: skip
    return v[0], v[1], v[2]


def _altitudes(text: str) -> tuple[float, float]:
    base, _, step = text.partition(":")
    try:
        b, s = float(base), float(step or 0.0)
    except ValueError as e:
        raise SitlSetupError(f"--altitudes: expected BASE:STEP in metres (80:10), "
                             f"got {text!r}") from e  # fmt: skip
    return b, s


def config_from_args(args: argparse.Namespace) -> SitlConfig:
    """The :class:`SitlConfig` of the ``sitl`` sub-command's options."""
    base, step = _altitudes(args.altitudes)
    return SitlConfig(
        count=args.count, home=_home(args.home),
        binary=Path(args.binary) if args.binary else None,
        defaults=Path(args.defaults) if args.defaults else None,
        layout=args.layout, spacing_m=args.spacing, heading_deg=args.heading,
        altitude_base_m=base, altitude_step_m=step, speedup=args.speedup,
        base_port=args.base_port, workdir=Path(args.workdir),
    )  # fmt: skip


def _printer(quiet: bool, every_s: float = 10.0) -> Callable[[str], None]:
    """Status lines: rewritten in place on a terminal; otherwise printed when they change
    (after the elapsed time) or every ``every_s`` seconds."""
    tty = sys.stdout.isatty()
    last_body, last_s = [""], [-math.inf]

    def show(line: str) -> None:
        if quiet:
            return
        if tty:
            print("\r" + line[:200].ljust(100), end="", flush=True)
            return
        body = line.partition("|")[2]
        now = time.monotonic()
        if body != last_body[0] or now - last_s[0] >= every_s:
            last_body[0], last_s[0] = body, now
            print(line, flush=True)

    return show


def _main(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    swarm = SitlSwarm(config)  # checks the binary and defaults file: exit 2, nothing started
    show = _printer(args.quiet)
    tty = sys.stdout.isatty() and not args.quiet
    previous = signal.signal(signal.SIGTERM, signal.default_int_handler)  # stop as on Ctrl-C
    phase = "starting"
    try:
        with swarm:
            c = swarm.config
            print(f"{c.count} ArduPlane SITL instance(s) from {c.binary} (defaults {c.defaults}), "
                  f"speedup {c.speedup:g}, {c.layout} at {c.spacing_m:g} m")  # fmt: skip
            print(port_table(swarm))
            print("links: serial0 -> the service (udpin on the 'service' port), serial1 -> a "
                  "ground station ('GCS'), serial2 -> this launcher")  # fmt: skip
            if not only_loopback():
                print("note: SITL binds UDP 5501 + 10 i on every interface; on a shared "
                      "machine run this inside a network namespace (docs/sitl.md)")  # fmt: skip
            phase = "waiting for heartbeats"
            swarm.wait_ready(args.ready_timeout, on_status=show)
            if not args.no_takeoff:
                phase = "take-off"
                times = swarm.wait_airborne(args.takeoff_timeout, on_status=show)
                if tty:
                    print()
                print("airborne: " + ", ".join(f"vehicle {sid} at {t:.1f} s"
                                               for sid, t in times.items()))  # fmt: skip
            elif tty:
                print()
            phase = "holding"  # the swarm is up: from here on, a stop is the normal end
            print("\nguide them with (fill in MISSION_FILE and INFORMED_IDS; the mission's "
                  "home or --origin should be near --home):")  # fmt: skip
            print("  " + shlex.join(serve_command(swarm.ports)))
            gcs = [p.gcs for p in swarm.ports]
            print("ground station: listen on UDP " + ", ".join(map(str, gcs)) + ", e.g.")
            print("  mavproxy.py " + " ".join(f"--master udpin:127.0.0.1:{p}" for p in gcs))
            how = (f"for {args.duration:g} s" if args.duration is not None
                   else "until Ctrl-C or SIGTERM")  # fmt: skip
            print(f"holding the swarm {how}; output of each instance in its folder", flush=True)
            swarm.hold(args.duration, on_status=show)
    except KeyboardInterrupt:
        if tty:
            print()
        if phase != "holding":
            print(f"swarm-guidance sitl: interrupted while {phase}; stopped", file=sys.stderr)
            return 130
    except SitlRunError as e:  # started, then failed: exit 1 (setup errors exit 2)
        if tty:
            print()
        print(f"swarm-guidance sitl: error: {e}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
    print("stopped every SITL instance")
    return 0


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``sitl`` sub-command to the swarm-guidance command line."""
    s = subparsers.add_parser(
        "sitl", help="launch ArduPlane SITL instances and take them off",
        description="Launch ArduPlane SITL instances (system ids 1..N) with a fixed port "
                    "layout, take them off, print the serve command (docs/sitl.md).",
    )  # fmt: skip
    s.add_argument("--count", type=int, required=True, help="number of vehicles (sysid 1..N)")
    s.add_argument("--binary", help=f"ArduPlane SITL binary (default: ${BINARY_ENV})")
    s.add_argument("--defaults", help=f"defaults file (default: {DEFAULTS_IN_TREE} of the "
                                      "binary's ArduPilot tree)")  # fmt: skip
    s.add_argument("--home", required=True,
                   help="LAT,LON,ALT of the centre of the homes (write --home=-35.36,...)")
    s.add_argument("--layout", choices=("line", "ring"), default="line",
                   help="line: perpendicular to the heading; ring: facing along it (ccw)")
    s.add_argument("--spacing", type=float, default=60.0, help="between neighbours, m (60)")
    s.add_argument("--heading", type=float, default=0.0, help="take-off heading, deg (0)")
    s.add_argument("--altitudes", default="80:10", metavar="BASE:STEP",
                   help="take-off altitude of vehicle i: BASE + STEP i, m above home (80:10)")
    s.add_argument("--speedup", type=float, default=1.0, help="SITL speed-up factor (1)")
    s.add_argument("--base-port", type=int, default=DEFAULT_BASE_PORT,
                   help="vehicle i's links on UDP P + 10 i + {0 service, 1 GCS, 2 launcher} "
                        f"(default {DEFAULT_BASE_PORT})")  # fmt: skip
    s.add_argument("--workdir", default=str(DEFAULT_WORKDIR),
                   help=f"folder of the instances' folders (default {DEFAULT_WORKDIR})")
    s.add_argument("--no-takeoff", action="store_true", help="start them on the ground")
    s.add_argument("--duration", type=float,
                   help="stop this many seconds after the swarm is up (default: Ctrl-C)")
    s.add_argument("--takeoff-timeout", type=float, default=300.0,
                   help="seconds for every vehicle to get airborne (300)")
    s.add_argument("--ready-timeout", type=float, default=60.0,
                   help="seconds for every vehicle's first heartbeat (60)")
    s.add_argument("--quiet", action="store_true", help="no status lines")
    s.set_defaults(func=_main)
    return s
