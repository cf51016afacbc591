"""A guidance service on one loopback link and a scripted vehicle's socket facing it: the
set-up of the tests that play an autopilot's answers to the service's stream requests."""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.adapters import make_adapter
from swarm_guidance.service.link import MavLinks
from swarm_guidance.service.service import GuidanceService, ServiceConfig

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"
ORIGIN = (-35.363261, 149.165230, 584.0)


@dataclass
class ScriptedVehicle:
    """The service (its clock ``clock[0]``, s) and vehicle 1's socket, which sends to ``to``
    as ``tx`` (system 1, component 1)."""

    service: GuidanceService
    links: MavLinks
    clock: list[float]
    sock: socket.socket
    to: Any
    tx: mavlink2.MAVLink

    def close(self) -> None:
        self.links.close()
        self.sock.close()


def scripted_vehicle(**config: Any) -> ScriptedVehicle:
    """Vehicle 1 (informed) of 3D run 1's service, on ``udpin:127.0.0.1:0``, with the
    ArduPlane adapter (tecs); ``config``: more ServiceConfig fields."""
    sc = load_scenario(THESIS / "3d-run1.toml")
    cfg = ServiceConfig(params=sc.params, waypoints_m=np.array([[0.0, 600.0, 120.0]]),
                        origin=ORIGIN, informed=frozenset({1}), vehicles=(1,),
                        **config)  # fmt: skip
    links = MavLinks(["udpin:127.0.0.1:0"])
    clock = [100.0]
    service = GuidanceService(cfg, links, make_adapter("ardupilot", "tecs"), lambda: clock[0])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    return ScriptedVehicle(service, links, clock, sock, links.conns[0].port.getsockname(), tx)
