"""The conformance script: one sequence of MAVLink messages, played against ArduPlane SITL and
against flight_sim alike.

``tests/fixtures/arduplane/record.py`` plays :data:`SCRIPT` against a real ArduPlane SITL (its
serial0 is the companion link, serial1 the ground station's) and records what comes back;
``test_arduplane_conformance.py`` plays the same :data:`SCRIPT` against flight_sim (its first
link and its ground-station link) and compares the two with :mod:`tests.conformance.analysis`.

A :class:`Step` lasts ``duration_s``. At its start the step's commands go out once; while it
lasts the companion streams SET_ATTITUDE_TARGET (type_mask 198, roll only) at
:data:`SETPOINT_HZ` when ``roll_deg`` is set, with the altitude-only
SET_POSITION_TARGET_GLOBAL_INT when ``altitude_offset_m`` is set (the offset is about the AMSL
altitude the aircraft had when the first altitude step began). Both links send a HEARTBEAT at
1 Hz throughout, as the guidance service and a ground station do.

The only scaled quantity is airspeed: ``play(..., speed_scale=k)`` sends ``k`` times each
GUIDED_CHANGE_SPEED of the script (ArduPlane SITL's plane cruises at 22 m/s, flight_sim's X8
at 11 m/s: k = 0.5). Bank angles, altitudes and times are played as written.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Protocol

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav

COMPANION, GCS = "companion", "gcs"
"""The two links: ArduPlane's serial0 / flight_sim's first link, and serial1 / the
ground-station link."""

GUIDED, RTL, LOITER = 15, 11, 12
SETPOINT_HZ = 20.0
HEARTBEAT_HZ = 1.0
MASK_ROLL = 198
MASK_ALTITUDE_ONLY = 1 | 2 | 8 | 16 | 32 | 64 | 128 | 256 | 1024 | 2048
"""SET_POSITION_TARGET_GLOBAL_INT type_mask: every field ignored but z (as the service sends)."""

TARGET_SYSTEM, TARGET_COMPONENT = 1, 1
SOURCE = {COMPANION: (255, 191), GCS: (255, 190)}
"""(system, component) each link speaks as."""

RECORDED = frozenset({
    "HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "COMMAND_ACK", "STATUSTEXT",
    "SYSTEM_TIME", "NAV_CONTROLLER_OUTPUT", "SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT",
    "ATTITUDE_TARGET",
})  # fmt: skip
"""Messages kept in a recording (the rest are dropped on write)."""


@dataclass(frozen=True)
class MessageInterval:
    """SET_MESSAGE_INTERVAL (COMMAND_LONG 511) for ``message`` at ``rate_hz``."""

    message: str
    rate_hz: float
    link: str = COMPANION


@dataclass(frozen=True)
class SetMode:
    """DO_SET_MODE (COMMAND_LONG 176) to ArduPlane mode number ``mode``."""

    mode: int
    link: str = COMPANION


@dataclass(frozen=True)
class ChangeSpeed:
    """GUIDED_CHANGE_SPEED (COMMAND_INT 43000): param1 0 (airspeed), param2 the speed, param3
    0 (the autopilot's own acceleration)."""

    airspeed_mps: float
    link: str = COMPANION


Command = MessageInterval | SetMode | ChangeSpeed


@dataclass(frozen=True)
class Step:
    """One step of the script (see the module docstring)."""

    name: str
    duration_s: float
    roll_deg: float | None = None
    altitude_offset_m: float | None = None
    commands: tuple[Command, ...] = ()


SCRIPT: tuple[Step, ...] = (
    # (a) what streams unasked
    Step("defaults", 12.0),
    # (b) the rate request
    Step("rates", 10.0, commands=(
        MessageInterval("GLOBAL_POSITION_INT", 20.0),
        MessageInterval("ATTITUDE", 10.0),
        MessageInterval("VFR_HUD", 10.0),
    )),
    # (c) GUIDED, nothing forced yet
    Step("guided", 3.0, commands=(SetMode(GUIDED),)),
    # (d) bank steps, roll only (mask 198)
    Step("bank_0", 6.0, roll_deg=0.0),
    Step("bank_+30", 8.0, roll_deg=30.0),
    Step("bank_-30", 8.0, roll_deg=-30.0),
    Step("bank_0_end", 8.0, roll_deg=0.0),
    # (e) airspeed steps, wings held level
    Step("speed_22", 10.0, roll_deg=0.0, commands=(ChangeSpeed(22.0),)),
    Step("speed_26", 15.0, roll_deg=0.0, commands=(ChangeSpeed(26.0),)),
    Step("speed_20", 15.0, roll_deg=0.0, commands=(ChangeSpeed(20.0),)),
    Step("speed_22_end", 15.0, roll_deg=0.0, commands=(ChangeSpeed(22.0),)),
    # (f) altitude steps by the altitude-only position target, wings held level
    Step("alt_+30", 30.0, roll_deg=0.0, altitude_offset_m=30.0),
    Step("alt_-30", 30.0, roll_deg=0.0, altitude_offset_m=0.0),
    # (g) the 3 s expiry: hold 30 deg, then send nothing
    Step("expiry_hold", 6.0, roll_deg=30.0),
    Step("expiry", 12.0),
    # (h) the ground station takes the aircraft (RTL on the other link) while the companion
    # keeps streaming its roll
    Step("gcs_before", 8.0, roll_deg=-20.0),
    Step("gcs_rtl", 15.0, roll_deg=-20.0, commands=(SetMode(RTL, link=GCS),)),
)  # fmt: skip


def step_named(name: str, script: tuple[Step, ...] = SCRIPT) -> Step:
    """The step called ``name``."""
    for s in script:
        if s.name == name:
            return s
    raise KeyError(name)


class Vehicle(Protocol):
    """What the player needs of the aircraft under test: a clock, a way to send on either link
    and to let time pass while what arrives is recorded, and the newest message of a type."""

    def now(self) -> float:
        """The recording's clock, s."""
        ...

    def send(self, link: str, msg: Any) -> None:
        """Send ``msg`` (a pymavlink message object) on ``link``."""
        ...

    def wait_until(self, t: float) -> None:
        """Let time pass until ``t`` on :meth:`now`'s clock, receiving and recording."""
        ...

    def latest(self, link: str, kind: str) -> Any | None:
        """The newest message of type ``kind`` received on ``link``, or None."""
        ...


def quaternion_roll(roll_rad: float) -> list[float]:
    """The quaternion (w, x, y, z) of a pure roll."""
    return [math.cos(roll_rad / 2.0), math.sin(roll_rad / 2.0), 0.0, 0.0]


def message_id(name: str) -> int:
    """MAVLink message id of message ``name``."""
    return int(getattr(mav, f"MAVLINK_MSG_ID_{name}"))


def command_message(cmd: Command, speed_scale: float) -> tuple[Any, dict[str, Any]]:
    """The MAVLink message of a command and what to log of it."""
    if isinstance(cmd, MessageInterval):
        interval_us = float(round(1e6 / cmd.rate_hz))
        msg = mav.MAVLink_command_long_message(
            TARGET_SYSTEM, TARGET_COMPONENT, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            float(message_id(cmd.message)), interval_us, 0, 0, 0, 0, 0,
        )  # fmt: skip
        return msg, {"command": mav.MAV_CMD_SET_MESSAGE_INTERVAL, "message": cmd.message,
                     "rate_hz": cmd.rate_hz}  # fmt: skip
    if isinstance(cmd, SetMode):
        msg = mav.MAVLink_command_long_message(
            TARGET_SYSTEM, TARGET_COMPONENT, mav.MAV_CMD_DO_SET_MODE, 0,
            float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(cmd.mode), 0, 0, 0, 0, 0,
        )  # fmt: skip
        return msg, {"command": mav.MAV_CMD_DO_SET_MODE, "mode": cmd.mode}
    speed = cmd.airspeed_mps * speed_scale
    msg = mav.MAVLink_command_int_message(
        TARGET_SYSTEM, TARGET_COMPONENT, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_GUIDED_CHANGE_SPEED,
        0, 0, 0.0, float(speed), 0.0, 0.0, 0, 0, 0.0,
    )  # fmt: skip
    return msg, {"command": mav.MAV_CMD_GUIDED_CHANGE_SPEED, "airspeed_mps": speed}


def heartbeat(link: str) -> Any:
    """The HEARTBEAT each link sends: the companion an onboard controller, the other a GCS."""
    kind = mav.MAV_TYPE_ONBOARD_CONTROLLER if link == COMPANION else mav.MAV_TYPE_GCS
    return mav.MAVLink_heartbeat_message(kind, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                         mav.MAV_STATE_ACTIVE, 3)  # fmt: skip


def play(
    vehicle: Vehicle,
    script: tuple[Step, ...] = SCRIPT,
    speed_scale: float = 1.0,
    on_step: Callable[[Step], None] | None = None,
) -> list[dict[str, Any]]:
    """Play ``script`` against ``vehicle``; returns the log of what was sent, each entry a
    dict with ``t`` (on the vehicle's clock) and ``kind``: ``step`` (a step began: ``name``),
    ``command`` (``link``, ``name``, the command's fields), ``setpoints`` (at a step's end:
    ``count``, ``first_t``, ``last_t``, ``roll_deg``, ``alt_amsl_m``) and ``end``."""
    log: list[dict[str, Any]] = []
    t = vehicle.now()
    next_beat = t
    base_alt_m: float | None = None
    period = 1.0 / SETPOINT_HZ
    for step in script:
        if on_step is not None:
            on_step(step)
        t_start = vehicle.now()
        log.append({"t": t_start, "kind": "step", "name": step.name})
        for cmd in step.commands:
            msg, fields = command_message(cmd, speed_scale)
            vehicle.send(cmd.link, msg)
            log.append({"t": vehicle.now(), "kind": "command", "link": cmd.link,
                        "step": step.name, **fields})  # fmt: skip
        alt_amsl: float | None = None
        if step.altitude_offset_m is not None:
            if base_alt_m is None:
                gpi = vehicle.latest(COMPANION, "GLOBAL_POSITION_INT")
                if gpi is None:
                    raise RuntimeError("no GLOBAL_POSITION_INT yet: no base for the altitude steps")
                base_alt_m = gpi.alt / 1000.0
            alt_amsl = base_alt_m + step.altitude_offset_m
        streaming = step.roll_deg is not None
        t_end = t_start + step.duration_s
        next_sp = t_start
        count, first_t, last_t = 0, math.nan, math.nan
        while True:
            now = vehicle.now()
            if now >= t_end - 1e-9:
                break
            if now >= next_beat - 1e-9:
                for link in (COMPANION, GCS):
                    vehicle.send(link, heartbeat(link))
                next_beat += 1.0 / HEARTBEAT_HZ
            if streaming and now >= next_sp - 1e-9:
                roll = math.radians(step.roll_deg or 0.0)
                t_ms = int(now * 1000) & 0xFFFFFFFF
                vehicle.send(COMPANION, mav.MAVLink_set_attitude_target_message(
                    t_ms, TARGET_SYSTEM, TARGET_COMPONENT, MASK_ROLL, quaternion_roll(roll),
                    0.0, 0.0, 0.0, 0.0))  # fmt: skip
                if alt_amsl is not None:
                    vehicle.send(COMPANION, mav.MAVLink_set_position_target_global_int_message(
                        t_ms, TARGET_SYSTEM, TARGET_COMPONENT, mav.MAV_FRAME_GLOBAL_INT,
                        MASK_ALTITUDE_ONLY, 0, 0, float(alt_amsl), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                        0.0, 0.0))  # fmt: skip
                count += 1
                first_t = now if count == 1 else first_t
                last_t = now
                next_sp += period
                if next_sp < now:  # fell behind: keep the rate, not the backlog
                    next_sp = now + period
            due = [t_end, next_beat] + ([next_sp] if streaming else [])
            vehicle.wait_until(min(due))
        if streaming:
            log.append({"t": vehicle.now(), "kind": "setpoints", "step": step.name,
                        "count": count, "first_t": first_t, "last_t": last_t,
                        "roll_deg": step.roll_deg, "alt_amsl_m": alt_amsl})  # fmt: skip
    log.append({"t": vehicle.now(), "kind": "end"})
    return log


def step_dict(step: Step) -> dict[str, Any]:
    """``step`` as plain data (each command with its ``type``), for a JSON record."""
    return {
        "name": step.name,
        "duration_s": step.duration_s,
        "roll_deg": step.roll_deg,
        "altitude_offset_m": step.altitude_offset_m,
        "commands": [{"type": type(c).__name__, **asdict(c)} for c in step.commands],
    }
