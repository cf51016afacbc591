"""The simulated autopilot of one aircraft: ArduPlane's modes, arming and GUIDED semantics.

No MAVLink types here: :class:`Autopilot` takes plain numbers (mode numbers, MAV_CMD ids and
their params, as ArduPlane reads them) and drives one aircraft of a :class:`FlightSim` through
its setpoints. The MAVLink endpoint (:mod:`flight_sim.mavlink_endpoint`) decodes messages and
calls it; tests may call it directly.

Behaviour imitated (ArduPlane ``GCS_MAVLink_Plane.cpp``, ``mode_guided.cpp``; see the
project's ``docs/design/flight.md`` §4, §10):

- modes MANUAL 0, CIRCLE 1, AUTO 10, RTL 11, LOITER 12, GUIDED 15 (ArduPlane's numbers);
- GUIDED loiters about the guided point (the position where GUIDED was entered, moved by
  DO_REPOSITION or MISSION_ITEM_INT current = 2); SET_ATTITUDE_TARGET forces roll, pitch, the
  rudder (Euler yaw, used directly as rudder) and throttle as its type_mask says; each forced
  axis expires 3 s after its last message; GUIDED_CHANGE_SPEED / ALTITUDE / HEADING hold until
  the mode changes; any mode change clears every override;
- AUTO flies the uploaded mission (item 0 is home, as in ArduPilot) and, after its last item,
  returns to launch (RTL: loiter about home);
- disarmed, the motor stops; disarming in flight is refused unless forced (param2 21196);
- :meth:`Autopilot.failsafe` stands in for ArduPlane's failsafes: a mode change announced by
  a CRITICAL status text.

What the autopilot has to tell its ground stations (status texts, mission items reached) it
hands as :data:`Notice` values to every queue taken with :meth:`Autopilot.subscribe`: one per
MAVLink link, so each link sends every notice once, as ArduPilot sends each text on every
channel.

Times are simulated seconds (the clock of the :class:`FlightSim`), so expiries scale with the
simulation speed-up as they do in SITL.

:class:`PX4Autopilot` is the PX4 personality (``flight-sim --autopilot px4``): PX4's custom
modes (main mode << 16 | sub mode << 24) MANUAL, AUTO.LOITER, AUTO.MISSION, AUTO.RTL and
OFFBOARD, each flown by the ArduPlane behaviour of the same kind; OFFBOARD as PX4 fixed-wing
offboard with attitude setpoints (see its docstring).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pymap3d

from flight_sim.control import G
from flight_sim.errors import ConfigError
from flight_sim.sim import FlightSim

# ArduPlane mode numbers.
MANUAL, CIRCLE, AUTO, RTL, LOITER, GUIDED = 0, 1, 10, 11, 12, 15
MODE_NAMES = {
    MANUAL: "MANUAL",
    CIRCLE: "CIRCLE",
    AUTO: "AUTO",
    RTL: "RTL",
    LOITER: "LOITER",
    GUIDED: "GUIDED",
}

# MAV_RESULT.
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4

# MAV_SEVERITY, for status texts.
SEVERITY_EMERGENCY, SEVERITY_CRITICAL, SEVERITY_WARNING, SEVERITY_INFO = 0, 2, 4, 6

# MAV_CMD ids used here.
CMD_NAV_WAYPOINT = 16
CMD_NAV_LOITER_UNLIM = 17
CMD_NAV_LOITER_TURNS = 18
CMD_NAV_LOITER_TIME = 19
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_DO_SET_MODE = 176
CMD_DO_CHANGE_SPEED = 178
CMD_DO_REPOSITION = 192
CMD_DO_SET_MISSION_CURRENT = 224
CMD_MISSION_START = 300
CMD_COMPONENT_ARM_DISARM = 400
CMD_GUIDED_CHANGE_SPEED = 43000
CMD_GUIDED_CHANGE_ALTITUDE = 43001
CMD_GUIDED_CHANGE_HEADING = 43002

FORCE_DISARM_MAGIC = 21196
GLIDE_RAD = math.atan(1.0 / 10.0)
"""Flight-path angle flown with the motor off (a glide ratio of 10), rad."""
OVERRIDE_TIMEOUT_S = 3.0
"""A forced axis of SET_ATTITUDE_TARGET lasts this long after its last message."""

# MAV_FRAME values whose z is above home rather than AMSL.
_RELATIVE_FRAMES = frozenset({3, 6, 10, 11})
_GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})


def default_params(sim: FlightSim, system_id: int) -> dict[str, float]:
    """The parameter set (ArduPlane 4.5+ names and units) for one aircraft."""
    g = sim.gains
    return {
        "SYSID_THISMAV": float(system_id),
        "SYSID_MYGCS": 255.0,
        "ROLL_LIMIT_DEG": float(np.degrees(g.bank_max_rad)),
        "PTCH_LIM_MAX_DEG": float(np.degrees(g.pitch_max_rad)),
        "PTCH_LIM_MIN_DEG": float(np.degrees(g.pitch_min_rad)),
        "AIRSPEED_MIN": float(g.v_min_mps),
        "AIRSPEED_MAX": float(g.v_max_mps),
        "AIRSPEED_CRUISE": float(g.cruise_mps),
        "TRIM_THROTTLE": float(round(100 * g.throttle_trim)),
        "WP_LOITER_RAD": 60.0,
        "WP_RADIUS": 15.0,
        "RTL_ALTITUDE": 100.0,
        "TECS_CLMB_MAX": float(g.climb_max_mps),
        "TECS_SINK_MAX": float(g.sink_max_mps),
    }


MIN_RADIUS_M = 5.0
"""Smallest loiter radius taken from a command or parameter; smaller ones mean "default"."""


def loiter_radius(value: float, fallback: float) -> float:
    """``|value|`` as a loiter radius (m), or ``fallback`` if it is not finite or too small."""
    if not math.isfinite(value) or abs(value) < MIN_RADIUS_M:
        return fallback
    return abs(value)


def as_int(value: float, default: int = -1) -> int:
    """A float MAVLink parameter read as an integer (mode, flags, ids); ``default`` if it is
    not finite or beyond int32."""
    if not math.isfinite(value) or abs(value) >= 2**31:
        return default
    return int(value)


def forced_axes(type_mask: int) -> tuple[bool, bool, bool, bool]:
    """Which of roll, pitch, yaw (as rudder) and throttle a SET_ATTITUDE_TARGET forces, read
    as ArduPlane reads its ``type_mask``.

    ArduPlane inverts the mask, then takes an Euler angle from the quaternion when either the
    (inverted) attitude bit 7 or that axis's body-rate bit is set, and all three when only
    bit 7 is; the throttle when the inverted bit 6 is set. So 198 forces roll only, 196 roll
    and pitch, 132 roll, pitch and throttle, 0 everything.
    """
    inv = (type_mask ^ 0xFF) & 0xFF
    att = inv & 0b10000111
    all_angles = att == 0b10000000
    return (
        bool(att & 0b10000001) or all_angles,
        bool(att & 0b10000010) or all_angles,
        bool(att & 0b10000100) or all_angles,
        bool(inv & 0b01000000),
    )


@dataclass
class Override:
    """A forced value and the simulated time of its last message (``-inf``: not forced)."""

    value: float = 0.0
    last_s: float = -math.inf

    def active(self, now_s: float) -> bool:
        """Forced and not yet expired."""
        return now_s - self.last_s < OVERRIDE_TIMEOUT_S


@dataclass
class Counters:
    """What was ignored or refused, by reason."""

    bad_bytes: int = 0
    unknown_messages: int = 0
    other_system: int = 0
    rejected_signature: int = 0
    refused_setpoints: int = 0
    handler_errors: int = 0
    commands: dict[int, int] = field(default_factory=dict)


@dataclass(frozen=True)
class StatusText:
    """A text for the ground stations (STATUSTEXT), with its MAV_SEVERITY number."""

    text: str
    severity: int = SEVERITY_INFO


@dataclass(frozen=True)
class ItemReached:
    """Mission item ``seq`` was reached (MISSION_ITEM_REACHED)."""

    seq: int


Notice = StatusText | ItemReached
"""What the autopilot tells every ground station, in the order it happened."""

NOTICE_QUEUE_LEN = 32
"""Notices a subscriber's queue holds; older ones are dropped from a link that is not read."""


@dataclass(frozen=True)
class NavItem:
    """A mission item as AUTO flies it: ``command``, ENU east/north/up (m) and ``params``."""

    seq: int
    command: int
    en_m: tuple[float, float]
    up_m: float
    params: tuple[float, float, float, float]


class Autopilot:
    """Autopilot of aircraft ``index`` of ``sim``.

    Args:
        sim: the simulation whose aircraft this drives.
        index: which aircraft.
        system_id: MAVLink system id (SYSID_THISMAV).
        armed: start armed (an airborne start is armed: it is flying).
        mode: start mode.
    """

    def __init__(
        self,
        sim: FlightSim,
        index: int,
        system_id: int,
        armed: bool = True,
        mode: int = LOITER,
    ) -> None:
        self.sim = sim
        self.index = index
        self.params = default_params(sim, system_id)
        self.armed = armed
        self.mode = mode
        self.counters = Counters()
        self.roll = Override()
        self.pitch = Override()
        self.yaw = Override()
        self.throttle = Override()
        self.guided_en_m = (0.0, 0.0)
        self.guided_up_m = 100.0
        self.guided_radius_m = 60.0
        self.guided_speed: tuple[float, float] | None = None
        self.guided_heading: tuple[float, float] | None = None  # course rad, bank limit rad
        self.loiter_en_m = (0.0, 0.0)
        self.loiter_up_m = 100.0
        self.loiter_radius_m = 60.0
        self.loiter_direction = 1.0
        self.mission: list[NavItem] = []
        self.mission_seq = 0
        self._leg_start_en = (0.0, 0.0)
        self._loiter_start_s: float | None = None
        self._loiter_turn_angle = 0.0
        self._last_bearing: float | None = None
        self._subscribers: list[deque[Notice]] = []
        self._crash_reported = False

    # ----------------------------------------------------------------------------- helpers
    @property
    def system_id(self) -> int:
        """Current SYSID_THISMAV."""
        return int(self.params["SYSID_THISMAV"])

    def _here(self) -> tuple[tuple[float, float], float]:
        p = self.sim.pos_enu_m()[self.index]
        return (float(p[0]), float(p[1])), float(p[2])

    # ----------------------------------------------------------------------------- notices
    def subscribe(self, maxlen: int = NOTICE_QUEUE_LEN) -> deque[Notice]:
        """A new queue that receives every notice from now on (each link takes its own and
        pops from its left). It keeps the ``maxlen`` newest."""
        queue: deque[Notice] = deque(maxlen=maxlen)
        self._subscribers.append(queue)
        return queue

    def unsubscribe(self, queue: deque[Notice]) -> None:
        """Stop filling ``queue`` (a link that closes)."""
        self._subscribers = [q for q in self._subscribers if q is not queue]

    def _notify(self, notice: Notice) -> None:
        for queue in self._subscribers:
            queue.append(notice)

    def _say(self, text: str, severity: int = SEVERITY_INFO) -> None:
        self._notify(StatusText(text, severity))

    def to_enu(
        self, lat_deg: float, lon_deg: float, alt_m: float, frame: int
    ) -> tuple[float, float, float]:
        """ENU (east, north, up) of a geodetic point given in MAV_FRAME ``frame``."""
        home = self.sim.home
        up = alt_m if frame in _RELATIVE_FRAMES else alt_m - home[2]
        e, n, _ = pymap3d.geodetic2enu(lat_deg, lon_deg, home[2], *home)
        return float(e), float(n), float(up)

    # ----------------------------------------------------------------------------- modes
    #: Which autopilot this imitates ("ardupilot" | "px4"); the endpoint speaks accordingly.
    personality = "ardupilot"

    @property
    def custom_mode(self) -> int:
        """The mode as HEARTBEAT.custom_mode carries it (ArduPlane's number)."""
        return self.mode

    @property
    def mode_name(self) -> str:
        return MODE_NAMES.get(self.mode, str(self.mode))

    def set_custom_mode(self, custom_mode: int) -> int:
        """SET_MODE's custom mode (ArduPlane's number here); returns a MAV_RESULT."""
        return self.set_mode(custom_mode)

    def set_mode(self, mode: int) -> int:
        """Switch to ArduPlane mode number ``mode``; returns a MAV_RESULT."""
        if mode not in MODE_NAMES:
            return DENIED
        if mode == AUTO and not self.mission:
            return FAILED
        en, up = self._here()
        self.roll, self.pitch, self.yaw, self.throttle = (
            Override(),
            Override(),
            Override(),
            Override(),
        )
        self.guided_speed = None
        self.guided_heading = None
        radius = self.params["WP_LOITER_RAD"]
        self.loiter_radius_m = loiter_radius(radius, 60.0)
        self.loiter_direction = -1.0 if radius < 0 else 1.0
        if mode == GUIDED:
            self.guided_en_m, self.guided_up_m = en, up
            self.guided_radius_m = self.loiter_radius_m
        elif mode in (LOITER, CIRCLE):
            self.loiter_en_m, self.loiter_up_m = en, up
        elif mode == RTL:
            self.loiter_en_m = (0.0, 0.0)
            self.loiter_up_m = self.params["RTL_ALTITUDE"]
        elif mode == AUTO:
            self._leg_start_en = en
            if self.mission_seq < 1 or self.mission_seq >= len(self.mission):
                self.mission_seq = 1 if len(self.mission) > 1 else 0
            self._start_item()
        self.mode = mode
        self._apply()
        return ACCEPTED

    def failsafe(self, mode: int, reason: str) -> int:
        """A failsafe fired (radio, ground-station or battery loss, as ArduPlane's would):
        switch to ``mode`` (usually RTL) and say so in a CRITICAL status text, e.g.
        "Failsafe: GCS, changing mode to RTL". Returns the mode change's MAV_RESULT (AUTO
        without a mission fails, and the text says so).

        Raises:
            ConfigError: ``mode`` is not one of the modes flown here.
        """
        if mode not in MODE_NAMES:
            raise ConfigError(f"failsafe: unknown mode {mode}")
        result = self.set_mode(mode)
        change = "changing" if result == ACCEPTED else "cannot change"
        self._say(f"Failsafe: {reason}, {change} mode to {MODE_NAMES[mode]}", SEVERITY_CRITICAL)
        return result

    def loiter_about(
        self, en_m: tuple[float, float], up_m: float, radius_m: float, direction: float
    ) -> None:
        """Enter LOITER about a given circle (the airborne start's ring)."""
        self.set_mode(LOITER)
        self.loiter_en_m, self.loiter_up_m = en_m, up_m
        self.loiter_radius_m = loiter_radius(radius_m, 60.0)
        self.loiter_direction = -1.0 if direction < 0 else 1.0
        self._apply()

    def arm(self, arm: bool, force: bool = False) -> int:
        """Arm or disarm; disarming in the air needs ``force``. Returns a MAV_RESULT."""
        if arm and self.sim.crashed[self.index]:
            return FAILED
        if not arm and self.armed and not force:
            st = self.sim.state()
            if st.airspeed_mps[self.index] > 0.8 * self.sim.gains.v_min_mps:
                return FAILED
        self.armed = arm
        self._apply()
        return ACCEPTED

    # ----------------------------------------------------------------------------- setpoints
    def _apply(self, now_s: float | None = None) -> None:
        """Push this mode's setpoints into the simulation."""
        sim, i = self.sim, self.index
        now = sim.time_s if now_s is None else now_s
        g = sim.gains
        # math's radians and min/max give np.radians' and np.clip's doubles for a scalar
        lim = math.radians(self.params["ROLL_LIMIT_DEG"])
        sim.set_bank_limit(i, lim)
        cruise = min(max(float(self.params["AIRSPEED_CRUISE"]), g.v_min_mps), g.v_max_mps)
        if self.mode == MANUAL:
            # No RC in simulation: sticks centred, which we fly as wings level at trim pitch
            # and trim throttle.
            sim.set_bank(i, 0.0)
            sim.set_pitch(i, g.pitch_trim_rad)
            sim.set_throttle(i, self.params["TRIM_THROTTLE"] / 100.0)
        elif self.mode == CIRCLE:
            # ArduPlane's CIRCLE: a gentle constant-bank circle, no centre.
            v = float(sim.state().airspeed_mps[i])
            bank = math.atan(v * v / (G * max(self.loiter_radius_m, 1.0)))
            sim.set_bank(i, self.loiter_direction * min(bank, lim))
            sim.set_altitude(i, self.loiter_up_m)
            sim.set_airspeed(i, cruise)
        elif self.mode in (LOITER, RTL):
            sim.set_orbit(i, [self.loiter_en_m], self.loiter_radius_m, self.loiter_direction)
            sim.set_altitude(i, self.loiter_up_m)
            sim.set_airspeed(i, cruise)
        elif self.mode == AUTO:
            self._apply_auto(cruise)
        elif self.mode == GUIDED:
            self._apply_guided(now, cruise, lim)
        if not self.armed:
            # Motor off: glide, trading height for speed rather than stalling to hold height.
            sim.set_throttle(i, 0.0)
            sim.set_pitch(i, g.pitch_trim_rad - GLIDE_RAD)

    def reapply(self) -> None:
        """Push the setpoints again (after a parameter changed)."""
        self._apply()

    def _apply_guided(self, now: float, cruise: float, lim: float) -> None:
        sim, i = self.sim, self.index
        if self.roll.active(now):
            sim.set_bank(i, min(max(float(self.roll.value), -lim), lim))
        elif self.guided_heading is not None:
            course, bank_lim = self.guided_heading
            sim.set_course(i, course, min(bank_lim, lim))
        else:
            sim.set_orbit(i, [self.guided_en_m], self.guided_radius_m, self.loiter_direction)
        if self.pitch.active(now):
            sim.set_pitch(i, self.pitch.value)
        else:
            sim.set_altitude(i, self.guided_up_m)
        if self.throttle.active(now):
            sim.set_throttle(i, min(max(float(self.throttle.value), 0.0), 1.0))
        elif self.guided_speed is not None:
            sim.set_airspeed(i, self.guided_speed[0], self.guided_speed[1])
        else:
            sim.set_airspeed(i, cruise)
        sim.set_rudder_override(i, self.yaw.value / 45.0 if self.yaw.active(now) else math.nan)

    def _apply_auto(self, cruise: float) -> None:
        sim, i = self.sim, self.index
        sim.set_rudder_override(i, math.nan)
        if not (0 <= self.mission_seq < len(self.mission)):
            return
        item = self.mission[self.mission_seq]
        if item.command == CMD_NAV_WAYPOINT:
            sim.set_line(i, [self._leg_start_en], [item.en_m])
        else:
            radius = item.params[2]  # param3 of every loiter item is its radius
            r = loiter_radius(radius, self.loiter_radius_m)
            sim.set_orbit(i, [item.en_m], r, -1.0 if radius < 0 else 1.0)
        sim.set_altitude(i, item.up_m)
        sim.set_airspeed(i, cruise)

    # ----------------------------------------------------------------------------- AUTO
    def load_mission(self, items: Sequence[tuple[int, int, Sequence[float]]]) -> None:
        """Take a mission as ``(command, frame, params7)`` in sequence order (item 0 home)."""
        out: list[NavItem] = []
        for seq, (command, frame, p) in enumerate(items):
            if frame in _GLOBAL_FRAMES and not (math.isnan(p[4]) or math.isnan(p[5])):
                e, n, up = self.to_enu(p[4], p[5], p[6], frame)
            else:
                e, n, up = 0.0, 0.0, float(p[6]) if not math.isnan(p[6]) else 0.0
            out.append(NavItem(seq, int(command), (e, n), up, (p[0], p[1], p[2], p[3])))
        self.mission = out
        self.mission_seq = 1 if len(out) > 1 else 0
        if self.mode == AUTO:
            self.set_mode(AUTO if out else RTL)

    def set_current(self, seq: int) -> int:
        """Make mission item ``seq`` the current one (MISSION_SET_CURRENT); in AUTO fly to it
        from here. Returns a MAV_RESULT."""
        if not 0 <= seq < len(self.mission):
            return DENIED
        self.mission_seq = max(seq, 1) if len(self.mission) > 1 else seq
        if self.mode == AUTO:
            self._leg_start_en = self._here()[0]
            self._start_item()
            self._apply()
        return ACCEPTED

    def _start_item(self) -> None:
        # Skip DO_ commands we do not fly, applying the speed change.
        while 0 <= self.mission_seq < len(self.mission):
            item = self.mission[self.mission_seq]
            if item.command == CMD_DO_CHANGE_SPEED:
                if item.params[1] > 0:
                    self.params["AIRSPEED_CRUISE"] = float(item.params[1])
                self.mission_seq += 1
                continue
            if item.command == CMD_NAV_RETURN_TO_LAUNCH:
                self.mission_seq = len(self.mission)
                break
            if item.command in (
                CMD_NAV_WAYPOINT,
                CMD_NAV_LOITER_UNLIM,
                CMD_NAV_LOITER_TURNS,
                CMD_NAV_LOITER_TIME,
            ):
                break
            self.mission_seq += 1
        self._loiter_start_s = None
        self._loiter_turn_angle = 0.0
        self._last_bearing = None

    def _advance(self, en: tuple[float, float]) -> None:
        self._notify(ItemReached(self.mission_seq))
        self._leg_start_en = self.mission[self.mission_seq].en_m
        self.mission_seq += 1
        self._start_item()
        if self.mission_seq >= len(self.mission):
            self._say("Mission complete, changing mode to RTL")
            self.set_mode(RTL)
            self.mission_seq = len(self.mission) - 1
        else:
            self._apply()

    def _tick_auto(self) -> None:
        if not (0 <= self.mission_seq < len(self.mission)):
            return
        item = self.mission[self.mission_seq]
        en, _ = self._here()
        dx, dy = item.en_m[0] - en[0], item.en_m[1] - en[1]
        if item.command == CMD_NAV_WAYPOINT:
            leg = (item.en_m[0] - self._leg_start_en[0], item.en_m[1] - self._leg_start_en[1])
            past = leg[0] * dx + leg[1] * dy < 0  # crossed the line through the waypoint
            if math.hypot(dx, dy) <= self.params["WP_RADIUS"] or past:
                self._advance(en)
        elif item.command in (CMD_NAV_LOITER_TIME, CMD_NAV_LOITER_TURNS):
            # As in ArduPlane, time and turns count once the aircraft is on its circle.
            radius = loiter_radius(item.params[2], self.loiter_radius_m)
            if self._loiter_start_s is None:
                if math.hypot(dx, dy) > radius + self.params["WP_RADIUS"]:
                    return
                self._loiter_start_s = self.sim.time_s
            if item.command == CMD_NAV_LOITER_TIME:
                if self.sim.time_s - self._loiter_start_s >= item.params[0]:
                    self._advance(en)
                return
            bearing = math.atan2(-dx, -dy)
            if self._last_bearing is not None:
                d = (bearing - self._last_bearing + math.pi) % (2 * math.pi) - math.pi
                self._loiter_turn_angle += abs(d)
            self._last_bearing = bearing
            if self._loiter_turn_angle >= 2 * math.pi * max(item.params[0], 0.0):
                self._advance(en)

    def tick(self, now_s: float) -> None:
        """Run the autopilot's slow logic: crash, override expiry and mission progress."""
        if self.sim.crashed[self.index]:
            if self.armed or not self._crash_reported:
                self._crash_reported = True
                self.armed = False
                # ArduPlane's crash detection speaks at EMERGENCY ("Crash detected").
                self._say("Crash: disarming", SEVERITY_EMERGENCY)
            return
        if self.mode == GUIDED:
            expired = False
            for o in (self.roll, self.pitch, self.yaw, self.throttle):  # Override.active inline
                if o.last_s > -math.inf and not now_s - o.last_s < OVERRIDE_TIMEOUT_S:
                    expired = True
                    break
            if expired:
                for o in (self.roll, self.pitch, self.yaw, self.throttle):
                    if o.last_s > -math.inf and not o.active(now_s):
                        o.last_s = -math.inf
                self._apply(now_s)
        elif self.mode == AUTO:
            self._tick_auto()

    # ----------------------------------------------------------------------------- GUIDED
    def attitude_target(
        self,
        type_mask: int,
        q: Sequence[float],
        thrust: float,
        now_s: float,
    ) -> bool:
        """SET_ATTITUDE_TARGET as ArduPlane reads it. Returns False if ignored.

        The mask is inverted; bits 0-2 with bit 7 select the Euler axes taken from ``q``
        (bit 7 alone: all three), bit 6 the throttle (``thrust`` 0..1). Body rates are never
        used as rates.
        """
        if self.mode != GUIDED:
            return False
        w, x, y, z = q
        fin = math.isfinite
        if not (fin(w) and fin(x) and fin(y) and fin(z) and fin(thrust)):
            self.counters.refused_setpoints += 1
            return False
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if norm < 1e-6:
            self.counters.refused_setpoints += 1
            return False
        w, x, y, z = w / norm, x / norm, y / norm, z / norm
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        f_roll, f_pitch, f_yaw, f_thr = forced_axes(type_mask)
        if f_roll:
            self.roll = Override(roll, now_s)
        if f_pitch:
            self.pitch = Override(pitch, now_s)
        if f_yaw:
            self.yaw = Override(math.degrees(yaw), now_s)
        if f_thr:
            self.throttle = Override(thrust, now_s)
        self._apply(now_s)
        return True

    def position_target_altitude(self, alt_m: float, frame: int) -> bool:
        """SET_POSITION_TARGET_GLOBAL_INT: only the altitude is used (GUIDED only)."""
        if self.mode != GUIDED or not math.isfinite(alt_m):
            return False
        self.guided_up_m = alt_m if frame in _RELATIVE_FRAMES else alt_m - self.sim.home[2]
        self._apply()
        return True

    def reposition(
        self, lat_deg: float, lon_deg: float, alt_m: float, frame: int, radius_m: float = 0.0
    ) -> int:
        """Move the guided point (DO_REPOSITION, MISSION_ITEM_INT current=2)."""
        if not all(math.isfinite(v) for v in (lat_deg, lon_deg, alt_m)):
            self.counters.refused_setpoints += 1
            return DENIED
        e, n, up = self.to_enu(lat_deg, lon_deg, alt_m, frame)
        self.guided_en_m, self.guided_up_m = (e, n), up
        if loiter_radius(radius_m, 0.0) > 0.0:
            self.guided_radius_m = abs(radius_m)
            self.loiter_direction = -1.0 if radius_m < 0 else 1.0
        self.guided_heading = None
        self._apply()
        return ACCEPTED

    # ----------------------------------------------------------------------------- commands
    def command(
        self,
        command: int,
        params: Sequence[float],
        frame: int = 0,
        x: float = 0.0,
        y: float = 0.0,
        z: float = 0.0,
        is_int: bool = False,
    ) -> int:
        """Execute a COMMAND_LONG (``params`` 1-7) or COMMAND_INT (``params`` 1-4 plus
        ``frame``, ``x``/``y`` degrees, ``z``). Returns a MAV_RESULT."""
        self.counters.commands[command] = self.counters.commands.get(command, 0) + 1
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        if command == CMD_DO_SET_MODE:
            return self.set_mode(as_int(p[1])) if as_int(p[0], 0) & 1 else DENIED
        if command == CMD_COMPONENT_ARM_DISARM:
            return self.arm(p[0] >= 0.5, force=as_int(p[1]) == FORCE_DISARM_MAGIC)
        if command == CMD_MISSION_START:
            return self.set_mode(AUTO)
        if command == CMD_DO_SET_MISSION_CURRENT:
            return self.set_current(as_int(p[0]))
        if command == CMD_GUIDED_CHANGE_SPEED:
            if self.mode != GUIDED:
                return FAILED
            speed = p[1]
            if not (self.params["AIRSPEED_MIN"] <= speed <= self.params["AIRSPEED_MAX"]):
                return DENIED
            self.guided_speed = (speed, max(p[2], 0.0) if math.isfinite(p[2]) else 0.0)
            self._apply()
            return ACCEPTED
        if command == CMD_GUIDED_CHANGE_ALTITUDE:
            if self.mode != GUIDED:
                return FAILED
            alt = z if is_int else p[6]
            if not math.isfinite(alt):
                return DENIED
            self.guided_up_m = alt if frame in _RELATIVE_FRAMES else alt - self.sim.home[2]
            self._apply()
            return ACCEPTED
        if command == CMD_GUIDED_CHANGE_HEADING:
            if self.mode != GUIDED:
                return FAILED
            if not (math.isfinite(p[1]) and math.isfinite(p[2])):
                return DENIED
            accel = p[2] if p[2] > 0 else G * math.tan(np.radians(self.params["ROLL_LIMIT_DEG"]))
            self.guided_heading = (math.radians(p[1]), math.atan(accel / G))
            self._apply()
            return ACCEPTED
        if command == CMD_DO_CHANGE_SPEED:
            if p[1] > 0 and math.isfinite(p[1]):
                if self.mode == GUIDED:
                    self.guided_speed = (p[1], 0.0)
                else:
                    self.params["AIRSPEED_CRUISE"] = p[1]
                self._apply()
            return ACCEPTED
        if command == CMD_DO_REPOSITION:
            if not is_int:
                return UNSUPPORTED
            if self.mode != GUIDED:
                if not as_int(p[1], 0) & 1:  # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
                    return DENIED
                self.set_mode(GUIDED)
            return self.reposition(x, y, z, frame, p[2])
        if command == CMD_NAV_RETURN_TO_LAUNCH:
            return self.set_mode(RTL)
        if command == CMD_NAV_LOITER_UNLIM:
            return self.set_mode(LOITER)
        return UNSUPPORTED


# ---------------------------------------------------------------------------------- PX4
def px4_mode(main: int, sub: int = 0) -> int:
    """PX4's custom mode: main mode in bits 16-23, sub mode in bits 24-31."""
    return (main << 16) | (sub << 24)


PX4_MANUAL = px4_mode(1)
PX4_LOITER = px4_mode(4, 3)
PX4_MISSION = px4_mode(4, 4)
PX4_RTL = px4_mode(4, 5)
PX4_OFFBOARD = px4_mode(6)
#: The PX4 modes flown here, and the behaviour (ArduPlane mode) that flies each.
PX4_BEHAVIOUR = {PX4_MANUAL: MANUAL, PX4_LOITER: LOITER, PX4_MISSION: AUTO, PX4_RTL: RTL,
                 PX4_OFFBOARD: GUIDED}  # fmt: skip
PX4_MODE_NAMES = {PX4_MANUAL: "MANUAL", PX4_LOITER: "AUTO.LOITER", PX4_MISSION: "AUTO.MISSION",
                  PX4_RTL: "AUTO.RTL", PX4_OFFBOARD: "OFFBOARD"}  # fmt: skip
#: PX4 main modes that exist but are not flown here (ALTCTL, POSCTL, ACRO, STABILIZED, ...).
PX4_KNOWN_MAIN = frozenset(range(1, 11))
#: The setpoint stream OFFBOARD needs before the switch (PX4 user guide: at least 2 Hz).
OFFBOARD_STREAM_HZ = 2.0
#: PX4's text when the offboard loss (or another) failsafe takes over.
PX4_FAILSAFE_TEXT = "Failsafe activated"
#: SET_ATTITUDE_TARGET type_mask bits as PX4 reads them: ignore the throttle, the attitude.
PX4_IGNORE_THRUST, PX4_IGNORE_ATTITUDE = 64, 128


class PX4Autopilot(Autopilot):
    """The PX4 personality (observed on PX4 SIH's fixed-wing plane, PX4 main 2026-03; see the
    project's ``docs/design/flight.md`` §4, §10):

    - HEARTBEAT.custom_mode is PX4's (main << 16 | sub << 24); DO_SET_MODE takes param2 main,
      param3 sub; SET_MODE the encoded custom mode. MANUAL, AUTO.LOITER, AUTO.MISSION,
      AUTO.RTL and OFFBOARD are flown; other PX4 modes are UNSUPPORTED here, unknown ones
      DENIED.
    - OFFBOARD is accepted only while a setpoint stream of at least 2 Hz runs (two
      SET_ATTITUDE_TARGETs within the last second, the last within half a second);
      otherwise TEMPORARILY_REJECTED, as PX4 answers a mode it cannot enter.
    - SET_ATTITUDE_TARGET is honoured only in OFFBOARD: the quaternion's roll and pitch unless
      type_mask bit 7 (ignore attitude), ``thrust`` as throttle unless bit 6; body rates are
      not flown; yaw is not used (no rudder). Setpoints hold until the next one: no 3 s expiry.
    - After ``COM_OF_LOSS_T`` (parameter, 1 s) without a setpoint in OFFBOARD: a CRITICAL
      STATUSTEXT "Failsafe activated" and AUTO.RTL (loiter about home at RTL_ALTITUDE).
    - ArduPlane's GUIDED_CHANGE_* commands are UNSUPPORTED.

    The endpoint answers DO_SET_MODE twice, ignores REQUEST_DATA_STREAM and sends a
    HEARTBEAT only at 1 Hz (no extra one on a mode change), as PX4 does.
    """

    personality = "px4"

    def __init__(self, sim: FlightSim, index: int, system_id: int, armed: bool = True,
                 mode: int = LOITER) -> None:  # fmt: skip
        super().__init__(sim, index, system_id, armed=armed, mode=mode)
        self.params["COM_OF_LOSS_T"] = 1.0
        self._setpoints_s: deque[float] = deque(maxlen=16)

    @property
    def custom_mode(self) -> int:
        return {v: k for k, v in PX4_BEHAVIOUR.items()}.get(self.mode, PX4_LOITER)

    @property
    def mode_name(self) -> str:
        return PX4_MODE_NAMES.get(self.custom_mode, str(self.custom_mode))

    @property
    def last_setpoint_s(self) -> float:
        return self._setpoints_s[-1] if self._setpoints_s else -math.inf

    def offboard_stream(self, now_s: float) -> bool:
        """Whether a setpoint stream of at least OFFBOARD_STREAM_HZ is running at ``now_s``."""
        recent = [t for t in self._setpoints_s if now_s - 1.0 < t <= now_s]
        return len(recent) >= OFFBOARD_STREAM_HZ and now_s - recent[-1] <= 1 / OFFBOARD_STREAM_HZ

    def set_custom_mode(self, custom_mode: int) -> int:
        """Switch to PX4 mode ``custom_mode``; returns a MAV_RESULT (see the class)."""
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        cm = px4_mode(main, sub)
        if cm not in PX4_BEHAVIOUR:
            return UNSUPPORTED if main in PX4_KNOWN_MAIN else DENIED
        if cm == PX4_OFFBOARD:
            if not self.offboard_stream(self.sim.time_s):
                return TEMPORARILY_REJECTED
            kept = (self.roll, self.pitch, self.throttle)
            result = self.set_mode(GUIDED)
            self.roll, self.pitch, self.throttle = kept  # the stream's last setpoint at once
            self._apply()
            return result
        return self.set_mode(PX4_BEHAVIOUR[cm])

    def command(self, command: int, params: Sequence[float], frame: int = 0, x: float = 0.0,
                y: float = 0.0, z: float = 0.0, is_int: bool = False) -> int:  # fmt: skip
        if command == CMD_DO_SET_MODE:
            self.counters.commands[command] = self.counters.commands.get(command, 0) + 1
            p = [float(v) for v in params] + [0.0] * (3 - len(params))
            if not as_int(p[0], 0) & 1:
                return DENIED
            return self.set_custom_mode(px4_mode(as_int(p[1], 0) & 0xFF, as_int(p[2], 0) & 0xFF))
        if command in (CMD_GUIDED_CHANGE_SPEED, CMD_GUIDED_CHANGE_ALTITUDE,
                       CMD_GUIDED_CHANGE_HEADING):  # fmt: skip
            self.counters.commands[command] = self.counters.commands.get(command, 0) + 1
            return UNSUPPORTED
        return super().command(command, params, frame, x, y, z, is_int)

    def attitude_target(self, type_mask: int, q: Sequence[float], thrust: float,
                        now_s: float) -> bool:  # fmt: skip
        """SET_ATTITUDE_TARGET as PX4 fixed-wing offboard reads it. Returns False if not
        flown (outside OFFBOARD, or refused); the stream counts for OFFBOARD either way."""
        use_att = not type_mask & PX4_IGNORE_ATTITUDE
        use_thr = not type_mask & PX4_IGNORE_THRUST
        if not all(math.isfinite(v) for v in (*q, thrust)) or not (use_att or use_thr):
            self.counters.refused_setpoints += 1
            return False
        w, x, y, z = q
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if use_att and norm < 1e-6:
            self.counters.refused_setpoints += 1
            return False
        self._setpoints_s.append(now_s)
        if use_att:
            w, x, y, z = w / norm, x / norm, y / norm, z / norm
            self.roll = Override(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)), now_s)
            self.pitch = Override(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))), now_s)
        if use_thr:
            self.throttle = Override(min(max(thrust, 0.0), 1.0), now_s)
        if self.mode != GUIDED:
            return False
        self._apply(now_s)
        return True

    def position_target_altitude(self, alt_m: float, frame: int) -> bool:
        return False  # fixed-wing offboard here flies attitude setpoints only

    def _apply_guided(self, now: float, cruise: float, lim: float) -> None:
        """OFFBOARD: the last setpoint's roll, pitch and throttle, held until the next."""
        sim, i = self.sim, self.index
        sim.set_rudder_override(i, math.nan)
        if self.roll.last_s > -math.inf:
            sim.set_bank(i, min(max(float(self.roll.value), -lim), lim))
        if self.pitch.last_s > -math.inf:
            sim.set_pitch(i, self.pitch.value)
        if self.throttle.last_s > -math.inf:
            sim.set_throttle(i, min(max(float(self.throttle.value), 0.0), 1.0))

    def tick(self, now_s: float) -> None:
        """The offboard-loss failsafe; otherwise as the base (crash, AUTO's progress)."""
        if self.sim.crashed[self.index] or self.mode != GUIDED:
            super().tick(now_s)
            return
        if now_s - self.last_setpoint_s > self.params["COM_OF_LOSS_T"]:
            self._say(PX4_FAILSAFE_TEXT, SEVERITY_CRITICAL)
            self.set_mode(RTL)
