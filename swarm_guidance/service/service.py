"""The guidance service: live telemetry in, the swarm control law, setpoints out.

:class:`GuidanceService` is a small stateful shell around the pure core. It takes its clock and
its links as arguments, so the same class flies real autopilots on the wall clock and
simulated aircraft in lock-step on simulated time. Each :meth:`GuidanceService.tick`:

1. reads every waiting message and updates the vehicle tracks (bad input dropped, counted);
2. forms the swarm of *fresh* vehicles (a stale link leaves the graph and is not commanded);
3. applies the waypoint rule (:func:`mission.advance_waypoint`) and evaluates the control law
   with :func:`swarm_guidance.control.compute_controls` — the very function the simulator
   integrates;
4. turns (a, r, q) into limited setpoints and sends them through the autopilot adapter;
5. then computes λ2 and V of the swarm's graph for the record (:func:`guide_diagnostics`:
   neither is flown, so neither delays a setpoint).

Steps 3 to 5 without any MAVLink are :func:`guide`. With the default engine the law, V, λ2
and the setpoints run through their compiled equivalents in :mod:`swarm_guidance.kernel`
(each tested equal to the numpy function it replaces).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mission.frames import LocalFrame
from mission.sequencing import SWITCH_RULES, advance_waypoint, reached
from swarm_guidance import graph
from swarm_guidance.control import Controls, compute_controls
from swarm_guidance.energy import Energy, energy
from swarm_guidance.params import ControllerParams
from swarm_guidance.service.adapters import Adapter, VehicleSetpoint
from swarm_guidance.service.authority import (
    ACCEPTED,
    CMD_DO_SET_MODE,
    IN_PROGRESS,
    RESULT_NAMES,
    AckLog,
    Control,
    ControlLedger,
    ControlPolicy,
    Fitness,
)
from swarm_guidance.service.frames import dead_reckon, initial_frame
from swarm_guidance.service.link import MavLinks
from swarm_guidance.service.rejoin import RejoinConfig, RejoinMemory, rejoin_controls
from swarm_guidance.service.setpoints import (
    Setpoints,
    VehicleLimits,
    compute_setpoints,
    integrate_altitude,
)
from swarm_guidance.service.telemetry import REBOOT_BACKSTEP_S, PositionFix, VehicleTrack
from swarm_guidance.simulate import Obstacles
from swarm_guidance.state import SwarmState

Array = NDArray[np.float64]

#: Commands the service sends, by MAV_CMD id, for messages.
COMMAND_NAMES = {176: "DO_SET_MODE", 511: "SET_MESSAGE_INTERVAL", 512: "REQUEST_MESSAGE",
                 43000: "GUIDED_CHANGE_SPEED"}  # fmt: skip

#: MAV_TYPE values of aircraft the service may guide (fixed wing and its VTOL variants).
FIXED_WING_TYPES = frozenset({1, 19, 20, 21, 22, 23, 24, 25})


@dataclass(frozen=True)
class ServiceConfig:
    """Static configuration of one service instance.

    vehicles: system ids of the swarm (agent k of a scenario is system id k); None to adopt
    the fixed-wing vehicles heard during ``discover_s``. informed: system ids that know the
    waypoint. vehicle: companion mode, command only this system id (None: command all).
    origin: geodetic (lat, lon, alt_m AMSL) of the local ENU frame. waypoints_m: (m, 3) ENU.
    """

    params: ControllerParams
    waypoints_m: Array
    origin: tuple[float, float, float]
    informed: frozenset[int]
    vehicles: tuple[int, ...] | None = None
    vehicle: int | None = None
    switch_radius_m: float = 20.0
    #: mission.sequencing.SWITCH_RULES: "pass" counts a waypoint as ArduPlane does (within the
    #: horizontal radius, or past the line through it perpendicular to the leg).
    switch_rule: str = "pass"
    #: The altitude target (the law's own trajectory) stays within this of the aircraft, m.
    altitude_leash_m: float = 40.0
    #: The law's Ua, Ur, Uq from the airframe's limits (VehicleLimits.law_limits), clipped.
    airframe_limits: bool = False
    #: A follower with no neighbour for rejoin.after_s steers back towards the swarm.
    rejoin: RejoinConfig = field(default_factory=RejoinConfig)
    #: Obstacles of the scenario (law.md §10.5: bodies, still or moving, repelling), in the
    #: service's ENU frame at the service's start; None: only vehicles not flying the law.
    obstacles: Obstacles | None = None
    #: Ablations (both True in flight): dead-reckon telemetry to the tick; fly the 3D law's
    #: pitch channel (False: q = 0, each aircraft holds its altitude target).
    dead_reckoning: bool = True
    pitch_channel: bool = True
    #: Neighbours' telemetry is dead-reckoned this much beyond the tick, to the moment the
    #: command acts on the aircraft (uplink, autopilot and airframe lag), s.
    command_lead_s: float = 0.0
    #: What the uplink carries to all vehicles together, bytes/s (a telemetry radio's share);
    #: None: unlimited (UDP). Within it, commands go first, then attitude, then altitude.
    uplink_bytes_per_s: float | None = None
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    rate_hz: float = 20.0
    link_timeout_s: float = 1.0
    take_control: bool = False
    discover_s: float = 5.0
    stream_rate_hz: float = 25.0
    #: Ask each vehicle the service may command, on the autopilot port the service talks to,
    #: to stop every stream the service does not use (SET_MESSAGE_INTERVAL -1, one message at
    #: a time once its telemetry is confirmed; set back to the default at release). PX4's
    #: onboard link streams some 270 such messages a second, ArduPlane some 28. Off by
    #: default: rates are per autopilot port, and a ground station that shares the service's
    #: port (through a router, or one radio) would lose them too. Not with an uplink budget:
    #: the requests would compete with the setpoints.
    stop_unused_streams: bool = False
    #: auto: the compiled kernel's per-tick law unless the params use the law.md §10 extensions;
    #: reference: the numpy law. Both compute the same function (tested).
    engine: str = "auto"
    #: How often λ2 (a diagnostic, not used by the law) is recomputed, s: 0 every tick; None
    #: every tick up to graph.DENSE_LAMBDA2_MAX fresh vehicles (a dense solve of a few ms at
    #: most) and once a second above, where the sparse solve takes about 10 ms per 1 000
    #: vehicles. It is also recomputed whenever the set of fresh vehicles changes size.
    lambda2_period_s: float | None = None

    def __post_init__(self) -> None:
        if not (1.0 <= self.rate_hz <= 100.0):
            raise ValueError(f"rate_hz must be in [1, 100], got {self.rate_hz}")
        if self.link_timeout_s <= 0:
            raise ValueError("link_timeout_s must be > 0")
        if self.waypoints_m.ndim != 2 or self.waypoints_m.shape[1] != 3:
            raise ValueError("waypoints_m must be (n_waypoints, 3)")
        if self.stop_unused_streams and self.uplink_bytes_per_s is not None:
            raise ValueError("stop_unused_streams needs an unbudgeted uplink (uplink_bytes_per_s "
                             "None): its requests would compete with the setpoints")
        if self.engine not in ("auto", "kernel", "reference"):
            raise ValueError(f"engine must be auto, kernel or reference, got {self.engine!r}")
        if self.lambda2_period_s is not None and not (self.lambda2_period_s >= 0.0):
            raise ValueError(f"lambda2_period_s must be >= 0, got {self.lambda2_period_s}")
        if self.switch_rule not in SWITCH_RULES:
            raise ValueError(f"switch_rule must be one of {SWITCH_RULES}, got {self.switch_rule!r}")
        if self.uplink_bytes_per_s is not None and not self.uplink_bytes_per_s > 0:
            raise ValueError("uplink_bytes_per_s must be > 0")
        if not self.command_lead_s >= 0:
            raise ValueError("command_lead_s must be >= 0")
        if not self.altitude_leash_m > 0:
            raise ValueError("altitude_leash_m must be > 0")
        if self.engine == "kernel" and self.params.extensions.active:
            raise ValueError("the kernel implements the thesis law only: use engine reference")

    def controller_params(self) -> ControllerParams:
        """The law's parameters with its yaw-rate limit tied to the bank limit (flight.md §3):
        Ur = g tan(bank_max) / u_crs, if that is the tighter of the two. With
        ``airframe_limits`` all of Ua, Ur, Uq come from the vehicle limits
        (:meth:`VehicleLimits.law_limits`: one source of truth for the law and the setpoints),
        and a law without saturation is clipped after the sum (``post``)."""
        ag = self.params.agent
        if not self.airframe_limits:
            ur = min(ag.max_yaw_rate, self.limits.yaw_rate_limit(ag.cruise_speed))
            return replace(self.params, agent=replace(ag, max_yaw_rate=ur))
        ua, ur, uq = self.limits.law_limits(ag.cruise_speed)
        p = replace(self.params, agent=replace(
            ag, max_accel=min(ag.max_accel, ua), max_yaw_rate=min(ag.max_yaw_rate, ur),
            max_pitch_rate=min(ag.max_pitch_rate, uq)))  # fmt: skip
        if p.saturation.scheme == "none":
            p = replace(p, saturation=replace(p.saturation, scheme="post"))
        return p


@dataclass
class TickRecord:
    """What one tick saw and did, for the records and the status table.

    ids: (n,) system ids of the swarm (every vehicle, fresh or not); active: (n,) bool.
    State and controls are (n, ...) with the dead-reckoned estimate for stale vehicles and
    zero controls for vehicles not in the graph.
    """

    t: float
    ids: tuple[int, ...]
    active: NDArray[np.bool_]
    commanded: NDArray[np.bool_]
    state: SwarmState
    a: Array
    r: Array
    q: Array
    terms_a: Array
    terms_r: Array
    terms_q: Array
    degree: Array
    waypoint_index: int
    lambda2: float  # the latest λ2 of the fresh vehicles' graph (ServiceConfig.lambda2_period_s)
    V: float
    bank_rad: Array
    airspeed_cmd_mps: Array
    link_age_s: Array
    modes: list[str]
    compute_s: float = 0.0  # state estimate, law, setpoints, λ2, V (not the MAVLink I/O)
    diagnostics_s: float = 0.0  # of compute_s, λ2 and V: computed after the setpoints' send
    vehicle_time_s: Array | None = None  # (n,) each vehicle's time_boot of its last fix
    control: list[str] = field(default_factory=list)  # (n,) authority state (authority.Control)
    why: list[str] = field(default_factory=list)  # (n,) why a vehicle is (not) commanded
    member: NDArray[np.bool_] | None = None  # (n,) flies the law: a neighbour in the graph
    obstacle: NDArray[np.bool_] | None = None  # (n,) fresh but not flying the law
    heard: NDArray[np.bool_] | None = None  # (n,) a position fix has arrived
    rejoining: NDArray[np.bool_] | None = None  # (n,) steering back to the swarm (rejoin.py)
    input_hz: Array | None = None  # (n,) position fixes per second arriving
    streams_confirmed: NDArray[np.bool_] | None = None  # (n,) the asked rate arrives
    run_s: float = 0.0  # run time: service clock since the service started


@dataclass(frozen=True)
class Guidance:
    """One tick's output for the fresh vehicles: the law's controls, λ2 (NaN if skipped) and V
    of their graph, and the limited setpoints."""

    controls: Controls
    setpoints: Setpoints
    lambda2: float
    V: float


@dataclass(frozen=True)
class TickFunctions:
    """The four functions of a tick's computation: by default the numpy ones; see
    :func:`compiled_tick_functions` for their compiled equivalents (each tested equal)."""

    law: Callable[..., Controls] = compute_controls
    energy: Callable[..., Energy] = energy
    lambda2: Callable[..., float] = graph.lambda2
    setpoints: Callable[..., Setpoints] = compute_setpoints


NUMPY_TICK = TickFunctions()


def compiled_tick_functions() -> TickFunctions:
    """kernel_controls, kernel_energy, kernel_lambda2 and kernel_setpoints of
    :mod:`swarm_guidance.kernel`: the thesis law only (no docs/design/law.md §10 extensions)."""
    from swarm_guidance import kernel

    return TickFunctions(kernel.kernel_controls, kernel.kernel_energy, kernel.kernel_lambda2,
                         kernel.kernel_setpoints)  # fmt: skip


def guide(
    sub: SwarmState,
    target: Array,
    informed: NDArray[np.bool_],
    airspeed_mps: Array,
    params: ControllerParams,
    limits: VehicleLimits,
    *,
    fns: TickFunctions = NUMPY_TICK,
    warm: graph.Lambda2Warm | None = None,
    lambda2: bool = True,
    obstacles_m: Array | None = None,
    obstacle_radius_m: Array | None = None,
    obstacle_gain: Array | None = None,
    diagnostics: bool = True,
) -> Guidance:
    """The computation of one tick, without any MAVLink: the control law on the fresh
    vehicles' state, λ2 and V of their graph, and the setpoints within ``limits``; a planar
    (2D) law holds each aircraft's altitude.

    sub: state of the n fresh vehicles; target (3,) ENU, m; informed (n,); airspeed_mps (n,);
    fns: the numpy functions or their compiled equivalents; warm: the λ2 warm start carried
    from tick to tick; lambda2: False to skip λ2 (NaN); obstacles_m: (m, 3) ENU positions of
    vehicles that do not fly the law (kept clear of by APF repulsion only), or None;
    obstacle_radius_m, obstacle_gain: (m,) each, the bodies' radii and gains (law.md §10.5;
    None: points of gain 1, as vehicles are); diagnostics: False to leave λ2 and V out (both
    NaN), for :func:`guide_diagnostics` to compute later.
    """
    if obstacles_m is None:
        c: Controls = fns.law(sub, target, informed, params)
    elif obstacle_radius_m is None and obstacle_gain is None:
        c = fns.law(sub, target, informed, params, obstacles_m=obstacles_m)
    else:
        c = fns.law(sub, target, informed, params, obstacles_m=obstacles_m,
                    obstacle_radius_m=obstacle_radius_m, obstacle_gain=obstacle_gain)
    lam2, Vval = math.nan, math.nan
    if diagnostics:
        lam2, Vval = guide_diagnostics(sub, target, informed, params, c.pairs, fns=fns,
                                       warm=warm, lambda2=lambda2)  # fmt: skip
    sp = fns.setpoints(c.a, c.r, c.q, sub.T, sub.N, sub.B, sub.u, sub.R, airspeed_mps, limits)
    if params.model == "2d":  # hold each aircraft's altitude in a planar run
        hold = np.clip(sub.R[:, 2], limits.min_altitude_m, limits.max_altitude_m)
        flat = np.zeros(sub.n_agents)
        sp = replace(sp, altitude_m=hold, climb_mps=flat, pitch_rad=flat)
    return Guidance(c, sp, lam2, Vval)


def guide_diagnostics(
    sub: SwarmState,
    target: Array,
    informed: NDArray[np.bool_],
    params: ControllerParams,
    pairs: graph.Pairs,
    *,
    fns: TickFunctions = NUMPY_TICK,
    warm: graph.Lambda2Warm | None = None,
    lambda2: bool = True,
) -> tuple[float, float]:
    """λ2 (NaN if ``lambda2`` is False) and V of the fresh vehicles' graph ``pairs`` (the
    law's, :attr:`Controls.pairs`): what :func:`guide` records beside the setpoints. Neither
    is flown, so the service computes them after the tick's setpoints are sent."""
    lam2 = fns.lambda2(sub.n_agents, pairs, warm) if lambda2 else math.nan
    return lam2, fns.energy(sub, target, informed, params, pairs).V


@dataclass
class ServiceCounters:
    unknown_system: int = 0
    not_a_vehicle: int = 0
    rejected_setpoints: int = 0
    ticks: int = 0
    stalls: int = 0  # ticks that came after a stall of the service itself
    late_ticks: int = 0  # ticks dropped by the schedule (never replayed)
    mode_requests: int = 0
    acks: int = 0
    refusals: int = 0  # COMMAND_ACKs other than ACCEPTED / IN_PROGRESS
    failsafes: int = 0
    reboots: int = 0
    lost_to_pilot: int = 0  # vehicles lost to a mode change by someone else (a pilot)


CMD_SET_MESSAGE_INTERVAL = 511
#: Messages that update only their own vehicle's track when it is tracked already, and those
#: the service handles but in the tick's order (GuidanceService.prefetch).
_TRACK_KINDS = frozenset({"GLOBAL_POSITION_INT", "VFR_HUD", "ATTITUDE"})
_WAIT_FOR_TICK = frozenset({"HEARTBEAT", "COMMAND_ACK", "STATUSTEXT"})

#: Telemetry streams: the position rate must reach this share of the asked rate over the
#: confirmation window; requests are repeated from STREAM_RETRY_S, backing off to at most
#: STREAM_RETRY_MAX_S; after STREAM_WARN_TRIES the operator is told.
STREAM_CONFIRM_SHARE = 0.7
STREAM_CONFIRM_WINDOW_S = 1.0
STREAM_RETRY_S = 1.0
STREAM_RETRY_MAX_S = 5.0
STREAM_WARN_TRIES = 4

#: What the service uses of a vehicle's telemetry, and the messages that are no stream
#: (replies, protocols, notifications: a -1 request means nothing to them; ArduPlane answers
#: one for TIMESYNC with a STATUSTEXT on every link). Every other message a tracked vehicle
#: sends at least UNUSED_MIN_SEEN times is asked to stop (GuidanceService._stop_unused): once
#: per vehicle and tick, the next SET_MESSAGE_INTERVAL answer taken as its answer (within
#: UNUSED_ACK_S), asked again if it still comes (UNUSED_MIN_SEEN times after the answer)
#: UNUSED_RETRY_S after the request, UNUSED_TRIES times at most; a refusal leaves it on.
USED_STREAMS = frozenset({"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD"})
NOT_STREAMS = frozenset({
    "COMMAND_ACK", "COMMAND_LONG", "COMMAND_INT", "STATUSTEXT", "TIMESYNC", "PARAM_VALUE",
    "AUTOPILOT_VERSION", "MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT",
    "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_ITEM_REACHED",
    "FILE_TRANSFER_PROTOCOL", "LOG_ENTRY", "LOG_DATA", "BAD_DATA", "PING", "EVENT",
    "RESPONSE_EVENT_ERROR", "CURRENT_EVENT_SEQUENCE",
})  # fmt: skip
UNUSED_MIN_SEEN = 2
UNUSED_ACK_S = 1.0
UNUSED_RETRY_S = 3.0
UNUSED_TRIES = 3


@dataclass
class StreamState:
    """Where the telemetry request to one vehicle stands."""

    requested_s: float = -math.inf
    tries: int = 0
    confirmed: bool = False
    confirmed_s: float = -math.inf
    #: Ask for the REQUEST_DATA_STREAM groups too: the message intervals alone did not bring
    #: the position rate at the first try, or were refused.
    groups: bool = False
    #: The intervals brought the telemetry once: a refused SET_MESSAGE_INTERVAL from then on
    #: answers something else (a stop request's, late), not "intervals unknown".
    ever_confirmed: bool = False
    #: Streams the service does not use, by message id: (name, how many arrived since it
    #: was first seen or last asked to stop).
    unused: dict[int, tuple[str, int]] = field(default_factory=dict)
    #: Stop requests sent per message id: (how many, when the last went out).
    stop_asked: dict[int, tuple[int, float]] = field(default_factory=dict)
    #: The stop request waiting for its answer: (message id, when it went out).
    stop_pending: tuple[int, float] | None = None
    #: Message ids left on: refused, or still coming after UNUSED_TRIES requests.
    kept: set[int] = field(default_factory=set)
    #: Message ids whose stop request was refused (nothing to set back at release).
    refused: set[int] = field(default_factory=set)

    def forget_stops(self) -> None:
        """Start the stop requests afresh: the vehicle's rates were reset (a reboot, or its
        telemetry asked for again), so what was stopped may stream again."""
        self.unused.clear()
        self.stop_asked.clear()
        self.stop_pending = None


#: Upper bounds of a MAVLink 2 frame: header 10, checksum 2, signature 13 bytes.
FRAME_OVERHEAD, SIGNATURE_BYTES = 12, 13
#: Message kinds by priority when the uplink is short: commands first, the altitude last.
_PRIORITY = {"COMMAND_LONG": 0, "COMMAND_INT": 0, "SET_ATTITUDE_TARGET": 1,
             "SET_POSITION_TARGET_GLOBAL_INT": 2}  # fmt: skip
#: Below this attitude rate ArduPlane's 3 s expiry and PX4's 2 Hz offboard rule are at risk.
MIN_ATTITUDE_HZ = 2.0


def frame_bytes(msg: Any, signed: bool) -> int:
    """Bytes on the wire of one MAVLink 2 frame at most (its full payload)."""
    return FRAME_OVERHEAD + type(msg).unpacker.size + (SIGNATURE_BYTES if signed else 0)


class UplinkBudget:
    """A share of the uplink per vehicle, as a token bucket: each tick a vehicle's messages go
    out in priority order while its bucket holds their bytes; what does not fit this tick is
    dropped (the adapters repeat what matters). Tells the operator once when even attitude at
    MIN_ATTITUDE_HZ does not fit."""

    def __init__(self, bytes_per_s: float, signed: bool, note: Callable[..., None],
                 reserve_bytes_per_s: float = 0.0):  # fmt: skip
        self.bytes_per_s = bytes_per_s
        # the service's own heartbeat (and the like) comes out of the same uplink
        self.for_setpoints = max(bytes_per_s - reserve_bytes_per_s, 0.1 * bytes_per_s)
        self.signed = signed
        self.note = note
        self.tokens: dict[int, tuple[float, float]] = {}
        self.dropped = 0
        self._warned_for = -1

    def admit(self, sid: int, msgs: list[Any], now: float, n_vehicles: int) -> list[Any]:
        share = self.for_setpoints / max(n_vehicles, 1)
        tokens, last = self.tokens.get(sid, (share * 0.1, now))
        tokens = min(tokens + share * max(now - last, 0.0), share)  # at most 1 s banked
        out = []
        for m in sorted(msgs, key=lambda m: _PRIORITY.get(m.get_type(), 1)):
            cost = frame_bytes(m, self.signed)
            if cost <= tokens or _PRIORITY.get(m.get_type(), 1) == 0:
                tokens -= cost
                out.append(m)
            else:
                self.dropped += 1
        self.tokens[sid] = (tokens, now)
        att = [m for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET"]
        if att and n_vehicles != self._warned_for:
            need = MIN_ATTITUDE_HZ * frame_bytes(att[0], self.signed)
            if need > share:
                self._warned_for = n_vehicles
                self.note(now, sid, "uplink", f"the uplink ({self.bytes_per_s:.0f} B/s for "
                          f"{n_vehicles} vehicles) cannot carry attitude at {MIN_ATTITUDE_HZ:g} Hz:"
                          " fewer vehicles per link, or a faster link")  # fmt: skip
        return out


@dataclass(frozen=True)
class ReleaseReport:
    """What :meth:`GuidanceService.release` did: ids confirmed released, ids whose release was
    not confirmed, and the rest with the state they were left in."""

    released: list[int]
    unconfirmed: list[int]
    left: dict[int, str]

    def lines(self) -> list[str]:
        out = [f"released (confirmed): {self.released}"]
        if self.unconfirmed:
            out.append(f"release NOT confirmed: {self.unconfirmed}")
        for sid, why in sorted(self.left.items()):
            out.append(f"left as it was: {sid} ({why})")
        return out


class GuidanceService:
    """The swarm controller flying vehicles over MAVLink.

    ``clock()`` returns the service time in seconds (wall, simulated, or the vehicles' own:
    :class:`~.clock.FollowingClock`, fed by ``fix_observer``); ``links`` is a
    :class:`~swarm_guidance.service.link.MavLinks`; ``adapter`` an autopilot adapter. Who
    commands each vehicle is :attr:`control` (:class:`~.authority.ControlLedger`).
    """

    def __init__(
        self,
        config: ServiceConfig,
        links: MavLinks,
        adapter: Adapter,
        clock: Callable[[], float],
        *,
        law: Callable[..., Controls] | None = None,
        fix_observer: Callable[[int, float], None] | None = None,
    ):
        self.config = config
        self._fix_observer = fix_observer  # e.g. clock.FollowingClock.observe
        self.params = config.controller_params()
        compiled = config.engine != "reference" and not self.params.extensions.active
        self._fns = compiled_tick_functions() if compiled else NUMPY_TICK
        if law is not None:  # another implementation of the same law (benchmarks)
            self._fns = replace(self._fns, law=law)
        self.links = links
        self.adapter = adapter
        self.clock = clock
        self.tracks: dict[int, VehicleTrack] = {}
        self.ids: tuple[int, ...] | None = config.vehicles
        self.waypoint = 0
        self.counters = ServiceCounters()
        self.started_s = clock()
        self._last_heartbeat = -math.inf
        self._streams: dict[int, StreamState] = {}
        self.last_record: TickRecord | None = None
        #: Called in each tick once it has sent all it sends (``fly`` starts its aircraft's
        #: next period there while the tick finishes its record).
        self.after_sends: Callable[[], None] | None = None
        self.waypoint_times: list[float] = [math.nan] * config.waypoints_m.shape[0]
        self._ref = config.origin
        self._frame = LocalFrame(config.origin)  # geodetic -> ENU about the origin
        self._lambda2_warm = graph.Lambda2Warm()  # λ2 of one tick starts from the last
        self._lambda2 = (0.0, -math.inf, -1)  # last λ2, when, over how many vehicles
        self.control = ControlLedger(
            ControlPolicy(take_control=config.take_control,
                          prestream_s=adapter.prestream_s,
                          min_altitude_m=config.limits.min_altitude_m),
            adapter.control_mode, adapter.release_mode, adapter.controllable, adapter.takeable,
            adapter.mode_name, commandable=self._commandable,
        )  # fmt: skip
        self.acks = AckLog()
        self._leg_start: Array | None = None  # where the current leg began (switch rule)
        self.rejoin = RejoinMemory(config.rejoin)
        self._rejoining: set[int] = set()
        heartbeat = FRAME_OVERHEAD + 9 + (SIGNATURE_BYTES if links.signed else 0)
        self._budget = UplinkBudget(config.uplink_bytes_per_s or math.inf, signed=links.signed,
                                    note=self.control.note,
                                    reserve_bytes_per_s=1.5 * heartbeat * len(links.conns))
        #: each vehicle's altitude target (the law's own trajectory) and when it was set
        self._alt_target: dict[int, tuple[float, float]] = {}
        self.status_texts: list[tuple[float, int, int, str]] = []
        self._last_tick_s = -math.inf

    # ------------------------------------------------------------------ telemetry in
    def _track(self, sysid: int, now: float) -> VehicleTrack | None:
        if self.ids is not None and sysid not in self.ids:
            self.counters.unknown_system += 1
            return None
        tr = self.tracks.get(sysid)
        if tr is None:
            if len(self.tracks) >= 255:  # a MAVLink network addresses at most 255 systems
                self.counters.unknown_system += 1
                return None
            tr = self.tracks[sysid] = VehicleTrack(sysid)
        return tr

    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        return ts in (0, self.links.source_system)

    def handle(self, msg: Any, now: float,
               enu: tuple[float, float, float] | None = None) -> None:  # fmt: skip
        """Update the tracks from one decoded message (pymavlink message object); ``enu``: a
        GLOBAL_POSITION_INT's local position if already converted (:meth:`poll`)."""
        sysid = msg.get_srcSystem()
        if sysid == self.links.source_system and msg.get_srcComponent() == (
            self.links.source_component
        ):
            return  # our own echo
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type not in FIXED_WING_TYPES or msg.autopilot == 8:  # 8: MAV_AUTOPILOT_INVALID
                self.counters.not_a_vehicle += 1
                return
            tr = self._track(sysid, now)
            if tr is not None:
                tr.update_heartbeat(int(msg.custom_mode), bool(msg.base_mode & 128), now)
                self.control.heartbeat(sysid, tr.custom_mode, now)
                self.counters.lost_to_pilot = self.control.lost_to_mode_change
            return
        if kind == "COMMAND_ACK":
            if sysid in self.tracks and self._for_us(msg):
                self._on_ack(sysid, int(msg.command), int(msg.result), now)
            return
        if kind == "STATUSTEXT":
            if sysid in self.tracks:
                text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(
                    "utf-8", "replace")  # fmt: skip
                text = text.rstrip("\x00")
                self.status_texts.append((now, sysid, int(msg.severity), text))
                before = len(self.control.events)
                self.control.status_text(sysid, int(msg.severity), text, now)
                self.counters.failsafes += len(self.control.events) - before > 0
            return
        if kind not in _TRACK_KINDS:
            if (self.config.stop_unused_streams and kind not in NOT_STREAMS
                    and kind not in USED_STREAMS and msg.get_srcComponent() == 1):
                # the autopilot's own streams only (a camera or gimbal with the vehicle's id
                # is not what a request to component 1 answers for)
                st = self._streams.get(sysid)
                msg_id = msg.get_msgId()  # negative for ids the dialect does not know
                if st is not None and sysid in self.tracks and msg_id > 0:
                    name, seen = st.unused.get(msg_id, (kind, 0))
                    st.unused[msg_id] = (name, seen + 1)
            return
        tr = self.tracks.get(sysid)
        if tr is None:
            if self.ids is None or sysid not in self.ids:
                self.counters.unknown_system += 1
                return
            tr = self._track(sysid, now)
            if tr is None:
                return
        if kind == "GLOBAL_POSITION_INT":
            lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                tr.counters.rejected_position += 1
                return
            e, n, u = self._frame.enu(lat, lon, alt) if enu is None else enu
            vel = np.array([msg.vy * 0.01, msg.vx * 0.01, -msg.vz * 0.01])  # cm/s, ENU
            reboots = tr.counters.reboots
            taken = tr.update_position(PositionFix(np.array([e, n, u], dtype=float), vel,
                                                   msg.time_boot_ms * 1e-3, now))  # fmt: skip
            if taken and self._fix_observer is not None:
                self._fix_observer(sysid, msg.time_boot_ms * 1e-3)
            if tr.counters.reboots != reboots:
                self.counters.reboots += 1
                self.control.reboot(sysid, now)
                st = self._streams.get(sysid)
                if st is not None:  # a rebooted autopilot streams its defaults again
                    st.forget_stops()
        elif kind == "VFR_HUD":
            tr.update_airspeed(float(msg.airspeed), now)
        else:
            tr.update_attitude(float(msg.roll), float(msg.pitch), float(msg.yaw))

    def _on_ack(self, sid: int, command: int, result: int, now: float) -> None:
        self.counters.acks += 1
        self.acks.add(now, sid, command, result)
        if command == CMD_SET_MESSAGE_INTERVAL and self._stop_answered(sid, result, now):
            return
        if result not in (ACCEPTED, IN_PROGRESS):
            self.counters.refusals += 1
            if command != CMD_DO_SET_MODE:
                self.control.note(now, sid, "ack", f"command {COMMAND_NAMES.get(command, command)}"
                                  f" refused: {RESULT_NAMES.get(result, result)}")  # fmt: skip
        if command == CMD_SET_MESSAGE_INTERVAL and result not in (ACCEPTED, IN_PROGRESS):
            st = self._streams.get(sid)
            # it knows no intervals: ask for the groups (not once the intervals have brought
            # the telemetry: a refusal then answers something else, a late stop request's)
            if st is not None and not st.groups and not st.ever_confirmed:
                st.groups = True
                self.links.request_stream_groups(sid, self.config.stream_rate_hz)
        self.control.ack(sid, command, result, now)
        self.adapter.on_ack(sid, command, result)

    def poll(self) -> int:
        now = self.clock()
        msgs = self.links.poll()
        fixes = self._local_positions(msgs)
        for m, enu in zip(msgs, fixes, strict=True):
            self.handle(m, now, enu)
        return len(msgs)

    def prefetch(self, links: Sequence[int], now: float) -> None:
        """Decode what waits on these links now (:meth:`MavLinks.prefetch`) and handle, as the
        next tick's :meth:`poll` would at ``now``, the leading messages that touch only their
        own vehicle's track: position, airspeed and attitude of a vehicle already tracked (and
        messages the service does not use). The first other message (a HEARTBEAT, an ACK, a
        STATUSTEXT, a vehicle not tracked yet, a fix that would mean a reboot) and everything
        after it on that link wait for the tick, so each vehicle's messages are handled in
        the order they arrived and everything that orders events across vehicles happens at
        the tick as before: the records are the same. ``fly`` calls this while its aircraft
        step in worker processes, with the links whose sockets are readable, ``now`` being the
        time the aircraft step to."""
        def handle(msgs: list[Any]) -> int:
            return self._handle_early(msgs, now)

        for k in links:
            self.links.prefetch(k, handle)

    def _handle_early(self, msgs: list[Any], now: float) -> int:
        if self._fix_observer is not None:
            return 0
        last: dict[int, float] = {}  # the latest vehicle time seen of each vehicle, s
        n = 0
        for m in msgs:
            kind = m.get_type()
            if kind in _WAIT_FOR_TICK:
                break
            if kind in _TRACK_KINDS:
                tr = self.tracks.get(m.get_srcSystem())
                if tr is None:
                    break
                if kind == "GLOBAL_POSITION_INT":
                    sid, t = m.get_srcSystem(), m.time_boot_ms * 1e-3
                    before = last.get(sid, tr.fix.vehicle_time_s if tr.fix is not None else None)
                    if before is not None and t < before - REBOOT_BACKSTEP_S:
                        break  # a reboot: the tick handles it, in order with the others
                    last[sid] = t if before is None else max(before, t)
            n += 1
        for m in msgs[:n]:  # a few at a time: each fix converted alone (the same numbers)
            if m.get_type() != "BAD_DATA":  # poll drops those, counted
                self.handle(m, now)
        return n

    def _local_positions(self, msgs: Sequence[Any]) -> list[tuple[float, float, float] | None]:
        """The local ENU position of every GLOBAL_POSITION_INT in ``msgs`` (None for the
        others), converted all at once: ``LocalFrame.enu`` on arrays gives each the same
        numbers as one at a time, without numpy's cost per call."""
        out: list[tuple[float, float, float] | None] = [None] * len(msgs)
        at = [i for i, m in enumerate(msgs) if m.get_type() == "GLOBAL_POSITION_INT"]
        if not at:
            return out
        lat = np.array([msgs[i].lat for i in at], dtype=float) * 1e-7
        lon = np.array([msgs[i].lon for i in at], dtype=float) * 1e-7
        alt = np.array([msgs[i].alt for i in at], dtype=float) * 1e-3
        e, n, u = (c.tolist() for c in self._frame.enu(lat, lon, alt))
        for j, i in enumerate(at):
            out[i] = (e[j], n[j], u[j])
        return out

    # ------------------------------------------------------------------ housekeeping
    def _housekeeping(self, now: float) -> None:
        if now - self._last_heartbeat >= 1.0:
            self.links.heartbeat()
            self._last_heartbeat = now
        if self.ids is None and now - self.started_s >= self.config.discover_s and self.tracks:
            self.ids = tuple(sorted(self.tracks))
        for sid in self.ids or tuple(self.tracks):
            tr = self.tracks.get(sid)
            if tr is not None:
                self._confirm_streams(tr, now)
                if self.config.stop_unused_streams:
                    self._stop_unused(tr.system_id, now)

    def _confirm_streams(self, tr: VehicleTrack, now: float) -> None:
        """Ask a vehicle for its telemetry once it has been heard (a request sent before the
        link knows its peer is lost), measure the position rate that arrives, and ask again
        (backing off) until it holds; say when it is confirmed, and when it is not."""
        want = self.config.stream_rate_hz
        st = self._streams.setdefault(tr.system_id, StreamState())
        rate = tr.input_rate_hz(now, STREAM_CONFIRM_WINDOW_S)
        holds = rate >= STREAM_CONFIRM_SHARE * want
        if holds and now - st.requested_s >= STREAM_CONFIRM_WINDOW_S:
            if not st.confirmed:
                st.confirmed, st.confirmed_s, st.ever_confirmed = True, now, True
                self.control.note(now, tr.system_id, "streams",
                                  f"position telemetry confirmed at {rate:.0f} Hz")  # fmt: skip
            return
        if st.confirmed and not holds and now - st.confirmed_s > STREAM_CONFIRM_WINDOW_S:
            st.confirmed, st.tries = False, 0  # it fell (a reboot resets the rates): ask again
            self.control.note(now, tr.system_id, "streams",
                              f"position telemetry fell to {rate:.1f} Hz: asking again")
        if st.confirmed:
            return
        backoff = min(STREAM_RETRY_S * (1.5**st.tries), STREAM_RETRY_MAX_S)
        if now - st.requested_s < backoff:
            return
        # the message intervals first (exactly the messages used); the groups as well from
        # the second try, for an autopilot that knows only those
        st.groups = st.groups or st.tries > 0
        self.links.request_streams(tr.system_id, want, groups=st.groups)
        st.requested_s, st.tries = now, st.tries + 1
        st.forget_stops()  # the rates were lost (or never set)
        if st.tries == STREAM_WARN_TRIES:
            self.control.note(now, tr.system_id, "streams",
                              f"asked {st.tries} times for {want:g} Hz; position arrives at "
                              f"{rate:.1f} Hz")  # fmt: skip

    def _stop_unused(self, sid: int, now: float) -> None:
        """Ask vehicle ``sid`` to stop one stream the service does not use, once its
        telemetry is confirmed and no stop request waits for its answer (USED_STREAMS)."""
        st = self._streams.get(sid)
        if st is None or not st.confirmed or not self._commandable(sid):
            return
        if st.stop_pending is not None:
            if now - st.stop_pending[1] < UNUSED_ACK_S:
                return
            msg_id = st.stop_pending[0]  # unanswered: asked again if it still comes from now
            st.unused[msg_id] = (st.unused[msg_id][0], 0)
            st.stop_pending = None
        for msg_id, (name, seen) in st.unused.items():
            if msg_id in st.kept or seen < UNUSED_MIN_SEEN:
                continue
            tries, last = st.stop_asked.get(msg_id, (0, -math.inf))
            if now - last < UNUSED_RETRY_S:
                continue
            if tries >= UNUSED_TRIES:
                st.kept.add(msg_id)
                self.control.note(now, sid, "streams", f"{name} still comes after {tries} "
                                  "requests to stop it: left on")  # fmt: skip
                continue
            self.links.set_message_interval(sid, msg_id, -1.0)
            st.stop_asked[msg_id] = (tries + 1, now)
            st.stop_pending = (msg_id, now)
            return

    def _restore_streams(self) -> None:
        """Set every stream the service stopped back to the autopilot's default rate
        (SET_MESSAGE_INTERVAL 0), so the port is left as the service found it."""
        for sid, st in self._streams.items():
            for msg_id in st.stop_asked:
                if msg_id not in st.refused:
                    self.links.set_message_interval(sid, msg_id, 0.0)
            st.stop_asked.clear()
            st.stop_pending = None

    def _stop_answered(self, sid: int, result: int, now: float) -> bool:
        """Whether a SET_MESSAGE_INTERVAL answer from ``sid`` is the answer to the stop
        request waiting for one (then handled here: a refusal leaves that stream on)."""
        st = self._streams.get(sid)
        if st is None or st.stop_pending is None or now - st.stop_pending[1] > UNUSED_ACK_S:
            return False
        msg_id, _ = st.stop_pending
        st.stop_pending = None
        # counted again from the answer on: what was on its way before it is no sign
        name = st.unused.get(msg_id, (str(msg_id), 0))[0]
        st.unused[msg_id] = (name, 0)
        if result not in (ACCEPTED, IN_PROGRESS):
            self.counters.refusals += 1
            st.kept.add(msg_id)
            st.refused.add(msg_id)
            self.control.note(now, sid, "streams", f"{name} not stopped: "
                              f"{RESULT_NAMES.get(result, result)}")  # fmt: skip
        return True

    def _commandable(self, sid: int) -> bool:
        return self.config.vehicle is None or self.config.vehicle == sid

    def airborne(self, tr: VehicleTrack) -> bool:
        """Armed and above the altitude floor: only then may the service take a vehicle."""
        return (
            tr.armed and tr.fix is not None
            and tr.fix.position_m[2] >= self.config.limits.min_altitude_m
        )  # fmt: skip

    def _fitness(self, sid: int, now: float) -> Fitness:
        tr = self.tracks.get(sid)
        if tr is None:
            return Fitness(False, False, False, math.nan, -1)
        alt = float(tr.fix.position_m[2]) if tr.fix is not None else math.nan
        return Fitness(math.isfinite(tr.heartbeat_s), tr.fresh(now, self.config.link_timeout_s),
                       tr.armed, alt, tr.custom_mode)  # fmt: skip

    def _authority(self, ids: Sequence[int], now: float) -> None:
        """Advance who commands whom, and send the mode requests that result."""
        for sid, mode in self.control.step(now, {s: self._fitness(s, now) for s in ids}):
            for m in self.adapter.mode_messages(sid, mode):
                self.links.send(m, sid)
            self.counters.mode_requests += 1

    def _stall_check(self, now: float) -> None:
        """After a stall of the service (a late tick), re-read every vehicle's mode before
        commanding: hold setpoints until a HEARTBEAT newer than the stall, and ask for one."""
        gap = now - self._last_tick_s
        self._last_tick_s = now
        if not (gap > max(3.0 / self.config.rate_hz, 0.5)) or not math.isfinite(gap):
            return
        self.counters.stalls += 1
        self.control.stalled(now)
        for sid in self.tracks:
            if self.control.vehicles.get(sid) is not None:
                self.links.request_heartbeat(sid)

    # ------------------------------------------------------------------ the control tick
    def tick(self) -> TickRecord | None:
        """Read telemetry, compute and send setpoints. Returns the tick's record (or None
        while no vehicle of the swarm has been heard yet).

        Everything the tick sends on a UDP link (its heartbeat, stream and mode requests,
        setpoints) goes out together before :attr:`after_sends` (``MavLinks.batched``): a
        few datagrams a link, not one a message."""
        with contextlib.ExitStack() as sends:
            sends.enter_context(self.links.batched())
            return self._tick(sends)

    def _tick(self, sends: contextlib.ExitStack) -> TickRecord | None:
        self.poll()
        now = self.clock()
        t_compute = time.perf_counter()
        self._housekeeping(now)
        self._stall_check(now)
        ids = self.ids
        if ids is None:
            return None
        self._authority(ids, now)
        heard = np.array([s in self.tracks and self.tracks[s].fix is not None for s in ids])
        if not heard.any():
            return None  # nothing to guide yet (a silent vehicle never blocks the others)
        self.counters.ticks += 1
        n = len(ids)
        tracks = [self.tracks.get(s) for s in ids]
        active = np.array([t is not None and t.fresh(now, self.config.link_timeout_s)
                           for t in tracks])  # fmt: skip
        nan3 = np.full(3, np.nan)
        R0 = np.array([t.fix.position_m if t is not None and t.fix else nan3 for t in tracks])
        V = np.array([t.fix.velocity_mps if t is not None and t.fix else nan3 for t in tracks])
        rec_s = np.array([t.fix.received_s if t is not None and t.fix else now for t in tracks])
        age = np.maximum(0.0, now - rec_s)
        lead = age + self.config.command_lead_s if self.config.dead_reckoning else 0.0 * age
        R = dead_reckon(R0, V, lead)  # as VehicleTrack.predicted, for all at once
        is2d = self.params.model == "2d"
        if is2d:
            V[:, 2] = 0.0
        u = np.linalg.norm(V, axis=1)
        u_ok = np.isfinite(u) & (u > 1e-6)
        T = np.where(u_ok[:, None], V / np.where(u_ok, u, 1.0)[:, None], np.array([1.0, 0, 0]))
        if is2d:
            T, N, B = initial_frame(T)
        else:
            N = np.zeros((n, 3))
            B = np.zeros((n, 3))
            for k, tr in enumerate(tracks):
                if tr is not None and tr.frame is not None:
                    _, N[k], B[k] = tr.frame
                else:
                    _, Nk, Bk = initial_frame(T[k : k + 1])
                    N[k], B[k] = Nk[0], Bk[0]
        state = SwarmState(R, T, N, B, u)
        informed = np.array([s in self.config.informed for s in ids])
        modes = [t.custom_mode if t is not None else -1 for t in tracks]
        # neighbours fly the law; any other fresh vehicle is an obstacle to keep clear of
        follows = [self.control.follows_law(s, m) for s, m in zip(ids, modes, strict=True)]
        member = active & np.array(follows, dtype=bool)
        obstacle = active & ~member
        wps = self.config.waypoints_m
        act = np.flatnonzero(member)
        zeros = np.zeros(n)
        a, r, q = zeros.copy(), zeros.copy(), zeros.copy()
        ta, tr_, tq = (np.zeros((n, 4)) for _ in range(3))
        deg = zeros.copy()
        lam2, Vval = 0.0, 0.0
        commanded = np.zeros(n, dtype=bool)
        bank = np.full(n, np.nan)
        vcmd = np.full(n, np.nan)
        send_start = math.nan
        rejoining = np.zeros(n, dtype=bool)
        if act.size:
            sub = SwarmState(R[act], T[act], N[act], B[act], u[act])
            self._advance_waypoint(sub, informed[act], now)
            target = wps[self.waypoint].copy()
            if is2d:
                target[2] = 0.0  # z plays no part in the planar law
            obs, obs_radius, obs_gain = self._obstacles(R[obstacle], now)
            air = np.array([tracks[k].airspeed_mps for k in act])  # type: ignore[union-attr]
            air = np.where(np.isfinite(air), air, u[act])
            period = self.config.lambda2_period_s
            if period is None:
                period = 0.0 if act.size <= graph.DENSE_LAMBDA2_MAX else 1.0
            want = now - self._lambda2[1] >= period or act.size != self._lambda2[2]
            g = guide(sub, target, informed[act], air, self.params, self.config.limits,
                      fns=self._fns, obstacles_m=obs if obs.size else None,
                      obstacle_radius_m=obs_radius, obstacle_gain=obs_gain,
                      diagnostics=False)  # fmt: skip
            c, sp = g.controls, g.setpoints
            pairs = c.pairs
            if not self.config.pitch_channel and not is2d:
                c, sp = self._no_pitch(sub, c, air)
            member_ids = [ids[k] for k in act]
            rows, goals = self.rejoin.update(member_ids, sub.R, sub.T * sub.u[:, None],
                                             c.pairs, informed[act], now,
                                             self.params.agent.sensing_range)  # fmt: skip
            if rows.size:
                c, sp = self._rejoin(sub, rows, goals, c, sp, air)
                rejoining[act[rows]] = True
            self._note_rejoin({ids[k] for k in np.flatnonzero(rejoining)}, now)
            sp = self._altitude_targets(member_ids, sp, sub.R[:, 2], now)
            for s in list(self._alt_target):  # a target lives while the vehicle is ours
                if self.control.of(s).state not in (Control.COMMANDED, Control.TAKING):
                    del self._alt_target[s]
            a[act], r[act], q[act] = c.a, c.r, c.q
            ta[act], tr_[act], tq[act] = c.terms_a, c.terms_r, c.terms_q
            deg[act] = c.degree
            bank[act], vcmd[act] = sp.bank_rad, sp.airspeed_mps
            send_start = time.perf_counter()
            mine = [k for k in range(act.size) if self.control.streams_setpoints(ids[act[k]])]
            mine_tracks = [tracks[act[k]] for k in mine]
            commanded[act[mine]] = self._send_setpoints(
                mine_tracks, sp, mine, air, sub.R[:, 2], now
            )
        compute = (send_start if act.size else time.perf_counter()) - t_compute
        sends.close()  # the tick's datagrams leave now
        if self.after_sends is not None:
            self.after_sends()  # the tick sends nothing more
        diag_s = 0.0
        if act.size:
            # λ2 and V are recorded, never flown: computed once the setpoints are out
            t_diag = time.perf_counter()
            lam2, Vval = guide_diagnostics(sub, target, informed[act], self.params, pairs,
                                           fns=self._fns, warm=self._lambda2_warm,
                                           lambda2=want)  # fmt: skip
            if want:
                self._lambda2 = (lam2, now, act.size)
            lam2 = self._lambda2[0]
            diag_s = time.perf_counter() - t_diag
        vcs = [self.control.of(s) for s in ids]
        rec = TickRecord(
            compute_s=compute + diag_s, diagnostics_s=diag_s, t=now, ids=ids, active=active,
            commanded=commanded, state=state,
            a=a, r=r, q=q,
            terms_a=ta, terms_r=tr_, terms_q=tq, degree=deg, waypoint_index=self.waypoint,
            lambda2=lam2, V=Vval, bank_rad=bank, airspeed_cmd_mps=vcmd,
            link_age_s=np.array([t.age_s(now) if t is not None else math.inf for t in tracks]),
            modes=[self.adapter.mode_name(m) if m >= 0 else "-" for m in modes],
            vehicle_time_s=np.array([t.fix.vehicle_time_s if t is not None and t.fix else np.nan
                                     for t in tracks]),
            control=[vc.state.value for vc in vcs], why=[vc.reason for vc in vcs],
            member=member, obstacle=obstacle, heard=heard, rejoining=rejoining,
            input_hz=np.array([t.input_rate_hz(now) if t is not None else 0.0 for t in tracks]),
            streams_confirmed=np.array([self._streams.get(s, StreamState()).confirmed
                                        for s in ids]),
            run_s=now - self.started_s,
        )  # fmt: skip
        self.last_record = rec
        return rec

    def _obstacles(
        self, vehicles: Array, now: float
    ) -> tuple[Array, Array | None, Array | None]:
        """What the members keep clear of: the vehicles not flying the law (points of gain 1)
        and the scenario's obstacles where they are now (bodies of their radius and gain)."""
        ob = self.config.obstacles
        if ob is None or ob.count == 0:
            return vehicles, None, None
        m = vehicles.shape[0]
        pos = np.vstack([vehicles, ob.at(now - self.started_s)])
        radius = np.concatenate([np.zeros(m), ob.radius_m])
        gain = np.concatenate([np.ones(m), ob.gain])
        return pos, radius, gain

    def _no_pitch(self, sub: SwarmState, c: Controls, air: Array) -> tuple[Controls, Setpoints]:
        """The 3D law without its pitch channel (an ablation): q = 0, climb 0."""
        q = np.zeros_like(c.q)
        sp = self._fns.setpoints(c.a, c.r, q, sub.T, sub.N, sub.B, sub.u, sub.R, air,
                                 self.config.limits)  # fmt: skip
        zero = np.zeros_like(q)
        return replace(c, q=q), replace(sp, climb_mps=zero, pitch_rad=zero)

    def _note_rejoin(self, now_rejoining: set[int], now: float) -> None:
        cfg = self.config.rejoin
        for sid in sorted(now_rejoining - self._rejoining):
            if sid in self.rejoin.alone_since:
                why = f"no neighbour for {cfg.after_s:g} s: steering back to the swarm"
            else:
                why = (f"nearest neighbour beyond {cfg.hold_at:g} x the sensing range: "
                       "steering towards its neighbours")
            self.control.note(now, sid, "rejoin", why)
        for sid in sorted(self._rejoining - now_rejoining):
            self.control.note(now, sid, "rejoin", "back among neighbours")
        self._rejoining = now_rejoining

    def _rejoin(
        self, sub: SwarmState, rows: NDArray[np.intp], goals: Array, c: Controls,
        sp: Setpoints, air: Array,
    ) -> tuple[Controls, Setpoints]:  # fmt: skip
        """Rows ``rows`` of the members steer towards ``goals`` instead of the law."""
        planar = self.params.model == "2d"
        ra, rr, rq = rejoin_controls(sub.R[rows], sub.T[rows], sub.N[rows], sub.B[rows],
                                     sub.u[rows], goals, self.params.limits, planar)  # fmt: skip
        a, r, q = c.a.copy(), c.r.copy(), c.q.copy()
        a[rows], r[rows], q[rows] = ra, rr, rq
        s2 = self._fns.setpoints(ra, rr, rq, sub.T[rows], sub.N[rows], sub.B[rows],
                                 sub.u[rows], sub.R[rows], air[rows], self.config.limits)
        fields = {}
        for name in ("bank_rad", "pitch_rad", "load_factor", "airspeed_mps", "climb_mps",
                     "altitude_m", "flight_path_rad", "course_rad", "valid"):  # fmt: skip
            v = getattr(sp, name).copy()
            v[rows] = getattr(s2, name)
            fields[name] = v
        if planar:
            fields["pitch_rad"][rows] = 0.0
            fields["climb_mps"][rows] = 0.0
        return replace(c, a=a, r=r, q=q), replace(sp, **fields)

    def _advance_waypoint(self, sub: SwarmState, informed: NDArray[np.bool_], now: float) -> None:
        cfg = self.config
        wps = cfg.waypoints_m
        pos_seq = sub.R.copy()
        if self.params.model == "2d":
            pos_seq[:, 2] = wps[self.waypoint, 2]
        if self._leg_start is None and informed.any():
            self._leg_start = pos_seq[informed].mean(axis=0)  # the first leg starts here
        new_wp = advance_waypoint(self.waypoint, pos_seq, informed, wps, cfg.switch_radius_m,
                                  rule=cfg.switch_rule, leg_start_m=self._leg_start)  # fmt: skip
        if new_wp != self.waypoint:
            self.waypoint_times[self.waypoint] = now
            self._leg_start = wps[self.waypoint].copy()
            self.waypoint = new_wp
        elif (
            self.waypoint == wps.shape[0] - 1 and math.isnan(self.waypoint_times[-1])
            and reached(self.waypoint, pos_seq, informed, wps, cfg.switch_radius_m,
                        rule=cfg.switch_rule, leg_start_m=self._leg_start)
        ):  # fmt: skip
            self.waypoint_times[-1] = now

    def _altitude_targets(self, ids: Sequence[int], sp: Setpoints, alt_now: Array,
                          now: float) -> Setpoints:  # fmt: skip
        """The commanded altitude is the law's own altitude trajectory, integrated from its
        commanded climb (none in 2D), led by the lookahead, within floor and ceiling."""
        lim = self.config.limits
        prev = np.array([self._alt_target.get(s, (math.nan, now))[0] for s in ids])
        dt = np.array([min(now - self._alt_target.get(s, (0.0, now))[1], 1.0) for s in ids])
        climb = sp.climb_mps if self.params.model == "3d" else np.zeros(len(ids))
        target = integrate_altitude(prev, alt_now, climb, dt, lim, self.config.altitude_leash_m)
        for s, t in zip(ids, target, strict=True):
            if math.isfinite(t):
                self._alt_target[s] = (float(t), now)
        lead = np.clip(target + climb * lim.lookahead_s, lim.min_altitude_m, lim.max_altitude_m)
        return replace(sp, altitude_m=np.where(np.isfinite(lead), lead, sp.altitude_m))

    def _send_setpoints(
        self,
        tracks: Sequence[VehicleTrack],
        sp: Setpoints,
        rows: Sequence[int],
        air: Array,
        alt_now: Array,
        now: float,
    ) -> NDArray[np.bool_]:
        """Setpoints to ``tracks``, whose rows in ``sp`` are ``rows``; True where the vehicle
        is in the service's mode (commanded)."""
        sent = np.zeros(len(tracks), dtype=bool)
        # every row as Python floats at once (float() of each array item, without its cost)
        valid, bank, pitch = sp.valid.tolist(), sp.bank_rad.tolist(), sp.pitch_rad.tolist()
        speed, climb, alt = sp.airspeed_mps.tolist(), sp.climb_mps.tolist(), sp.altitude_m.tolist()
        air_l, alt_l, origin_alt = air.tolist(), alt_now.tolist(), float(self._ref[2])
        with self.links.batched():  # within the tick's batch; on their own, batched too
            for j, (k, tr) in enumerate(zip(rows, tracks, strict=True)):
                if not valid[k]:
                    self.counters.rejected_setpoints += 1
                    continue
                vs = VehicleSetpoint(
                    bank_rad=bank[k], pitch_rad=pitch[k], airspeed_mps=speed[k],
                    climb_mps=climb[k], altitude_m=alt[k], yaw_rad=float(tr.yaw_rad),
                    airspeed_now_mps=air_l[k], origin_alt_m=origin_alt, altitude_now_m=alt_l[k],
                )  # fmt: skip
                if not vs.finite():
                    self.counters.rejected_setpoints += 1
                    continue
                msgs = self.adapter.setpoint_messages(tr.system_id, vs, now)
                if self.config.uplink_bytes_per_s is not None:
                    msgs = self._budget.admit(tr.system_id, msgs, now, len(tracks))
                for m in msgs:
                    self.links.send(m, tr.system_id)
                sent[j] = self.control.commanded(tr.system_id)
        return sent

    # ------------------------------------------------------------------ shutdown
    def release(
        self,
        wait: Callable[[float], None] | None = None,
        timeout_s: float = 5.0,
    ) -> ReleaseReport:
        """Hand back every vehicle the service took and that is still in its mode, confirmed
        by COMMAND_ACK and HEARTBEAT, asking again (bounded) where no answer comes.

        ``wait(seconds)`` lets time pass between polls (sleep on the wall clock, or fly the
        simulation in lock-step); None sends the requests once and does not wait. Vehicles
        the service never took, or that someone else took from it, are left as they are.
        """
        now = self.clock()
        ids = list(self.ids or tuple(self.tracks))
        self._restore_streams()
        modes = {s: t.custom_mode for s, t in self.tracks.items()}
        todo = self.control.begin_release(now, modes)
        for sid in todo:
            for m in self.adapter.mode_messages(sid, self.control.release_mode):
                self.links.send(m, sid)
            self.counters.mode_requests += 1
        if wait is not None:
            deadline = now + timeout_s
            while self.control.releasing() and self.clock() < deadline:
                wait(0.05)
                self.poll()
                t = self.clock()
                fit = {s: self._fitness(s, t) for s in self.control.releasing()}
                for sid, mode in self.control.step(t, fit):
                    for m in self.adapter.mode_messages(sid, mode):
                        self.links.send(m, sid)
                    self.counters.mode_requests += 1
        self.control.finish_release(self.clock())
        summary = self.control.summary(ids)
        left = {s: f"{self.control.of(s).state.value}: {self.control.of(s).reason}"
                for s in ids if self.control.of(s).state not in (Control.RELEASED,
                                                                 Control.UNCONFIRMED)}  # fmt: skip
        return ReleaseReport(summary.get("released", []), summary.get("unconfirmed", []), left)


def status_table(rec: TickRecord) -> str:
    """The live status table: one row per vehicle, with why a vehicle is not commanded."""
    n_cmd = int(rec.commanded.sum())
    head = (f"t={rec.run_s:8.2f}s  waypoint {rec.waypoint_index + 1}  λ2={rec.lambda2:5.2f}  "
            f"fresh {int(rec.active.sum())}/{len(rec.ids)}  commanded {n_cmd}")  # fmt: skip
    rows = [head, " sys  link age   in Hz  mode         nbrs      a      r      q   bank  V_cmd"
                  "  control"]  # fmt: skip
    for k, sid in enumerate(rec.ids):
        age = rec.link_age_s[k]
        hz = rec.input_hz[k] if rec.input_hz is not None else math.nan
        if rec.commanded[k]:
            ctl = "yes"
        else:
            state = rec.control[k] if rec.control else "-"
            why = rec.why[k] if rec.why else ""
            ctl = f"no: {state}" + (f" ({why})" if why and why != state else "")
            if rec.obstacle is not None and rec.obstacle[k]:
                ctl += " [obstacle]"
        rows.append(
            f"{sid:4d}  {age:7.2f}s  {hz:6.1f}  {rec.modes[k]:<11} {int(rec.degree[k]):4d} "
            f"{rec.a[k]:6.2f} {rec.r[k]:6.3f} {rec.q[k]:6.3f} "
            f"{math.degrees(rec.bank_rad[k]):6.1f} "
            f"{rec.airspeed_cmd_mps[k]:6.1f}  {ctl}"
            + ("" if rec.active[k] else "  STALE")
        )
    return "\n".join(rows)
