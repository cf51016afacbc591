"""The compiled inner loop equals the numpy one bit for bit."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flight_sim import control, control_compiled
from flight_sim.control import C172X_GAINS, X8_GAINS, AttitudeCommand, Integrators, Measured

pytestmark = pytest.mark.timeout(120)

# Mostly flight-like values, with the edges the loops meet: zero, signed zero, tiny dynamic
# pressure, saturation, NaN and infinities.
_VALUE = st.one_of(
    st.floats(-30.0, 30.0, allow_nan=False),
    st.floats(-1e3, 1e3, allow_nan=False),
    st.sampled_from([0.0, -0.0, 1e-4, -1e-4, np.pi, -np.pi, 0.2, 1.0, 5.0]),
    st.floats(allow_nan=True, allow_infinity=True),
)


def _column(n: int) -> st.SearchStrategy[np.ndarray]:
    return st.lists(_VALUE, min_size=n, max_size=n).map(lambda v: np.array(v, dtype=np.float64))


@st.composite
def _case(draw: st.DrawFn) -> tuple[Measured, AttitudeCommand, Integrators, control.Gains, float]:
    n = draw(st.integers(1, 40))  # past the vector loops' width, with remainders
    col = _column(n)
    meas = Measured(**{f.name: draw(col) for f in fields(Measured)})
    forced = draw(st.one_of(st.just(np.zeros(0, dtype=bool)),
                            st.lists(st.booleans(), min_size=n, max_size=n).map(np.array)))
    rate = draw(st.one_of(st.just(np.zeros(0)), col))
    cmd = AttitudeCommand(roll_rad=draw(col), pitch_rad=draw(col), airspeed_mps=draw(col),
                          climb_mps=draw(col), throttle=draw(col), throttle_forced=forced,
                          airspeed_rate_mps2=rate)  # fmt: skip
    integ = Integrators(draw(col), draw(col), draw(col), draw(col), draw(col))
    gains = draw(st.sampled_from([X8_GAINS, C172X_GAINS]))
    dt = draw(st.sampled_from([1 / 120, 1 / 60, 0.01]))
    return meas, cmd, integ, gains, dt


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal bit for bit, signed zeros included; NaN where NaN (numpy promises no payload)."""
    a, b = np.asarray(a), np.asarray(b)
    both_nan = np.isnan(a) & np.isnan(b)
    return a.shape == b.shape and bool(np.all(both_nan | (a.view(np.int64) == b.view(np.int64))))


@settings(max_examples=400, deadline=None)
@given(_case())
def test_the_compiled_inner_loop_gives_the_numpy_loops_bits(case) -> None:
    meas, cmd, integ, gains, dt = case
    vector = control_compiled.gain_vector(gains)
    with np.errstate(all="ignore"):  # NaN and infinities are drawn on purpose
        s_ref, i_ref = control.inner_loop(meas, cmd, integ, gains, dt)
        s, i = control_compiled.inner_loop(meas, cmd, integ, vector, dt)
    assert _same(s, s_ref)
    for f in fields(Integrators):
        assert _same(getattr(i, f.name), getattr(i_ref, f.name)), f.name


def test_gain_vector_follows_the_gains() -> None:
    # a gain the loop reads changes its output, through the vector
    meas = Measured(**{f.name: np.array([0.1]) for f in fields(Measured)})
    cmd = AttitudeCommand(*(np.array([0.3]) for _ in range(5)))
    integ = Integrators.zeros(1)
    a = control_compiled.inner_loop(meas, cmd, integ, control_compiled.gain_vector(X8_GAINS), 0.01)
    b = control_compiled.inner_loop(meas, cmd, integ, control_compiled.gain_vector(C172X_GAINS),
                                    0.01)  # fmt: skip
    assert not np.array_equal(a[0], b[0])
