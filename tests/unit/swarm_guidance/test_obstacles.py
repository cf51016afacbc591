"""Obstacles (aircraft not under command): repelled by the APF's repulsive part only, in the
reference law and in the compiled kernel alike."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_guidance import control
from swarm_guidance.control import (
    compute_controls,
    control_terms_dense,
    finite_obstacles,
    neighbour_weight,
    obstacle_pairs,
)
from swarm_guidance.kernel import kernel_controls
from swarm_guidance.params import (
    APF,
    CONSENSUS,
    DAMPING,
    TARGET,
    ControllerParams,
    Extensions,
    Gains,
)

from ..kernel.test_kernel import controller_cases
from .helpers import agents, only, params
from .test_control import FAR, g_hand, random_state

KEYS = ("a", "r", "q", "terms_a", "terms_r", "terms_q")
NONE = np.zeros(1, dtype=bool)  # one agent, not informed


def _equal(x, y) -> None:
    for k in (*KEYS, "degree"):
        np.testing.assert_array_equal(getattr(x, k), getattr(y, k), err_msg=k)
    np.testing.assert_array_equal(x.pairs, y.pairs)


def _close(x, y, rtol=1e-10, atol=1e-12) -> None:
    for k in KEYS:
        np.testing.assert_allclose(getattr(x, k), getattr(y, k), rtol=rtol, atol=atol, err_msg=k)


# ------------------------------------------------------------------ hand-worked cases


def test_g_inside_the_separation_by_hand():
    # b = 2 exp(18^2 / 50), so g(10) = 20 - 20 exp((324 - 64) / 50) = 20 (1 - e^5.2)
    assert g_hand(10.0) == pytest.approx(20.0 * (1.0 - math.exp(5.2)))
    assert g_hand(10.0) == pytest.approx(-3605.44, abs=0.01)


def test_obstacle_ahead_inside_the_separation_brakes():
    # One agent heading +x, an obstacle 10 m ahead. Obstacle gain as for a swarm member:
    # N + m = 2, L_ii + M_i = 1: scale 1/1 (1 - 1/3) = 2/3. Rhat_io . T = -1, so
    # a_apf = -kp1 (2/3) g(10) (-1) = 0.1 (2/3) g(10) = -240.36 m/s^2.
    s = agents([[0, 0, 0]], [0], [10.0])
    c = compute_controls(s, FAR, NONE, params(**only(kp1=0.1)), obstacles_m=[[10.0, 0, 0]])
    assert c.terms_a[0, APF] == pytest.approx(0.1 * (2 / 3) * g_hand(10.0))
    assert c.terms_a[0, APF] == pytest.approx(-240.363, abs=1e-3)
    assert c.a[0] == c.terms_a[0, APF]
    assert c.terms_r[0, APF] == 0.0  # straight ahead: no turn
    assert c.degree.tolist() == [0.0]  # an obstacle is not a neighbour
    assert c.pairs.shape == (0, 2)


def test_obstacle_abeam_on_the_left_turns_the_agent_right():
    # Heading +x, N = +y; obstacle 10 m to the left: Rhat_io . N = -1, r = 0.006 (2/3) g(10) < 0
    s = agents([[0, 0, 0]], [0], [10.0])
    c = compute_controls(s, FAR, NONE, params(**only(kp2=0.006)), obstacles_m=[[0, 10.0, 0]])
    assert c.terms_r[0, APF] == pytest.approx(0.006 * (2 / 3) * g_hand(10.0))
    assert c.r[0] < 0  # away from the obstacle
    s_right = agents([[0, 0, 0]], [0], [10.0])
    c_right = compute_controls(
        s_right, FAR, NONE, params(**only(kp2=0.006)), obstacles_m=[[0, -10.0, 0]]
    )
    assert c_right.r[0] == pytest.approx(-c.r[0])


def test_obstacle_above_pitches_the_agent_down_in_3d():
    s = agents([[0, 0, 100.0]], [0], [10.0])
    c = compute_controls(s, FAR, NONE, params("3d", **only(kp3=0.01)), obstacles_m=[[0, 0, 110.0]])
    assert c.terms_q[0, APF] == pytest.approx(0.01 * (2 / 3) * g_hand(10.0))
    assert c.q[0] < 0


@pytest.mark.parametrize(
    "where",
    [[50.0, 0, 0], [0, 149.0, 0], [150.0, 0, 0], [150.001, 0, 0], [0, 1e4, 0]],
    ids=["beyond-r_sep", "near-r_sen", "at-r_sen", "outside-r_sen", "far"],
)
def test_an_obstacle_that_does_not_repel_has_no_effect(where):
    # Beyond r_sep g > 0 (it would attract): no effect; outside r_sen: not sensed at all.
    s = agents([[0, 0, 0]], [40], [12.0])
    p = params(kp1=0.5, kp2=0.05)
    _equal(
        compute_controls(s, FAR, NONE, p, obstacles_m=[where]), compute_controls(s, FAR, NONE, p)
    )


def test_obstacles_in_range_count_in_the_obstacle_gain_even_when_they_do_not_repel():
    # One obstacle at 10 m plus one at 50 m (in range, beyond r_sep): N + m = 3, L + M = 2,
    # scale = 1/2 (1 - 2/4) = 1/4. With the second outside r_sen instead: L + M = 1, scale
    # = 1/2 (1 - 1/4) = 3/8.
    s = agents([[0, 0, 0]], [0], [10.0])
    p = params(**only(kp1=0.1))
    near = compute_controls(s, FAR, NONE, p, obstacles_m=[[10.0, 0, 0], [0, 50.0, 0]])
    out = compute_controls(s, FAR, NONE, p, obstacles_m=[[10.0, 0, 0], [0, 500.0, 0]])
    assert near.terms_a[0, APF] == pytest.approx(0.1 * (1 / 4) * g_hand(10.0))
    assert out.terms_a[0, APF] == pytest.approx(0.1 * (3 / 8) * g_hand(10.0))


def test_agent_part_keeps_its_scale_and_other_terms_are_unaffected():
    # Two guided agents 30 m apart along +x, an obstacle 12 m to the left of agent 1 only
    # (agent 2 is sqrt(30^2 + 12^2) = 32.3 m from it: in range, beyond r_sep).
    s = agents([[0, 0, 0], [30.0, 0, 0]], [0, 90], [10.0, 14.0])
    inf = np.array([True, False])
    wp = np.array([300.0, 200.0, 0.0])
    p = params()  # every 2D gain of 2D run 1
    plain = compute_controls(s, wp, inf, p)
    c = compute_controls(s, wp, inf, p, obstacles_m=[[0, 12.0, 0]])
    for key in ("terms_a", "terms_r"):
        got, ref = getattr(c, key), getattr(plain, key)
        np.testing.assert_array_equal(got[:, [CONSENSUS, TARGET, DAMPING]],
                                      ref[:, [CONSENSUS, TARGET, DAMPING]])  # fmt: skip
    np.testing.assert_array_equal(c.degree, plain.degree)
    np.testing.assert_array_equal(c.pairs, plain.pairs)
    # N + m = 3 and L_11 + M_1 = 2: scale 1/2 (1 - 2/4) = 1/4 for the obstacle's part;
    # Rhat_io = (0, -1, 0): along -N_1 for agent 1 (heading +x).
    extra_r = -0.006 * (1 / 4) * g_hand(12.0) * -1.0
    assert c.terms_r[0, APF] - plain.terms_r[0, APF] == pytest.approx(extra_r)
    assert c.terms_a[0, APF] == pytest.approx(plain.terms_a[0, APF])  # abeam: no braking
    np.testing.assert_array_equal(c.terms_a[1], plain.terms_a[1])  # beyond r_sep for agent 2
    np.testing.assert_array_equal(c.terms_r[1], plain.terms_r[1])


def test_obstacles_are_followed_in_neither_speed_nor_heading():
    # Nothing about an obstacle but its position enters the law: no consensus with it.
    s = agents([[0, 0, 0]], [0], [10.0])
    p = params(**only(kc1=5.0, kc2=6.0))
    c = compute_controls(s, FAR, NONE, p, obstacles_m=[[0, 30.0, 0]])
    assert c.a[0] == 0.0
    assert c.r[0] == 0.0


# ------------------------------------------------------------------ no obstacles: the plain law


@pytest.mark.parametrize("method", ["auto", "direct", "tree", "dense"])
@pytest.mark.parametrize("model", ["2d", "3d"])
def test_none_empty_and_far_obstacles_give_exactly_the_plain_law(method, model):
    rng = np.random.default_rng(3)
    s = random_state(12, rng)
    inf = rng.random(12) < 0.5
    p = params(model=model, scheme="pre", kc3=4.0, kp3=0.003, ko3=0.001)
    wp = np.array([300.0, 200.0, 50.0])
    plain = compute_controls(s, wp, inf, p, neighbour_method=method)
    for obs in (None, np.empty((0, 3)), np.array([]), [[1e5, 1e5, 0.0]],
                [[np.nan, 0, 0], [0, np.inf, 0]]):  # fmt: skip
        _equal(compute_controls(s, wp, inf, p, neighbour_method=method, obstacles_m=obs), plain)
        _equal(kernel_controls(s, wp, inf, p, neighbour_method=method, obstacles_m=obs),
               kernel_controls(s, wp, inf, p, neighbour_method=method))  # fmt: skip


def test_non_finite_obstacles_are_ignored_and_bad_shapes_refused():
    obs = np.array([[10.0, 0, 0], [np.nan, 0, 0], [0, -np.inf, 3.0]])
    np.testing.assert_array_equal(finite_obstacles(obs), [[10.0, 0, 0]])
    assert finite_obstacles(None).shape == (0, 3)
    s = agents([[0, 0, 0]], [0], [10.0])
    p = params(**only(kp1=0.1, kp2=0.006))
    one = compute_controls(s, FAR, NONE, p, obstacles_m=obs[:1])
    _equal(compute_controls(s, FAR, NONE, p, obstacles_m=obs), one)
    _equal(kernel_controls(s, FAR, NONE, p, obstacles_m=obs),
           kernel_controls(s, FAR, NONE, p, obstacles_m=obs[:1]))  # fmt: skip
    for bad in ([1.0, 2.0, 3.0], np.zeros((2, 2)), np.zeros((1, 2, 3))):
        with pytest.raises(ValueError, match=r"\(m, 3\)"):
            compute_controls(s, FAR, NONE, p, obstacles_m=bad)
        with pytest.raises(ValueError, match=r"\(m, 3\)"):
            kernel_controls(s, FAR, NONE, p, obstacles_m=bad)


# ------------------------------------------------------------------ the §10 extensions


def _ext(**ext) -> ControllerParams:
    return ControllerParams(gains=Gains(**only(kp1=0.1, kp2=0.006)), extensions=Extensions(**ext))


def test_deadband_applies_to_obstacles():
    s = agents([[0, 0, 0]], [0], [10.0])
    for d, zero in ((19.0, True), (17.0, False)):
        c = compute_controls(s, FAR, NONE, _ext(apf_deadband_m=2.0), obstacles_m=[[d, 0, 0]])
        assert (c.terms_a[0, APF] == 0.0) == zero


def test_smooth_weights_apply_to_obstacles():
    s = agents([[0, 0, 0]], [0], [10.0])
    band = 140.0  # the weight falls from 1 at 10 m to 0 at 150 m
    c = compute_controls(s, FAR, NONE, _ext(smooth_band_m=band), obstacles_m=[[15.0, 0, 0]])
    w = neighbour_weight(np.array([15.0]), 150.0, band)[0]
    assert 0.9 < w < 1.0
    assert c.terms_a[0, APF] == pytest.approx(0.1 * (2 / 3) * g_hand(15.0) * w)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 20), st.integers(0, 12), st.integers(0, 2**32 - 1))
def test_edge_list_and_dense_laws_agree_on_obstacles_with_extensions_on(n, m, seed):
    rng = np.random.default_rng(seed)
    s = random_state(n, rng, spread=60.0)
    obs = rng.uniform(-80.0, 80.0, (m, 3))
    inf = rng.random(n) < 0.5
    p = ControllerParams(
        gains=Gains(**only(kc1=1.0, kc2=1.0, kp1=0.1, kp2=0.01, kc3=1.0, kp3=0.01)),
        model="3d",
        extensions=Extensions(smooth_band_m=30.0, apf_deadband_m=1.5, altitude_gain=0.02),
    )
    wp = np.array([100.0, -50.0, 20.0])
    c = compute_controls(s, wp, inf, p, obstacles_m=obs)
    ta, tr, tq = control_terms_dense(s, wp, inf, p, obs)
    np.testing.assert_allclose(c.terms_a, ta, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(c.terms_r, tr, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(c.terms_q, tq, rtol=1e-10, atol=1e-9)


# ------------------------------------------------------------------ kernel = reference


@st.composite
def cases_with_obstacles(draw: st.DrawFn):
    state, target, informed, params = draw(controller_cases())
    m = draw(st.integers(1, 12))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    r_sen = params.agent.sensing_range
    # Obstacles near agents, about half within 15 m (inside r_sep) of one, the rest within
    # r_sen; in the plane of a 2D swarm; sometimes one with a non-finite coordinate.
    reach = rng.choice([15.0, r_sen], (m, 1))
    near = state.R[rng.integers(0, state.n_agents, m)] + rng.uniform(-1.0, 1.0, (m, 3)) * reach
    if params.model == "2d":
        near[:, 2] = 0.0
    if draw(st.booleans()):
        near[rng.integers(0, m)] = [np.nan, 0.0, 0.0]
    return state, target, informed, params, near


@settings(max_examples=150, deadline=None)
@given(cases_with_obstacles(), st.sampled_from(["auto", "direct", "tree", "dense"]))
def test_kernel_controls_equal_compute_controls_with_obstacles(case, method):
    state, target, informed, params, obs = case
    ref = compute_controls(state, target, informed, params, neighbour_method=method,
                           obstacles_m=obs)  # fmt: skip
    got = kernel_controls(state, target, informed, params, neighbour_method=method,
                          obstacles_m=obs)  # fmt: skip
    np.testing.assert_array_equal(got.pairs, ref.pairs)
    np.testing.assert_array_equal(got.degree, ref.degree)
    _close(got, ref)


@settings(max_examples=40, deadline=None)
@given(cases_with_obstacles(), st.integers(0, 2**32 - 1))
def test_permuting_obstacles_does_not_change_the_controls(case, seed):
    state, target, informed, params, obs = case
    perm = np.random.default_rng(seed).permutation(obs.shape[0])
    for law in (compute_controls, kernel_controls):
        c = law(state, target, informed, params, obstacles_m=obs)
        cp = law(state, target, informed, params, obstacles_m=obs[perm])
        _close(cp, c, rtol=1e-12, atol=1e-9)


def test_kd_tree_and_direct_obstacle_search_find_the_same_pairs(monkeypatch):
    rng = np.random.default_rng(11)
    R = rng.uniform(-400, 400, (150, 3))
    obs = rng.uniform(-400, 400, (40, 3))
    obs[0] = R[3] + [80.0, 0.0, 0.0]  # exactly r_sen = 80 m away
    assert R.shape[0] * obs.shape[0] > control.OBSTACLE_DIRECT_MAX
    tree = obstacle_pairs(R, obs, 80.0)
    monkeypatch.setattr(control, "OBSTACLE_DIRECT_MAX", 10**9)
    direct = obstacle_pairs(R, obs, 80.0)
    np.testing.assert_array_equal(tree, direct)
    assert [3, 0] in tree.tolist()
    assert tree.shape[0] > 20


def test_large_swarm_with_many_obstacles_kernel_equals_reference():
    rng = np.random.default_rng(7)
    n, m = 200, 40  # beyond OBSTACLE_DIRECT_MAX: KD-tree candidates in the reference
    s = random_state(n, rng, spread=300.0)
    obs = s.R[rng.integers(0, n, m)] + rng.uniform(-25.0, 25.0, (m, 3))  # many inside r_sep
    p = params("3d", scheme="post", kc3=4.0, kp3=0.003, ko3=0.001)
    inf = rng.random(n) < 0.3
    wp = np.array([400.0, 400.0, 0.0])
    ref = compute_controls(s, wp, inf, p, obstacles_m=obs)
    _close(kernel_controls(s, wp, inf, p, obstacles_m=obs), ref)
    _close(compute_controls(s, wp, inf, p, neighbour_method="dense", obstacles_m=obs), ref,
           rtol=1e-10, atol=1e-9)  # fmt: skip
    assert np.any(ref.terms_a[:, APF] != compute_controls(s, wp, inf, p).terms_a[:, APF])
