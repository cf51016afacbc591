"""flight_report with PX4's mode names, the closest approach to each waypoint and the lowest
airspeed, counted only in the service's mode."""

from __future__ import annotations

import os

import numpy as np
import pymap3d
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_guidance.service.adapters import PX4Adapter
from swarm_guidance.service.flight_report import read_report
from swarm_guidance.service.link import TlogWriter

ORIGIN = (47.397742, 8.545594, 489.4)
LOITER, OFFBOARD = (4 << 16) | (3 << 24), 6 << 16


def test_px4_modes_waypoints_and_the_lowest_airspeed_in_offboard(tmp_path):
    path = tmp_path / "service.tlog"
    clock = [2000.0]
    log = TlogWriter(path, lambda: clock[0])
    enc = mav.MAVLink(None, srcSystem=8, srcComponent=1)
    for k in range(301):  # 30 s at 10 Hz: east at 10 m/s, 100 m up; OFFBOARD from t = 10 s
        t = 0.1 * k
        clock[0] = 2000.0 + t
        lat, lon, alt = pymap3d.enu2geodetic(10.0 * t, 0.0, 100.0, *ORIGIN)
        log.write(
            enc.global_position_int_encode(
                k * 100, round(lat * 1e7), round(lon * 1e7), round(alt * 1000), 100000, 0, 0, 0, 0
            ).pack(enc)
        )
        # 7 m/s while still in loiter, never below 10.5 once in OFFBOARD
        air = 7.0 if t < 10.0 else 10.5 + 0.01 * k
        log.write(enc.vfr_hud_encode(air, 10.0, 90, 60, alt, 0.0).pack(enc))
        if k % 10 == 0:
            log.write(enc.heartbeat_encode(1, 12, 217, OFFBOARD if t >= 10.0 else LOITER,
                                           4).pack(enc))  # fmt: skip
    log.close()
    wps = np.array([[50.0, 30.0, 110.0], [200.0, -20.0, 90.0]])
    rep = read_report(path, ORIGIN, mode_name=PX4Adapter().mode_name, waypoints_m=wps)
    v = rep.vehicles[8]
    assert set(v.mode_s) == {"AUTO.LOITER", "OFFBOARD"}
    assert v.min_airspeed_mps == pytest.approx(7.0)
    (d1, z1, _), (d2, z2, e2) = v.waypoints
    assert (d1, z1) == pytest.approx((30.0, -10.0), abs=0.05)  # passed 30 m south of it at 5 s
    assert (d2, z2, e2) == pytest.approx((20.0, 10.0, 500**0.5), abs=0.05)
    only = read_report(path, ORIGIN, mode_name=PX4Adapter().mode_name, waypoints_m=wps,
                       only_in="OFFBOARD").vehicles[8]  # fmt: skip
    assert only.min_airspeed_mps == pytest.approx(10.5 + 0.01 * 100, abs=1e-3)
    assert only.waypoints[0][0] == pytest.approx(np.hypot(100.0 - 50.0, 30.0), abs=0.05)
    assert "OFFBOARD" in "\n".join(rep.lines())
