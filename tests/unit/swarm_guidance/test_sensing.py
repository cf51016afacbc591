"""Sensor noise and communication delay on the neighbour state (docs/design/law.md §10.5): what an
agent knows of its neighbours is their state d steps ago plus seeded Gaussian noise."""

import tomllib

import numpy as np
import pytest

from swarm_guidance.control import compute_controls
from swarm_guidance.errors import ScenarioError
from swarm_guidance.kernel import simulate_fast
from swarm_guidance.runner import choose_engine
from swarm_guidance.scenario import load_scenario, scenario_from_dict
from swarm_guidance.simulate import Problem, Sensing, sensed_state, simulate
from tests.unit.swarm_guidance.helpers import six_agent_toml

from .helpers import agents, params
from .test_control import FAR

BASE = six_agent_toml("sensing", 1.0, "[400.0, 400.0]")


def _sc(extra: str):
    return scenario_from_dict(tomllib.loads(BASE + extra))


def test_sensed_state_adds_the_noise_to_position_and_velocity():
    s = agents([[0, 0, 0], [10.0, 5.0, 0]], [0, 90], [10.0, 12.0])
    e_p = np.array([[1.0, -2.0, 0.0], [0.5, 0.0, 0.0]])
    e_v = np.array([[0.0, 10.0, 0.0], [0.0, 0.0, 0.0]])
    seen = sensed_state(s, e_p, e_v)
    np.testing.assert_array_equal(seen.R, s.R + e_p)
    # agent 1: (10, 0) + (0, 10) = (10, 10): speed 10 sqrt 2, heading 45 degrees
    assert seen.u[0] == pytest.approx(10.0 * np.sqrt(2.0))
    np.testing.assert_allclose(seen.T[0], [np.sqrt(0.5), np.sqrt(0.5), 0.0])
    assert seen.u[1] == pytest.approx(12.0)
    np.testing.assert_allclose(seen.T[1], s.T[1], atol=1e-15)


def test_noise_has_its_standard_deviation_stays_in_the_plane_in_2d_and_follows_the_seed():
    sens = Sensing(position_noise_m=2.0, velocity_noise_mps=0.5, seed=7)
    p1, v1 = sens.draw(np.random.default_rng(7), 20000, "2d")
    assert np.std(p1[:, :2]) == pytest.approx(2.0, rel=0.02)
    assert np.std(v1[:, :2]) == pytest.approx(0.5, rel=0.02)
    assert np.all(p1[:, 2] == 0.0)
    assert np.all(v1[:, 2] == 0.0)
    p2, _ = sens.draw(np.random.default_rng(7), 20000, "2d")
    np.testing.assert_array_equal(p1, p2)
    p3, _ = sens.draw(np.random.default_rng(7), 50, "3d")
    assert np.all(p3[:, 2] != 0.0)


def test_a_run_with_noise_is_reproducible_by_its_seed():
    a = simulate(_sc("[sensing]\nposition_noise_m = 1.0\nvelocity_noise_mps = 0.2\nseed = 3\n")
                 .problem(), _sc("").initial, 0.01, 0.5, 5)  # fmt: skip
    sc = _sc("[sensing]\nposition_noise_m = 1.0\nvelocity_noise_mps = 0.2\nseed = 3\n")
    b = simulate(sc.problem(), sc.initial, 0.01, 0.5, 5)
    c_sc = _sc("[sensing]\nposition_noise_m = 1.0\nvelocity_noise_mps = 0.2\nseed = 4\n")
    c = simulate(c_sc.problem(), c_sc.initial, 0.01, 0.5, 5)
    np.testing.assert_array_equal(a.R, b.R)
    np.testing.assert_array_equal(a.a, b.a)
    assert np.abs(a.a - c.a).max() > 1e-6
    clean = simulate(_sc("").problem(), sc.initial, 0.01, 0.5, 5)
    assert np.abs(a.a - clean.a).max() > 1e-6


@pytest.mark.parametrize("d", [1, 3])
def test_a_delay_of_d_steps_is_the_state_d_steps_ago(d):
    # Every logged step (log_every = 1): the controls are the law with each agent's own
    # state now and its neighbours' states d steps ago (the first state before step d).
    sc = _sc(f"[sensing]\ndelay_s = {d * 0.01}\n")
    tr = simulate(sc.problem(), sc.initial, sc.dt, 0.2, 1)
    for k in (0, 1, d, d + 1, 10, 20):
        seen = tr.state_at(max(k - d, 0))
        c = compute_controls(tr.state_at(k), sc.waypoints_m[0], sc.informed, sc.params,
                             sensed=seen)  # fmt: skip
        np.testing.assert_allclose(tr.a[k], c.a, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tr.r[k], c.r, rtol=0, atol=1e-9)
    free = simulate(_sc("").problem(), sc.initial, sc.dt, 0.2, 1)
    assert np.abs(free.a[5] - tr.a[5]).max() > 1e-9


def test_a_neighbour_seen_late_is_seen_where_it_was():
    # Two agents; agent 2 (informed of nothing) is seen by agent 1 where it was: with a
    # neighbour state 20 m further off, agent 1's APF term is the one at that distance.
    s = agents([[0, 0, 0], [30.0, 0, 0]], [0, 0], [10.0, 10.0])
    old = agents([[0, 0, 0], [50.0, 0, 0]], [0, 0], [10.0, 10.0])
    p = params(kp1=0.1, kc1=0.0, kd=0.0, ko1=0.0)
    now = compute_controls(s, FAR, np.zeros(2, bool), p, sensed=old)
    ref = compute_controls(old, FAR, np.zeros(2, bool), p)
    assert now.terms_a[0, 1] == pytest.approx(ref.terms_a[0, 1])
    # agent 2 sees agent 1 at its true place (0, 0): 30 m behind it
    assert now.terms_a[1, 1] == pytest.approx(
        compute_controls(s, FAR, np.zeros(2, bool), p).terms_a[1, 1]
    )


def test_sensing_is_the_reference_simulators_and_the_kernel_says_so():
    sc = _sc("[sensing]\nposition_noise_m = 0.5\n")
    assert choose_engine(sc, "auto") == "reference"
    with pytest.raises(ValueError, match="--engine reference"):
        choose_engine(sc, "kernel")
    with pytest.raises(ValueError, match="sensing noise or delay"):
        simulate_fast(sc.problem(), sc.initial, sc.dt, 0.1, 1)
    assert Problem(params=sc.params, informed=sc.informed,
                   waypoints_m=sc.waypoints_m).sensing.active is False  # fmt: skip


@pytest.mark.parametrize(
    ("extra", "field", "what"),
    [
        ("[sensing]\ndelay_s = 0.015\n", "sensing.delay_s", "multiple of dt = 0.01"),
        ("[sensing]\nposition_noise_m = -1.0\n", "sensing.position_noise_m", ">= 0"),
        ("[sensing]\nseed = 1.5\n", "sensing.seed", "integer"),
        ("[sensing]\nlatency = 0.1\n", "sensing.latency", "unknown key"),
    ],
    ids=["delay-not-a-multiple", "negative-noise", "seed", "unknown"],
)
def test_sensing_errors_name_file_and_field(tmp_path, extra, field, what):
    path = tmp_path / "bad.toml"
    path.write_text(BASE + extra)
    with pytest.raises(ScenarioError) as e:
        load_scenario(path)
    assert e.value.field == field
    assert str(path) in str(e.value)
    assert what in str(e.value)
