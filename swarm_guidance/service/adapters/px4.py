"""PX4 fixed-wing in OFFBOARD (docs/design/flight.md §4).

Fixed-wing offboard takes SET_ATTITUDE_TARGET with a quaternion and thrust (body rates
ignored, type_mask 7). PX4 needs the setpoint stream (>= 2 Hz) running before it accepts the
switch into OFFBOARD, and leaves OFFBOARD after COM_OF_LOSS_T (1 s) without setpoints.

Attitude and thrust come from the companion's energy controller (:class:`AttitudeStrategy`,
one state per vehicle), within ``limits`` after every correction and with its airspeed floor
first: PX4 holds neither speed nor altitude of its own here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mav

from swarm_guidance.service.adapters.base import VehicleSetpoint, euler_to_quaternion
from swarm_guidance.service.adapters.energy import AttitudeStrategy, EnergyState
from swarm_guidance.service.setpoints import VehicleLimits

MASK_ATTITUDE_THRUST = 1 | 2 | 4  # ignore roll, pitch and yaw body rates
#: PX4 custom mode: main mode in bits 16-23, sub mode in bits 24-31.
MAIN_AUTO, MAIN_OFFBOARD = 4, 6
SUB_AUTO_LOITER, SUB_AUTO_MISSION = 3, 4
MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
              7: "STABILIZED"}  # fmt: skip


AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


@dataclass
class PX4Adapter:
    attitude: AttitudeStrategy = field(default_factory=AttitudeStrategy)
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    name: str = "px4"
    control_mode: int = MAIN_OFFBOARD << 16
    release_mode: int = (MAIN_AUTO << 16) | (SUB_AUTO_LOITER << 24)
    #: PX4 accepts OFFBOARD only with a setpoint stream of at least 2 Hz already running.
    prestream_s: float = 1.0
    #: The energy controller's state per vehicle.
    energy: dict[int, EnergyState] = field(default_factory=dict, repr=False)

    def setpoint_messages(self, target_system: int, sp: VehicleSetpoint, now_s: float) -> list[Any]:
        if not sp.finite():
            return []
        c, self.energy[target_system] = self.attitude.step(
            self.energy.get(target_system), sp, self.limits, now_s
        )
        q = euler_to_quaternion(c.roll_rad, c.pitch_rad, sp.yaw_rad)
        return [mav.MAVLink_set_attitude_target_message(
            int(now_s * 1000) & 0xFFFFFFFF, target_system, 1, MASK_ATTITUDE_THRUST, q, 0.0, 0.0,
            0.0, c.thrust)]  # fmt: skip

    def mode_messages(self, target_system: int, custom_mode: int) -> list[Any]:
        self.energy.pop(target_system, None)  # a new spell of control starts from the trims
        return [_set_mode(target_system, (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)]

    def take_control_messages(self, target_system: int) -> list[Any]:
        return self.mode_messages(target_system, self.control_mode)

    def release_messages(self, target_system: int) -> list[Any]:
        return self.mode_messages(target_system, self.release_mode)

    def controllable(self, custom_mode: int) -> bool:
        return (custom_mode >> 16) & 0xFF == MAIN_OFFBOARD

    def takeable(self, custom_mode: int) -> bool:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return main == MAIN_AUTO and sub in (SUB_AUTO_LOITER, SUB_AUTO_MISSION)

    def on_ack(self, target_system: int, command: int, result: int) -> None:
        return None  # PX4 fixed-wing offboard takes no acknowledged setpoint command

    def mode_name(self, custom_mode: int) -> str:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        name = MAIN_MODES.get(main, f"mode {custom_mode}")
        if main == MAIN_AUTO and sub in AUTO_SUB_MODES:
            return f"{name}.{AUTO_SUB_MODES[sub]}"
        return name


def _set_mode(target_system: int, main: int, sub: int) -> Any:
    return mav.MAVLink_command_long_message(
        target_system, 1, mav.MAV_CMD_DO_SET_MODE, 0,
        float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub), 0, 0, 0, 0,
    )  # fmt: skip
