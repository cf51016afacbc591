"""What the service knows of each vehicle, from its telemetry (no MAVLink types here).

The link layer decodes messages into the plain values below; :class:`VehicleTrack` validates
them (NaN or out-of-range values are rejected and counted), keeps the Bishop frame by parallel
transport, and answers whether the vehicle is fresh. Times are the service clock's seconds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from swarm_guidance.service.frames import MIN_SPEED_FOR_DIRECTION, initial_frame, transport_one

Array = NDArray[np.float64]

#: Plausibility bounds for telemetry; anything outside is rejected.
MAX_SPEED_MPS = 150.0
MAX_ABS_LOCAL_M = 1.0e6
MAX_ALT_M = 20_000.0
#: A fix whose vehicle clock is this much behind the last one is a reboot, not a late datagram
#: (a datagram that late would be far beyond any link timeout anyway), s.
REBOOT_BACKSTEP_S = 3.0
#: Window over which the arriving position rate is measured, s.
RATE_WINDOW_S = 2.0


@dataclass(frozen=True)
class PositionFix:
    """One position / velocity report, already in the local ENU frame.

    position_m, velocity_mps: (3,) ENU. vehicle_time_s: the vehicle's time_boot_ms / 1000.
    """

    position_m: Array
    velocity_mps: Array
    vehicle_time_s: float
    received_s: float


@dataclass
class Counters:
    """Per-vehicle counts of what was rejected."""

    rejected_position: int = 0
    rejected_airspeed: int = 0
    rejected_attitude: int = 0
    out_of_order: int = 0
    reboots: int = 0


@dataclass
class VehicleTrack:
    """The service's picture of one vehicle."""

    system_id: int
    fix: PositionFix | None = None
    airspeed_mps: float = math.nan
    airspeed_received_s: float = -math.inf
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    custom_mode: int = -1
    armed: bool = False
    heartbeat_s: float = -math.inf
    frame: tuple[Array, Array, Array] | None = None
    counters: Counters = field(default_factory=Counters)
    fix_times_s: deque[float] = field(default_factory=deque, repr=False)

    def update_position(self, fix: PositionFix) -> bool:
        """Take a position fix if it is finite and plausible; carry the frame. True if taken."""
        p, v = fix.position_m, fix.velocity_mps
        ok = p.shape == (3,) and v.shape == (3,)
        speed = math.nan
        if ok:  # the checks on Python floats: a fix a vehicle, many times a second
            (x, y, z), (vx, vy, vz) = p.tolist(), v.tolist()
            ok = (
                math.isfinite(x + y + z + vx + vy + vz)  # no NaN and no infinity
                and abs(x) < MAX_ABS_LOCAL_M and abs(y) < MAX_ABS_LOCAL_M and abs(z) < MAX_ALT_M
                and (speed := float(np.linalg.norm(v))) < MAX_SPEED_MPS
                and math.isfinite(fix.vehicle_time_s)
            )  # fmt: skip
        if not ok:
            self.counters.rejected_position += 1
            return False
        if self.fix is not None and fix.vehicle_time_s < self.fix.vehicle_time_s:
            if fix.vehicle_time_s < self.fix.vehicle_time_s - REBOOT_BACKSTEP_S:
                # its clock restarted: a rebooted autopilot, start the track afresh
                self.counters.reboots += 1
                self.fix, self.frame = None, None
                self.fix_times_s.clear()
            else:
                self.counters.out_of_order += 1  # an old datagram arriving late
                return False
        if speed >= MIN_SPEED_FOR_DIRECTION:
            if self.frame is None:
                Tn, Nn, Bn = initial_frame((v / speed)[None, :])
                self.frame = (Tn[0], Nn[0], Bn[0])
            else:  # v / speed on the floats already at hand: the same quotients
                self.frame = transport_one(self.frame, (vx / speed, vy / speed, vz / speed))
        self.fix = fix
        ft = self.fix_times_s
        ft.append(fix.received_s)
        while ft and ft[0] <= fix.received_s - RATE_WINDOW_S:
            ft.popleft()
        return True

    def input_rate_hz(self, now_s: float, window_s: float = RATE_WINDOW_S) -> float:
        """Position fixes per second that arrived in the last ``window_s`` (at most
        RATE_WINDOW_S) before ``now_s``."""
        ft = self.fix_times_s
        while ft and ft[0] <= now_s - RATE_WINDOW_S:
            ft.popleft()
        if window_s >= RATE_WINDOW_S:  # what is left is the window (it counts a record's rate)
            return len(ft) / RATE_WINDOW_S
        start = now_s - min(window_s, RATE_WINDOW_S)
        n = 0  # the times are in arrival order (never earlier): count back from the newest
        for t in reversed(ft):
            if t <= start:
                break
            n += 1
        return n / min(window_s, RATE_WINDOW_S)

    def update_airspeed(self, airspeed_mps: float, now_s: float) -> bool:
        if not (math.isfinite(airspeed_mps) and 0.0 <= airspeed_mps < MAX_SPEED_MPS):
            self.counters.rejected_airspeed += 1
            return False
        self.airspeed_mps = airspeed_mps
        self.airspeed_received_s = now_s
        return True

    def update_attitude(self, roll: float, pitch: float, yaw: float) -> bool:
        if not all(math.isfinite(x) and abs(x) <= 2 * math.pi for x in (roll, pitch, yaw)):
            self.counters.rejected_attitude += 1
            return False
        self.roll_rad, self.pitch_rad, self.yaw_rad = roll, pitch, yaw
        return True

    def update_heartbeat(self, custom_mode: int, armed: bool, now_s: float) -> None:
        self.custom_mode, self.armed, self.heartbeat_s = custom_mode, armed, now_s

    def age_s(self, now_s: float) -> float:
        return math.inf if self.fix is None else now_s - self.fix.received_s

    def fresh(self, now_s: float, timeout_s: float) -> bool:
        """Usable for the swarm: a position fix and a frame no older than ``timeout_s``."""
        return self.frame is not None and self.age_s(now_s) <= timeout_s

    def predicted(self, now_s: float) -> tuple[Array, Array, float]:
        """Position dead-reckoned to ``now_s`` (R + v age), velocity and speed."""
        assert self.fix is not None
        age = max(0.0, now_s - self.fix.received_s)
        v = self.fix.velocity_mps
        return self.fix.position_m + v * age, v, float(np.linalg.norm(v))
