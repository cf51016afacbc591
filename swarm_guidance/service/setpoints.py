"""From the controller's (a, r, q) to what an autopilot takes (docs/design/flight.md §2).

Work with world vectors in ENU:

    a_vec = a T + u (r N + q B)     commanded inertial acceleration
    f = a_vec - g_vec               specific force, g_vec = (0, 0, -g)
    f_perp = f - (f . T) T          the lift the airframe must make
    bank = angle of f_perp about T from the vertical plane through T (positive right wing down)
    load factor = |f_perp| / g

Every output is limited before it leaves (bank, load factor, pitch, airspeed, climb rate,
altitude floor and ceiling), and a non-finite input never produces a setpoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarm_guidance.errors import ParameterError

Array = NDArray[np.float64]
G = 9.80665  # m/s^2
UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class VehicleLimits:
    """Limits of one aircraft; they bound every setpoint and set the controller's saturation."""

    max_bank_deg: float = 45.0
    max_load_factor: float = 2.0
    max_pitch_deg: float = 20.0
    min_pitch_deg: float = -15.0
    min_airspeed_mps: float = 11.0
    max_airspeed_mps: float = 22.0
    max_climb_mps: float = 4.0
    max_sink_mps: float = 3.0
    min_altitude_m: float = 30.0  # relative to the ENU origin
    max_altitude_m: float = 400.0
    lookahead_s: float = 1.0  # horizon over which a and the climb change are applied

    def __post_init__(self) -> None:
        checks = [
            (all(math.isfinite(v) for v in self.__dict__.values()), "every limit must be finite"),
            (0 < self.max_bank_deg < 90, "max_bank_deg must be in (0, 90)"),
            (self.max_load_factor >= 1.0, "max_load_factor must be >= 1"),
            (self.min_pitch_deg < 0 < self.max_pitch_deg, "pitch limits must straddle 0"),
            (self.min_pitch_deg > -90 and self.max_pitch_deg < 90, "pitch limits within ±90°"),
            (0 < self.min_airspeed_mps < self.max_airspeed_mps, "airspeed limits out of order"),
            (self.max_climb_mps > 0 and self.max_sink_mps > 0, "climb / sink must be > 0"),
            (self.min_altitude_m < self.max_altitude_m, "altitude limits out of order"),
            (self.lookahead_s > 0, "lookahead_s must be > 0"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ParameterError(f"vehicle limits: {msg}")

    def bank_limit_rad(self) -> float:
        """The bank limit, rad: max_bank_deg, or the bank of a level turn at the load-factor
        limit (n = 1 / cos(bank)) if that is tighter."""
        return min(math.radians(self.max_bank_deg), math.acos(1.0 / self.max_load_factor))

    def law_limits(self, speed_mps: float) -> tuple[float, float, float]:
        """(Ua, Ur, Uq) the airframe can follow at ``speed_mps``: the level acceleration the
        climb limit's excess power gives, Ua = g climb_max / u; the yaw rate of a level turn
        at the bank limit, Ur = g tan(bank_max) / u; the pitch rate of a pull-up at the load
        factor limit, Uq = g (n_max - 1) / u."""
        u = max(speed_mps, 1e-3)
        return (G * self.max_climb_mps / u, self.yaw_rate_limit(u),
                G * (self.max_load_factor - 1.0) / u)  # fmt: skip

    def yaw_rate_limit(self, speed_mps: float) -> float:
        """Ur = g tan(bank_max) / u: the yaw rate a level turn at the bank limit gives."""
        return G * math.tan(math.radians(self.max_bank_deg)) / max(speed_mps, 1e-3)


@dataclass(frozen=True)
class Setpoints:
    """Limited setpoints for n aircraft, (n,) each. Angles in radians; bank positive right."""

    bank_rad: Array
    pitch_rad: Array
    load_factor: Array
    airspeed_mps: Array
    climb_mps: Array
    altitude_m: Array  # target altitude in the ENU frame (z), lookahead ahead
    flight_path_rad: Array  # commanded flight-path angle
    course_rad: Array  # commanded course, radians clockwise from north
    valid: NDArray[np.bool_]  # False where an input was not finite: send nothing


def bank_and_load(
    a: Array, r: Array, q: Array, T: Array, N: Array, B: Array, u: Array
) -> tuple[Array, Array]:
    """Bank angle (rad, positive right wing down) and load factor from (a, r, q). (n,) each."""
    a_vec = a[:, None] * T + u[:, None] * (r[:, None] * N + q[:, None] * B)
    f = a_vec + G * UP
    f_perp = f - np.einsum("ij,ij->i", f, T)[:, None] * T
    up_perp = UP - T[:, 2:3] * T
    norm = np.linalg.norm(up_perp, axis=1, keepdims=True)
    up_perp = np.where(norm > 1e-9, up_perp / np.maximum(norm, 1e-300), B)
    right = np.cross(T, up_perp)
    bank = np.arctan2(np.einsum("ij,ij->i", f_perp, right), np.einsum("ij,ij->i", f_perp, up_perp))
    load = np.linalg.norm(f_perp, axis=1) / G
    return bank, load


def compute_setpoints(
    a: Array,
    r: Array,
    q: Array,
    T: Array,
    N: Array,
    B: Array,
    u: Array,
    R: Array,
    airspeed_mps: Array,
    limits: VehicleLimits,
) -> Setpoints:
    """Limited attitude / speed / climb setpoints for n aircraft.

    a, r, q, u, airspeed_mps: (n,); T, N, B, R: (n, 3) ENU. The airspeed command is the current
    airspeed plus a over the lookahead; the climb follows the flight path the commanded
    T' = r N + q B gives over the lookahead.
    """
    lim = limits
    n = a.shape[0]
    cols = [x.reshape(n, -1) for x in (a, r, q, u, airspeed_mps, T, N, B, R)]
    valid: NDArray[np.bool_] = np.asarray(np.isfinite(np.concatenate(cols, axis=1)).all(axis=1))
    vair = airspeed_mps
    if not valid.all():  # a neutral, finite stand-in where an input was not (never sent)
        sel = valid[:, None]
        R = np.where(sel, R, 0.0)
        T = np.where(sel, T, np.array([1.0, 0.0, 0.0]))
        N = np.where(sel, N, np.array([0.0, 1.0, 0.0]))
        B = np.where(sel, B, UP)
        a, r, q, u, vair = (np.where(valid, v, 0.0) for v in (a, r, q, u, airspeed_mps))

    bank, load = bank_and_load(a, r, q, T, N, B, u)
    max_bank = lim.bank_limit_rad()  # the load-factor limit caps a level turn's bank too
    bank = np.clip(bank, -max_bank, max_bank)
    load = np.clip(load, 0.0, lim.max_load_factor)

    dTz = r * N[:, 2] + q * B[:, 2]  # d(T_z)/dt
    gamma_cmd = np.arcsin(np.clip(T[:, 2] + dTz * lim.lookahead_s, -1.0, 1.0))
    pitch = np.clip(gamma_cmd, math.radians(lim.min_pitch_deg), math.radians(lim.max_pitch_deg))
    airspeed = np.clip(vair + a * lim.lookahead_s, lim.min_airspeed_mps, lim.max_airspeed_mps)
    climb = np.clip(u * np.sin(pitch), -lim.max_sink_mps, lim.max_climb_mps)
    alt = np.clip(R[:, 2] + climb * lim.lookahead_s, lim.min_altitude_m, lim.max_altitude_m)
    # below the floor (or above the ceiling) climb back towards it, whatever the swarm wants
    climb = np.where(R[:, 2] < lim.min_altitude_m, np.maximum(climb, 0.0), climb)
    climb = np.where(R[:, 2] > lim.max_altitude_m, np.minimum(climb, 0.0), climb)
    Tdot = r[:, None] * N + q[:, None] * B
    Tc = T + Tdot * lim.lookahead_s
    course = np.mod(np.arctan2(Tc[:, 0], Tc[:, 1]), 2 * np.pi)  # clockwise from north
    return Setpoints(bank, pitch, load, airspeed, climb, alt, gamma_cmd, course, valid)


def integrate_altitude(
    target_m: Array,
    altitude_now_m: Array,
    climb_mps: Array,
    dt_s: Array,
    limits: VehicleLimits,
    leash_m: float,
) -> Array:
    """The next altitude targets of the law's own altitude trajectory. (n,) each.

    target_m: the previous targets (NaN: none yet, start at the aircraft's altitude);
    climb_mps: the commanded climb; dt_s: time since the previous target. The target moves
    only by the commanded climb, never to where the aircraft happens to be, except that it is
    kept within ``leash_m`` of the aircraft (so a target the aircraft cannot follow does not
    run away: anti-windup) and within the floor and ceiling.
    """
    alt = np.asarray(altitude_now_m, dtype=float)
    t = np.where(np.isfinite(target_m), target_m, alt) + climb_mps * dt_s
    t = np.clip(t, alt - leash_m, alt + leash_m)
    return np.clip(t, limits.min_altitude_m, limits.max_altitude_m)
