import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_guidance.service.link import LinkError, read_signing_key
from swarm_guidance.service.telemetry import PositionFix, VehicleTrack


def fix(p, v, tv, tr):
    return PositionFix(np.asarray(p, float), np.asarray(v, float), tv, tr)


def test_track_takes_plausible_fixes_and_carries_the_frame():
    tr = VehicleTrack(3)
    assert not tr.fresh(0.0, 1.0)
    assert tr.update_position(fix([0, 0, 100], [10, 0, 0], 1.0, 0.0))
    T, _N, B = tr.frame
    np.testing.assert_allclose(T, [1, 0, 0])
    np.testing.assert_allclose(B, [0, 0, 1])
    assert tr.fresh(0.5, 1.0)
    assert not tr.fresh(1.01, 1.0)  # older than the timeout: out of the swarm
    R, _V, u = tr.predicted(0.5)  # dead reckoning with u T
    np.testing.assert_allclose(R, [5, 0, 100])
    assert u == pytest.approx(10.0)


@pytest.mark.parametrize(
    ("p", "v"),
    [
        ([math.nan, 0, 0], [10, 0, 0]),
        ([0, 0, 0], [10, math.inf, 0]),
        ([2e6, 0, 0], [10, 0, 0]),
        ([0, 0, 0], [300, 0, 0]),
        ([0, 0, 5e4], [10, 0, 0]),
    ],
)
def test_nan_and_out_of_range_telemetry_is_rejected_and_counted(p, v):
    tr = VehicleTrack(1)
    assert tr.update_position(fix([0, 0, 100], [10, 0, 0], 1.0, 0.0))
    assert not tr.update_position(fix(p, v, 2.0, 0.1))
    assert tr.counters.rejected_position == 1
    np.testing.assert_allclose(tr.fix.position_m, [0, 0, 100])  # the good fix is kept


def test_late_datagrams_and_bad_airspeed_or_attitude_are_dropped():
    tr = VehicleTrack(1)
    tr.update_position(fix([0, 0, 100], [10, 0, 0], 5.0, 0.0))
    assert not tr.update_position(fix([1, 0, 100], [10, 0, 0], 4.0, 0.1))
    assert tr.counters.out_of_order == 1
    assert not tr.update_airspeed(math.nan, 0.0)
    assert not tr.update_airspeed(-1.0, 0.0)
    assert tr.update_airspeed(12.0, 0.0)
    assert tr.counters.rejected_airspeed == 2
    assert not tr.update_attitude(0.0, math.nan, 0.0)
    assert tr.counters.rejected_attitude == 1


def test_slow_vehicle_has_no_direction_until_it_moves():
    tr = VehicleTrack(1)
    tr.update_position(fix([0, 0, 0], [0.1, 0, 0], 1.0, 0.0))
    assert tr.frame is None
    assert not tr.fresh(0.0, 1.0)  # without a frame it cannot join the swarm


def test_signing_key_file(tmp_path):
    k = tmp_path / "key"
    k.write_text("00" * 31 + "ff\n")
    assert read_signing_key(k) == bytes(31) + b"\xff"
    k.write_text("correct horse battery staple\n")
    import hashlib

    assert read_signing_key(k) == hashlib.sha256(b"correct horse battery staple").digest()
    k.write_text("")
    with pytest.raises(LinkError, match="empty"):
        read_signing_key(k)
    with pytest.raises(LinkError, match="cannot read"):
        read_signing_key(tmp_path / "missing")


def test_a_clock_that_restarts_is_a_reboot_and_the_track_starts_afresh():
    from swarm_guidance.service.telemetry import PositionFix, VehicleTrack

    tr = VehicleTrack(1)
    v = np.array([10.0, 0.0, 0.0])
    for k in range(5):
        assert tr.update_position(PositionFix(np.array([k, 0.0, 100.0]), v, 100.0 + k, k))
    # a datagram one second late: rejected as out of order
    assert not tr.update_position(PositionFix(np.array([0.0, 0, 100]), v, 103.0, 5.0))
    assert tr.counters.out_of_order == 1
    assert tr.counters.reboots == 0
    # the clock restarted: a reboot, taken, and later fixes are taken too
    assert tr.update_position(PositionFix(np.array([9.0, 0, 100]), v, 0.5, 6.0))
    assert tr.counters.reboots == 1
    assert tr.update_position(PositionFix(np.array([10.0, 0, 100]), v, 0.6, 6.1))
    assert tr.fix.vehicle_time_s == 0.6


def test_the_input_rate_is_the_rate_fixes_arrive():
    from swarm_guidance.service.telemetry import PositionFix, VehicleTrack

    tr = VehicleTrack(1)
    v = np.array([10.0, 0.0, 0.0])
    for k in range(41):  # 20 Hz for 2 s
        tr.update_position(PositionFix(np.array([k * 0.5, 0, 100]), v, k * 0.05, k * 0.05))
    assert abs(tr.input_rate_hz(2.0) - 20.0) < 1e-9
    assert tr.input_rate_hz(10.0) == 0.0  # nothing for longer than the window


@settings(max_examples=200, deadline=None)
@given(
    gaps=st.lists(st.sampled_from([0.0, 0.01, 0.04, 0.05, 0.3, 1.7]), min_size=0, max_size=80),
    later=st.floats(0.0, 5.0),
    window=st.floats(0.05, 5.0),
)
def test_the_input_rate_counts_the_fixes_within_the_window(gaps, later, window):
    """Against a count of every kept arrival time inside the window (ties included: equal
    arrival times, and times exactly at the window's start, which do not count)."""
    from swarm_guidance.service.telemetry import RATE_WINDOW_S

    tr = VehicleTrack(1)
    v = np.array([10.0, 0.0, 0.0])
    t = 0.0
    for k, gap in enumerate(gaps):
        t += gap
        assert tr.update_position(PositionFix(np.array([k * 0.5, 0, 100]), v, t, t))
    now = t + later
    kept = list(tr.fix_times_s)
    got = tr.input_rate_hz(now, window)
    w = min(window, RATE_WINDOW_S)
    survivors = [x for x in kept if x > now - RATE_WINDOW_S]
    assert got == sum(1 for x in survivors if x > now - w) / w


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.floats(-89.9, 89.9), st.floats(-179.9, 179.9),
                          st.floats(-400.0, 9000.0)), min_size=1, max_size=40))  # fmt: skip
def test_local_frame_is_pymap3d_to_the_bit_one_point_or_many(points) -> None:
    """LocalFrame.enu gives pymap3d.geodetic2enu's numbers to the last bit, for one point at a
    time and for arrays of points (the service converts a poll's fixes at once)."""
    import pymap3d

    from mission.frames import LocalFrame

    origin = (-35.363261, 149.165230, 584.0)
    lf = LocalFrame(origin)
    lat, lon, alt = (np.array(c) for c in zip(*points, strict=True))
    many = lf.enu(lat, lon, alt)
    for k, (a, b, c) in enumerate(points):
        one = lf.enu(a, b, c)
        ref = pymap3d.geodetic2enu(a, b, c, *origin)
        assert [float(x) for x in one] == [float(x) for x in ref]
        assert [float(x[k]) for x in many] == [float(x) for x in one]
