"""(a, r, q) to setpoints: hand-worked signs and magnitudes, and limits as properties."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_guidance.errors import ParameterError
from swarm_guidance.service.frames import initial_frame, parallel_transport
from swarm_guidance.service.setpoints import G, VehicleLimits, bank_and_load, compute_setpoints
from swarm_guidance.state import orthonormalise

LEVEL_EAST = (np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]), np.array([[0, 0, 1.0]]))


def one(x):
    return np.array([float(x)])


def test_level_turn_bank_matches_atan_ur_over_g():
    T, N, B = LEVEL_EAST
    bank, load = bank_and_load(one(0), one(0.2), one(0), T, N, B, one(20.0))
    # docs/design/flight.md §2: u = 20 m/s, r = 0.2 rad/s -> 22.2 deg; r > 0 turns left (towards N)
    assert math.degrees(bank[0]) == pytest.approx(-22.2, abs=0.05)
    assert bank[0] == pytest.approx(-math.atan(20 * 0.2 / G))
    assert load[0] == pytest.approx(math.hypot(1.0, 20 * 0.2 / G))
    bank_r, _ = bank_and_load(one(0), one(-0.2), one(0), T, N, B, one(20.0))
    assert bank_r[0] == pytest.approx(-bank[0])  # right turn, right wing down


def test_straight_and_level_needs_one_g_and_no_bank():
    T, N, B = LEVEL_EAST
    bank, load = bank_and_load(one(1.5), one(0), one(0), T, N, B, one(15.0))
    assert bank[0] == pytest.approx(0.0)
    assert load[0] == pytest.approx(1.0)  # forward acceleration is thrust, not lift
    _, load_up = bank_and_load(one(0), one(0), one(0.3), T, N, B, one(15.0))
    assert load_up[0] == pytest.approx(1 + 15 * 0.3 / G)  # pull-up adds lift


def test_setpoints_are_limited():
    T, N, B = LEVEL_EAST
    lim = VehicleLimits(max_bank_deg=30.0, max_load_factor=3.0)
    sp = compute_setpoints(one(50), one(5.0), one(3.0), T, N, B, one(15), np.array([[0, 0, 100.0]]),
                           one(15), lim)  # fmt: skip
    assert sp.bank_rad[0] == pytest.approx(-math.radians(30))
    assert sp.airspeed_mps[0] == lim.max_airspeed_mps
    assert sp.pitch_rad[0] == pytest.approx(math.radians(lim.max_pitch_deg))
    assert sp.climb_mps[0] <= lim.max_climb_mps
    assert sp.valid[0]


def test_load_factor_limit_caps_bank():
    lim = VehicleLimits(max_bank_deg=80.0, max_load_factor=2.0)  # n = 2 allows 60 deg
    T, N, B = LEVEL_EAST
    sp = compute_setpoints(one(0), one(2.0), one(0), T, N, B, one(20), np.array([[0, 0, 100.0]]),
                           one(20), lim)  # fmt: skip
    assert abs(sp.bank_rad[0]) == pytest.approx(math.radians(60.0))


def test_altitude_floor_and_non_finite_input():
    T, N, B = LEVEL_EAST
    lim = VehicleLimits(min_altitude_m=50.0)
    R = np.array([[0, 0, 20.0], [0, 0, 100.0]])
    T2, N2, B2 = (np.repeat(v, 2, axis=0) for v in (T, N, B))
    sp = compute_setpoints(np.zeros(2), np.zeros(2), np.array([-2.0, np.nan]), T2, N2, B2,
                           np.full(2, 15.0), R, np.full(2, 15.0), lim)  # fmt: skip
    assert sp.altitude_m[0] >= 50.0
    assert sp.climb_mps[0] >= 0.0  # below the floor: never descend
    assert sp.valid.tolist() == [True, False]
    assert all(np.isfinite(getattr(sp, f)).all() for f in ("bank_rad", "pitch_rad", "climb_mps"))


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.float64, (8, 3), elements=st.floats(-50, 50)),
    arrays(np.float64, (8, 3), elements=st.floats(-1, 1)),
    arrays(np.float64, (8, 3), elements=st.floats(-1, 1)),
    st.floats(5, 30),
)
def test_setpoints_never_exceed_limits(ctl, t, n, speed):
    rng_T = t + np.array([1e-3, 0, 0])
    T, N, B = orthonormalise(rng_T, n + np.array([0, 1e-3, 1e-4]))
    if not (np.all(np.isfinite(T)) and np.all(np.isfinite(N))):
        return
    lim = VehicleLimits()
    u = np.full(8, speed)
    R = np.zeros((8, 3))
    sp = compute_setpoints(ctl[:, 0], ctl[:, 1], ctl[:, 2], T, N, B, u, R, u, lim)
    assert np.all(np.abs(sp.bank_rad) <= math.radians(lim.max_bank_deg) + 1e-12)
    assert np.all(sp.load_factor <= lim.max_load_factor)
    assert np.all(
        (sp.airspeed_mps >= lim.min_airspeed_mps) & (sp.airspeed_mps <= lim.max_airspeed_mps)
    )
    assert np.all(sp.pitch_rad <= math.radians(lim.max_pitch_deg) + 1e-12)
    assert np.all(sp.pitch_rad >= math.radians(lim.min_pitch_deg) - 1e-12)
    assert np.all((sp.climb_mps <= lim.max_climb_mps) & (sp.climb_mps >= -lim.max_sink_mps))
    assert np.all((sp.altitude_m >= lim.min_altitude_m) & (sp.altitude_m <= lim.max_altitude_m))


def test_yaw_rate_limit_from_bank_limit():
    lim = VehicleLimits(max_bank_deg=45.0)
    assert lim.yaw_rate_limit(10.0) == pytest.approx(G / 10.0)
    with pytest.raises(ParameterError, match="max_bank_deg"):
        VehicleLimits(max_bank_deg=95.0)


def test_initial_frame_and_parallel_transport():
    T = np.array([[0.0, 1.0, 0.0]])  # flying north
    T0, N0, B0 = initial_frame(T)
    np.testing.assert_allclose(B0, [[0, 0, 1]])
    np.testing.assert_allclose(N0, [[-1, 0, 0]])  # N = up x T: to the left (west)
    # a climb: rotation about N takes T up, N stays, B tilts back
    Tc = np.array([[0.0, math.cos(0.3), math.sin(0.3)]])
    _T1, N1, B1 = parallel_transport(T0, N0, B0, Tc)
    np.testing.assert_allclose(N1, N0, atol=1e-12)
    np.testing.assert_allclose(B1, [[0, -math.sin(0.3), math.cos(0.3)]], atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, (5, 3), elements=st.floats(-1, 1)),
       arrays(np.float64, (5, 3), elements=st.floats(-1, 1)))  # fmt: skip
def test_parallel_transport_keeps_frames_orthonormal_and_is_minimal(a, b):
    a = a + np.array([1e-3, 2e-3, 0])
    b = b + np.array([0, 1e-3, 3e-3])
    T0, N0, B0 = initial_frame(a)
    T1, N1, B1 = parallel_transport(T0, N0, B0, b)
    F = np.stack([T1, N1, B1], axis=1)
    np.testing.assert_allclose(F @ F.transpose(0, 2, 1), np.broadcast_to(np.eye(3), F.shape),
                               atol=1e-9)  # fmt: skip
    # the smallest rotation leaves the axis T0 x T1 fixed: components of N, B along it kept
    k = np.cross(T0, T1)
    nk = np.linalg.norm(k, axis=1)
    ok = nk > 1e-6
    kh = k[ok] / nk[ok, None]
    np.testing.assert_allclose(np.sum(N1[ok] * kh, 1), np.sum(N0[ok] * kh, 1), atol=1e-9)
    np.testing.assert_allclose(np.sum(B1[ok] * kh, 1), np.sum(B0[ok] * kh, 1), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, (1, 3), elements=st.floats(-1, 1)),
       arrays(np.float64, (1, 3), elements=st.floats(-1, 1)))  # fmt: skip
def test_single_frame_transport_equals_the_vectorised_one(a, b):
    from swarm_guidance.service.frames import transport_one

    a = a + np.array([1e-3, 2e-3, 0])
    b = b + np.array([0, 1e-3, 3e-3])
    T0, N0, B0 = initial_frame(a)
    want = parallel_transport(T0, N0, B0, b)
    got = transport_one((T0[0], N0[0], B0[0]), b[0])
    for w, g_ in zip(want, got, strict=True):
        np.testing.assert_allclose(g_, w[0], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.integers(0, 2**32 - 1), st.booleans())
def test_compiled_setpoints_equal_compute_setpoints(n, seed, spoil):
    """kernel_setpoints (the service's per-tick path) gives compute_setpoints' Setpoints,
    limits and validity included; a non-finite input makes that vehicle invalid in both."""
    from swarm_guidance.kernel import kernel_setpoints

    rng = np.random.default_rng(seed)
    T0 = rng.normal(size=(n, 3))
    T0[:, 2] *= 0.3
    T, N, B = initial_frame(T0 / np.linalg.norm(T0, axis=1, keepdims=True))
    a, r, q = rng.normal(0, 4, n), rng.normal(0, 0.5, n), rng.normal(0, 0.5, n)
    u = rng.uniform(8, 25, n)
    R = rng.uniform(-100, 500, (n, 3))  # below the floor and above the ceiling too
    air = u + rng.normal(0, 1, n)
    if spoil:
        a[rng.integers(n)] = np.nan
        R[rng.integers(n), 1] = np.inf
    lim = VehicleLimits(max_bank_deg=float(rng.uniform(20, 70)),
                        max_load_factor=float(rng.uniform(1.2, 4)))  # fmt: skip
    want = compute_setpoints(a, r, q, T, N, B, u, R, air, lim)
    got = kernel_setpoints(a, r, q, T, N, B, u, R, air, lim)
    np.testing.assert_array_equal(got.valid, want.valid)
    for key in ("bank_rad", "pitch_rad", "load_factor", "airspeed_mps", "climb_mps",
                "altitude_m", "flight_path_rad", "course_rad"):  # fmt: skip
        np.testing.assert_allclose(getattr(got, key), getattr(want, key), rtol=1e-12,
                                   atol=1e-12, err_msg=key)  # fmt: skip


def test_the_altitude_target_follows_the_commanded_climb_not_the_aircraft():
    from swarm_guidance.service.setpoints import VehicleLimits, integrate_altitude

    lim = VehicleLimits(min_altitude_m=30.0, max_altitude_m=400.0)
    # a new target starts where the aircraft is; then it moves by the climb only
    t = integrate_altitude(np.array([np.nan]), np.array([100.0]), np.array([2.0]),
                           np.array([0.5]), lim, 40.0)  # fmt: skip
    assert t[0] == pytest.approx(101.0)
    # the aircraft sank 10 m below: the target holds (no re-basing on the aircraft)
    t = integrate_altitude(np.array([120.0]), np.array([110.0]), np.array([0.0]),
                           np.array([0.05]), lim, 40.0)  # fmt: skip
    assert t[0] == pytest.approx(120.0)
    # leash: a target 60 m away from an aircraft that cannot follow is kept 40 m away
    t = integrate_altitude(np.array([170.0]), np.array([110.0]), np.array([0.0]),
                           np.array([0.05]), lim, 40.0)  # fmt: skip
    assert t[0] == pytest.approx(150.0)
    # floor and ceiling
    t = integrate_altitude(np.array([31.0, 399.0]), np.array([35.0, 395.0]),
                           np.array([-4.0, 4.0]), np.array([1.0, 1.0]), lim, 40.0)  # fmt: skip
    assert t.tolist() == [30.0, 400.0]
