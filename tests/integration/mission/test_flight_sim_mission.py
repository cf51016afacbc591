"""Upload then download a thesis mission to flight_sim's simulated ArduPlane over UDP loopback,
with one packet lost on the way and recovered by the protocol's retries."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import pytest

from flight_sim.rings import ring_start
from flight_sim.runner import RunnerConfig, SwarmRunner
from flight_sim.sim import FlightSim
from mission import read_mission
from mission.protocol import download, mission_wire_items, upload, wire_item
from mission.thesis import HOME, WAYPOINTS_ENU_M
from tests.integration.mission.udp_peers import LossyRelay, ground_connection

pytestmark = pytest.mark.timeout(30)

MISSIONS = Path(__file__).parents[3] / "scenarios" / "missions"


def test_thesis_mission_round_trip_through_flight_sim() -> None:
    sim = FlightSim(1, home=(HOME.lat_deg, HOME.lon_deg, HOME.alt_m))
    # Port 0: the endpoint binds a free port of 127.0.0.1. Real time, so that the vehicle's
    # protocol timeouts (simulated time) and ours (wall clock) run at the same pace.
    runner = SwarmRunner(sim, RunnerConfig(base_port=0, port_step=0, speedup=1.0))
    runner.start_on_rings(ring_start(1, sim.gains.cruise_mps))
    thread = threading.Thread(target=runner.run, daemon=True)
    thread.start()
    name = "thesis-3d-run1.plan"
    items = mission_wire_items(read_mission(MISSIONS / name))

    def lose_item_1(direction: str, msg: Any) -> bool:
        return direction == "up" and msg.get_type() == "MISSION_ITEM_INT" and msg.seq == 1

    try:
        with LossyRelay(runner.endpoints[0].address[1], lose_item_1) as relay:
            conn = ground_connection(relay.port)
            try:
                upload(conn, 1, items)
                assert relay.dropped == [("up", "MISSION_ITEM_INT")]
                assert relay.count("down", "MISSION_REQUEST_INT", seq=1) >= 2
                downloaded = download(conn, 1)
            finally:
                conn.close()
        autopilot_mission = runner.autopilots[0].mission
    finally:
        runner.stop()
        thread.join(timeout=5.0)
        runner.close()
    assert len(downloaded) == len(items) == 3
    for got, sent in zip(downloaded, items, strict=True):
        assert got.core_equal(wire_item(sent))
    # The autopilot took the mission: item 0 is home, then the two waypoints, which it
    # places where the reference runs put them (its own conversion, to a metre).
    assert [item.command for item in autopilot_mission] == [16, 16, 16]
    for nav, want in zip(autopilot_mission[1:], WAYPOINTS_ENU_M[name], strict=True):
        assert nav.en_m == pytest.approx(want[:2], abs=1.0)
        assert nav.up_m == pytest.approx(want[2], abs=1.0)
