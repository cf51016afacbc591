"""Autopilot adapters: limited setpoints in, MAVLink messages out. One module per autopilot.

Only this package and :mod:`swarm_guidance.service.link` import pymavlink.
"""

from __future__ import annotations

from swarm_guidance.service.adapters.ardupilot import ArduPlaneAdapter
from swarm_guidance.service.adapters.base import (
    Adapter,
    AttitudeCommand,
    VehicleSetpoint,
    euler_to_quaternion,
    within_limits,
)
from swarm_guidance.service.adapters.energy import AttitudeStrategy, EnergyState
from swarm_guidance.service.adapters.px4 import PX4Adapter
from swarm_guidance.service.setpoints import VehicleLimits


def make_adapter(
    autopilot: str,
    strategy: str = "attitude",
    limits: VehicleLimits | None = None,
    **trims: float,
) -> Adapter:
    """The adapter for ``autopilot`` (ardupilot | px4) with ``strategy`` (attitude | tecs).

    limits: the aircraft's limits, which every message stays within (default
    ``VehicleLimits()``: pass the service's own); trims: fields of :class:`AttitudeStrategy`.
    """
    lim = VehicleLimits() if limits is None else limits
    if autopilot == "ardupilot":
        return ArduPlaneAdapter(strategy=strategy, attitude=AttitudeStrategy(**trims), limits=lim)
    if autopilot == "px4":
        if strategy != "attitude":
            raise ValueError("PX4 fixed-wing offboard takes attitude setpoints only")
        return PX4Adapter(attitude=AttitudeStrategy(**trims), limits=lim)
    raise ValueError(f"unknown autopilot {autopilot!r}; expected 'ardupilot' or 'px4'")


__all__ = [
    "Adapter",
    "ArduPlaneAdapter",
    "AttitudeCommand",
    "AttitudeStrategy",
    "EnergyState",
    "PX4Adapter",
    "VehicleSetpoint",
    "euler_to_quaternion",
    "make_adapter",
    "within_limits",
]
