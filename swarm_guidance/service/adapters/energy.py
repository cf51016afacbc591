"""The companion's own energy controller: pitch and thrust for the attitude strategy.

When the service forces roll, pitch and thrust itself (ArduPlane mask 132, PX4 OFFBOARD), the
autopilot holds neither altitude nor speed, so this controller must. It is a total-energy
controller (TECS): thrust changes the aircraft's total energy, pitch trades potential against
kinetic energy. Energies are per unit weight (m), their rates in m/s of climb equivalent:

    potential h,  kinetic V² / (2 g);   rates  ḣ  and  k V̇  with  k = V_d / g

Demands, from the service's setpoints (``altitude_m`` the target, ``climb_mps`` the commanded
climb, ``airspeed_mps`` the speed target), with the airspeed floor first:

    V_p  = min_airspeed + floor_margin                    the protection speed
    V_d  = clip(max(V_sp, V_p + floor_margin), V_min, V_max)
    ḣ_d  = clip(ḣ_sp + (h_sp - h) / τ_h, -max_sink, max_climb),  moving at most
           max_vertical_accel per second from its last value
    V̇_d  = clip((V_d - V) / τ_V, ±max_accel)

The climb demand's slew limit keeps thrust from falling faster than the nose can follow when
the law's climb ends at once (a waypoint passed in a climb): with the thrust cut and the nose
still high, a draggy airframe loses its speed within a few tenths of a second.

Pitch sees ḣ_b = ḣ_d (1 - u) for a climb (ḣ_b = ḣ_d for a descent), where
u = clip((V_p + floor_margin - V) / floor_margin, 0, 1): pitch's share of a climb fades out as
the speed falls from V_p + floor_margin to V_p (TECS's underspeed rule: pitch then serves the
speed alone, thrust still the whole demand), so that the pitch does not jump when the floor
below takes over.

Errors of the total-energy rate (thrust) and of the energy-balance rate (pitch), with the
measured ḣ and V̇ the filtered differences of successive altitudes and airspeeds:

    e_T = (ḣ_d + k V̇_d) - (ḣ + k V̇)
    e_B = (ḣ_b - k V̇_d) - (ḣ - k V̇)

    thrust = ff(ḣ_d + k V̇_d + k_T e_T + I_T),         I_T' = ki_T e_T
    pitch  = θ_trim + (ḣ_b + k_B e_B) / V_d + I_B,     I_B' = ki_B e_B / V_d

ff is the thrust feed-forward: the trim throttle, raised towards ``max_throttle`` in
proportion to the energy rate over ``climb_full_throttle_mps`` and lowered towards
``min_throttle`` over ``sink_idle_mps`` (PX4's TECS does the same with FW_T_CLMB_MAX and
FW_T_SINK_MIN). The thrust terms stay energy rates (m/s) until ff maps them to throttle, so the
gains hold for any airframe: its throttle authority is in ff. The pitch feed-forward is the
flight-path angle of the climb demand only: thrust supplies the kinetic share, and when it
cannot (saturated, or a wrong trim) the balance error trades height for speed. Both
integrators are clamped, stop while their output is saturated in the direction of their error,
and stop while the floor acts. A state older than ``reset_after_s`` (or from a later time)
starts again from the trims.

The trims may be scheduled on the demanded speed V_d: the throttle linearly
(``throttle_per_mps`` about ``trim_airspeed_mps``), the pitch as lift asks,
θ_trim(V) = θ_0 + (θ_trim - θ_0) (V_trim / V)² with θ_0 the pitch of zero lift (on this
project's X8 model this fits the level-flight pitch from 10.5 to 21 m/s within 0.1°).

**Airspeed floor.** With d = V_p - V > 0 (V the measured airspeed) the floor wins over
everything above:

    cap    = clip(min(θ_trim, max(floor_pitch, θ_trim - k_floor d)), min_pitch, max_pitch)
    pitch  = min(pitch, cap),   thrust = max_throttle

Every output is within the limits after every correction: roll within the bank limit, pitch
within the pitch limits, thrust within [min_throttle, max_throttle].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm_guidance.errors import ParameterError
from swarm_guidance.service.adapters.base import (
    AttitudeCommand,
    VehicleSetpoint,
    clip,
    within_limits,
)
from swarm_guidance.service.setpoints import G, VehicleLimits

__all__ = ["AttitudeStrategy", "EnergyState"]


@dataclass(frozen=True)
class EnergyState:
    """One aircraft's controller state: its last sample (time s, altitude m, airspeed m/s),
    the filtered climb rate (m/s) and acceleration (m/s²), and the two integrators (total
    energy rate, m/s of climb equivalent; pitch, rad)."""

    t_s: float
    altitude_m: float
    airspeed_mps: float
    climb_mps: float = 0.0
    accel_mps2: float = 0.0
    thrust_integ: float = 0.0
    pitch_integ_rad: float = 0.0
    climb_demand_mps: float = math.nan  # the last (slewed) ḣ_d; NaN: none yet


@dataclass(frozen=True)
class AttitudeStrategy:
    """Trims and gains of the attitude strategy's energy controller (see the module).

    Static parameters only; the per-aircraft state is an :class:`EnergyState` that
    :meth:`step` takes and returns (the adapters keep one per vehicle).
    """

    trim_pitch_deg: float = 2.0
    trim_throttle: float = 0.45
    #: The speed at which the trims hold level flight, m/s (NaN: the trims at every speed).
    trim_airspeed_mps: float = math.nan
    #: Extra trim throttle per m/s of demanded speed above ``trim_airspeed_mps``.
    throttle_per_mps: float = 0.0
    #: The pitch of zero lift, deg (NaN: no pitch schedule). With it the trim pitch at speed V
    #: is θ_0 + (θ_trim - θ_0) (V_trim / V)²: lift ∝ V² α at a fixed load.
    zero_lift_pitch_deg: float = math.nan
    min_throttle: float = 0.0
    max_throttle: float = 1.0
    #: Climb at full throttle and sink at idle, at the trim speed, m/s (feed-forward scale).
    climb_full_throttle_mps: float = 3.0
    sink_idle_mps: float = 2.0
    #: Time constants of the altitude and speed loops, s.
    altitude_tc_s: float = 4.0
    speed_tc_s: float = 2.0
    max_accel_mps2: float = 1.5
    #: How fast the climb demand ḣ_d may change, m/s².
    max_vertical_accel_mps2: float = 1.0
    #: Total-energy rate error added to the energy rate demand (1) and its integral (1/s),
    #: both mapped to thrust by the feed-forward, so they hold for any airframe's throttle.
    k_thrust: float = 0.5
    ki_thrust: float = 0.2
    max_thrust_integ_mps: float = 3.0
    #: Energy-balance rate error to pitch (rad per rad of flight path) and its integral (1/s).
    k_pitch: float = 0.5
    ki_pitch: float = 0.1
    max_pitch_integ_deg: float = 8.0
    #: Time constant of the filter on the measured climb rate and acceleration, s.
    rate_filter_s: float = 0.4
    #: A state older than this is stale (control taken anew): start again from the trims, s.
    reset_after_s: float = 1.0
    #: The floor acts below min_airspeed + floor_margin_mps, m/s; the speed demand stays a
    #: further margin above it, so that the floor acts only on a real deficit.
    floor_margin_mps: float = 0.5
    #: Pitch cap lowered by this per m/s of deficit, deg / (m/s).
    k_floor_deg: float = 2.0
    #: The lowest pitch cap (nose down), deg; the pitch limit still applies.
    floor_pitch_deg: float = -10.0

    def __post_init__(self) -> None:
        optional = ("trim_airspeed_mps", "zero_lift_pitch_deg")  # NaN: not scheduled
        values = [v for k, v in self.__dict__.items() if not (k in optional and math.isnan(v))]
        positive = (self.climb_full_throttle_mps, self.sink_idle_mps, self.altitude_tc_s,
                    self.speed_tc_s, self.max_accel_mps2, self.max_vertical_accel_mps2,
                    self.reset_after_s)  # fmt: skip
        gains = (self.k_thrust, self.ki_thrust, self.max_thrust_integ_mps, self.k_pitch,
                 self.ki_pitch, self.max_pitch_integ_deg, self.rate_filter_s,
                 self.floor_margin_mps, self.k_floor_deg)  # fmt: skip
        checks = [
            (all(math.isfinite(v) for v in values), "every field must be finite"),
            (0.0 <= self.min_throttle <= self.max_throttle <= 1.0,
             "throttle range must satisfy 0 <= min_throttle <= max_throttle <= 1"),
            (min(positive) > 0.0, "climb/sink rates, time constants, accelerations and "
             "reset_after_s must be > 0"),
            (min(gains) >= 0.0, "gains and margins must be >= 0"),
            (not self.trim_airspeed_mps <= 0.0, "trim_airspeed_mps must be > 0"),
            (math.isnan(self.zero_lift_pitch_deg) or self.zero_lift_pitch_deg < self.trim_pitch_deg,
             "zero_lift_pitch_deg must be below trim_pitch_deg"),
        ]  # fmt: skip
        for ok, msg in checks:
            if not ok:
                raise ParameterError(f"attitude strategy: {msg}")

    # ------------------------------------------------------------------ the pieces
    def floor_deficit(self, sp: VehicleSetpoint, limits: VehicleLimits) -> float:
        """d = min_airspeed + floor_margin - V, m/s: the floor acts where d > 0."""
        return limits.min_airspeed_mps + self.floor_margin_mps - sp.airspeed_now_mps

    def underspeed(self, sp: VehicleSetpoint, limits: VehicleLimits) -> float:
        """u in [0, 1]: 0 from V_p + floor_margin up, 1 at the protection speed V_p and below."""
        return clip(1.0 + self.floor_deficit(sp, limits) / max(self.floor_margin_mps, 1e-9),
                    0.0, 1.0)  # fmt: skip

    def speed_demand(self, sp: VehicleSetpoint, limits: VehicleLimits) -> float:
        """V_d, m/s: the speed target, kept a margin above the protection speed."""
        floor = limits.min_airspeed_mps + 2.0 * self.floor_margin_mps
        return clip(max(sp.airspeed_mps, floor), limits.min_airspeed_mps,
                    limits.max_airspeed_mps)  # fmt: skip

    def trim_pitch_rad(self, speed_mps: float) -> float:
        """The pitch of level flight at ``speed_mps`` (the trim, or its schedule), rad."""
        trim = self.trim_pitch_deg
        if not (math.isnan(self.trim_airspeed_mps) or math.isnan(self.zero_lift_pitch_deg)):
            z = self.zero_lift_pitch_deg
            trim = z + (trim - z) * (self.trim_airspeed_mps / speed_mps) ** 2
        return math.radians(trim)

    def feed_forward(self, energy_rate_mps: float, speed_mps: float) -> float:
        """Thrust for an energy rate demand (m/s of climb equivalent) at a demanded speed."""
        trim = self.trim_throttle
        if not math.isnan(self.trim_airspeed_mps):
            trim += self.throttle_per_mps * (speed_mps - self.trim_airspeed_mps)
        trim = clip(trim, self.min_throttle, self.max_throttle)
        if energy_rate_mps >= 0.0:
            up = (self.max_throttle - trim) / self.climb_full_throttle_mps
            return trim + up * energy_rate_mps
        return trim + (trim - self.min_throttle) * energy_rate_mps / self.sink_idle_mps

    # ------------------------------------------------------------------ the law
    def step(
        self,
        state: EnergyState | None,
        sp: VehicleSetpoint,
        limits: VehicleLimits,
        now_s: float,
    ) -> tuple[AttitudeCommand, EnergyState]:
        """The attitude and thrust to force for ``sp`` at ``now_s``, and the next state.

        ``state`` None (or stale, or from a later time): start from the trims with no
        measured rates and empty integrators.
        """
        sp = within_limits(sp, limits)
        h, v = sp.altitude_now_m, sp.airspeed_now_mps
        has_h = math.isfinite(h)
        dt = math.nan if state is None else now_s - state.t_s
        fresh = state is not None and 0.0 <= dt <= self.reset_after_s
        climb, accel, i_t, i_b, last_d = 0.0, 0.0, 0.0, 0.0, math.nan
        if state is not None and fresh:
            climb, accel = state.climb_mps, state.accel_mps2
            i_t, i_b = state.thrust_integ, state.pitch_integ_rad
            last_d = state.climb_demand_mps
            if dt > 0.0:
                a = dt / (self.rate_filter_s + dt)
                if has_h and math.isfinite(state.altitude_m):
                    climb += a * ((h - state.altitude_m) / dt - climb)
                accel += a * ((v - state.airspeed_mps) / dt - accel)
        # demands: the floor first, then the altitude and speed loops
        v_d = self.speed_demand(sp, limits)
        h_err = sp.altitude_m - h if has_h else 0.0
        climb_d = clip(sp.climb_mps + h_err / self.altitude_tc_s, -limits.max_sink_mps,
                       limits.max_climb_mps)  # fmt: skip
        if math.isfinite(last_d):
            step = self.max_vertical_accel_mps2 * max(dt, 0.0)
            climb_d = clip(climb_d, last_d - step, last_d + step)
        # no climbing on the speed margin: pitch's share of a climb fades out above the floor
        # (thrust still sees all of it)
        climb_b = climb_d * (1.0 - self.underspeed(sp, limits)) if climb_d > 0.0 else climb_d
        accel_d = clip((v_d - v) / self.speed_tc_s, -self.max_accel_mps2, self.max_accel_mps2)
        k = v_d / G
        e_t = (climb_d + k * accel_d) - (climb + k * accel)
        e_b = (climb_b - k * accel_d) - (climb - k * accel)
        thrust_u = self.feed_forward(climb_d + k * accel_d + self.k_thrust * e_t + i_t, v_d)
        trim = self.trim_pitch_rad(v_d)
        pitch_u = trim + (climb_b + self.k_pitch * e_b) / v_d + i_b
        lo, hi = math.radians(limits.min_pitch_deg), math.radians(limits.max_pitch_deg)
        thrust = clip(thrust_u, self.min_throttle, self.max_throttle)
        pitch = clip(pitch_u, lo, hi)
        d = self.floor_deficit(sp, limits)
        floor = d > 0.0
        if floor:
            lowest = max(lo, math.radians(self.floor_pitch_deg))
            cap = min(trim, max(lowest, trim - math.radians(self.k_floor_deg) * d))
            pitch = min(pitch, clip(cap, lo, hi))
            thrust = self.max_throttle
        elif fresh and dt > 0.0:  # integrate, unless saturated in the error's direction
            if not ((thrust_u >= self.max_throttle and e_t > 0.0)
                    or (thrust_u <= self.min_throttle and e_t < 0.0)):  # fmt: skip
                m = self.max_thrust_integ_mps
                i_t = clip(i_t + self.ki_thrust * e_t * dt, -m, m)
            if not ((pitch_u >= hi and e_b > 0.0) or (pitch_u <= lo and e_b < 0.0)):
                m = math.radians(self.max_pitch_integ_deg)
                i_b = clip(i_b + self.ki_pitch * e_b / v_d * dt, -m, m)
        nxt = EnergyState(now_s, h, v, climb, accel, i_t, i_b, climb_d)
        return AttitudeCommand(sp.bank_rad, pitch, thrust, floor), nxt

    def command(self, sp: VehicleSetpoint, limits: VehicleLimits) -> AttitudeCommand:
        """One command with no history (no measured rates, empty integrators)."""
        return self.step(None, sp, limits, 0.0)[0]
