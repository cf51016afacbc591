"""Six real ArduPlane SITL planes flown through a three-leg mission by `serve` (tecs and
attitude strategies; the attitude run with the unused streams stopped), judged on what the
autopilots themselves reported.

Skipped unless ``ARDUPLANE_SITL`` names the binary (CI has none; docs/sitl.md says how to
build one). It flies inside a network namespace of its own, as test_sitl_flight does.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_guidance.sitl import BINARY_ENV, SitlConfig, SitlSwarm, only_loopback
from tests.integration.sitl.test_sitl_flight import CHILD_ENV, SKIP_REASON, _in_own_namespace

ROOT = Path(__file__).resolve().parents[3]
HOME = (-35.363261, 149.165230, 584.0)
MISSION = ROOT / "scenarios" / "missions" / "sitl-3leg.plan"
SCENARIO = ROOT / "scenarios" / "sitl" / "arduplane-6.toml"
SPEEDUP = 2.0
pytestmark = [pytest.mark.slow, pytest.mark.skipif(not os.environ.get(BINARY_ENV),
                                                   reason=SKIP_REASON)]


@pytest.mark.timeout(900)
@pytest.mark.parametrize("strategy", ["tecs", "attitude"])
def test_six_sitl_planes_fly_the_mission_under_serve(tmp_path, request, strategy):
    if not only_loopback():
        if os.environ.get(CHILD_ENV):
            pytest.fail("inside the new namespace, yet more interfaces than lo are visible")
        _in_own_namespace(f"{Path(__file__)}::{request.node.name}")
        return
    from swarm_guidance.service.flight_report import read_report

    cfg = SitlConfig(count=6, home=HOME, binary=Path(os.environ[BINARY_ENV]), speedup=SPEEDUP,
                     spacing_m=80.0, altitude_base_m=100.0, altitude_step_m=15.0,
                     workdir=tmp_path / "sitl")  # fmt: skip
    out = tmp_path / "serve"
    with SitlSwarm(cfg) as swarm:
        swarm.wait_ready(120.0)
        swarm.wait_airborne(300.0)
        connects = [a for p in swarm.ports for a in ("--connect", f"udpin:127.0.0.1:{p.service}")]
        serve = subprocess.run(
            [str(Path(sys.executable).parent / "swarm-guidance"), "serve", *connects,
             "--mission", str(MISSION), "--scenario", str(SCENARIO), "--vehicles", "1-6",
             "--informed", "1,4", "--strategy", strategy, "--take-control",
             "--max-bank-deg", "45", "--min-airspeed", "15", "--max-airspeed", "28",
             "--min-altitude", "60", "--max-altitude", "250", "--clock", "vehicles",
             "--duration", "220", "--out", str(out), "--quiet",
             *(["--stop-unused-streams"] if strategy == "attitude" else [])],
            cwd=ROOT, capture_output=True, text=True, timeout=600,
        )  # fmt: skip
    print(serve.stdout[-3000:])
    assert serve.returncode == 0, serve.stdout[-3000:] + serve.stderr
    if strategy == "attitude":  # the streams it does not use stopped within the first minute
        late = _late_counts(out / "service.tlog", after_s=60.0, before_end_s=10.0)
        assert late.get("SIMSTATE", 0) == 0, late
        assert late.get("AHRS2", 0) == 0, late
        assert late["GLOBAL_POSITION_INT"] > 1000, late
    crit = json.loads((out / "criteria.json").read_text())
    times = crit["waypoint_times"]
    assert all(t is not None for t in times), times  # all three waypoints, aircraft rule
    assert crit["release"]["released"] == [1, 2, 3, 4, 5, 6]  # confirmed by ACK and HEARTBEAT
    rep = read_report(out / "service.tlog", HOME, only_in="GUIDED")
    assert rep.min_pair_distance_m > 4.0  # two wingspans, from the autopilots' own positions
    for sid, v in rep.vehicles.items():
        assert v.mode_s.get("GUIDED", 0.0) > 0.95 * rep.duration_s, (sid, v.mode_s)
        lo, hi = v.altitude_band_m
        assert lo >= 60.0 - 5.0, (sid, v.altitude_band_m)  # the floor ...
        assert hi <= 250.0 + 5.0, (sid, v.altitude_band_m)  # ... and the ceiling
        rates = np.array([r for t, r in v.rate_hz if t > 5.0])
        # 25 Hz of the vehicles' time asked; the tlog's clock is the wall's, SPEEDUP slower
        assert np.median(rates) / SPEEDUP > 20.0, (sid, np.median(rates))


def _late_counts(tlog: Path, after_s: float, before_end_s: float) -> dict[str, int]:
    """How many of each message from the vehicles the tlog holds from ``after_s`` of its own
    time on until ``before_end_s`` before its end (at release the streams are set back)."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    seen: list[tuple[float, str]] = []
    while (m := conn.recv_match()) is not None:
        if m.get_srcSystem() != 255:
            seen.append((getattr(m, "_timestamp", 0.0), m.get_type()))
    first, last = seen[0][0], seen[-1][0]
    counts: dict[str, int] = {}
    for t, kind in seen:
        if first + after_s <= t <= last - before_end_s:
            counts[kind] = counts.get(kind, 0) + 1
    return counts
