"""A swarm state as the telemetry its aircraft would send, in MAVLink.

:class:`TelemetryReplay` turns a :class:`~swarm_guidance.state.SwarmState` (ENU, m) into the
messages an ArduPlane in GUIDED sends for each aircraft: HEARTBEAT, GLOBAL_POSITION_INT,
ATTITUDE and VFR_HUD. Each message is packed by pymavlink as its aircraft's system and parsed
back by pymavlink, so :meth:`GuidanceService.handle` receives exactly what it would receive
from a link. It feeds the service a simulated trajectory at any tick rate and swarm size up to
MAVLink's 255 systems, without a flight model or sockets; it obeys no command (it is a
telemetry source, not an autopilot: for closed loops use ``flight_sim``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarm_guidance.state import SwarmState

MAV_TYPE_FIXED_WING = 1
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
ARDUPLANE_GUIDED = 15


class TelemetryReplay:
    """Telemetry of swarm states for the aircraft ``ids`` (agent k is system ids[k]).

    origin: (lat_deg, lon_deg, alt_m AMSL) of the ENU frame; custom_mode and armed go into
    every HEARTBEAT (default ArduPlane GUIDED, armed).
    """

    def __init__(
        self,
        ids: Sequence[int],
        origin: tuple[float, float, float],
        *,
        custom_mode: int = ARDUPLANE_GUIDED,
        armed: bool = True,
    ):
        if any(not (1 <= s <= 255) for s in ids) or len(set(ids)) != len(ids):
            raise ValueError("system ids must be distinct and in 1..255 (one MAVLink network)")
        self.ids = tuple(ids)
        self.origin = origin
        self.custom_mode = custom_mode
        self.base_mode = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        )
        self._mav = [mavlink2.MAVLink(None, srcSystem=s, srcComponent=1) for s in self.ids]
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True

    def packets(self, state: SwarmState, t_s: float) -> bytes:
        """The MAVLink 2 bytes of one telemetry round of every aircraft at vehicle time t_s."""
        if state.n_agents != len(self.ids):
            raise ValueError(f"state has {state.n_agents} agents, replay has {len(self.ids)}")
        lat, lon, alt = pymap3d.enu2geodetic(
            state.R[:, 0], state.R[:, 1], state.R[:, 2], *self.origin
        )
        v = state.T * state.u[:, None]  # ENU, m/s
        yaw = np.arctan2(state.T[:, 0], state.T[:, 1])  # from north, clockwise
        pitch = np.arcsin(np.clip(state.T[:, 2], -1.0, 1.0))
        boot_ms = round(t_s * 1000.0)
        out = bytearray()
        for k, mav in enumerate(self._mav):
            msgs = [
                mav.heartbeat_encode(MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_ARDUPILOTMEGA,
                                     self.base_mode, self.custom_mode, 4),
                mav.global_position_int_encode(
                    boot_ms, round(lat[k] * 1e7), round(lon[k] * 1e7),
                    round(alt[k] * 1e3), round((alt[k] - self.origin[2]) * 1e3),
                    round(v[k, 1] * 100), round(v[k, 0] * 100),
                    round(-v[k, 2] * 100), round(math.degrees(yaw[k]) % 360 * 100),
                ),
                mav.attitude_encode(boot_ms, 0.0, float(pitch[k]), float(yaw[k]), 0.0, 0.0, 0.0),
                mav.vfr_hud_encode(float(state.u[k]), float(state.u[k]),
                                   int(math.degrees(yaw[k]) % 360), 50, float(alt[k]),
                                   float(v[k, 2])),
            ]  # fmt: skip
            for m in msgs:
                out += m.pack(mav)
        return bytes(out)

    def messages(self, state: SwarmState, t_s: float) -> list[Any]:
        """:meth:`packets`, parsed back into pymavlink message objects."""
        return list(self._parser.parse_buffer(self.packets(state, t_s)) or [])
