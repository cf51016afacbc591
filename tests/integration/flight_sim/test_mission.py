"""Mission protocol over UDP loopback: upload, download identical, and AUTO flies it."""

from __future__ import annotations

import math
import threading
import time
from dataclasses import replace

import pymap3d
import pytest

from mission import protocol
from mission.model import MissionItem
from tests.integration.flight_sim.mavclient import mav, mavutil, swarm

pytestmark = pytest.mark.timeout(120)

HOME = (47.397742, 8.545594, 488.0)


def waypoint(east: float, north: float, up: float, command: int = 16) -> MissionItem:
    lat, lon, _ = pymap3d.enu2geodetic(east, north, 0.0, *HOME)
    return MissionItem(command, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, (0, 0, 0, 0, lat, lon, up))


def test_mission_uploaded_is_downloaded_identical_and_flown_in_auto() -> None:
    items = [
        MissionItem(16, mav.MAV_FRAME_GLOBAL, (0, 0, 0, 0, HOME[0], HOME[1], HOME[2])),
        waypoint(250.0, 0.0, 100.0),
        MissionItem(178, 2, (0, 14.0, -1, 0, 0, 0, 0)),  # DO_CHANGE_SPEED 14 m/s
        waypoint(250.0, 250.0, 110.0),
        waypoint(0.0, 250.0, 100.0),
    ]
    # The transfer runs in real time: the vehicle's protocol timeouts run on simulated time,
    # the ground's on the wall clock, and faster than real time they would race each other.
    with swarm(speedup=1.0) as runner:
        thread = threading.Thread(target=runner.run, kwargs={"duration_s": 400.0}, daemon=True)
        thread.start()
        port = runner.endpoints[0].address[1]
        conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190
        )
        try:
            conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            protocol.upload(conn, 1, items)
            back = protocol.download(conn, 1)
            assert back == [protocol.wire_item(it) for it in items]
            runner.stop()
            thread.join(10.0)
            # then fly the mission 20 times faster than real time
            runner.config = replace(runner.config, speedup=20.0)
            thread = threading.Thread(target=runner.run, kwargs={"duration_s": 400.0},
                                      daemon=True)  # fmt: skip
            thread.start()

            conn.mav.command_long_send(
                1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 10, 0, 0, 0, 0, 0
            )  # AUTO
            reached: list[int] = []
            deadline = time.monotonic() + 60.0
            while len(reached) < 3 and time.monotonic() < deadline:
                m = conn.recv_match(type="MISSION_ITEM_REACHED", blocking=True, timeout=1.0)
                if m is not None and (not reached or m.seq != reached[-1]):
                    reached.append(m.seq)
                    st = runner.sim.state()
                    target = {1: (250.0, 0.0), 3: (250.0, 250.0), 4: (0.0, 250.0)}[m.seq]
                    d = math.hypot(st.pos_enu_m[0, 0] - target[0], st.pos_enu_m[0, 1] - target[1])
                    assert d < 40.0, (m.seq, d)
            assert reached == [1, 3, 4]
            # Past the last item the plane returns to launch, as ArduPlane does.
            assert runner.autopilots[0].mode == 11
            assert runner.autopilots[0].params["AIRSPEED_CRUISE"] == pytest.approx(14.0)
        finally:
            runner.stop()
            thread.join(10.0)
            conn.close()
