"""The adapter interface and what all adapters share.

Every adapter limits what it sends with the aircraft's :class:`VehicleLimits` *after* every
correction it makes (trim, altitude feedback, the airspeed floor), so no message leaves outside
them: roll within ± :meth:`VehicleLimits.bank_limit_rad`, pitch within the pitch limits, thrust
within the strategy's throttle range, airspeed within the airspeed limits and altitude within
floor and ceiling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Protocol

from mission.frames import euler_to_quaternion, quaternion_to_euler
from swarm_guidance.errors import ParameterError
from swarm_guidance.service.setpoints import VehicleLimits

__all__ = [
    "Adapter",
    "AttitudeCommand",
    "AttitudeStrategy",
    "VehicleSetpoint",
    "clip",
    "euler_to_quaternion",
    "quaternion_to_euler",
    "within_limits",
]


def clip(x: float, lo: float, hi: float) -> float:
    """x limited to [lo, hi] (lo <= hi)."""
    return max(lo, min(hi, x))


@dataclass(frozen=True)
class VehicleSetpoint:
    """Limited setpoints of one aircraft (see :mod:`swarm_guidance.service.setpoints`).

    Angles in radians (bank positive right wing down, yaw clockwise from north), speeds m/s,
    altitude in metres above the mission origin's altitude (AMSL = origin_alt + altitude_m).
    """

    bank_rad: float
    pitch_rad: float
    airspeed_mps: float
    climb_mps: float
    altitude_m: float
    yaw_rad: float
    airspeed_now_mps: float
    origin_alt_m: float = 0.0
    altitude_now_m: float = math.nan  # for the attitude strategy's altitude feedback

    def finite(self) -> bool:
        """Every field a setpoint is made of is finite (the current altitude may be unknown)."""
        return all(math.isfinite(v) for k, v in self.__dict__.items() if k != "altitude_now_m")


def within_limits(sp: VehicleSetpoint, limits: VehicleLimits) -> VehicleSetpoint:
    """``sp`` with bank, flight-path pitch, airspeed, climb and altitude limited to ``limits``.

    The service's setpoints are limited already (:func:`~swarm_guidance.service.setpoints.
    compute_setpoints`); the adapters limit again because they are the last step before the
    wire, whatever produced ``sp``.
    """
    lim = limits
    bank = lim.bank_limit_rad()
    return replace(
        sp,
        bank_rad=clip(sp.bank_rad, -bank, bank),
        pitch_rad=clip(sp.pitch_rad, math.radians(lim.min_pitch_deg),
                       math.radians(lim.max_pitch_deg)),
        airspeed_mps=clip(sp.airspeed_mps, lim.min_airspeed_mps, lim.max_airspeed_mps),
        climb_mps=clip(sp.climb_mps, -lim.max_sink_mps, lim.max_climb_mps),
        altitude_m=clip(sp.altitude_m, lim.min_altitude_m, lim.max_altitude_m),
    )  # fmt: skip


@dataclass(frozen=True)
class AttitudeCommand:
    """Roll and pitch attitude (rad), thrust in [0, 1], and whether the airspeed floor acted."""

    roll_rad: float
    pitch_rad: float
    thrust: float
    floor_active: bool


@dataclass(frozen=True)
class AttitudeStrategy:
    """The companion's own energy law for the attitude strategy (roll + pitch + throttle).

    With ``sp`` first limited by :func:`within_limits`:

        pitch  = clip(γ_cmd + trim_pitch + clip(k_alt (h_cmd - h), ±max_alt_correction),
                      min_pitch, max_pitch)
        thrust = clip(trim_throttle + k_speed (V_cmd - V) + k_climb h'_cmd,
                      min_throttle, max_throttle)

    **Airspeed floor.** When the service forces pitch and thrust, nothing else protects the
    airspeed, so the floor wins over the swarm. With the deficit below the protection speed

        d = (min_airspeed + floor_margin) - V          (m/s; V the measured airspeed)

    and d > 0:

        cap    = clip(min(trim_pitch, max(floor_pitch, trim_pitch - k_floor d)),
                      min_pitch, max_pitch),   floor_pitch = max(min_pitch, floor_pitch_deg)
        pitch  = min(pitch, cap)
        thrust = max_throttle

    The cap is non-increasing in d, starts at the trim pitch and stops at ``floor_pitch_deg``
    (nose down), never below the pitch limit; ``min`` means the floor only ever lowers the
    pitch the swarm asked for. With d <= 0 the output is the plain law above. The altitude
    correction may ask to climb at the same time: the floor still wins, since a stall loses
    more height than the correction would gain.
    """

    trim_pitch_deg: float = 2.0
    k_alt: float = 0.02  # rad of pitch per m of altitude error
    max_alt_correction_deg: float = 6.0
    trim_throttle: float = 0.45
    k_speed: float = 0.08  # throttle per m/s of airspeed error
    k_climb: float = 0.06  # throttle per m/s of commanded climb
    min_throttle: float = 0.0
    max_throttle: float = 1.0
    #: The floor acts below min_airspeed + floor_margin_mps, m/s. Small: the swarm may command
    #: min_airspeed itself, and inside the margin the floor's full throttle fights that
    #: command (2 m/s held the x8 of flight_sim, cruise 11 m/s, 11-14 m above its altitude).
    floor_margin_mps: float = 0.5
    #: Pitch cap lowered by this per m/s of deficit, deg / (m/s).
    k_floor_deg: float = 2.0
    #: The lowest pitch cap (nose down), deg; the pitch limit still applies.
    floor_pitch_deg: float = -10.0

    def __post_init__(self) -> None:
        checks = [
            (all(math.isfinite(v) for v in self.__dict__.values()), "every field must be finite"),
            (0.0 <= self.min_throttle <= self.max_throttle <= 1.0,
             "throttle range must satisfy 0 <= min_throttle <= max_throttle <= 1"),
            (min(self.k_alt, self.max_alt_correction_deg, self.k_speed, self.k_floor_deg,
                 self.floor_margin_mps) >= 0.0, "gains and margins must be >= 0"),
        ]  # fmt: skip
        for ok, msg in checks:
            if not ok:
                raise ParameterError(f"attitude strategy: {msg}")

    def floor_deficit(self, sp: VehicleSetpoint, limits: VehicleLimits) -> float:
        """d = min_airspeed + floor_margin - V, m/s: the floor acts where d > 0."""
        return limits.min_airspeed_mps + self.floor_margin_mps - sp.airspeed_now_mps

    def command(self, sp: VehicleSetpoint, limits: VehicleLimits) -> AttitudeCommand:
        """The attitude and thrust to force for ``sp``, within ``limits`` (see the class)."""
        sp = within_limits(sp, limits)
        lo, hi = math.radians(limits.min_pitch_deg), math.radians(limits.max_pitch_deg)
        trim = math.radians(self.trim_pitch_deg)
        p = sp.pitch_rad + trim
        if math.isfinite(sp.altitude_now_m):
            c = math.radians(self.max_alt_correction_deg)
            p += clip(self.k_alt * (sp.altitude_m - sp.altitude_now_m), -c, c)
        pitch = clip(p, lo, hi)
        t = (
            self.trim_throttle
            + self.k_speed * (sp.airspeed_mps - sp.airspeed_now_mps)
            + self.k_climb * sp.climb_mps
        )
        thrust = clip(t, self.min_throttle, self.max_throttle)
        d = self.floor_deficit(sp, limits)
        if d > 0.0:
            lowest = max(lo, math.radians(self.floor_pitch_deg))
            cap = min(trim, max(lowest, trim - math.radians(self.k_floor_deg) * d))
            pitch = min(pitch, clip(cap, lo, hi))
            thrust = self.max_throttle
        return AttitudeCommand(sp.bank_rad, pitch, thrust, d > 0.0)


class Adapter(Protocol):
    """What the service needs of an autopilot dialect."""

    name: str
    #: The custom mode the setpoints need (GUIDED, OFFBOARD) and the one a vehicle is handed
    #: back in (LOITER), as HEARTBEAT.custom_mode shows them.
    control_mode: int
    release_mode: int
    #: Seconds of setpoint stream the autopilot wants before it accepts control_mode.
    prestream_s: float

    def setpoint_messages(self, target_system: int, sp: VehicleSetpoint, now_s: float) -> list[Any]:
        """Messages that put ``sp`` into effect on the vehicle (may be empty this tick)."""
        ...

    def mode_messages(self, target_system: int, custom_mode: int) -> list[Any]:
        """Messages that ask the vehicle to switch to ``custom_mode`` (acknowledged)."""
        ...

    def take_control_messages(self, target_system: int) -> list[Any]:
        """Messages that switch the vehicle into the mode the setpoints need."""
        ...

    def release_messages(self, target_system: int) -> list[Any]:
        """Messages that hand the vehicle back to a safe autonomous mode (loiter)."""
        ...

    def controllable(self, custom_mode: int) -> bool:
        """Whether a vehicle in ``custom_mode`` (HEARTBEAT) takes our setpoints."""
        ...

    def takeable(self, custom_mode: int) -> bool:
        """Whether the service may take a vehicle flying in ``custom_mode`` (an autonomous
        mode such as loiter; never a pilot's manual mode, a take-off, a landing or a return)."""
        ...

    def on_ack(self, target_system: int, command: int, result: int) -> None:
        """A COMMAND_ACK for one of this adapter's commands (a refusal is not retried blindly)."""
        ...

    def mode_name(self, custom_mode: int) -> str: ...
