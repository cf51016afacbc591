"""The conformance script played against flight_sim: one X8 behind its two MAVLink links.

:class:`FlightSimVehicle` is the :class:`tests.conformance.script.Vehicle` of a
:class:`~flight_sim.runner.SwarmRunner` with one aircraft and its ground-station link, on real
UDP sockets of 127.0.0.1, in lock-step: time passes only in :meth:`wait_until`, one I/O period
(1/60 s) at a time, and what arrived is stamped with the simulated time at which it arrived.
"""

from __future__ import annotations

import math
import os
import random
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from flight_sim.control import Gains
from flight_sim.rings import ring_start
from flight_sim.runner import RunnerConfig, SwarmRunner
from flight_sim.sim import FlightSim
from tests.conformance.analysis import Recording
from tests.conformance.script import COMPANION, GCS, RECORDED, SCRIPT, SOURCE, Step, play

mavutil.set_dialect("ardupilotmega")

X8_SPEED_SCALE = 11.0 / 22.0
"""GUIDED_CHANGE_SPEED mapping: flight_sim's X8 cruises at 11 m/s, ArduPlane SITL's plane at
22 m/s; each commanded airspeed is scaled by the ratio of the cruise speeds (22 -> 11, 26 ->
13, 20 -> 10, all inside the X8's AIRSPEED_MIN..MAX of 10..22 m/s)."""


class FlightSimVehicle:
    """Aircraft 0 of ``runner`` through pymavlink clients on its first and ground-station
    links, stamping what arrives with simulated time."""

    def __init__(self, runner: SwarmRunner) -> None:
        self.runner = runner
        self.conns = {
            COMPANION: self._connect(runner.endpoints[0].address[1], COMPANION),
            GCS: self._connect(runner.gcs_endpoints[0].address[1], GCS),
        }
        self.links: dict[str, list[tuple[float, Any]]] = {COMPANION: [], GCS: []}
        self._latest: dict[tuple[str, str], Any] = {}
        self.t0 = 0.0

    @staticmethod
    def _connect(port: int, link: str) -> Any:
        sysid, compid = SOURCE[link]
        conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=compid
        )
        conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        return conn

    def now(self) -> float:
        return self.runner.sim.time_s

    def send(self, link: str, msg: Any) -> None:
        self.conns[link].mav.send(msg)

    def latest(self, link: str, kind: str) -> Any | None:
        return self._latest.get((link, kind))

    def _drain(self) -> None:
        t = self.now()
        for link, conn in self.conns.items():
            while True:
                m = conn.recv_match(blocking=False)
                if m is None:
                    break
                kind = m.get_type()
                if kind == "BAD_DATA":
                    continue
                self._latest[(link, kind)] = m
                if kind in RECORDED:
                    self.links[link].append((t - self.t0, m))

    def wait_until(self, t: float) -> None:
        period = self.runner.config.io_divider * self.runner.sim.dt_s
        while self.now() < t - 1e-9:
            self.runner.run(min(t - self.now(), period))
            self._drain()

    def recording(self, log: list[dict[str, Any]]) -> Recording:
        """The messages received and the player's log, on the script's clock."""
        shifted = []
        for e in log:
            e = dict(e)
            for k in ("t", "first_t", "last_t"):
                if k in e and e[k] is not None and math.isfinite(e[k]):
                    e[k] -= self.t0
            shifted.append(e)
        return Recording(self.links, shifted, {"speed_scale": X8_SPEED_SCALE})

    def close(self) -> None:
        for c in self.conns.values():
            c.close()


@contextmanager
def x8_runner(gains: Gains | None = None, **config: Any) -> Iterator[SwarmRunner]:
    """One X8 circling at 100 m in LOITER (flight_sim's airborne start), with its
    ground-station link, on free ports of 127.0.0.1, unpaced; ``gains`` other than the X8's
    own if given."""
    sim = FlightSim(1, home=(-35.363262, 149.165237, 584.0), gains=gains)
    runner = None
    for _ in range(30):
        base = random.randrange(20000, 60000, 10)
        try:
            runner = SwarmRunner(sim, RunnerConfig(
                base_port=base, gcs_base_port=base + 2, speedup=math.inf, **config))  # fmt: skip
            break
        except OSError:
            continue
    if runner is None:
        raise RuntimeError("no free UDP ports on 127.0.0.1")
    try:
        runner.start_on_rings(ring_start(1, sim.gains.cruise_mps))
        runner.run(2.0)
        yield runner
    finally:
        runner.close()


def play_flight_sim(
    script: tuple[Step, ...] = SCRIPT, gains: Gains | None = None, **config: Any
) -> Recording:
    """Play ``script`` against one X8 (speeds scaled by :data:`X8_SPEED_SCALE`)."""
    with x8_runner(gains, **config) as runner:
        v = FlightSimVehicle(runner)
        try:
            v.t0 = v.now()
            log = play(v, script, speed_scale=X8_SPEED_SCALE)
            return v.recording(log)
        finally:
            v.close()
