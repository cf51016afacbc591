"""Recovery: a rebooted autopilot rejoins, a silent vehicle never blocks the others.

The service is fed real pymavlink telemetry of a simulated swarm (TelemetryReplay) and ticked
on a clock of its own.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarm_guidance.kernel import simulate_fast
from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.adapters import make_adapter
from swarm_guidance.service.authority import Control
from swarm_guidance.service.link import MavLinks
from swarm_guidance.service.replay import TelemetryReplay
from swarm_guidance.service.service import GuidanceService, ServiceConfig
from swarm_guidance.service.setpoints import VehicleLimits

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"
ORIGIN = (-35.363261, 149.165230, 584.0)
RATE_HZ = 20.0


def _rig(vehicles: tuple[int, ...]):
    sc = load_scenario(THESIS / "3d-run1.toml")
    every = round(1.0 / (RATE_HZ * sc.dt))
    tr = simulate_fast(sc.problem(), sc.initial, sc.dt, 4.0, every, lambda2=False)
    cfg = ServiceConfig(params=sc.params, waypoints_m=sc.waypoints_m, origin=ORIGIN,
                        vehicles=vehicles, rate_hz=RATE_HZ, informed=frozenset({1, 3}),
                        limits=VehicleLimits(max_altitude_m=3000.0))  # fmt: skip
    links = MavLinks(["udpin:127.0.0.1:0"])
    clock = [0.0]
    service = GuidanceService(cfg, links, make_adapter("ardupilot", "tecs", limits=cfg.limits),
                              lambda: clock[0])  # fmt: skip
    return sc, tr, service, links, clock


def test_a_listed_vehicle_never_heard_is_reported_and_does_not_stop_the_others():
    _sc, tr, service, links, clock = _rig((1, 2, 3, 4, 5, 9))  # 9 is never heard
    replay = TelemetryReplay([1, 2, 3, 4, 5], ORIGIN)
    try:
        recs = []
        for k in range(40):
            clock[0] = k / RATE_HZ
            for m in replay.messages(tr.state_at(k), clock[0]):
                service.handle(m, clock[0])
            recs.append(service.tick())
        rec = recs[-1]
        assert all(r is not None for r in recs)  # ticking from the first round
        assert rec.ids == (1, 2, 3, 4, 5, 9)
        assert rec.commanded.tolist() == [True] * 5 + [False]
        assert rec.why[5] == "never heard"
        assert not rec.heard[5]
        assert (rec.degree[:5] == 4).all()
        assert np.abs(rec.a[:5]).max() > 0  # the law is applied to the five
    finally:
        links.close()


def test_a_rebooted_autopilot_rejoins_within_the_link_timeout_and_is_not_retaken():
    _sc, tr, service, links, clock = _rig((1, 2, 3, 4, 5))
    replay = TelemetryReplay([1, 2, 3, 4, 5], ORIGIN)
    # vehicle 4 reboots at t = 2 s: its clock restarts at zero and it comes back in LOITER
    rebooted = TelemetryReplay([4], ORIGIN, custom_mode=12)
    try:
        seen = []
        for k in range(80):
            t = k / RATE_HZ
            clock[0] = t
            st = tr.state_at(k)
            msgs = replay.messages(st, 100.0 + t)  # the autopilots booted 100 s ago
            if t >= 2.0:
                msgs = [m for m in msgs if m.get_srcSystem() != 4]
                if t >= 2.3:  # it is up again 0.3 s later
                    sub = type(st)(st.R[3:4], st.T[3:4], st.N[3:4], st.B[3:4], st.u[3:4])
                    msgs += rebooted.messages(sub, t - 2.3)
            for m in msgs:
                service.handle(m, t)
            seen.append((t, service.tick()))
        assert service.tracks[4].counters.reboots == 1
        assert service.counters.reboots == 1
        after = [r for t, r in seen if t >= 2.3 + service.config.link_timeout_s]
        assert after
        assert all(r.active[3] for r in after)
        assert all(not r.commanded[3] and r.obstacle[3] for r in after)  # an obstacle now
        assert service.control.vehicles[4].state is Control.LOST
        assert service.tracks[4].counters.out_of_order == 0  # not mistaken for late data
    finally:
        links.close()
