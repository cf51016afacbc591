"""The guidance service with the PX4 adapter flying flight_sim's PX4 personality.

Three X8 aircraft behind flight_sim endpoints that speak as PX4 (custom modes, OFFBOARD only
after a 2 Hz setpoint stream, attitude setpoints only in OFFBOARD, the COM_OF_LOSS_T failsafe
to AUTO.RTL, the ACK to a mode change twice), the service talking to them over real UDP
loopback sockets, in lock-step on simulated time. The service takes each from AUTO.LOITER
after its one-second pre-stream, flies them with the attitude strategy's energy controller
(the shipped X8 airframe file), and when it stalls for 1.5 s the aircraft fail safe to
AUTO.RTL: the service must let them go and never take them back by itself.
"""

from __future__ import annotations

import numpy as np
import pytest

from flight_sim.autopilot import PX4_FAILSAFE_TEXT, px4_mode
from flight_sim.rings import circling_start
from flight_sim.runner import RunnerConfig, SwarmRunner
from flight_sim.sim import FlightSim
from swarm_guidance.airframe import load_airframe
from swarm_guidance.initial import rings
from swarm_guidance.params import AgentParams, ControllerParams
from swarm_guidance.service.adapters import make_adapter
from swarm_guidance.service.authority import Control
from swarm_guidance.service.link import MavLinks
from swarm_guidance.service.service import GuidanceService, ServiceConfig
from tests.integration.flight_sim.mavclient import free_base_port

pytestmark = pytest.mark.timeout(180)

HOME = (47.397742, 8.545594, 488.0)
OFFBOARD, RTL, LOITER = px4_mode(6), px4_mode(4, 5), px4_mode(4, 3)
RATE_HZ = 20.0
N = 3


class Loop:
    """Aircraft, their PX4-speaking endpoints and the service, stepped together."""

    def __init__(self) -> None:
        x8 = load_airframe("x8")
        self.limits = x8.vehicle_limits()
        self.sim = FlightSim(N, home=HOME)
        base = free_base_port(N)
        self.runner = SwarmRunner(self.sim, RunnerConfig(base_port=base, speedup=float("inf"),
                                                         autopilot="px4"))  # fmt: skip
        start = rings([N], [60.0], [0.0], [100.0], 11.5)
        self.runner.start_on_rings(circling_start(start.R, start.T, start.u))
        params = ControllerParams(agent=AgentParams(cruise_speed=11.5), model="2d")
        self.config = ServiceConfig(
            params=params, waypoints_m=np.array([[600.0, 400.0, 100.0]]), origin=HOME,
            informed=frozenset({1}), vehicles=tuple(range(1, N + 1)), limits=self.limits,
            rate_hz=RATE_HZ, take_control=True,
        )  # fmt: skip
        self.links = MavLinks([f"udpout:127.0.0.1:{base + 10 * i}" for i in range(N)],
                              source_system=255, source_component=191)  # fmt: skip
        self.adapter = make_adapter("px4", limits=self.limits, **x8.attitude)
        self.service = GuidanceService(self.config, self.links, self.adapter,
                                       clock=lambda: self.sim.time_s)  # fmt: skip
        self.sent: list[tuple[float, str, int]] = []  # (t, type or command id, target)
        send = self.links.send

        def record(msg, target=None):  # what the service put on the wire, and when
            kind = msg.get_type()
            if kind == "COMMAND_LONG":
                kind = f"COMMAND {msg.command}"
            self.sent.append((self.sim.time_s, kind, getattr(msg, "target_system", 0)))
            return send(msg, target)

        self.links.send = record  # type: ignore[method-assign]

    def advance(self, seconds: float) -> None:
        steps = max(1, round(seconds / self.sim.dt_s))
        div = self.runner.config.io_divider
        done = 0
        while done < steps:
            self.runner.io()
            k = min(div, steps - done)
            self.sim.step(k)
            done += k
        self.runner.io()

    def run(self, seconds: float, tick: bool = True) -> list:
        """``seconds`` of flight, the service ticking at RATE_HZ (or stalled: not ticking)."""
        recs = []
        t_end = self.sim.time_s + seconds
        while self.sim.time_s < t_end - 1e-9:
            self.advance(1.0 / RATE_HZ)
            if tick:
                recs.append(self.service.tick())
        return recs

    def modes(self) -> list[str]:
        return [ap.mode_name for ap in self.runner.autopilots]

    def close(self) -> None:
        self.links.close()
        self.runner.close()


@pytest.fixture
def loop():
    lp = Loop()
    try:
        yield lp
    finally:
        lp.close()


def test_px4_aircraft_are_taken_into_offboard_after_the_prestream_flown_then_fail_safe(loop):
    # --- taken: a second of setpoints first, then one OFFBOARD request each, accepted
    loop.run(6.0)
    assert loop.modes() == ["OFFBOARD"] * N
    for sid in range(1, N + 1):
        first_sp = min(t for t, kind, s in loop.sent if kind == "SET_ATTITUDE_TARGET" and s == sid)
        modes = [t for t, kind, s in loop.sent if kind == "COMMAND 176" and s == sid]
        assert modes, f"no mode request to {sid}"
        assert modes[0] - first_sp >= 1.0 - 1e-6  # the pre-stream ran a second
        assert loop.service.control.of(sid).state is Control.COMMANDED
    aps = loop.runner.autopilots
    assert all(ap.counters.commands.get(176, 0) == 1 for ap in aps)  # no retry was needed

    # --- flown: altitude held by the companion's energy controller, the floor respected
    informed_wp = np.array([600.0, 400.0])
    d0 = np.linalg.norm(loop.sim.state().pos_enu_m[0, :2] - informed_wp)
    alt, air = [], []
    for _ in range(20):
        loop.run(1.0)
        st = loop.sim.state()
        alt.append(st.pos_enu_m[:, 2].copy())
        air.append(st.airspeed_mps.copy())
    A, V = np.stack(alt), np.stack(air)
    assert loop.modes() == ["OFFBOARD"] * N
    assert np.abs(A - 100.0).max() < 8.0  # 2D: each holds the altitude it was taken at
    assert V.min() > loop.limits.min_airspeed_mps
    d1 = np.linalg.norm(loop.sim.state().pos_enu_m[0, :2] - informed_wp)
    assert d1 < d0 - 150.0  # the informed aircraft heads for the waypoint

    # --- stalled 1.5 s: no setpoints, PX4 fails safe after COM_OF_LOSS_T (1 s) to AUTO.RTL
    t_stall = loop.sim.time_s
    loop.run(1.5, tick=False)
    assert loop.modes() == ["AUTO.RTL"] * N
    recs = loop.run(5.0)
    texts = [text for _, _, _, text in loop.service.status_texts]
    assert texts.count(PX4_FAILSAFE_TEXT) == N
    for sid in range(1, N + 1):
        assert loop.service.control.of(sid).state is Control.LOST
    # the service respects it: no setpoint after the stall, and no mode request ever again
    assert not [1 for t, kind, _ in loop.sent if t > t_stall and kind == "SET_ATTITUDE_TARGET"]
    assert all(ap.counters.commands.get(176, 0) == 1 for ap in aps)
    assert not recs[-1].commanded.any()
    assert loop.modes() == ["AUTO.RTL"] * N  # still returning: nobody took them back
    assert loop.service.counters.failsafes >= 1
