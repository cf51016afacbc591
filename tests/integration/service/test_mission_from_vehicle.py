"""--mission-from-vehicle: the service takes its waypoints from a vehicle's stored mission."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from flight_sim.rings import ring_start
from flight_sim.runner import RunnerConfig, SwarmRunner
from flight_sim.sim import FlightSim
from mission import load_local_waypoints, read_mission
from mission.protocol import connect, mission_wire_items, upload
from swarm_guidance.service.cli import _mission_from_vehicle
from swarm_guidance.service.link import MavLinks

ROOT = Path(__file__).resolve().parents[3]
PLAN = ROOT / "scenarios" / "missions" / "thesis-3d-run1.plan"


def test_waypoints_downloaded_from_a_vehicle_equal_the_plans():
    home = read_mission(PLAN).home
    sim = FlightSim(2, home=tuple(home))
    # real time: the vehicle's protocol timeouts run on simulated time and the ground's on the
    # wall clock; faster than real time they would race each other on a loaded machine
    runner = SwarmRunner(sim, RunnerConfig(base_port=29760, speedup=1.0))
    runner.start_on_rings(ring_start(2, 11.0))
    th = threading.Thread(target=runner.run, kwargs={"duration_s": 120.0}, daemon=True)
    th.start()
    links = None
    try:
        conn = connect("udpout:127.0.0.1:29760", source_system=250)
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        upload(conn, 1, mission_wire_items(read_mission(PLAN)))
        conn.close()
        links = MavLinks(["udpout:127.0.0.1:29760"], source_system=255)
        wps, origin = _mission_from_vehicle(links, 1)
        want = load_local_waypoints(PLAN)
        np.testing.assert_allclose(wps, want.enu_m, atol=0.05)  # 1e-7 deg on the wire
        np.testing.assert_allclose(origin, want.origin, atol=1e-6)
    finally:
        runner.stop()
        th.join(timeout=10)
        if links is not None:
            links.close()
        runner.close()
