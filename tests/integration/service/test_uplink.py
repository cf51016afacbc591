"""The uplink budget: what the service sends fits a telemetry radio's share, and the swarm is
still flown (flight_sim aircraft over real UDP loopback, in lock-step)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.fly import ClosedLoop, FlyOptions

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"
GUIDED = 15


def _fly(port: int, seconds: float, budget: float | None):
    sc = load_scenario(THESIS / "2d-run1.toml")
    loop = ClosedLoop(sc, FlyOptions(base_port=port, tlog=False, uplink_bytes_per_s=budget))
    try:
        loop.run(4.0)  # taken, streams confirmed
        b0 = loop.links.counters.sent_bytes
        att0 = loop.links.counters.sent["SET_ATTITUDE_TARGET"]
        loop.run(seconds)
        rate = (loop.links.counters.sent_bytes - b0) / seconds
        att = (loop.links.counters.sent["SET_ATTITUDE_TARGET"] - att0) / seconds / 6
        modes = [ap.mode for ap in loop.runner.autopilots]
        rec = loop.service.last_record
        return rate, att, modes, rec, loop.service
    finally:
        loop.links.close()
        loop.runner.close()


def test_a_57600_baud_radio_carries_the_swarm_within_its_share():
    budget = 57600 / 10 * 0.5  # 2880 B/s for six aircraft
    free_rate, _, _, _, _ = _fly(36760, 10.0, None)
    assert free_rate > budget  # unlimited, the swarm would not fit
    rate, att, modes, rec, svc = _fly(36860, 10.0, budget)
    assert rate <= budget, rate  # heartbeats included
    assert att >= 2.0  # each aircraft still gets attitude well above ArduPlane's 3 s expiry
    assert modes == [GUIDED] * 6
    assert rec.commanded.all()
    assert np.isfinite(rec.bank_rad).all()
    assert not any(e.kind == "uplink" for e in svc.control.events)


def test_an_uplink_too_small_for_the_swarm_is_reported():
    _, att, _, _, svc = _fly(36960, 3.0, 400.0)  # 400 B/s for six: under 2 Hz each
    assert any(e.kind == "uplink" for e in svc.control.events)
    assert att < 2.0
