"""Flown missions with flight_sim aircraft through the service (real UDP loopback, lock-step):
streams confirmed at start, every waypoint of a three-leg mission counted by the aircraft
rule, and the altitude band held within the floor and ceiling."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.fly import ClosedLoop, FlyOptions
from swarm_guidance.service.setpoints import VehicleLimits

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"


def test_telemetry_requested_at_start_is_confirmed_within_two_seconds():
    sc = load_scenario(THESIS / "2d-run1.toml")
    # aircraft that stream position at 1 Hz until asked, as ArduPlane does on a serial port
    loop = ClosedLoop(sc, FlyOptions(base_port=37760, tlog=False, sim_stream_rate_hz=1.0))
    try:
        confirmed_at: dict[int, float] = {}

        def each(lp, rec):
            if rec is None:
                return
            for k, sid in enumerate(rec.ids):
                if rec.streams_confirmed[k]:
                    confirmed_at.setdefault(sid, lp.sim.time_s)

        loop.run(4.0, each)
        assert sorted(confirmed_at) == [1, 2, 3, 4, 5, 6]
        assert max(confirmed_at.values()) <= 2.0, confirmed_at
        rec = loop.service.last_record
        assert (rec.input_hz >= 0.7 * loop.config.stream_rate_hz).all(), rec.input_hz
        notes = [e for e in loop.service.control.events if e.kind == "streams"]
        assert len(notes) == 6  # one "confirmed" per vehicle
    finally:
        loop.links.close()
        loop.runner.close()


@pytest.mark.slow
def test_every_waypoint_of_a_three_leg_mission_is_counted_by_the_aircraft_rule():
    sc = load_scenario(THESIS / "2d-run1.toml")
    wps = np.array([[400.0, 400.0, 0.0], [800.0, 600.0, 0.0], [500.0, 900.0, 0.0]])
    sc = replace(sc, waypoints_m=wps)
    loop = ClosedLoop(sc, FlyOptions(base_port=38760, tlog=False))
    svc = loop.service
    try:
        t = 0.0
        while t < 200.0 and not np.isfinite(svc.waypoint_times).all():
            loop.run(5.0)
            t += 5.0
        times = np.array(svc.waypoint_times) - svc.started_s
        assert np.isfinite(times).all(), times
        assert (np.diff(times) > 0).all()
        assert svc.config.switch_rule == "pass"
    finally:
        loop.links.close()
        loop.runner.close()


@pytest.mark.slow
def test_the_altitude_band_stays_within_the_floor_and_ceiling():
    sc = load_scenario(THESIS / "3d-run1.toml")
    # the waypoints climb to 1500 and 1640 m (with the 100 m offset); the ceiling is 1380 m
    lim = VehicleLimits(max_bank_deg=35.0, min_airspeed_mps=10.5, max_airspeed_mps=22.0,
                        min_altitude_m=1250.0, max_altitude_m=1380.0)  # fmt: skip
    loop = ClosedLoop(sc, FlyOptions(base_port=39760, tlog=False, limits=lim))
    alts: list[np.ndarray] = []
    try:
        loop.run(60.0, lambda lp, rec: alts.append(lp.sim.state().pos_enu_m[:, 2].copy()))
        A = np.stack(alts)
        late = A[len(A) // 3 :]  # once the aircraft, started at 1280-1316 m, have settled
        assert late.max() <= lim.max_altitude_m + 5.0, late.max()
        assert late.min() >= lim.min_altitude_m - 5.0, late.min()
        assert A.max() - A.min() > 40.0  # it did climb to the ceiling: the test bites
        assert loop.service.last_record.commanded.all()
    finally:
        loop.links.close()
        loop.runner.close()
