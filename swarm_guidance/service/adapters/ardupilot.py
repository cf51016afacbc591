"""ArduPlane in GUIDED (docs/design/flight.md §4).

SET_ATTITUDE_TARGET is read by ArduPlane with the body-rate ignore bits as axis selectors:
type_mask 198 forces roll only, 196 roll + pitch, 132 roll + pitch + throttle; yaw (rudder) is
never forced. Forced axes expire 3 s after the last message, so the setpoint stream must run
well above 1 Hz. Strategies:

- ``attitude``: roll + pitch + throttle by SET_ATTITUDE_TARGET (mask 132).
- ``tecs``: roll by SET_ATTITUDE_TARGET (mask 198), airspeed by COMMAND_INT
  MAV_CMD_GUIDED_CHANGE_SPEED, altitude by the altitude-only SET_POSITION_TARGET_GLOBAL_INT, so
  the autopilot's energy controller keeps pitch and throttle.

Every field sent is within ``limits`` after every correction (see
:mod:`swarm_guidance.service.adapters.base`). With the attitude strategy the autopilot holds
neither speed nor altitude: pitch and thrust come from the companion's energy controller
(:mod:`~swarm_guidance.service.adapters.energy`), its airspeed floor first, one controller
state per vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_guidance.service.adapters.base import (
    VehicleSetpoint,
    euler_to_quaternion,
    within_limits,
)
from swarm_guidance.service.adapters.energy import AttitudeStrategy, EnergyState
from swarm_guidance.service.setpoints import VehicleLimits

MASK_ROLL = 198
MASK_ROLL_PITCH = 196
MASK_ROLL_PITCH_THROTTLE = 132
#: SET_POSITION_TARGET_GLOBAL_INT: ignore everything but z (bits X, Y, VX..AZ, YAW, YAW_RATE).
MASK_ALTITUDE_ONLY = 1 | 2 | 8 | 16 | 32 | 64 | 128 | 256 | 1024 | 2048

#: ArduPlane custom modes.
MODES = {0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 5: "FBWA", 6: "FBWB", 10: "AUTO", 11: "RTL",
         12: "LOITER", 15: "GUIDED"}  # fmt: skip
GUIDED, LOITER = 15, 12
#: Modes the service may take a vehicle from: autonomous flight, not a pilot's hands.
TAKEABLE = frozenset({1, 10, 12})  # CIRCLE, AUTO, LOITER


@dataclass
class ArduPlaneAdapter:
    """Setpoints to ArduPlane GUIDED messages (and to our flight_sim, which reads them alike)."""

    strategy: str = "attitude"
    attitude: AttitudeStrategy = field(default_factory=AttitudeStrategy)
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    #: Seconds between GUIDED_CHANGE_SPEED commands (acknowledged commands; not every tick).
    speed_period_s: float = 0.5
    #: Smallest airspeed change worth a new GUIDED_CHANGE_SPEED, m/s.
    speed_step_mps: float = 0.2
    speed_accel_mps2: float = 0.0  # param3 of GUIDED_CHANGE_SPEED; 0 = autopilot default
    name: str = "ardupilot"
    control_mode: int = GUIDED
    release_mode: int = LOITER
    prestream_s: float = 0.0
    _last_speed: dict[int, tuple[float, float]] = field(default_factory=dict, repr=False)
    #: The last speed each vehicle refused (DENIED: outside AIRSPEED_MIN..MAX): not sent
    #: again until the wanted speed moves away from it.
    refused_speed: dict[int, float] = field(default_factory=dict, repr=False)
    #: The altitude target goes out when it moved this much, or as a refresh (ArduPlane keeps
    #: it until the mode changes, so every tick would only spend the uplink), m and s.
    altitude_step_m: float = 0.5
    altitude_refresh_s: float = 1.0
    _last_alt: dict[int, tuple[float, float]] = field(default_factory=dict, repr=False)
    #: The energy controller's state per vehicle (attitude strategy).
    energy: dict[int, EnergyState] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.strategy not in ("attitude", "tecs"):
            raise ValueError(f"unknown strategy {self.strategy!r}; expected 'attitude' or 'tecs'")

    def setpoint_messages(self, target_system: int, sp: VehicleSetpoint, now_s: float) -> list[Any]:
        if not sp.finite():
            return []
        t_ms = int(now_s * 1000) & 0xFFFFFFFF
        if self.strategy == "attitude":
            c, self.energy[target_system] = self.attitude.step(
                self.energy.get(target_system), sp, self.limits, now_s
            )
            q = euler_to_quaternion(c.roll_rad, c.pitch_rad, sp.yaw_rad)
            return [mav.MAVLink_set_attitude_target_message(
                t_ms, target_system, 1, MASK_ROLL_PITCH_THROTTLE, q, 0.0, 0.0, 0.0,
                c.thrust)]  # fmt: skip
        sp = within_limits(sp, self.limits)
        q = euler_to_quaternion(sp.bank_rad, 0.0, sp.yaw_rad)
        # thrust is ignored under mask 198; send the least the strategy allows all the same
        out: list[Any] = [mav.MAVLink_set_attitude_target_message(
            t_ms, target_system, 1, MASK_ROLL, q, 0.0, 0.0, 0.0,
            self.attitude.min_throttle)]  # fmt: skip
        if self._speed_due(target_system, sp.airspeed_mps, now_s):
            out.append(
                mav.MAVLink_command_int_message(
                    target_system, 1, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0,
                    0, 0.0, float(sp.airspeed_mps), float(self.speed_accel_mps2), 0.0, 0, 0, 0.0,
                )
            )  # fmt: skip
            self._last_speed[target_system] = (now_s, sp.airspeed_mps)
        alt = float(sp.origin_alt_m + sp.altitude_m)
        last = self._last_alt.get(target_system)
        if last is None or abs(alt - last[1]) >= self.altitude_step_m or (
            now_s - last[0] >= self.altitude_refresh_s
        ):  # fmt: skip
            out.append(mav.MAVLink_set_position_target_global_int_message(
                t_ms, target_system, 1, mav.MAV_FRAME_GLOBAL_INT, MASK_ALTITUDE_ONLY, 0, 0,
                alt, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # fmt: skip
            self._last_alt[target_system] = (now_s, alt)
        return out

    def _speed_due(self, target_system: int, airspeed: float, now_s: float) -> bool:
        """A new GUIDED_CHANGE_SPEED when none was sent, when the speed changed enough after
        the minimum period, or as a refresh every four periods."""
        refused = self.refused_speed.get(target_system)
        if refused is not None:
            if abs(airspeed - refused) < self.speed_step_mps:
                return False
            del self.refused_speed[target_system]
        last = self._last_speed.get(target_system)
        if last is None:
            return True
        elapsed = now_s - last[0]
        changed = abs(airspeed - last[1]) >= self.speed_step_mps
        return (elapsed >= self.speed_period_s and changed) or elapsed >= 4 * self.speed_period_s

    def mode_messages(self, target_system: int, custom_mode: int) -> list[Any]:
        # GUIDED_CHANGE_SPEED and the altitude last only until the mode changes: send anew
        self._last_speed.pop(target_system, None)
        self._last_alt.pop(target_system, None)
        self.energy.pop(target_system, None)  # a new spell of control starts from the trims
        return [_set_mode(target_system, custom_mode)]

    def take_control_messages(self, target_system: int) -> list[Any]:
        return self.mode_messages(target_system, GUIDED)

    def release_messages(self, target_system: int) -> list[Any]:
        return self.mode_messages(target_system, LOITER)

    def controllable(self, custom_mode: int) -> bool:
        return custom_mode == GUIDED

    def takeable(self, custom_mode: int) -> bool:
        return custom_mode in TAKEABLE

    def on_ack(self, target_system: int, command: int, result: int) -> None:
        if command == mav.MAV_CMD_GUIDED_CHANGE_SPEED and result not in (0, 5):
            last = self._last_speed.get(target_system)
            if last is not None:
                self.refused_speed[target_system] = last[1]

    def mode_name(self, custom_mode: int) -> str:
        return MODES.get(custom_mode, f"mode {custom_mode}")


def _set_mode(target_system: int, custom_mode: int) -> Any:
    return mav.MAVLink_command_long_message(
        target_system, 1, mav.MAV_CMD_DO_SET_MODE, 0,
        float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(custom_mode), 0, 0, 0, 0, 0,
    )  # fmt: skip
