"""The adapter interface and what all adapters share.

Every adapter limits what it sends with the aircraft's :class:`VehicleLimits` *after* every
correction it makes (the energy controller's trims and feedback, the airspeed floor:
:mod:`~swarm_guidance.service.adapters.energy`), so no message leaves outside them: roll
within ± :meth:`VehicleLimits.bank_limit_rad`, pitch within the pitch limits, thrust within
the strategy's throttle range, airspeed within the airspeed limits and altitude within floor
and ceiling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

from mission.frames import euler_to_quaternion, quaternion_to_euler
from swarm_guidance.service.setpoints import VehicleLimits

__all__ = [
    "Adapter",
    "AttitudeCommand",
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
    altitude_now_m: float = math.nan  # for the attitude strategy's energy controller

    def finite(self) -> bool:
        """Every field a setpoint is made of is finite (the current altitude may be unknown)."""
        f = math.isfinite
        return (f(self.bank_rad) and f(self.pitch_rad) and f(self.airspeed_mps)
                and f(self.climb_mps) and f(self.altitude_m) and f(self.yaw_rad)
                and f(self.airspeed_now_mps) and f(self.origin_alt_m))  # fmt: skip


def within_limits(sp: VehicleSetpoint, limits: VehicleLimits) -> VehicleSetpoint:
    """``sp`` with bank, flight-path pitch, airspeed, climb and altitude limited to ``limits``.

    The service's setpoints are limited already (:func:`~swarm_guidance.service.setpoints.
    compute_setpoints`); the adapters limit again because they are the last step before the
    wire, whatever produced ``sp``.
    """
    lim = limits
    bank = lim.bank_limit_rad()
    return VehicleSetpoint(  # the fields in order (dataclasses.replace, without its cost)
        bank_rad=clip(sp.bank_rad, -bank, bank),
        pitch_rad=clip(sp.pitch_rad, math.radians(lim.min_pitch_deg),
                       math.radians(lim.max_pitch_deg)),
        airspeed_mps=clip(sp.airspeed_mps, lim.min_airspeed_mps, lim.max_airspeed_mps),
        climb_mps=clip(sp.climb_mps, -lim.max_sink_mps, lim.max_climb_mps),
        altitude_m=clip(sp.altitude_m, lim.min_altitude_m, lim.max_altitude_m),
        yaw_rad=sp.yaw_rad, airspeed_now_mps=sp.airspeed_now_mps, origin_alt_m=sp.origin_alt_m,
        altitude_now_m=sp.altitude_now_m,
    )  # fmt: skip


@dataclass(frozen=True)
class AttitudeCommand:
    """Roll and pitch attitude (rad), thrust in [0, 1], and whether the airspeed floor acted."""

    roll_rad: float
    pitch_rad: float
    thrust: float
    floor_active: bool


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
