"""A swarm of simulated aircraft behind MAVLink endpoints, run in lock-step.

:class:`SwarmRunner` ties a :class:`~flight_sim.sim.FlightSim`, one
:class:`~flight_sim.autopilot.Autopilot` and one
:class:`~flight_sim.mavlink_endpoint.MavlinkEndpoint` per aircraft together and runs them: the
FDMs and controllers step at the FDM rate; every ``io_divider`` steps (60 Hz at 120 Hz) the
sockets are read, the autopilots' slow logic runs and due telemetry is sent. Time is simulated
time; ``speedup`` paces it against the wall clock (``math.inf``: as fast as possible).

With ``gcs_base_port`` each aircraft also has a ground-station link, as ArduPlane SITL has a
second serial port: a second endpoint on the same autopilot, so a pilot (or a test playing
one) can change modes while the guidance service flies the aircraft over the first link.
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from flight_sim.autopilot import LOITER, Autopilot, PX4Autopilot
from flight_sim.errors import ConfigError
from flight_sim.mavlink_endpoint import Address, MavlinkEndpoint, SharedPort
from flight_sim.rings import RingStart
from flight_sim.sim import FlightSim, Wind


@dataclass(frozen=True)
class RunnerConfig:
    """How to run: ports, extra outputs, signing, rates and pacing.

    ``stream_rate_hz``: every streamed message goes out at this rate on the first links until
    a client asks otherwise (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM); None (the default):
    at ArduPlane's own defaults, 1 Hz each, as on an ArduPlane serial port
    (:data:`~flight_sim.mavlink_endpoint.ARDUPLANE_DEFAULT_RATE_HZ`).

    ``gcs_base_port``: aircraft i's ground-station link listens on ``gcs_base_port +
    port_step i`` (None: no such links). It streams at ``gcs_stream_rate_hz`` (None: at
    ``stream_rate_hz``) until its ground station asks otherwise; ``outs`` get only the first
    links' telemetry; the signing key holds on both.
    """

    base_port: int = 5760
    port_step: int = 10
    host: str = "127.0.0.1"
    outs: tuple[Address, ...] = ()
    key: bytes | None = None
    stream_rate_hz: float | None = None
    speedup: float = 1.0
    io_divider: int = 2
    armed: bool = True
    gcs_base_port: int | None = None
    gcs_stream_rate_hz: float | None = None
    #: The autopilot imitated: "ardupilot" (ArduPlane, the default) or "px4" (PX4's modes,
    #: OFFBOARD and its failsafes: :class:`~flight_sim.autopilot.PX4Autopilot`).
    autopilot: str = "ardupilot"
    #: Aircraft i's system id is first_system_id + i: a process serving aircraft k.. of a
    #: larger swarm (``swarm-guidance fly --aircraft-processes``) gives them their ids in it.
    first_system_id: int = 1
    #: Every aircraft's first link on the one UDP port ``base_port``, as behind a MAVLink
    #: router (:class:`~flight_sim.mavlink_endpoint.SharedPort`): a client reaches them all
    #: there, each by its system id. The ground-station links keep a port each.
    shared_port: bool = False


class SwarmRunner:
    """``sim``'s aircraft, each behind its own MAVLink endpoint.

    Aircraft ``i`` has system id ``config.first_system_id + i`` (``i + 1`` by default) and
    listens on ``host:(base_port + port_step i)`` (``endpoints[i]``; with
    ``config.shared_port`` all on ``host:base_port``, :attr:`ports`) and, with
    ``config.gcs_base_port``, on ``host:(gcs_base_port + port_step i)`` too
    (``gcs_endpoints[i]``, its ground-station link).

    Raises:
        ConfigError: the ground-station ports overlap the first links' ports or run past
            65535.
        OSError: a port cannot be bound.
    """

    def __init__(self, sim: FlightSim, config: RunnerConfig) -> None:
        self.sim = sim
        self.config = config
        kinds = {"ardupilot": Autopilot, "px4": PX4Autopilot}
        if config.autopilot not in kinds:
            raise ConfigError(f"unknown autopilot {config.autopilot!r}; expected {sorted(kinds)}")
        self.autopilots = [
            kinds[config.autopilot](
                sim, i, system_id=config.first_system_id + i, armed=config.armed, mode=LOITER
            )
            for i in range(sim.n_aircraft)
        ]
        self.endpoints: list[MavlinkEndpoint] = []
        self.gcs_endpoints: list[MavlinkEndpoint] = []
        """Aircraft i's ground-station link at index i; empty when there are none."""
        self._links: list[MavlinkEndpoint] = []  # every endpoint, first links then the GCS'
        self.ports: list[SharedPort] = []
        """The shared port of the first links (``config.shared_port``), else none."""
        try:
            if config.shared_port:
                self.ports.append(SharedPort(config.base_port, host=config.host))
            for i, ap in enumerate(self.autopilots):
                self.endpoints.append(
                    MavlinkEndpoint(
                        ap,
                        self.ports[0] if self.ports else config.base_port + config.port_step * i,
                        host=config.host,
                        outs=config.outs,
                        key=config.key,
                        stream_rate_hz=config.stream_rate_hz,
                    )
                )
            self._links = list(self.endpoints)
            if config.gcs_base_port is not None:
                self.open_gcs_links(config.gcs_base_port)
        except (OSError, ConfigError):
            self.close()
            raise
        self._stop = False

    def open_gcs_links(self, gcs_base_port: int) -> list[MavlinkEndpoint]:
        """Give every aircraft its ground-station link on ``gcs_base_port + port_step i``
        (what ``config.gcs_base_port`` does at construction); returns them.

        Raises:
            ConfigError: the links are open already, or the ports overlap the first links' or
                run past 65535.
            OSError: a port cannot be bound (no link is left open then).
        """
        cfg = self.config
        if self.gcs_endpoints:
            raise ConfigError("the ground-station links are open already")
        n = len(self.autopilots)
        ports = [gcs_base_port + cfg.port_step * i for i in range(n)]
        if ports and not 0 <= ports[0] <= ports[-1] < 65536:
            raise ConfigError(f"ground-station ports {ports[0]}..{ports[-1]} are not all UDP ports")
        if set(ports) & {ep.address[1] for ep in self.endpoints}:
            raise ConfigError(
                f"ground-station ports {ports[0]}.. overlap the aircraft's ports {cfg.base_port}.."
            )
        rate = cfg.stream_rate_hz if cfg.gcs_stream_rate_hz is None else cfg.gcs_stream_rate_hz
        links: list[MavlinkEndpoint] = []
        try:
            for ap, ep, port in zip(self.autopilots, self.endpoints, ports, strict=True):
                links.append(
                    MavlinkEndpoint(
                        ap, port, host=cfg.host, key=cfg.key, stream_rate_hz=rate,
                        mission=ep.mission, link_id=1,
                    )
                )  # fmt: skip
        except OSError:
            for link in links:
                link.close()
            raise
        self.gcs_endpoints = links
        self._links = self.endpoints + links
        self.config = replace(cfg, gcs_base_port=gcs_base_port)
        return links

    def start_on_rings(self, start: RingStart, launch_height_m: float | None = None) -> None:
        """Place every aircraft on its ring, circling it in LOITER.

        With ``launch_height_m`` each starts that high above home instead (a catapult or
        hand launch at cruise speed, no runway) and climbs to its ring's altitude.
        """
        pos = start.pos_enu_m.copy()
        if launch_height_m is not None:
            pos[:, 2] = launch_height_m
        self.sim.place(
            pos, start.course_rad, start.airspeed_mps, start.center_en_m, start.direction
        )
        for i, ap in enumerate(self.autopilots):
            r = float(np.hypot(*(start.pos_enu_m[i, :2] - start.center_en_m[i])))
            ap.params["WP_LOITER_RAD"] = float(start.direction[i]) * r
            ap.loiter_about(
                (float(start.center_en_m[i, 0]), float(start.center_en_m[i, 1])),
                float(start.pos_enu_m[i, 2]),
                r,
                float(start.direction[i]),
            )
            if not ap.armed:
                ap.reapply()

    def close(self) -> None:
        """Close every socket."""
        for ep in self.endpoints + self.gcs_endpoints:
            ep.close()
        for port in self.ports:
            port.close()

    @property
    def selectables(self) -> list[SharedPort | MavlinkEndpoint]:
        """What to wait on for input: the shared ports and the endpoints of their own."""
        return [*self.ports, *(ep for ep in self._links if ep.shared is None)]

    def stop(self) -> None:
        """Make :meth:`run` return after its current step."""
        self._stop = True

    def io(self) -> None:
        """Read sockets, run the autopilots' slow logic, send due telemetry."""
        now = self.sim.time_s
        waits = self.selectables
        ready: set[SharedPort | MavlinkEndpoint] = set(waits)
        if len(waits) > 1:
            r, _, _ = select.select(waits, [], [], 0)
            ready = set(r)
        for port in self.ports:
            if port in ready:
                port.read()
        for ep in self._links:  # in link order, whatever port they are on
            if ep.inbox if ep.shared is not None else ep in ready:
                ep.poll(now)
        for ap in self.autopilots:
            ap.tick(now)
        for ep in self._links:
            ep.tick(now)
            ep.send_due(now)
            ep.flush()
        for port in self.ports:
            port.flush()

    def run(
        self,
        duration_s: float = math.inf,
        status: Callable[[SwarmRunner, float], None] | None = None,
        status_interval_s: float = 1.0,
    ) -> None:
        """Run for ``duration_s`` of simulated time (or until :meth:`stop`).

        ``status(self, real_time_factor)`` is called every ``status_interval_s`` of wall time.
        """
        sim, cfg = self.sim, self.config
        t_end = sim.time_s + duration_s
        wall0, sim0 = time.monotonic(), sim.time_s
        last_status_wall, last_status_sim = wall0, sim0
        self._stop = False
        while not self._stop and sim.time_s < t_end - 1e-9:
            self.io()
            sim.step(cfg.io_divider)
            if math.isfinite(cfg.speedup):
                # Pace: simulated time runs speedup times the wall clock; wait on the sockets.
                ahead = (sim.time_s - sim0) / cfg.speedup - (time.monotonic() - wall0)
                if ahead > 0 and self._links:
                    select.select(self.selectables, [], [], ahead)
                elif ahead > 0:
                    time.sleep(ahead)
            now = time.monotonic()
            if status is not None and now - last_status_wall >= status_interval_s:
                rtf = (sim.time_s - last_status_sim) / max(now - last_status_wall, 1e-9)
                status(self, rtf)
                last_status_wall, last_status_sim = now, sim.time_s
        self.io()

    def status_line(self, real_time_factor: float) -> str:
        """One line: sim time, real-time factor, then mode / airspeed / altitude per aircraft."""
        st = self.sim.state()
        parts = [f"t={st.time_s:8.1f}s rtf={real_time_factor:6.1f}x"]
        for ap in self.autopilots:
            i = ap.index
            arm = "" if ap.armed else " DISARMED"
            if self.sim.crashed[i]:
                arm = " CRASHED"
            parts.append(
                f"{ap.system_id}:{ap.mode_name}{arm} "
                f"{st.airspeed_mps[i]:.1f}m/s {st.pos_enu_m[i, 2]:.0f}m"
            )
        ignored = self.ignored()
        if any(ignored.values()):
            parts.append("ignored " + " ".join(f"{k}={v}" for k, v in ignored.items() if v))
        return " | ".join(parts)

    def ignored(self) -> dict[str, int]:
        """Totals over all aircraft of what was ignored: malformed bytes, unknown messages,
        messages for other system ids, rejected signatures, refused setpoints."""
        out = {"bad_bytes": 0, "unknown": 0, "other_sysid": 0, "bad_signature": 0, "refused": 0}
        for ap in self.autopilots:
            c = ap.counters
            out["bad_bytes"] += c.bad_bytes
            out["unknown"] += c.unknown_messages
            out["other_sysid"] += c.other_system
            out["bad_signature"] += c.rejected_signature
            out["refused"] += c.refused_setpoints + c.handler_errors
        for port in self.ports:  # what reached no aircraft
            out["bad_bytes"] += port.bad_bytes
            out["other_sysid"] += port.other_system
        return out


def wind_from(speed_mps: float, from_deg: float, turbulence: int = 0) -> Wind:
    """Wind of ``speed_mps`` blowing from ``from_deg`` (true, meteorological convention)."""
    to = math.radians(from_deg + 180.0)
    return Wind(
        east_mps=speed_mps * math.sin(to),
        north_mps=speed_mps * math.cos(to),
        turbulence=turbulence,
        turbulence_wind_mps=max(speed_mps, 5.0) if turbulence else 0.0,
    )
