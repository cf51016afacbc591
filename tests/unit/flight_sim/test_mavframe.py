"""The streamed telemetry's frames and MAVLink units: the bytes and integers of the
per-message path (pymavlink's pack, ``_ck`` on each value)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flight_sim.mavlink_endpoint import _ck, _telemetry_row, _telemetry_rows
from flight_sim.sim import AircraftState
from mission.mavwire import frame_plan

f32 = st.floats(width=32, allow_nan=False)
u32 = st.integers(0, 2**32 - 1)
i32 = st.integers(-(2**31), 2**31 - 1)
i16 = st.integers(-32768, 32767)
u16 = st.integers(0, 65535)

CASES = {
    "GLOBAL_POSITION_INT": (
        frame_plan(mavlink.MAVLink_global_position_int_message),
        mavlink.MAVLink_global_position_int_message,
        st.tuples(u32, i32, i32, i32, i32, i16, i16, i16, u16),
    ),
    "ATTITUDE": (
        frame_plan(mavlink.MAVLink_attitude_message),
        mavlink.MAVLink_attitude_message,
        st.tuples(u32, f32, f32, f32, f32, f32, f32),
    ),
    "VFR_HUD": (
        frame_plan(mavlink.MAVLink_vfr_hud_message),
        mavlink.MAVLink_vfr_hud_message,
        st.tuples(f32, f32, f32, f32, st.integers(-32768, 32767), u16),
    ),
}


def _mav(signed: bool, seq: int, src: int, ts: int):
    m = mavlink.MAVLink(None, srcSystem=src, srcComponent=1)
    m.seq = seq
    if signed:
        m.signing.secret_key = bytes(range(32))
        m.signing.sign_outgoing = True
        m.signing.link_id = 1
        m.signing.timestamp = ts
    return m


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from(sorted(CASES)),
    st.data(),
    st.booleans(),
    st.integers(0, 255),
    st.integers(1, 255),
    st.integers(0, 2**48),
)
def test_a_plan_frames_what_pymavlink_packs(name, data, signed, seq, src, ts):
    plan, cls, values = CASES[name]
    wire = data.draw(values)
    ours, theirs = _mav(signed, seq, src, ts), _mav(signed, seq, src, ts)
    # the wire order is the ordered field names'; the constructor takes the field names'
    fields = dict(zip(cls.ordered_fieldnames, wire, strict=True))
    msg = cls(*(fields[f] for f in cls.fieldnames))
    assert plan.frame(ours, wire) == msg.pack(theirs)
    assert ours.signing.timestamp == theirs.signing.timestamp


@settings(max_examples=200, deadline=None)
@given(u32, st.lists(f32, min_size=4, max_size=4), f32, st.booleans(), st.integers(0, 255))
def test_attitude_target_with_its_quaternion_in_line_frames_as_pymavlink(t, q, thr, signed, seq):
    ours, theirs = _mav(signed, seq, 7, 10**9), _mav(signed, seq, 7, 10**9)
    want = theirs.attitude_target_encode(t, 0b111, q, 0.0, 0.0, 0.0, thr).pack(theirs)
    plan = frame_plan(mavlink.MAVLink_attitude_target_message)
    assert plan.frame(ours, (t, *q, 0.0, 0.0, 0.0, thr, 0b111)) == want


def _state(x: np.ndarray) -> AircraftState:
    """An AircraftState of ``x`` (n, 16): position, velocity, lat, lon, alt, attitude, rates,
    airspeed (throttle a tenth of it)."""
    return AircraftState(
        time_s=1.0, pos_enu_m=x[:, 0:3], vel_enu_mps=x[:, 3:6], lat_deg=x[:, 6],
        lon_deg=x[:, 7], alt_m=x[:, 8], roll_rad=x[:, 9], pitch_rad=x[:, 10],
        yaw_rad=x[:, 11], p_rps=x[:, 12], q_rps=x[:, 13], r_rps=x[:, 14],
        airspeed_mps=x[:, 15], throttle=x[:, 15] / 10.0,
    )  # fmt: skip


class _Sim:
    def __init__(self, state: AircraftState, serviced_rows: slice | None = None) -> None:
        self._state = state
        self.serviced_rows = serviced_rows

    def state(self) -> AircraftState:
        return self._state


values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-400.0, 400.0),
    st.sampled_from([0.5, 1.5, -2.5, 0.005, 0.015, 327.675, -327.685, 2**31 - 0.5]),
)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 6).flatmap(lambda n: arrays(np.float64, (n, 16), elements=values)))
def test_the_telemetry_table_holds_the_integers_and_floats_of_each_value_taken_alone(x):
    n = x.shape[0]
    state = _state(x)
    rows = _telemetry_rows(state, 0, n)
    i32_ = 2**31 - 1
    for i in range(n):
        e, nn, u = state.vel_enu_mps[i].tolist()
        yaw = float(state.yaw_rad[i])
        yaw_deg = math.degrees(yaw) % 360.0
        lat, lon, alt = float(state.lat_deg[i]), float(state.lon_deg[i]), float(state.alt_m[i])
        up, thr = float(state.pos_enu_m[i, 2]), float(state.throttle[i])
        want_ints = (
            _ck(lat * 1e7, -i32_ - 1, i32_), _ck(lon * 1e7, -i32_ - 1, i32_),
            _ck(alt * 1000.0, -i32_ - 1, i32_), _ck(up * 1000.0, -i32_ - 1, i32_),
            _ck(nn * 100, -32768, 32767), _ck(e * 100, -32768, 32767),
            _ck(-u * 100, -32768, 32767), _ck(yaw_deg * 100, 0, 35999), _ck(yaw_deg, 0, 359),
            _ck(thr * 100.0, 0, 100),
        )  # fmt: skip
        got = rows[i]
        assert tuple(got[:10]) == want_ints
        assert all(type(v) is int for v in got[:10])
        want_floats = (e, nn, u, yaw, state.roll_rad[i], state.pitch_rad[i], state.p_rps[i],
                       state.q_rps[i], state.r_rps[i], state.airspeed_mps[i], alt, thr)  # fmt: skip
        np.testing.assert_array_equal(np.array(got[10:]), np.array(want_floats, dtype=float))
        assert all(type(v) is float for v in got[10:])


@settings(max_examples=100, deadline=None)
@given(st.integers(2, 8).flatmap(lambda n: st.tuples(
    arrays(np.float64, (n, 16), elements=values), st.integers(0, n - 1),
    st.integers(1, n), st.integers(0, n - 1))))  # fmt: skip
def test_a_table_of_the_serviced_rows_holds_what_the_table_of_all_holds(case):
    # A block's endpoints take their rows from a table of the block only: the same
    # integers and floats, bit for bit, as from the table of every aircraft; an aircraft
    # outside the serviced rows gets its row all the same.
    x, lo, length, index = case
    n = x.shape[0]
    hi = min(lo + length, n)
    state = _state(x)
    every = _telemetry_rows(state, 0, n)
    part = _telemetry_rows(state, lo, hi)
    assert len(part) == hi - lo
    for k, row in enumerate(part):
        want = every[lo + k]
        np.testing.assert_array_equal(np.array(row, dtype=float), np.array(want, dtype=float))
        assert [type(v) for v in row] == [type(v) for v in want]
    sim = _Sim(state, slice(lo, hi))
    for i in (index, *range(lo, hi)):
        np.testing.assert_array_equal(np.array(_telemetry_row(sim, i), dtype=float),
                                      np.array(every[i], dtype=float))  # fmt: skip
