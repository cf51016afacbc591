"""The service's tick on MAVLink telemetry of a simulated swarm (TelemetryReplay), and its λ2
rule. Real pymavlink encode and decode; the service's link listens on loopback, with no peer."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from swarm_guidance import graph
from swarm_guidance.control import compute_controls
from swarm_guidance.kernel import simulate_fast
from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.adapters import make_adapter
from swarm_guidance.service.link import MavLinks
from swarm_guidance.service.replay import TelemetryReplay
from swarm_guidance.service.service import GuidanceService, ServiceConfig, guide
from swarm_guidance.service.setpoints import VehicleLimits
from swarm_guidance.state import SwarmState

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"
ORIGIN = (-35.363261, 149.165230, 584.0)
RATE_HZ = 20.0


def _fly_replay(name: str, seconds: float, **config):
    """Ticks of a service fed, at 20 Hz, a kernel run of the scenario as telemetry."""
    sc = load_scenario(THESIS / f"{name}.toml")
    every = round(1.0 / (RATE_HZ * sc.dt))
    tr = simulate_fast(sc.problem(), sc.initial, sc.dt, seconds, every, lambda2=False)
    ids = list(range(1, sc.n_agents + 1))
    replay = TelemetryReplay(ids, ORIGIN)
    cfg = ServiceConfig(params=sc.params, waypoints_m=sc.waypoints_m, origin=ORIGIN,
                        vehicles=tuple(ids), rate_hz=RATE_HZ,
                        informed=frozenset(int(k) + 1 for k in np.flatnonzero(sc.informed)),
                        **config)  # fmt: skip
    links = MavLinks(["udpin:127.0.0.1:0"])
    clock = [0.0]
    service = GuidanceService(cfg, links, make_adapter("ardupilot", "tecs"), lambda: clock[0])
    recs = []
    try:
        for k in range(tr.t.shape[0]):
            clock[0] = k / RATE_HZ
            for m in replay.messages(tr.state_at(k), clock[0]):
                service.handle(m, clock[0])
            recs.append(service.tick())
    finally:
        links.close()
    return sc, tr, service, recs


def test_the_service_sees_the_replayed_swarm_and_applies_the_law():
    sc, tr, service, recs = _fly_replay("3d-run1", 1.0)
    assert all(r is not None and r.active.all() for r in recs)
    for k in (0, len(recs) // 2, len(recs) - 1):
        rec = recs[k]
        # positions through lat/lon at 1e-7 degree and altitude at 1 mm: within 2 cm
        assert float(np.max(np.abs(rec.state.R - tr.R[k]))) < 0.02
        np.testing.assert_allclose(rec.state.u, tr.u[k], atol=0.02)  # speed at 1 cm/s
        want = compute_controls(rec.state, sc.waypoints_m[0], sc.informed, service.params)
        np.testing.assert_allclose(rec.a, want.a, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(rec.r, want.r, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(rec.q, want.q, rtol=1e-12, atol=1e-12)
        assert rec.lambda2 == pytest.approx(graph.lambda2(sc.n_agents, want.pairs), rel=1e-12)
    assert service.counters.rejected_setpoints == 0


def test_lambda2_is_recomputed_at_the_configured_period():
    _, _, _, every = _fly_replay("3d-run2", 3.0, lambda2_period_s=0.0)
    _, _, _, slow = _fly_replay("3d-run2", 3.0, lambda2_period_s=1.0)
    true = np.array([r.lambda2 for r in every])
    got = np.array([r.lambda2 for r in slow])
    assert np.unique(np.round(true, 12)).size > 20  # the graph changes from tick to tick
    held = [k for k in range(1, got.size) if got[k] == got[k - 1]]
    fresh = [k for k in range(got.size) if k not in held]
    assert fresh == [0, 20, 40, 60]  # t = 0, 1, 2, 3 s at 20 Hz
    np.testing.assert_allclose(got[fresh], true[fresh], rtol=1e-12)


def test_guide_without_lambda2_gives_nan_and_the_same_setpoints():
    sc = load_scenario(THESIS / "2d-run1.toml")
    st = sc.initial
    st = SwarmState(st.R + np.array([0.0, 0.0, 100.0]), st.T, st.N, st.B, st.u)  # 100 m up
    a = guide(st, sc.waypoints_m[0], sc.informed, st.u, sc.params, VehicleLimits())
    b = guide(st, sc.waypoints_m[0], sc.informed, st.u, sc.params, VehicleLimits(),
              lambda2=False)  # fmt: skip
    assert math.isnan(b.lambda2)
    assert a.lambda2 > 0.0
    np.testing.assert_array_equal(a.setpoints.bank_rad, b.setpoints.bank_rad)
    np.testing.assert_array_equal(a.setpoints.altitude_m, b.setpoints.altitude_m)
    # a planar law holds each aircraft's altitude
    np.testing.assert_array_equal(a.setpoints.altitude_m, st.R[:, 2])
    assert not np.any(a.setpoints.climb_mps)


def test_replay_and_config_refuse_bad_values():
    with pytest.raises(ValueError, match=r"in 1\.\.255"):
        TelemetryReplay([1, 256], ORIGIN)
    with pytest.raises(ValueError, match="distinct"):
        TelemetryReplay([3, 3], ORIGIN)
    sc = load_scenario(THESIS / "2d-run1.toml")
    with pytest.raises(ValueError, match="lambda2_period_s"):
        ServiceConfig(params=sc.params, waypoints_m=sc.waypoints_m, origin=ORIGIN,
                      informed=frozenset({1}), lambda2_period_s=-1.0)  # fmt: skip
