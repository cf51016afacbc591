"""Obstacles in scenarios (docs/design/law.md §10.5): bodies with a radius and a gain, static or
moving, validated from [[obstacles]], moved by the simulator, passed to the law, carried by the
kernel."""

import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_guidance.control import compute_controls, control_terms_dense
from swarm_guidance.errors import ScenarioError
from swarm_guidance.kernel import kernel_controls, simulate_fast
from swarm_guidance.params import APF
from swarm_guidance.scenario import scenario_from_dict
from swarm_guidance.simulate import Obstacles, Problem, simulate
from tests.unit.swarm_guidance.helpers import six_agent_toml

from ..kernel.test_kernel import controller_cases
from .helpers import agents, only, params
from .test_control import FAR, g_hand

NONE = np.zeros(1, dtype=bool)

BASE = six_agent_toml("obstacles", 3.0, "[400.0, 0.0]", log_every=False)


def _doc(extra: str) -> dict:
    return tomllib.loads(BASE + extra)


# ------------------------------------------------------------------ the law, by hand


def test_a_body_ahead_brakes_from_its_surface_with_its_gain():
    # Heading +x; a body of radius 5 with gain 2, centre 15 m ahead: its surface is 10 m
    # away. N + m = 2, L + M = 1: scale 2/3; Rhat_io . T = -1, so
    # a_apf = -kp1 (2/3) (2 g(10)) (-1) = 0.1 (4/3) g(10) = -480.7 m/s^2 (brakes).
    s = agents([[0, 0, 0]], [0], [10.0])
    c = compute_controls(s, FAR, NONE, params(**only(kp1=0.1)), obstacles_m=[[15.0, 0, 0]],
                         obstacle_radius_m=[5.0], obstacle_gain=[2.0])  # fmt: skip
    assert c.terms_a[0, APF] == pytest.approx(0.1 * (4 / 3) * g_hand(10.0))
    assert c.terms_a[0, APF] == pytest.approx(-480.73, abs=0.01)
    assert c.terms_r[0, APF] == 0.0


def test_inside_a_body_the_repulsion_is_held_at_one_wingspan_from_its_surface():
    # 3 m from the centre of a body of radius 5: d = max(3 - 5, r0 = 2) = 2, so the push is
    # |g(2)| along Rhat_io (here -x, against T): a_apf = 0.1 (2/3) g(2).
    s = agents([[0, 0, 0]], [0], [10.0])
    c = compute_controls(s, FAR, NONE, params(**only(kp1=0.1)), obstacles_m=[[3.0, 0, 0]],
                         obstacle_radius_m=[5.0])  # fmt: skip
    assert c.terms_a[0, APF] == pytest.approx(0.1 * (2 / 3) * g_hand(2.0))
    assert c.terms_a[0, APF] < 0


def test_a_body_is_sensed_from_its_surface():
    # Centre 160 m away, radius 15: the surface is 145 m away, inside r_sen = 150 m, and
    # counts in the obstacle gain (it does not repel there: g > 0 beyond r_sep).
    s = agents([[0, 0, 0]], [0], [10.0])
    p = params(**only(kp1=0.1))
    obs = [[10.0, 0, 0], [0, 160.0, 0]]
    with_body = compute_controls(s, FAR, NONE, p, obstacles_m=obs, obstacle_radius_m=[0, 15.0])
    point = compute_controls(s, FAR, NONE, p, obstacles_m=obs)
    # N + m = 3: scale 1/2 (1 - 2/4) = 1/4 when both count, 1/2 (1 - 1/4) = 3/8 when one does.
    assert with_body.terms_a[0, APF] == pytest.approx(0.1 * (1 / 4) * g_hand(10.0))
    assert point.terms_a[0, APF] == pytest.approx(0.1 * (3 / 8) * g_hand(10.0))


def test_radius_zero_and_gain_one_are_the_aircraft_obstacles_bit_for_bit():
    s = agents([[0, 0, 0], [25.0, 3.0, 0]], [0, 30], [10.0, 11.0])
    p = params(kp1=0.3, kp2=0.02)
    inf = np.array([True, False])
    obs = [[10.0, 4.0, 0], [30.0, -5.0, 0]]
    a = compute_controls(s, FAR, inf, p, obstacles_m=obs)
    b = compute_controls(s, FAR, inf, p, obstacles_m=obs, obstacle_radius_m=[0.0, 0.0],
                         obstacle_gain=[1.0, 1.0])  # fmt: skip
    for k in ("a", "r", "q", "terms_a", "terms_r", "terms_q"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))


def test_negative_radius_or_gain_is_refused():
    s = agents([[0, 0, 0]], [0], [10.0])
    with pytest.raises(ValueError, match="radii"):
        compute_controls(s, FAR, NONE, params(), obstacles_m=[[1, 0, 0]], obstacle_radius_m=-1)
    with pytest.raises(ValueError, match="gains"):
        compute_controls(s, FAR, NONE, params(), obstacles_m=[[1, 0, 0]], obstacle_gain=-1)


@settings(max_examples=25, deadline=None)
@given(case=controller_cases(), m=st.integers(1, 6), seed=st.integers(0, 2**31))
def test_bodies_dense_edge_list_and_kernel_agree(case, m, seed):
    state, target, informed, p = case
    rng = np.random.default_rng(seed)
    lo, hi = state.R.min(axis=0) - 20, state.R.max(axis=0) + 20
    obs = rng.uniform(lo, hi, (m, 3))
    rad = np.where(rng.uniform(size=m) < 0.5, 0.0, rng.uniform(1.0, 30.0, m))
    gain = rng.uniform(0.0, 3.0, m)
    ref = compute_controls(state, target, informed, p, obstacles_m=obs, obstacle_radius_m=rad,
                           obstacle_gain=gain)  # fmt: skip
    ker = kernel_controls(state, target, informed, p, obstacles_m=obs, obstacle_radius_m=rad,
                          obstacle_gain=gain)  # fmt: skip
    ta, tr, tq = control_terms_dense(state, target, informed, p, obs, rad, gain)
    scale = 1.0 + max(float(np.abs(ref.terms_a).max()), float(np.abs(ref.terms_r).max()))
    for k in ("terms_a", "terms_r", "terms_q", "a", "r", "q"):
        np.testing.assert_allclose(getattr(ker, k), getattr(ref, k), rtol=1e-9,
                                   atol=1e-9 * scale, err_msg=k)  # fmt: skip
    np.testing.assert_allclose(ta, ref.terms_a, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(tr, ref.terms_r, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(tq, ref.terms_q, rtol=1e-9, atol=1e-9 * scale)


# ------------------------------------------------------------------ scenario files


def test_obstacles_are_read_with_their_defaults():
    sc = scenario_from_dict(_doc("""
[[obstacles]]
position = [30.0, 30.0]
velocity = [1.0, -2.0]
radius = 5.0
gain = 2.0
[[obstacles]]
position = [-50.0, 0.0]
"""))
    ob = sc.obstacles
    assert ob is not None
    assert ob.count == 2
    np.testing.assert_array_equal(ob.position_m, [[30.0, 30.0, 0.0], [-50.0, 0.0, 0.0]])
    np.testing.assert_array_equal(ob.velocity_mps, [[1.0, -2.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(ob.radius_m, [5.0, 0.0])
    np.testing.assert_array_equal(ob.gain, [2.0, 1.0])
    assert sc.problem().obstacles is ob


@pytest.mark.parametrize(
    ("extra", "field", "what"),
    [
        ("[[obstacles]]\nvelocity = [1.0, 0.0]\n", "obstacles[0].position", "required"),
        ("[[obstacles]]\nposition = [1.0]\n", "obstacles[0].position", "expected 2 numbers"),
        ("[[obstacles]]\nposition = [1.0, 2.0]\n[[obstacles]]\nposition = [0.0, 0.0]\n"
         "radius = -3.0\n", "obstacles[1].radius", ">= 0"),
        ("[[obstacles]]\nposition = [1.0, 2.0]\ngain = \"big\"\n", "obstacles[0].gain",
         "expected a number"),
        ("[[obstacles]]\nposition = [1.0, 2.0]\nspeed = 3.0\n", "obstacles[0].speed",
         "unknown key"),
        ("[[obstacles]]\nposition = [1.0, 2.0, 50.0]\n", "obstacles[0].position", "z = 0.0"),
        ("obstacles = 3\n", "obstacles", "[[obstacles]]"),
    ],
    ids=["no-position", "short", "negative-radius", "gain-text", "unknown", "off-plane", "kind"],
)
def test_obstacle_errors_name_file_and_field(tmp_path, extra, field, what):
    path = tmp_path / "bad.toml"
    text = BASE.replace('name = "obstacles"', extra + 'name = "obstacles"') if extra.startswith(
        "obstacles =") else BASE + extra
    path.write_text(text)
    from swarm_guidance.scenario import load_scenario

    with pytest.raises(ScenarioError) as e:
        load_scenario(path)
    assert e.value.field == field
    assert str(path) in str(e.value)
    assert what in str(e.value)


# ------------------------------------------------------------------ the simulator


def test_the_simulator_moves_the_obstacles_and_the_kernel_agrees():
    sc = scenario_from_dict(_doc("""
[[obstacles]]
position = [30.0, 30.0]
velocity = [1.0, -2.0]
radius = 5.0
gain = 2.0
[[obstacles]]
position = [-50.0, 0.0]
"""))
    ref = simulate(sc.problem(), sc.initial, sc.dt, 1.0, 10)
    ker = simulate_fast(sc.problem(), sc.initial, sc.dt, 1.0, 10)
    assert ref.obstacles_R is not None
    assert ker.obstacles_R is not None
    expect = np.array([30.0, 30.0, 0.0]) + ref.t[:, None] * np.array([1.0, -2.0, 0.0])
    np.testing.assert_allclose(ref.obstacles_R[:, 0], expect, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ref.obstacles_R[:, 1], np.tile([-50.0, 0, 0], (11, 1)))
    np.testing.assert_allclose(ker.R, ref.R, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ker.obstacles_R, ref.obstacles_R, rtol=0, atol=1e-12)
    without = simulate(sc.problem().__class__(params=sc.params, informed=sc.informed,
                                              waypoints_m=sc.waypoints_m), sc.initial, sc.dt,
                       1.0, 10)  # fmt: skip
    assert np.abs(without.R - ref.R).max() > 1e-3  # the obstacles did something


def test_an_agent_flying_at_a_body_is_pushed_off_it():
    # One informed agent at the origin flying +x to a waypoint 300 m on; a body of radius
    # 10 m sits on its path, 1 m off the line. Without it the agent would fly through its
    # centre's neighbourhood; with it, it passes outside the body.
    s = agents([[0.0, 0.0, 0.0]], [0], [10.0])
    p = params(kp1=0.1, kp2=0.006, ko1=0.008, ko2=0.003)
    ob = Obstacles(np.array([[100.0, 1.0, 0.0]]), np.zeros((1, 3)), np.array([10.0]),
                   np.array([1.0]))  # fmt: skip
    pr = Problem(params=p, informed=np.array([True]), waypoints_m=np.array([[300.0, 0, 0]]),
                 obstacles=ob)  # fmt: skip
    tr = simulate(pr, s, 0.01, 20.0, 10)
    gap = np.linalg.norm(tr.R[:, 0, :] - ob.position_m[0], axis=1).min() - 10.0
    assert gap > 0.0
    free = simulate(Problem(params=p, informed=pr.informed, waypoints_m=pr.waypoints_m), s, 0.01,
                    20.0, 10)  # fmt: skip
    gap_free = np.linalg.norm(free.R[:, 0, :] - ob.position_m[0], axis=1).min() - 10.0
    assert gap_free < 0.0
    assert math.isfinite(gap)
