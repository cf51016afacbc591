"""`swarm-guidance fly`: a scenario flown by JSBSim aircraft through the guidance service.

The aircraft are :mod:`flight_sim` aircraft behind their own MAVLink endpoints on UDP loopback,
exactly as ``flight-sim`` serves them; the service talks to them through real sockets with the
ArduPlane adapter, in lock-step on simulated time: every control tick the aircraft fly
1 / rate s, their endpoints stream telemetry, and the service reads it, runs the control law
and sends setpoints. Faster than real time, and deterministic up to socket timing.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarm_guidance.scenario import Scenario
from swarm_guidance.service.adapters import make_adapter
from swarm_guidance.service.link import MavLinks, TlogWriter
from swarm_guidance.service.records import FlightRecorder
from swarm_guidance.service.rejoin import RejoinConfig
from swarm_guidance.service.service import (
    GuidanceService,
    ReleaseReport,
    ServiceConfig,
    TickRecord,
)
from swarm_guidance.service.setpoints import VehicleLimits
from swarm_guidance.simulate import Obstacles, Trajectory

if TYPE_CHECKING:
    from flight_sim.control import Gains
    from flight_sim.rings import RingStart
    from flight_sim.runner import RunnerConfig, SwarmRunner
    from flight_sim.sim import AircraftState, FlightSim
    from swarm_guidance.service.fly_workers import (
        AircraftGroup,
        AircraftProcessError,
        AircraftWorkers,
    )

#: ArduPilot's SITL home (CMAC, Canberra): lat, lon, alt AMSL.
DEFAULT_HOME = (-35.363261, 149.165230, 584.0)


#: FlyOptions.start values.
START_KINDS = ("circling", "tangent")
#: The loiter radius of a "tangent" start: straight flight for the few seconds of a take-over.
START_STRAIGHT_RADIUS_M = 1.0e5


def aircraft_start(kind: str, pos_enu_m: np.ndarray, tangent_enu: np.ndarray,
                   speed_mps: np.ndarray) -> RingStart:  # fmt: skip
    """Where and how the aircraft wait to be taken: ``pos_enu_m``, ``tangent_enu`` ``(n, 3)``,
    ``speed_mps`` ``(n,)``. "circling": on their rings about the ENU origin; "tangent": along
    their tangent, each loitering about a centre ``START_STRAIGHT_RADIUS_M`` to its left."""
    from flight_sim.rings import RingStart, circling_start

    if kind == "circling":
        return circling_start(pos_enu_m, tangent_enu, speed_mps)
    n = pos_enu_m.shape[0]
    h = tangent_enu[:, :2] / np.maximum(np.hypot(tangent_enu[:, 0], tangent_enu[:, 1]),
                                        1e-9)[:, None]  # fmt: skip
    left = np.column_stack([-h[:, 1], h[:, 0]])
    return RingStart(
        pos_enu_m=np.asarray(pos_enu_m, dtype=np.float64).copy(),
        course_rad=np.arctan2(h[:, 0], h[:, 1]),
        airspeed_mps=np.broadcast_to(np.asarray(speed_mps, dtype=np.float64), (n,)).copy(),
        center_en_m=pos_enu_m[:, :2] + START_STRAIGHT_RADIUS_M * left,
        direction=np.full(n, -1.0),  # the centre on the left: counter-clockwise
    )


def _lifted(ob: Obstacles | None, lift: np.ndarray) -> Obstacles | None:
    """The scenario's obstacles at the altitude the aircraft fly it (``altitude_offset_m``)."""
    return None if ob is None else replace(ob, position_m=ob.position_m + lift)


def x8_limits() -> VehicleLimits:
    """The vehicle limits of airframes/x8.toml, the aircraft ``fly`` flies by default."""
    from swarm_guidance.airframe import load_airframe

    lim: VehicleLimits = load_airframe("x8").vehicle_limits()
    return lim


@dataclass(frozen=True)
class FlyOptions:
    """How to fly a scenario in the closed loop."""

    aircraft: str = "x8"
    home: tuple[float, float, float] = DEFAULT_HOME
    altitude_offset_m: float = 100.0  # added to a scenario's z (2D runs sit at z = 0)
    autopilot: str = "ardupilot"
    strategy: str = "tecs"
    rate_hz: float = 20.0
    base_port: int = 15760
    signing_key: bytes | None = None
    duration_s: float | None = None
    #: The X8's limits, as airframes/x8.toml gives them (its climb is what full throttle gives).
    limits: VehicleLimits = field(default_factory=lambda: x8_limits())
    stream_rate_hz: float = 25.0
    #: ServiceConfig.stop_unused_streams: ask each aircraft to stop, on the service's link,
    #: the streams the service does not use (each aircraft's ground-station link is an
    #: endpoint of its own); not with an uplink budget.
    stop_unused_streams: bool = True
    link_timeout_s: float = 1.0
    record_every: int = 1
    tlog: bool = True
    vehicle: int | None = None  # companion mode: the service commands only this system id
    #: Aircraft i's ground-station link on gcs_base_port + 10 i (None: no such link): a
    #: pilot, or a test playing one, changes modes there while the service flies.
    gcs_base_port: int | None = None
    #: How the flown swarm counts a waypoint (mission.sequencing.SWITCH_RULES); the
    #: kinematic runs keep the thesis's sphere.
    switch_rule: str = "pass"
    #: The aircraft's default telemetry rate until the service asks (None: flight-sim's own
    #: default, which imitates ArduPlane's).
    sim_stream_rate_hz: float | None = None
    #: A follower alone for rejoin.after_s steers back to the swarm (a flight remedy).
    rejoin: RejoinConfig = field(default_factory=RejoinConfig)
    command_lead_s: float = 0.0  # see ServiceConfig.command_lead_s
    #: The law's Ua, Ur, Uq from the limits, clipped after the sum (ServiceConfig): the
    #: criteria of the limits then judge what the aircraft was asked (docs/flown-gap.md).
    airframe_limits: bool = True
    dead_reckoning: bool = True  # see ServiceConfig (ablations)
    pitch_channel: bool = True
    #: The uplink's capacity for the whole swarm, bytes/s (None: unlimited, as UDP).
    uplink_bytes_per_s: float | None = None
    #: How the aircraft wait for the service (ablations, docs/flown-gap.md): "circling" each
    #: loiters about the scenario's centre on its own ring (the thesis start); "tangent" each
    #: flies straight along its scenario tangent (a loiter of START_STRAIGHT_RADIUS_M), as a
    #: kinematic agent starts.
    start: str = "circling"
    #: The aircraft's low-level controller gains (None: the aircraft type's own).
    sim_gains: Gains | None = None
    #: How often λ2 of the swarm's graph is recomputed (ServiceConfig.lambda2_period_s; None:
    #: the service's default, every tick up to 400 vehicles). It is only recorded, never flown.
    lambda2_period_s: float | None = None
    #: The aircraft in this many child processes, in contiguous groups, stepped in parallel
    #: (0: in this process). The same messages and records, bit for bit
    #: (:mod:`swarm_guidance.service.fly_workers`); ``ClosedLoop.sim`` and ``.runner`` are then
    #: not in this process.
    aircraft_processes: int = 0
    #: With the aircraft in workers, the service takes in their telemetry while they step
    #: (GuidanceService.prefetch) instead of all at its tick: the same records, but it costs
    #: CPU time, so it pays only on a core the aircraft leave free. None: when this process
    #: may use more cores than the workers and itself (os.sched_getaffinity).
    early_telemetry: bool | None = None
    #: The aircraft of each process behind one UDP port, as behind a MAVLink router
    #: (``RunnerConfig.shared_port``): the service has one link per process, each carrying
    #: its aircraft's messages in datagrams of many packets. False: a port and a link per
    #: aircraft, as one SITL instance each. The same records either way, but with an uplink
    #: budget, whose share for the service's heartbeats counts links.
    shared_port: bool = True

    def __post_init__(self) -> None:
        if self.start not in START_KINDS:
            raise ValueError(f"start must be one of {START_KINDS}, got {self.start!r}")
        if self.aircraft_processes < 0:
            raise ValueError(f"aircraft_processes must be >= 0, got {self.aircraft_processes}")


@dataclass
class FlownRun:
    trajectory: Trajectory
    scenario: Scenario
    wall_s: float
    sim_s: float
    ticks: int
    tick_compute_s: list[float]
    tick_total_s: list[float]
    active: np.ndarray
    service: GuidanceService
    recorder: FlightRecorder
    bad_messages: int
    #: Sends a link could not make, by reason (LinkCounters.unsent: not input, not bad).
    unsent_messages: dict[str, int] = field(default_factory=dict)

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / max(self.wall_s, 1e-9)


def flyable(sc: Scenario, limits: VehicleLimits, aircraft_cruise_mps: float) -> Scenario:
    """The scenario as an aircraft can fly it: a cruise speed below the aircraft's minimum
    airspeed (the thesis's 10 m/s against a stall near 9 m/s) is raised to the aircraft's own
    cruise, or to the minimum airspeed if that is higher; otherwise the damping term would pull
    against the speed floor for the whole flight."""
    ag = sc.params.agent
    if ag.cruise_speed >= limits.min_airspeed_mps:
        return sc
    cruise = max(aircraft_cruise_mps, limits.min_airspeed_mps)
    return replace(sc, params=replace(sc.params, agent=replace(ag, cruise_speed=cruise)))


class ClosedLoop:
    """The aircraft, their endpoints and the service, stepped together.

    :meth:`run` calls ``on_tick(loop, record)`` after every control tick (fault injection)
    and ``on_record(loop, record)`` (status, view: it only looks, and the next period need
    not wait for it).

    With ``opts.aircraft_processes`` the aircraft fly in child processes
    (:class:`~swarm_guidance.service.fly_workers.AircraftWorkers`): :attr:`time_s`,
    :meth:`aircraft_state`, :attr:`cut` and :meth:`close` work as in-process; :attr:`sim` and
    :attr:`runner` raise :class:`~swarm_guidance.service.fly_workers.AircraftProcessError`.
    """

    def __init__(self, sc: Scenario, opts: FlyOptions, out: Path | None = None):
        from flight_sim.control import gains_for
        from flight_sim.runner import RunnerConfig, SwarmRunner
        from flight_sim.sim import FlightSim
        from swarm_guidance.service.fly_workers import AircraftGroup

        n = sc.n_agents
        self._sim: FlightSim | None = None
        self._runner: SwarmRunner | None = None
        self._group: AircraftGroup | None = None
        self._workers: AircraftWorkers | None = None
        self._steps = 0  # FDM steps flown, with the aircraft in child processes
        if opts.aircraft_processes == 0:
            self._sim = FlightSim(n, home=opts.home, aircraft=opts.aircraft, gains=opts.sim_gains)
            gains = self._sim.gains
        else:
            gains = opts.sim_gains or gains_for(opts.aircraft)  # what FlightSim takes
        sc = flyable(sc, opts.limits, gains.cruise_mps)
        self.sc, self.opts = sc, opts
        # telemetry at flight-sim's default rate; the service asks for position faster
        rc = RunnerConfig(base_port=opts.base_port, key=opts.signing_key, speedup=math.inf,
                          gcs_base_port=opts.gcs_base_port, shared_port=opts.shared_port)
        if opts.sim_stream_rate_hz is not None:
            rc = replace(rc, stream_rate_hz=opts.sim_stream_rate_hz)
        pos = sc.initial.R + np.array([0.0, 0.0, opts.altitude_offset_m])
        start = aircraft_start(opts.start, pos, sc.initial.T, sc.initial.u)
        if self._sim is not None:
            self._runner = SwarmRunner(self._sim, rc)
            self._group = AircraftGroup(self._sim, self._runner)
            self.dt_s = self._sim.dt_s
        else:
            self._workers = _start_workers(opts, n, rc, start)
            self.dt_s = self._workers.dt_s
        try:
            if self._runner is not None:
                self._runner.start_on_rings(start)
            self._setup(sc, opts, out, pos, gains)
        except BaseException:
            self._close_aircraft()
            raise

    def _setup(self, sc: Scenario, opts: FlyOptions, out: Path | None, pos: np.ndarray,
               g: Gains) -> None:  # fmt: skip
        n = sc.n_agents
        lift = np.array([0.0, 0.0, opts.altitude_offset_m])
        waypoints = sc.waypoints_m + lift
        if sc.model == "2d":
            waypoints[:, 2] = pos[0, 2]
        self.waypoints = waypoints
        ids = tuple(range(1, n + 1))
        self.config = ServiceConfig(
            params=sc.params, waypoints_m=waypoints, origin=opts.home,
            informed=frozenset(int(k) + 1 for k in np.flatnonzero(sc.informed)), vehicles=ids,
            switch_radius_m=sc.switch_radius_m, switch_rule=opts.switch_rule,
            uplink_bytes_per_s=opts.uplink_bytes_per_s, rejoin=opts.rejoin,
            command_lead_s=opts.command_lead_s, airframe_limits=opts.airframe_limits,
            dead_reckoning=opts.dead_reckoning, pitch_channel=opts.pitch_channel,
            limits=opts.limits, rate_hz=opts.rate_hz,
            link_timeout_s=opts.link_timeout_s, take_control=True,
            stream_rate_hz=opts.stream_rate_hz,
            stop_unused_streams=opts.stop_unused_streams and opts.uplink_bytes_per_s is None,
            vehicle=opts.vehicle,
            lambda2_period_s=opts.lambda2_period_s, obstacles=_lifted(sc.obstacles, lift),
        )  # fmt: skip
        self.tlog = None
        if out is not None and opts.tlog:
            out.mkdir(parents=True, exist_ok=True)
            epoch = time.time()
            self.tlog = TlogWriter(out / "flight.tlog", lambda: epoch + self.time_s)
        if opts.shared_port:  # a link to each process's port: aircraft `first` of its group
            from swarm_guidance.service.fly_workers import group_slices

            firsts = [f for f, _ in group_slices(n, max(opts.aircraft_processes, 1))]
        else:
            firsts = list(range(n))
        conns = [f"udpout:127.0.0.1:{opts.base_port + 10 * i}" for i in firsts]
        # a ground service is system 255; a companion shares its vehicle's id (component 191)
        source = 255 if opts.vehicle is None else opts.vehicle
        self.links = MavLinks(conns, source_system=source, source_component=191,
                              signing_key=opts.signing_key, tlog=self.tlog)  # fmt: skip
        # the attitude strategy trims for this airframe, as one would set it up for a real one
        self.adapter = make_adapter(opts.autopilot, opts.strategy, limits=opts.limits,
                                    trim_pitch_deg=math.degrees(g.pitch_trim_rad),
                                    trim_throttle=g.throttle_trim)  # fmt: skip
        self.service = GuidanceService(self.config, self.links, self.adapter,
                                       clock=lambda: self.time_s)  # fmt: skip
        #: Steps of the next advance, to start at the tick's last send (run() arms it), and
        #: of the advance so started (the aircraft in workers only).
        self._next_steps: int | None = None
        self._started_steps: int | None = None
        #: The time the aircraft in workers are flying to (the next tick's).
        self._upcoming_s = 0.0
        if self._workers is not None:
            early = opts.early_telemetry
            if early is None:
                early = len(os.sched_getaffinity(0)) > opts.aircraft_processes + 1
            if early:  # take in telemetry while the aircraft step
                self._workers.serve_while_waiting(self.links.datagram_sockets(), self._prefetch)
            self.service.after_sends = self._start_next
        self.recorder = FlightRecorder(self.config.informed, waypoints, opts.record_every)
        self.tick_compute_s: list[float] = []  # state estimate, law, setpoints, λ2 and V
        self.tick_total_s: list[float] = []  # also reading and decoding all telemetry, sending
        self.ticks = 0
        #: Aircraft indices whose link is cut: their datagrams are lost both ways.
        self.cut: set[int] = set()
        self.release: ReleaseReport | None = None  # what close() released

    @property
    def sim(self) -> FlightSim:
        """The aircraft's FlightSim (in-process only)."""
        if self._sim is None:
            raise _not_here("sim")
        return self._sim

    @property
    def runner(self) -> SwarmRunner:
        """The aircraft's SwarmRunner: autopilots, endpoints, GCS links (in-process only)."""
        if self._runner is None:
            raise _not_here("runner")
        return self._runner

    @property
    def time_s(self) -> float:
        """Simulated time, s (the aircraft's clock, which the service runs on)."""
        if self._sim is not None:
            return self._sim.time_s
        return self._steps * self.dt_s  # FlightSim.time_s, step for step

    def aircraft_state(self) -> AircraftState:
        """Every aircraft's own state (``FlightSim.state()``), in-process or from the workers."""
        if self._workers is not None:
            return self._workers.state()
        return self.sim.state()

    @property
    def aircraft_pids(self) -> list[int]:
        """Process ids of the aircraft's worker processes (none in-process)."""
        return [] if self._workers is None else self._workers.pids

    def advance(self, seconds: float) -> None:
        """Fly the aircraft for ``seconds`` with their endpoints serviced as in flight-sim."""
        steps = max(1, round(seconds / self.dt_s))
        if self._workers is not None:
            if self._started_steps is not None:  # under way since the last tick's sends
                started, self._started_steps = self._started_steps, None
                self._workers.finish()
                self._steps += started
                if started == steps:
                    return
            self._upcoming_s = (self._steps + steps) * self.dt_s  # time_s once done
            self._workers.advance(steps, self.cut)
            self._steps += steps
            return
        assert self._group is not None
        self._group.advance(steps, self.cut)

    def tick(self) -> TickRecord | None:
        t0 = time.perf_counter()
        rec = self.service.tick()
        if rec is not None:
            self.tick_total_s.append(time.perf_counter() - t0)
            self.tick_compute_s.append(rec.compute_s)
            self.recorder.add(rec)
        self.ticks += 1
        return rec

    def run(
        self,
        duration_s: float,
        on_tick: Callable[[ClosedLoop, TickRecord | None], None] | None = None,
        on_record: Callable[[ClosedLoop, TickRecord | None], None] | None = None,
    ) -> None:
        """Fly ``duration_s`` of simulated time, a control period then a tick at a time.

        ``on_tick(loop, record)`` after every tick may change the flight (cut a link, talk
        to the service as a pilot would): the next period waits for it. ``on_record(loop,
        record)``, also after every tick, only looks (prints, publishes, paces the wall
        clock) and must change nothing the flight depends on: with the aircraft in workers
        the next period may already be under way while it runs."""
        period = 1.0 / self.opts.rate_hz
        t_end = self.time_s + duration_s
        try:
            while self.time_s < t_end - 1e-9:
                self.advance(period)
                if on_tick is None and self.time_s < t_end - 1e-9:
                    # another period follows, and nothing can change between this tick and
                    # it: the aircraft in workers may fly it as soon as the tick's last
                    # datagram is out, while the tick finishes its record
                    self._next_steps = max(1, round(period / self.dt_s))
                rec = self.tick()
                if on_tick is not None:
                    on_tick(self, rec)
                if on_record is not None:
                    on_record(self, rec)
        finally:
            self._next_steps = None
            if self._started_steps is not None and not (
                self._workers is not None and self._workers.failed
            ):  # e.g. the tick raised after its sends: the aircraft end the period they began
                self.advance(self._started_steps * self.dt_s)

    def _start_next(self) -> None:
        """The service's tick sent its last datagram: start the advance run() armed."""
        if self._next_steps is not None and self._workers is not None:
            self._upcoming_s = (self._steps + self._next_steps) * self.dt_s
            self._workers.start(self._next_steps, self.cut)
            self._started_steps, self._next_steps = self._next_steps, None

    def _prefetch(self, links: list[int]) -> None:
        self.service.prefetch(links, self._upcoming_s)

    def close(self) -> None:
        try:
            if self._workers is None or not self._workers.failed:  # else they cannot fly
                self.release = self.service.release(wait=self.advance)
        finally:
            self.links.close()
            self._close_aircraft()

    def _close_aircraft(self) -> None:
        if self._runner is not None:
            self._runner.close()
        if self._workers is not None:
            self._workers.close()


def _not_here(name: str) -> AircraftProcessError:
    from swarm_guidance.service.fly_workers import AircraftProcessError

    return AircraftProcessError(
        f"ClosedLoop.{name} is not in this process with FlyOptions.aircraft_processes > 0 "
        "(--aircraft-processes): the aircraft fly in worker processes; use aircraft_processes=0"
    )


def _start_workers(opts: FlyOptions, n: int, rc: RunnerConfig,
                   start: RingStart) -> AircraftWorkers:  # fmt: skip
    """The aircraft in ``opts.aircraft_processes`` children, each a contiguous group built as
    ClosedLoop builds the whole swarm."""
    from swarm_guidance.service.fly_workers import (
        AircraftWorkers,
        GroupSpec,
        group_slices,
        start_rows,
    )

    specs = [GroupSpec(first=first, n_aircraft=k, home=opts.home, aircraft=opts.aircraft,
                       gains=opts.sim_gains, runner=rc, start=start_rows(start, first, k))
             for first, k in group_slices(n, opts.aircraft_processes)]  # fmt: skip
    return AircraftWorkers(specs)


def fly(
    sc: Scenario, opts: FlyOptions, out: Path | None = None,
    on_tick: Callable[[ClosedLoop, TickRecord | None], None] | None = None,
    on_record: Callable[[ClosedLoop, TickRecord | None], None] | None = None,
) -> FlownRun:  # fmt: skip
    """Fly ``sc`` in the closed loop; returns the record (also written to ``out`` if given).
    ``on_tick``, ``on_record``: as for :meth:`ClosedLoop.run`."""
    loop = ClosedLoop(sc, opts, out)
    duration = opts.duration_s or sc.duration
    wall0 = time.perf_counter()
    sim0 = loop.time_s
    try:
        loop.run(duration, on_tick, on_record)
    finally:
        wall = time.perf_counter() - wall0
        sim_s = loop.time_s - sim0
        loop.close()
    traj = loop.recorder.trajectory(loop.service.waypoint_times)
    return FlownRun(
        trajectory=traj, scenario=replace(loop.sc, waypoints_m=loop.waypoints), wall_s=wall,
        sim_s=sim_s, ticks=loop.ticks, tick_compute_s=loop.tick_compute_s,
        tick_total_s=loop.tick_total_s,
        active=loop.recorder.active(), service=loop.service, recorder=loop.recorder,
        bad_messages=loop.links.counters.bad_total,
        unsent_messages=dict(loop.links.counters.unsent),
    )  # fmt: skip
