"""In-process API: many JSBSim aircraft with their low-level controllers, stepped in lock-step.

:class:`FlightSim` is what the MAVLink endpoints drive and what tests and the guidance
service's in-process mode use directly, without sockets::

    sim = FlightSim(n_aircraft=3, home=(47.0, 8.0, 400.0))
    sim.place(pos_enu_m, course_rad, airspeed_mps)
    sim.set_bank([0], np.radians(30))
    sim.step(120)                      # one second at 120 Hz
    st = sim.state()                   # positions in local ENU about home

Each aircraft has three independent setpoint channels, each with its own mode:

- lateral: ``BANK`` (hold a bank angle), ``COURSE`` (hold a true course), ``ORBIT`` (circle a
  point: the guided point / loiter), ``LINE`` (fly the leg from one point to another);
- vertical: ``PITCH`` (hold a pitch attitude), ``ALTITUDE`` (climb/descend to and hold an
  altitude, ENU up about home, m), ``CLIMB`` (hold a climb rate, m/s);
- speed: ``THROTTLE`` (fixed throttle), ``AIRSPEED`` (hold a true airspeed, optionally ramped).

Setpoints are validated: a non-finite value raises :class:`SetpointError` and never reaches the
controller or the FDM.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace
from typing import TypeVar

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

from flight_sim import control, control_compiled, nav
from flight_sim.control import AttitudeCommand, G, Gains, Integrators, Measured
from flight_sim.errors import FlightSimError
from flight_sim.fdm import FIELDS, FdmBank, FdmState, InitialCondition
from mission.frames import LocalFrame

FloatArray = NDArray[np.float64]
Index = int | Sequence[int] | NDArray[np.integer] | slice | None
_Rows = TypeVar("_Rows", AttitudeCommand, control.HeightDemand)

BANK, COURSE, ORBIT, LINE = 0, 1, 2, 3
"""Lateral modes."""
PITCH, ALTITUDE, CLIMB = 0, 1, 2
"""Vertical modes."""
THROTTLE, AIRSPEED = 0, 1
"""Speed modes."""


BLOCK_AIRCRAFT = 32
"""At most this many aircraft :meth:`FlightSim.step_blocks` flies together, block after block,
once there are more than twice as many (its default ``block_aircraft``): a JSBSim FDM's memory
stays in the cache from one of its steps to the next only while a few dozen of them run in
turn."""

CRASH_AGL_M = 0.3
"""Height above the terrain at which the airframe touches it, m."""
CRASH_SINK_MPS = 1.5
"""Touching the ground sinking faster than this is a crash, m/s."""


class SetpointError(FlightSimError, ValueError):
    """A setpoint is not finite or out of its domain."""


@dataclass(frozen=True)
class Wind:
    """Steady wind (the direction it blows toward, ENU, m/s) and turbulence.

    ``turbulence`` is JSBSim's MIL-F-8785C / MIL-HDBK-1797 severity 0 (none) .. 7, with
    ``turbulence_wind_mps`` the wind at 20 ft that sets its intensity.
    """

    east_mps: float = 0.0
    north_mps: float = 0.0
    up_mps: float = 0.0
    turbulence: int = 0
    turbulence_wind_mps: float = 0.0


@dataclass(frozen=True)
class AircraftState:
    """State of every aircraft at ``time_s``; arrays are ``(n_aircraft,)`` or ``(n_aircraft, 3)``.

    ``pos_enu_m`` and ``vel_enu_mps`` local ENU about home (ground velocity); ``lat_deg``,
    ``lon_deg`` geodetic, ``alt_m`` AMSL; attitude roll/pitch/yaw (rad, yaw true from north);
    ``airspeed_mps`` true airspeed; ``throttle`` in [0, 1].
    """

    time_s: float
    pos_enu_m: FloatArray
    vel_enu_mps: FloatArray
    lat_deg: FloatArray
    lon_deg: FloatArray
    alt_m: FloatArray
    roll_rad: FloatArray
    pitch_rad: FloatArray
    yaw_rad: FloatArray
    p_rps: FloatArray
    q_rps: FloatArray
    r_rps: FloatArray
    airspeed_mps: FloatArray
    throttle: FloatArray

    @property
    def ground_speed_mps(self) -> FloatArray:
        """Horizontal ground speed, m/s."""
        return np.hypot(self.vel_enu_mps[:, 0], self.vel_enu_mps[:, 1])

    @property
    def course_rad(self) -> FloatArray:
        """Ground course, true from north, rad in [-π, π)."""
        return np.arctan2(self.vel_enu_mps[:, 0], self.vel_enu_mps[:, 1])


def _where_rows(keep: NDArray[np.bool_], old: _Rows, new: _Rows) -> _Rows:
    """``new`` with ``old``'s rows where ``keep``, field by field (a dataclass of per-aircraft
    arrays; a field of another length is taken from ``new``)."""
    n = len(keep)
    return replace(new, **{
        f.name: np.where(keep, getattr(old, f.name), getattr(new, f.name))
        for f in fields(new)
        if len(getattr(new, f.name)) == n and len(getattr(old, f.name)) == n
    })  # fmt: skip


_ROW_RECORDS = frozenset({"_fdm", "integ", "height_demand", "_cmd"})
"""FlightSim's attributes that are dataclasses of per-aircraft arrays."""

_RowLayout = tuple[tuple[str, ...], tuple[tuple[str, tuple[str, ...]], ...]]
"""FlightSim's per-aircraft arrays by name, and its per-aircraft records by name with their
per-aircraft fields (:meth:`FlightSim._row_layout`)."""


def _finite(name: str, value: ArrayLike) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise SetpointError(f"{name} must be finite, got {value!r}")
    return arr


class FlightSim:
    """``n_aircraft`` aircraft of type ``aircraft`` about a geodetic ``home``.

    Args:
        n_aircraft: number of aircraft.
        home: ``(lat_deg, lon_deg, alt_m)`` origin of the local ENU frame (alt AMSL).
        aircraft: JSBSim model name (``x8`` by default, or e.g. ``c172x``).
        dt_s: FDM and controller step, s.
        gains: controller gains; by default those of the aircraft type.
        wind: steady wind and turbulence.
    """

    def __init__(
        self,
        n_aircraft: int,
        home: tuple[float, float, float] = (47.0, 8.0, 400.0),
        aircraft: str = "x8",
        dt_s: float = 1.0 / 120.0,
        gains: Gains | None = None,
        wind: Wind | None = None,
    ) -> None:
        self.n_aircraft = int(n_aircraft)
        self.home = (float(home[0]), float(home[1]), float(home[2]))
        self.aircraft = aircraft
        self.dt_s = float(dt_s)
        self.gains = gains or control.gains_for(aircraft)
        # the compiled inner loop's gains, remade if gains is replaced
        self._gain_vector = (self.gains, control_compiled.gain_vector(self.gains))
        self.bank = FdmBank(aircraft, self.n_aircraft, self.dt_s)
        self.steps = 0
        n = self.n_aircraft
        g = self.gains
        self.lateral_mode = np.full(n, BANK, dtype=np.int8)
        self.vertical_mode = np.full(n, ALTITUDE, dtype=np.int8)
        self.speed_mode = np.full(n, AIRSPEED, dtype=np.int8)
        self.bank_cmd_rad = np.zeros(n)
        self.course_cmd_rad = np.zeros(n)
        self.orbit_center_en_m = np.zeros((n, 2))
        self.orbit_radius_m = np.full(n, 60.0)
        self.orbit_direction = np.ones(n)
        self.line_start_en_m = np.zeros((n, 2))
        self.line_end_en_m = np.zeros((n, 2))
        self.pitch_cmd_rad = np.zeros(n)
        self.alt_cmd_m = np.zeros(n)
        self.climb_cmd_mps = np.zeros(n)
        self.throttle_cmd = np.full(n, g.throttle_trim)
        self.airspeed_target_mps = np.full(n, g.cruise_mps)
        self.airspeed_cmd_mps = np.full(n, g.cruise_mps)
        self.airspeed_accel_mps2 = np.zeros(n)  # 0: step, > 0: ramp at this rate
        self.bank_limit_rad = np.full(n, g.bank_max_rad)
        self.rudder_override = np.full(n, np.nan)
        self.crashed = np.zeros(n, dtype=bool)
        """Aircraft that hit the ground (or whose FDM diverged): frozen where they came down."""
        self.course_bank_limit_rad = np.full(n, g.bank_max_rad)
        self.integ = Integrators.zeros(n)
        self.height_demand = control.HeightDemand.at(np.zeros(n))
        """The altitude command's TECS-style shaping state (see :func:`control.height_demand`)."""
        self._pitch_at_max = np.zeros(n, dtype=bool)
        self._pitch_at_min = np.zeros(n, dtype=bool)
        self._fdm: FdmState = self.bank.read()
        self._v_prev = self._fdm.airspeed_mps.copy()
        self._v_rate = np.zeros(n)
        self._surfaces = np.zeros((n, 4))
        self._pos_enu = np.zeros((n, 3))
        self._enu_frame = LocalFrame(self.home)
        self._enu_stale = True
        self._cmd = self._holding()
        # rows whose next step runs navigation although it is not a navigation step (a
        # setpoint came), and when each row's navigation last ran
        self._nav_due = np.ones(n, dtype=bool)
        self._nav_time_s = np.zeros(n)
        self._state: AircraftState | None = None
        self.nav_divider = 3
        self.block_aircraft = BLOCK_AIRCRAFT
        #: The rows whose endpoints are being serviced: a block's while :meth:`step_blocks`
        #: calls ``between`` for it, None (all) otherwise. Telemetry is made for these only.
        self.serviced_rows: slice | None = None
        self.wind = wind or Wind()

    # ----------------------------------------------------------------------------- placing
    def place(
        self,
        pos_enu_m: ArrayLike,
        course_rad: ArrayLike,
        airspeed_mps: ArrayLike | None = None,
        orbit_center_en_m: ArrayLike | None = None,
        orbit_direction: ArrayLike | None = None,
    ) -> None:
        """Put every aircraft airborne at ``pos_enu_m`` ``(n, 3)`` flying ``course_rad`` ``(n,)``
        at ``airspeed_mps`` (cruise by default), trimmed for level flight.

        With ``orbit_center_en_m`` ``(n, 2)`` each aircraft starts in the steady turn about that
        centre (direction ``+1`` clockwise, ``-1`` counter-clockwise) and its lateral mode is
        ``ORBIT`` about it; otherwise it holds its course. It holds its start altitude and speed.
        """
        n = self.n_aircraft
        pos = _finite("pos_enu_m", pos_enu_m).reshape(n, 3)
        course = np.broadcast_to(_finite("course_rad", course_rad), (n,)).astype(float)
        v = np.broadcast_to(
            _finite(
                "airspeed_mps", self.gains.cruise_mps if airspeed_mps is None else airspeed_mps
            ),
            (n,),
        ).astype(float)
        lat, lon, alt = pymap3d.enu2geodetic(pos[:, 0], pos[:, 1], pos[:, 2], *self.home)
        lat, lon, alt = np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(alt)
        roll = np.zeros(n)
        turn = np.zeros(n)
        if orbit_center_en_m is not None:
            center = _finite("orbit_center_en_m", orbit_center_en_m).reshape(n, 2)
            direction = np.broadcast_to(
                np.sign(
                    _finite("orbit_direction", 1.0 if orbit_direction is None else orbit_direction)
                ),
                (n,),
            ).astype(float)
            radius = np.maximum(np.hypot(*(pos[:, :2] - center).T), 1.0)
            roll = control.clip(
                direction * np.arctan(v**2 / (G * radius)),
                -self.gains.bank_max_rad,
                self.gains.bank_max_rad,
            )
            turn = direction * v / radius
            self.orbit_center_en_m[:] = center
            self.orbit_radius_m[:] = radius
            self.orbit_direction[:] = direction
            self.lateral_mode[:] = ORBIT
        else:
            self.lateral_mode[:] = COURSE
            self.course_cmd_rad[:] = course
        g = self.gains
        for i in range(n):
            self.bank.initialise(
                i,
                InitialCondition(
                    lat_deg=float(lat[i]),
                    lon_deg=float(lon[i]),
                    alt_m=float(alt[i]),
                    heading_rad=float(course[i]),
                    airspeed_mps=float(v[i]),
                    roll_rad=float(roll[i]),
                    turn_rate_rps=float(turn[i]),
                    pitch_rad=g.pitch_trim_rad,
                    throttle=g.throttle_trim,
                    terrain_m=self.home[2],
                ),
            )
        self._apply_wind()
        self.vertical_mode[:] = ALTITUDE
        self.alt_cmd_m[:] = pos[:, 2]
        self.speed_mode[:] = AIRSPEED
        self.airspeed_target_mps[:] = v
        self.airspeed_cmd_mps[:] = v
        self.airspeed_accel_mps2[:] = 0.0
        self.integ = Integrators.zeros(n)
        self.height_demand = control.HeightDemand.at(pos[:, 2])
        self._fdm = self.bank.read()
        self._v_prev = self._fdm.airspeed_mps.copy()
        self._v_rate = np.zeros(n)
        self._cmd = self._holding()
        self._nav_due[:] = True
        self._state = None
        self._update_enu()

    def _apply_wind(self) -> None:
        w = self.wind
        for fdm in self.bank.execs:
            # JSBSim's wind is the NED velocity of the air mass, ft/s.
            fdm["atmosphere/wind-north-fps"] = w.north_mps / 0.3048
            fdm["atmosphere/wind-east-fps"] = w.east_mps / 0.3048
            fdm["atmosphere/wind-down-fps"] = -w.up_mps / 0.3048
            if w.turbulence > 0:
                fdm["atmosphere/turb-type"] = 3
                fdm["atmosphere/turbulence/milspec/severity"] = float(w.turbulence)
                fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = (
                    w.turbulence_wind_mps / 0.3048
                )
            else:
                fdm["atmosphere/turb-type"] = 0

    def set_wind(self, wind: Wind) -> None:
        """Change the wind of every aircraft."""
        self.wind = wind
        self._apply_wind()

    # ----------------------------------------------------------------------------- setpoints
    def _idx(self, index: Index) -> NDArray[np.intp]:
        if index is None:
            return np.arange(self.n_aircraft)
        if isinstance(index, slice):
            return np.arange(self.n_aircraft)[index]
        idx = np.atleast_1d(np.asarray(index, dtype=np.intp))
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_aircraft):
            raise SetpointError(f"aircraft index out of range 0..{self.n_aircraft - 1}: {index}")
        return idx

    def _one(self, index: Index, value: ArrayLike) -> int | None:
        """``index`` as an int when it names one aircraft and ``value`` is one finite number:
        the setters then take a scalar path (an autopilot sets one aircraft at a time, many
        times a second), storing what the array path would store. None otherwise."""
        if (
            type(index) is int
            and 0 <= index < self.n_aircraft
            and isinstance(value, float | int)
            and math.isfinite(value)
        ):
            return index
        return None

    def set_bank(self, index: Index, bank_rad: ArrayLike) -> None:
        """Hold bank ``bank_rad`` (positive right), limited to the aircraft's bank limit."""
        k = self._one(index, bank_rad)
        if k is not None:
            lim = float(self.bank_limit_rad[k])
            self.bank_cmd_rad[k] = min(max(float(bank_rad), -lim), lim)  # type: ignore[arg-type]
            self.lateral_mode[k] = BANK
            self._nav_due[k] = True
            return
        i = self._idx(index)
        b = _finite("bank_rad", bank_rad)
        self.bank_cmd_rad[i] = control.clip(b, -self.bank_limit_rad[i], self.bank_limit_rad[i])
        self.lateral_mode[i] = BANK
        self._nav_due[i] = True

    def set_course(
        self, index: Index, course_rad: ArrayLike, bank_limit_rad: ArrayLike | None = None
    ) -> None:
        """Fly the true course ``course_rad``; turns bank at most ``bank_limit_rad``."""
        i = self._idx(index)
        self.course_cmd_rad[i] = control.wrap_pi(_finite("course_rad", course_rad))
        lim = (
            self.bank_limit_rad[i]
            if bank_limit_rad is None
            else _finite("bank_limit", bank_limit_rad)
        )
        self.course_bank_limit_rad[i] = np.minimum(np.abs(lim), self.bank_limit_rad[i])
        self.lateral_mode[i] = COURSE
        self._nav_due[i] = True

    def set_orbit(
        self,
        index: Index,
        center_en_m: ArrayLike,
        radius_m: ArrayLike,
        direction: ArrayLike = 1.0,
    ) -> None:
        """Circle ``center_en_m`` ``(k, 2)`` (ENU east, north) at ``radius_m``; ``direction``
        +1 clockwise, -1 counter-clockwise."""
        i = self._idx(index)
        c = _finite("center_en_m", center_en_m)
        r = _finite("radius_m", radius_m)
        if np.any(r <= 0):
            raise SetpointError(f"radius_m must be > 0, got {radius_m!r}")
        self.orbit_center_en_m[i] = c
        self.orbit_radius_m[i] = r
        self.orbit_direction[i] = np.where(_finite("direction", direction) < 0, -1.0, 1.0)
        self.course_bank_limit_rad[i] = self.bank_limit_rad[i]
        self.lateral_mode[i] = ORBIT
        self._nav_due[i] = True

    def set_line(self, index: Index, start_en_m: ArrayLike, end_en_m: ArrayLike) -> None:
        """Fly the straight leg from ``start_en_m`` to ``end_en_m`` (each ``(k, 2)``)."""
        i = self._idx(index)
        self.line_start_en_m[i] = _finite("start_en_m", start_en_m)
        self.line_end_en_m[i] = _finite("end_en_m", end_en_m)
        self.course_bank_limit_rad[i] = self.bank_limit_rad[i]
        self.lateral_mode[i] = LINE
        self._nav_due[i] = True

    def set_pitch(self, index: Index, pitch_rad: ArrayLike) -> None:
        """Hold pitch attitude ``pitch_rad`` (positive nose up), within the aircraft's limits."""
        k = self._one(index, pitch_rad)
        if k is not None:
            g = self.gains
            p_k = float(pitch_rad)  # type: ignore[arg-type]
            self.pitch_cmd_rad[k] = min(max(p_k, g.pitch_min_rad), g.pitch_max_rad)
            self.vertical_mode[k] = PITCH
            self._nav_due[k] = True
            return
        i = self._idx(index)
        p = _finite("pitch_rad", pitch_rad)
        self.pitch_cmd_rad[i] = control.clip(p, self.gains.pitch_min_rad, self.gains.pitch_max_rad)
        self.vertical_mode[i] = PITCH
        self._nav_due[i] = True

    def set_altitude(self, index: Index, alt_enu_m: ArrayLike) -> None:
        """Climb or descend to and hold ``alt_enu_m`` (ENU up about home, m)."""
        k = self._one(index, alt_enu_m)
        if k is not None:
            self.alt_cmd_m[k] = alt_enu_m
            self.vertical_mode[k] = ALTITUDE
            self._nav_due[k] = True
            return
        i = self._idx(index)
        self.alt_cmd_m[i] = _finite("alt_enu_m", alt_enu_m)
        self.vertical_mode[i] = ALTITUDE
        self._nav_due[i] = True

    def set_climb_rate(self, index: Index, climb_mps: ArrayLike) -> None:
        """Hold the climb rate ``climb_mps`` (up positive), within the aircraft's limits."""
        i = self._idx(index)
        c = _finite("climb_mps", climb_mps)
        self.climb_cmd_mps[i] = control.clip(c, -self.gains.sink_max_mps, self.gains.climb_max_mps)
        self.vertical_mode[i] = CLIMB
        self._nav_due[i] = True

    def set_throttle(self, index: Index, throttle: ArrayLike) -> None:
        """Fixed throttle in [0, 1]."""
        k = self._one(index, throttle)
        if k is not None:
            self.throttle_cmd[k] = min(max(float(throttle), 0.0), 1.0)  # type: ignore[arg-type]
            self.speed_mode[k] = THROTTLE
            self._nav_due[k] = True
            return
        i = self._idx(index)
        self.throttle_cmd[i] = control.clip(_finite("throttle", throttle), 0.0, 1.0)
        self.speed_mode[i] = THROTTLE
        self._nav_due[i] = True

    def set_airspeed(
        self, index: Index, airspeed_mps: ArrayLike, accel_mps2: ArrayLike = 0.0
    ) -> None:
        """Hold true airspeed ``airspeed_mps``, limited to the aircraft's speed range; with
        ``accel_mps2`` > 0 the command ramps at that rate, else it steps."""
        k = self._one(index, airspeed_mps)
        if k is not None and self._one(k, accel_mps2) is not None:
            g = self.gains
            vk = min(max(float(airspeed_mps), g.v_min_mps), g.v_max_mps)  # type: ignore[arg-type]
            if self.speed_mode[k] != AIRSPEED:
                self.airspeed_cmd_mps[k] = self._fdm.airspeed_mps[k]
            self.airspeed_target_mps[k] = vk
            self.airspeed_accel_mps2[k] = max(float(accel_mps2), 0.0)  # type: ignore[arg-type]
            self.speed_mode[k] = AIRSPEED
            self._nav_due[k] = True
            return
        i = self._idx(index)
        v = control.clip(
            _finite("airspeed_mps", airspeed_mps), self.gains.v_min_mps, self.gains.v_max_mps
        )
        a = _finite("accel_mps2", accel_mps2)
        if self.speed_mode[i].size and np.any(self.speed_mode[i] != AIRSPEED):
            # Coming from a fixed throttle: ramp from the speed flown now.
            self.airspeed_cmd_mps[i] = self._fdm.airspeed_mps[i]
        self.airspeed_target_mps[i] = v
        self.airspeed_accel_mps2[i] = np.maximum(a, 0.0)
        self.speed_mode[i] = AIRSPEED
        self._nav_due[i] = True

    def set_rudder_override(self, index: Index, rudder: ArrayLike) -> None:
        """Drive the rudder directly (normalised, positive yaws right) in place of turn
        coordination; NaN hands it back to the coordination loop."""
        if type(index) is int and 0 <= index < self.n_aircraft and isinstance(rudder, float):
            r = float(rudder)
            self.rudder_override[index] = r if math.isnan(r) else min(max(r, -1.0), 1.0)
            return
        i = self._idx(index)
        self.rudder_override[i] = control.clip(np.asarray(rudder, dtype=np.float64), -1.0, 1.0)

    def set_bank_limit(self, index: Index, bank_limit_rad: ArrayLike) -> None:
        """Per-aircraft bank limit (rad), at most the aircraft type's."""
        k = self._one(index, bank_limit_rad)
        if k is not None:
            lim_k = abs(float(bank_limit_rad))  # type: ignore[arg-type]
            self.bank_limit_rad[k] = min(lim_k, self.gains.bank_max_rad)
            self._nav_due[k] = True
            return
        i = self._idx(index)
        lim = np.abs(_finite("bank_limit_rad", bank_limit_rad))
        self.bank_limit_rad[i] = np.minimum(lim, self.gains.bank_max_rad)
        self._nav_due[i] = True

    # ----------------------------------------------------------------------------- stepping
    def _update_enu(self) -> None:
        self._enu_stale = False
        f = self._fdm
        if self._enu_frame.origin != self.home:
            self._enu_frame = LocalFrame(self.home)
        e, n, u = self._enu_frame.enu(f.lat_deg, f.lon_deg, f.alt_m)  # pymap3d.geodetic2enu's
        self._pos_enu = np.stack([np.atleast_1d(e), np.atleast_1d(n), np.atleast_1d(u)], axis=1)

    def _commands(self) -> AttitudeCommand:
        # Each aircraft's time since its navigation last ran: it runs every nav_divider steps,
        # or sooner after a setpoint change on that aircraft.
        dt_nav = np.minimum(np.maximum(self.time_s - self._nav_time_s, 0.0),
                            self.nav_divider * self.dt_s)  # fmt: skip
        self._nav_time_s = np.full(self.n_aircraft, self.time_s)
        f = self._fdm
        g = self.gains
        n = self.n_aircraft
        pos_en = self._pos_enu[:, :2]
        course = np.arctan2(f.v_east_mps, f.v_north_mps)
        gs = np.hypot(f.v_east_mps, f.v_north_mps)
        lat = self.lateral_mode
        course_cmd = self.course_cmd_rad.copy()
        roll_ff = np.zeros(n)
        orbit = lat == ORBIT
        if np.any(orbit):
            course_cmd[orbit] = nav.orbit_course(
                pos_en[orbit],
                self.orbit_center_en_m[orbit],
                self.orbit_radius_m[orbit],
                self.orbit_direction[orbit],
            )
            roll_ff[orbit] = nav.orbit_roll_feedforward(
                pos_en[orbit],
                self.orbit_center_en_m[orbit],
                self.orbit_radius_m[orbit],
                self.orbit_direction[orbit],
                gs[orbit],
            )
        line = lat == LINE
        if np.any(line):
            course_cmd[line] = nav.line_course(
                pos_en[line], self.line_start_en_m[line], self.line_end_en_m[line]
            )
        roll_cmd = control.course_to_roll(
            course_cmd, course, roll_ff, self.course_bank_limit_rad, g
        )
        roll_cmd = np.where(lat == BANK, self.bank_cmd_rad, roll_cmd)

        # Speed command, ramped where asked.
        ramp = self.airspeed_accel_mps2 > 0
        step = np.where(ramp, self.airspeed_accel_mps2 * dt_nav, np.inf)
        delta = control.clip(self.airspeed_target_mps - self.airspeed_cmd_mps, -step, step)
        self.airspeed_cmd_mps = self.airspeed_cmd_mps + delta
        ramp_rate = np.where(ramp & (np.abs(delta) >= step * 0.999), np.sign(delta), 0.0)
        ramp_rate = ramp_rate * self.airspeed_accel_mps2

        climb_meas = -f.v_down_mps
        meas = self._measured()
        # Altitude -> climb as ArduPlane's TECS shapes it: the target rate-limited and lagged,
        # the limits shrinking while throttle or pitch cannot follow.
        alt = self._pos_enu[:, 2]
        thr = self._surfaces[:, 3]
        hd, hdem_rate = control.height_demand(
            self.alt_cmd_m, self.height_demand, (thr >= 0.99) | self._pitch_at_max,
            (thr <= 0.01) | self._pitch_at_min, g, dt_nav,
        )  # fmt: skip
        alt_hold = self.vertical_mode == ALTITUDE
        self.height_demand = hd.reset_where(~alt_hold, alt)
        climb_cmd = control.height_to_climb(hd.demand_m, hdem_rate, alt, g)
        climb_cmd = np.where(self.vertical_mode == CLIMB, self.climb_cmd_mps, climb_cmd)
        pitch_alt, i_climb = control.climb_to_pitch(climb_cmd, meas, self.integ.climb, g, dt_nav)
        self._pitch_at_max = pitch_alt >= g.pitch_max_rad - 1e-6
        self._pitch_at_min = pitch_alt <= g.pitch_min_rad + 1e-6
        alt_mode = self.vertical_mode != PITCH
        pitch_cmd = np.where(alt_mode, pitch_alt, self.pitch_cmd_rad)
        self.integ = Integrators(
            self.integ.roll,
            self.integ.pitch,
            self.integ.beta,
            self.integ.energy,
            np.where(alt_mode, i_climb, self.integ.climb),
        )
        # Without an altitude target the energy loop holds speed only, at the present climb.
        climb_for_energy = np.where(alt_mode, climb_cmd, climb_meas)
        return AttitudeCommand(
            roll_rad=roll_cmd,
            pitch_rad=pitch_cmd,
            airspeed_mps=self.airspeed_cmd_mps,
            climb_mps=climb_for_energy,
            throttle=self.throttle_cmd,
            throttle_forced=self.speed_mode == THROTTLE,
            airspeed_rate_mps2=ramp_rate,
        )

    def _measured(self) -> Measured:
        f = self._fdm
        return Measured(
            roll_rad=f.roll_rad,
            pitch_rad=f.pitch_rad,
            p_rps=f.p_rps,
            q_rps=f.q_rps,
            r_rps=f.r_rps,
            airspeed_mps=f.airspeed_mps,
            airspeed_rate_mps2=self._v_rate,
            climb_mps=-f.v_down_mps,
            beta_rad=f.beta_rad,
            qbar_pa=f.qbar_pa,
        )

    def step(self, n_steps: int = 1) -> None:
        """Advance every aircraft by ``n_steps`` controller + FDM steps of ``dt_s``.

        The attitude, coordination and energy loops run every step; navigation (guided point,
        course, altitude) every ``nav_divider`` steps (40 Hz at the default 120 Hz)."""
        if self.n_aircraft == 0:
            self.steps += n_steps
            return
        alpha = self.dt_s / (self.dt_s + 0.1)  # 0.1 s low-pass of the airspeed rate
        for _ in range(n_steps):
            due = self._nav_due
            if self.steps % self.nav_divider == 0 or due.all():
                self._update_enu()
                self._cmd = self._commands()
                due[:] = False
            elif due.any():
                self._update_enu()
                self._navigate_early(due.copy())
                due[:] = False
            if self._gain_vector[0] is not self.gains:
                self._gain_vector = (self.gains, control_compiled.gain_vector(self.gains))
            self._surfaces, self.integ = control_compiled.inner_loop(
                self._measured(), self._cmd, self.integ, self._gain_vector[1], self.dt_s
            )
            forced = np.isfinite(self.rudder_override)
            if forced.any():
                self._surfaces[forced, 2] = self.gains.rudder_sign * self.rudder_override[forced]
            prev = self._fdm
            self._fdm = self.bank.step_read(self._surfaces)
            self._detect_crashes(prev)
            v = self._fdm.airspeed_mps
            self._v_rate = (1 - alpha) * self._v_rate + alpha * (v - self._v_prev) / self.dt_s
            self._v_prev = v
            self.steps += 1
        self._enu_stale = True

    def step_blocks(self, n_steps: int, every: int,
                    between: Callable[[slice], object]) -> None:  # fmt: skip
        """Advance every aircraft by ``n_steps`` steps, ``every`` steps at a time with
        ``between(rows)`` before the first batch, between batches and after the last, and
        the aircraft in blocks of at most ``block_aircraft``: each block flies the whole span
        before the next starts. While ``between`` runs for a block, :attr:`time_s` (and
        :meth:`state`, setpoints) are that block's; the others' rows are where they stopped.

        What each aircraft flies does not depend on the blocks: aircraft share nothing but
        the regular navigation steps, which come for all at the same steps, and a setpoint
        runs navigation early for its own aircraft only. (What ``between`` changes for every
        aircraft at once, the wind or the gains, reaches each block at its own time.) With a
        hundred aircraft or more the blocks keep each FDM's memory in the cache across its
        steps (docs/speed.md, round seven)."""
        n, size = self.n_aircraft, max(int(self.block_aircraft), 1)
        if n <= 2 * size:  # a few dozen run as fast all in turn, without the blocks' overhead
            done = 0
            while done < n_steps:
                between(slice(0, n))
                k = min(every, n_steps - done)
                self.step(k)
                done += k
            between(slice(0, n))
            return
        steps0 = self.steps
        if self._enu_stale:  # from here on each block's write-back keeps its rows' positions
            self._update_enu()
        blocks = -(-n // size)  # of nearly equal size, none larger than size
        layout = self._row_layout()
        try:
            for j in range(blocks):
                rows = slice(j * n // blocks, (j + 1) * n // blocks)
                self.serviced_rows = rows
                self.steps = steps0
                done = 0
                while done < n_steps:
                    between(rows)
                    k = min(every, n_steps - done)
                    part = self._rows(rows, layout)
                    part.step(k)
                    self._take_rows(rows, part, layout)
                    done += k
                between(rows)
        finally:
            self.serviced_rows = None
        self.steps = steps0 + n_steps
        self._state = None

    def _row_layout(self) -> _RowLayout:
        """The names of the per-aircraft arrays, and of each per-aircraft record with its
        per-aircraft fields: what :meth:`_rows` cuts out and :meth:`_take_rows` writes back
        (looked up once per :meth:`step_blocks`; no attribute comes or goes meanwhile)."""
        n = self.n_aircraft
        arrays = tuple(name for name, value in self.__dict__.items()
                       if isinstance(value, np.ndarray) and value.ndim and len(value) == n)
        records = tuple(
            (name, tuple(f.name for f in fields(value) if len(getattr(value, f.name)) == n))
            for name, value in self.__dict__.items() if name in _ROW_RECORDS
        )  # fmt: skip
        return arrays, records

    def _rows(self, rows: slice, layout: _RowLayout) -> FlightSim:
        """A FlightSim of aircraft ``rows`` only (a slice of step 1): every per-aircraft
        array a view of its rows here, every per-aircraft record (FDM state, integrators,
        commands) those rows of it, the FDMs those of :attr:`bank`."""
        arrays, records = layout
        part = object.__new__(FlightSim)
        d = self.__dict__.copy()
        views = {name: d[name][rows] for name in arrays}
        d.update(views)
        for name, cols in records:
            value = d[name]
            cut = object.__new__(type(value))  # the record's fields, those rows of its arrays
            cd = value.__dict__.copy()
            for c in cols:
                cd[c] = cd[c][rows]
            cut.__dict__.update(cd)
            d[name] = cut
        d["n_aircraft"] = len(range(self.n_aircraft)[rows])
        d["bank"] = self.bank.rows(rows)
        d["_state"] = None
        d["_row_views"] = views
        part.__dict__.update(d)
        return part

    def _take_rows(self, rows: slice, part: FlightSim, layout: _RowLayout) -> None:
        """Write what ``part`` (:meth:`_rows` of ``rows``) flew back into those rows here,
        its positions in the local frame included (the other rows' are theirs already)."""
        if part._enu_stale:
            part._update_enu()
        arrays, records = layout
        mine, theirs, views = self.__dict__, part.__dict__, part.__dict__["_row_views"]
        for name in arrays:
            new = theirs[name]
            if new is not views[name]:  # a new array: not flown in place
                mine[name][rows] = new
        for name, cols in records:
            md, td = mine[name].__dict__, theirs[name].__dict__
            for c in cols:
                md[c][rows] = td[c]
        self.steps = part.steps
        self._state = None

    def _detect_crashes(self, prev: FdmState) -> None:
        """Freeze every aircraft that hit the ground (touching it while sinking faster than
        ``CRASH_SINK_MPS``) or whose FDM diverged, where it came down."""
        f = self._fdm
        finite = np.isfinite(
            f.lat_deg + f.lon_deg + f.alt_m + f.roll_rad + f.pitch_rad + f.yaw_rad
            + f.p_rps + f.q_rps + f.r_rps + f.airspeed_mps + f.v_down_mps
        )  # fmt: skip
        hit = (f.agl_m < CRASH_AGL_M) & (f.v_down_mps > CRASH_SINK_MPS)
        bad = ~finite | hit | (f.airspeed_mps > 150.0)
        new = bad & ~self.crashed
        if not new.any():
            return
        for i in np.flatnonzero(new):
            row = dict(zip(FIELDS, prev.row(int(i)), strict=True))
            ground = row["alt_m"] - row["agl_m"]
            row.update(
                alt_m=ground + 0.1, agl_m=0.1, p_rps=0.0, q_rps=0.0, r_rps=0.0,
                airspeed_mps=0.0, qbar_pa=0.0, alpha_rad=0.0, beta_rad=0.0, v_north_mps=0.0,
                v_east_mps=0.0, v_down_mps=0.0, ay_mps2=0.0, throttle=0.0,
            )  # fmt: skip
            self.bank.freeze(int(i), np.array([row[k] for k in FIELDS]))
            self.crashed[i] = True
        self._fdm = self.bank.read()
        self._enu_stale = True

    def _holding(self) -> AttitudeCommand:
        """The commands before any navigation ran (every aircraft's is due at the next step):
        the attitude flown now."""
        n = self.n_aircraft
        f = self._fdm
        return AttitudeCommand(f.roll_rad.copy(), f.pitch_rad.copy(), self.airspeed_cmd_mps,
                               np.zeros(n), self.throttle_cmd, self.speed_mode == THROTTLE,
                               np.zeros(n))  # fmt: skip

    def _navigate_early(self, due: NDArray[np.bool_]) -> None:
        """Navigation for the aircraft of ``due`` only, between navigation steps (a setpoint
        came for them): computed for every row, kept for those. Every other aircraft keeps
        its commands and its navigation state, so an aircraft flies what it would fly alone
        (or in any other FlightSim)."""
        keep = ~due
        cmd, integ, hd = self._cmd, self.integ, self.height_demand
        speed, top, bottom, t_nav = (self.airspeed_cmd_mps, self._pitch_at_max,
                                     self._pitch_at_min, self._nav_time_s)  # fmt: skip
        self._cmd = _where_rows(keep, cmd, self._commands())
        self.integ = replace(self.integ, climb=np.where(keep, integ.climb, self.integ.climb))
        self.height_demand = _where_rows(keep, hd, self.height_demand)
        self.airspeed_cmd_mps = np.where(keep, speed, self.airspeed_cmd_mps)
        self._pitch_at_max = np.where(keep, top, self._pitch_at_max)
        self._pitch_at_min = np.where(keep, bottom, self._pitch_at_min)
        self._nav_time_s = np.where(keep, t_nav, self._nav_time_s)

    @property
    def navigation_due(self) -> bool:
        """Whether the next step runs navigation for some aircraft: for all every
        ``nav_divider`` steps, and for an aircraft sooner after a setpoint change on it."""
        return self.steps % self.nav_divider == 0 or bool(self._nav_due.any())

    def pos_enu_m(self) -> FloatArray:
        """Positions ``(n, 3)`` ENU about home, m (a view: do not modify)."""
        if self._enu_stale:
            self._update_enu()
        return self._pos_enu

    def attitude_command(self) -> tuple[FloatArray, FloatArray]:
        """Roll and pitch the attitude loops are tracking now, rad, each ``(n,)``."""
        return self._cmd.roll_rad.copy(), self._cmd.pitch_rad.copy()

    @property
    def time_s(self) -> float:
        """Simulated time since the start, s."""
        return self.steps * self.dt_s

    @property
    def surfaces(self) -> FloatArray:
        """Last commands sent to the FDMs ``(n, 4)``: aileron, elevator, rudder, throttle."""
        return self._surfaces.copy()

    def state(self) -> AircraftState:
        """State of every aircraft now (the same object until the next step: do not modify)."""
        if self._state is not None and self._state.time_s == self.time_s:
            return self._state
        if self._enu_stale:
            self._update_enu()
        f = self._fdm
        vel = np.stack([f.v_east_mps, f.v_north_mps, -f.v_down_mps], axis=1)
        self._state = AircraftState(
            time_s=self.time_s,
            pos_enu_m=self._pos_enu.copy(),
            vel_enu_mps=vel,
            lat_deg=f.lat_deg.copy(),
            lon_deg=f.lon_deg.copy(),
            alt_m=f.alt_m.copy(),
            roll_rad=f.roll_rad.copy(),
            pitch_rad=f.pitch_rad.copy(),
            yaw_rad=f.yaw_rad.copy(),
            p_rps=f.p_rps.copy(),
            q_rps=f.q_rps.copy(),
            r_rps=f.r_rps.copy(),
            airspeed_mps=f.airspeed_mps.copy(),
            throttle=f.throttle.copy(),
        )
        return self._state
