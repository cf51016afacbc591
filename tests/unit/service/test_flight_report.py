"""flight_report: the autopilots' own reports read back from a tlog written as serve writes it."""

from __future__ import annotations

import os

import pymap3d
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_guidance.service.flight_report import read_report
from swarm_guidance.service.link import TlogWriter

ORIGIN = (-35.363261, 149.165230, 584.0)
LOITER, GUIDED = 12, 15


def test_distances_modes_rates_and_altitudes_from_a_tlog(tmp_path):
    path = tmp_path / "service.tlog"
    clock = [1000.0]
    log = TlogWriter(path, lambda: clock[0])
    enc = {s: mav.MAVLink(None, srcSystem=s, srcComponent=1) for s in (1, 2)}
    ours = mav.MAVLink(None, srcSystem=255, srcComponent=191)
    for k in range(201):  # 20 s at 10 Hz
        clock[0] = 1000.0 + 0.1 * k
        for s in (1, 2):
            # vehicle 1 flies east at 20 m/s; vehicle 2 sits 100 m north of its path, 10 m
            # higher, and closes to 30 m at t = 10 s
            e = 20.0 * 0.1 * k if s == 1 else 200.0
            n = 0.0 if s == 1 else 30.0 + 7.0 * abs(0.1 * k - 10.0)
            up = 100.0 if s == 1 else 110.0
            lat, lon, alt = pymap3d.enu2geodetic(e, n, up, *ORIGIN)
            m = enc[s].global_position_int_encode(k * 100, round(lat * 1e7), round(lon * 1e7),
                                                  round(alt * 1000), round(up * 1000), 0, 0, 0, 0)
            log.write(m.pack(enc[s]))
            if k % 10 == 0:
                mode = GUIDED if (s == 1 or k >= 50) else LOITER
                log.write(enc[s].heartbeat_encode(1, 3, 217, mode, 4).pack(enc[s]))
        if k % 10 == 0:  # the service's own heartbeat: not an autopilot's
            log.write(ours.heartbeat_encode(18, 8, 0, 0, 4).pack(ours))
    log.close()
    rep = read_report(path, ORIGIN)
    assert rep.min_pair_distance_m == pytest.approx(((200 - 200) ** 2 + 30**2 + 10**2) ** 0.5,
                                                    abs=0.05)  # fmt: skip
    assert rep.min_pair == (1, 2)
    assert sorted(rep.vehicles) == [1, 2]
    assert rep.vehicles[1].mode_s == {"GUIDED": pytest.approx(20.0)}
    assert rep.vehicles[2].mode_s["LOITER"] == pytest.approx(5.0)
    assert rep.vehicles[2].mode_s["GUIDED"] == pytest.approx(15.0)
    assert all(r == pytest.approx(10.0) for _, r in rep.vehicles[1].rate_hz)
    assert rep.vehicles[2].altitude_band_m == pytest.approx((110.0, 110.0), abs=0.01)
    # counted only while in GUIDED: vehicle 2 is in it from t = 5 s, the closest pass is at 10 s
    only = read_report(path, ORIGIN, only_in="GUIDED")
    assert only.min_pair_distance_m == pytest.approx(rep.min_pair_distance_m, abs=0.05)
    before = read_report(path, ORIGIN, only_in="LOITER")
    assert before.min_pair is None  # vehicle 1 was never in LOITER
