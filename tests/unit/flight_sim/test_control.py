"""Pure laws of the low-level controller and navigation: signs, bounds, geometry."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from flight_sim import control, nav
from flight_sim.control import X8_GAINS, AttitudeCommand, Integrators, Measured
from flight_sim.rings import ring_start


def level(n: int = 1, v: float = 11.0) -> Measured:
    z = np.zeros(n)
    return Measured(
        roll_rad=z,
        pitch_rad=np.full(n, X8_GAINS.pitch_trim_rad),
        p_rps=z,
        q_rps=z,
        r_rps=z,
        airspeed_mps=np.full(n, v),
        airspeed_rate_mps2=z,
        climb_mps=z,
        beta_rad=z,
        qbar_pa=np.full(n, 0.5 * 1.225 * v * v),
    )


def command(roll: float = 0.0, pitch: float | None = None, v: float = 11.0) -> AttitudeCommand:
    p = X8_GAINS.pitch_trim_rad if pitch is None else pitch
    return AttitudeCommand(
        roll_rad=np.array([roll]),
        pitch_rad=np.array([p]),
        airspeed_mps=np.array([v]),
        climb_mps=np.zeros(1),
        throttle=np.zeros(1),
    )


def test_roll_error_to_the_right_deflects_aileron_to_roll_right() -> None:
    s, _ = control.inner_loop(level(), command(roll=0.3), Integrators.zeros(1), X8_GAINS, 1 / 120)
    assert s[0, 0] * X8_GAINS.aileron_sign > 0


def test_nose_up_error_deflects_elevator_nose_up() -> None:
    s, _ = control.inner_loop(level(), command(pitch=0.3), Integrators.zeros(1), X8_GAINS, 1 / 120)
    assert s[0, 1] * X8_GAINS.elevator_sign > 0


def test_slow_airspeed_opens_the_throttle_beyond_trim() -> None:
    s, _ = control.inner_loop(level(), command(v=15.0), Integrators.zeros(1), X8_GAINS, 1 / 120)
    assert s[0, 3] > X8_GAINS.throttle_trim


def test_gains_fall_with_dynamic_pressure() -> None:
    q = np.array([10.0, 74.0, 300.0])
    k = control.schedule(q, X8_GAINS)
    assert k[0] > k[1] > k[2]
    assert k[1] == pytest.approx(X8_GAINS.qbar_ref_pa / 74.0)


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.float64, (5, 10), elements=st.floats(-50, 50, allow_nan=False)),
    arrays(np.float64, (5, 3), elements=st.floats(-3, 3, allow_nan=False)),
)
def test_surface_commands_are_finite_and_within_travel(meas: np.ndarray, cmd: np.ndarray) -> None:
    m = Measured(*meas.T)
    c = AttitudeCommand(
        roll_rad=cmd[:, 0],
        pitch_rad=cmd[:, 1],
        airspeed_mps=11 + cmd[:, 2],
        climb_mps=cmd[:, 2],
        throttle=np.zeros(5),
    )
    s, integ = control.inner_loop(m, c, Integrators.zeros(5), X8_GAINS, 1 / 120)
    assert np.all(np.isfinite(s))
    assert np.all(np.abs(s[:, :3]) <= 1.0)
    assert np.all((s[:, 3] >= 0.0) & (s[:, 3] <= 1.0))
    assert np.all(np.abs(integ.roll) <= X8_GAINS.integ_limit)


def test_permuting_aircraft_permutes_their_commands() -> None:
    rng = np.random.default_rng(1)
    offsets = [0, 0, 0, 0, 0, 11, 0, 0, 0, 74]
    m = Measured(*(0.2 * rng.normal(size=4) + off for off in offsets))
    c = AttitudeCommand(*(rng.normal(size=4) * 0.2 for _ in range(5)))
    perm = np.array([2, 0, 3, 1])
    s, _ = control.inner_loop(m, c, Integrators.zeros(4), X8_GAINS, 1 / 120)

    mp = Measured(*(np.asarray(f)[perm] for f in m.__dict__.values()))
    cp = AttitudeCommand(*(np.asarray(f)[perm] for f in list(c.__dict__.values())[:5]))
    sp, _ = control.inner_loop(mp, cp, Integrators.zeros(4), X8_GAINS, 1 / 120)
    np.testing.assert_allclose(sp, s[perm])


def test_orbit_course_is_the_tangent_on_the_circle() -> None:
    # On the circle north of the centre: clockwise flies east (90°), counter-clockwise west.
    pos = np.array([[0.0, 100.0], [0.0, 100.0]])
    course = nav.orbit_course(pos, np.zeros((2, 2)), np.full(2, 100.0), np.array([1.0, -1.0]))
    np.testing.assert_allclose(np.degrees(control.wrap_pi(course)), [90.0, -90.0], atol=1e-9)


def test_orbit_course_points_inward_from_far_outside() -> None:
    pos = np.array([[0.0, 10_000.0]])
    c = nav.orbit_course(pos, np.zeros((1, 2)), np.array([100.0]), np.array([1.0]))
    assert abs(control.wrap_pi(c - np.pi)[0]) < np.radians(2.0)


def test_line_course_turns_toward_the_leg() -> None:
    # Leg due north along x = 0; right of it (x > 0) the course turns left (west of north).
    start, end = np.zeros((2, 2)), np.array([[0.0, 1000.0], [0.0, 1000.0]])
    pos = np.array([[50.0, 100.0], [-50.0, 100.0]])
    c = control.wrap_pi(nav.line_course(pos, start, end))
    assert c[0] < 0 < c[1]


def test_course_to_roll_is_limited_and_signed() -> None:
    lim = np.full(2, np.radians(30.0))
    r = control.course_to_roll(np.array([1.0, -1.0]), np.zeros(2), np.zeros(2), lim, X8_GAINS)
    np.testing.assert_allclose(r, [np.radians(30.0), -np.radians(30.0)])


def test_ring_start_lays_aircraft_tangent_counter_clockwise() -> None:
    rs = ring_start(20, 11.0)
    r = np.hypot(rs.pos_enu_m[:, 0], rs.pos_enu_m[:, 1])
    np.testing.assert_allclose(r[:15], 60.0)
    np.testing.assert_allclose(r[15:], 100.0)
    # Velocity direction is perpendicular to the radius and turns counter-clockwise.
    vel = np.column_stack([np.sin(rs.course_rad), np.cos(rs.course_rad)])
    cross = rs.pos_enu_m[:, 0] * vel[:, 1] - rs.pos_enu_m[:, 1] * vel[:, 0]
    np.testing.assert_allclose((rs.pos_enu_m[:, :2] * vel).sum(axis=1), 0.0, atol=1e-9)
    assert np.all(cross > 0)
    assert np.all(rs.direction == -1.0)


# --------------------------------------------------------------------------------- altitude
def run_demand(
    target: float, seconds: float, sat_climb: bool = False, sat_sink: bool = False,
    start: float = 0.0, dt: float = 0.025,
) -> tuple[control.HeightDemand, float]:  # fmt: skip
    hd = control.HeightDemand.at([start])
    rate = np.zeros(1)
    for _ in range(round(seconds / dt)):
        hd, rate = control.height_demand(
            np.array([target]), hd, np.array([sat_climb]), np.array([sat_sink]), X8_GAINS, dt
        )
    return hd, float(rate[0])


def test_the_altitude_target_is_rate_limited_at_the_climb_and_sink_limits() -> None:
    hd, _ = run_demand(30.0, 1.0)
    assert hd.limited_m[0] == pytest.approx(X8_GAINS.climb_max_mps * 1.0)
    hd, _ = run_demand(-30.0, 2.0)
    assert hd.limited_m[0] == pytest.approx(-X8_GAINS.sink_max_mps * 2.0)
    assert hd.demand_m[0] > hd.limited_m[0]  # the demand lags behind


def test_the_height_demand_lags_the_limited_target_and_its_rate_is_the_lags() -> None:
    dt, tc = 0.025, X8_GAINS.hdem_tconst_s
    hd0 = control.HeightDemand(np.array([2.0]), np.array([0.5]), np.ones(1), np.ones(1))
    hd, rate = control.height_demand(np.array([2.0]), hd0, np.zeros(1, bool), np.zeros(1, bool),
                                     X8_GAINS, dt)  # fmt: skip
    coef = dt / (dt + tc)
    assert hd.demand_m[0] == pytest.approx(2.0 * coef + 0.5 * (1 - coef))
    assert rate[0] == pytest.approx((2.0 - 0.5) / tc)
    hd, rate = run_demand(10.0, 40.0)  # long after: at the target, at rest
    assert hd.demand_m[0] == pytest.approx(10.0, abs=1e-3)
    assert rate == pytest.approx(0.0, abs=1e-3)


def test_climb_command_is_the_demands_rate_plus_the_error_over_the_time_constant() -> None:
    climb = control.height_to_climb(np.array([105.0]), np.array([0.5]), np.array([100.0]),
                                    X8_GAINS)  # fmt: skip
    assert climb[0] == pytest.approx(0.5 + 5.0 / X8_GAINS.tecs_time_const_s)
    far = control.height_to_climb(np.array([200.0, 0.0]), np.zeros(2), np.array([0.0, 200.0]),
                                  X8_GAINS)  # fmt: skip
    assert far.tolist() == [X8_GAINS.climb_max_mps, -X8_GAINS.sink_max_mps]


def test_the_limit_shrinks_while_the_aircraft_cannot_follow_and_comes_back() -> None:
    tc = X8_GAINS.hdem_tconst_s
    hd, _ = run_demand(30.0, tc, sat_climb=True)
    assert hd.climb_scale[0] == pytest.approx(np.exp(-1.0), rel=0.02)
    assert hd.sink_scale[0] == 1.0
    hd, _ = run_demand(-30.0, 2 * tc, sat_sink=True)
    assert hd.sink_scale[0] == pytest.approx(np.exp(-2.0), rel=0.03)
    # Saturated the other way (descending with the throttle at full) shrinks nothing.
    hd, _ = run_demand(-30.0, tc, sat_climb=True)
    assert (hd.climb_scale[0], hd.sink_scale[0]) == pytest.approx((1.0, 1.0))
    reset = hd.reset_where(np.array([True]), np.array([7.0]))
    assert (reset.limited_m[0], reset.demand_m[0], reset.climb_scale[0]) == (7.0, 7.0, 1.0)
