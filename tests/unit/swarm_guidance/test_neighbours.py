"""Limiting the neighbours considered (docs/design/law.md §10.3): the k nearest (a directed
relation) and a shrinking software radius."""

import math

import numpy as np
import pytest
from hypothesis import given, settings

from swarm_guidance import graph
from swarm_guidance.control import compute_controls, control_terms
from swarm_guidance.errors import ParameterError, ScenarioError
from swarm_guidance.kernel import simulate_fast
from swarm_guidance.params import CONSENSUS, ControllerParams, Extensions, Gains
from swarm_guidance.scenario import scenario_from_dict
from swarm_guidance.simulate import Problem, simulate

from ..kernel.test_kernel import controller_cases
from .helpers import agents, only
from .test_control import FAR

LINE = np.array([[0.0, 0, 0], [10.0, 0, 0], [25.0, 0, 0], [45.0, 0, 0], [70.0, 0, 0]])


def test_knn_picks_the_nearest_within_the_radius():
    e = graph.directed_edges(LINE, LINE, 150.0, knn=2)
    by = {i: sorted(e[e[:, 0] == i, 1].tolist()) for i in range(5)}
    # distances from 0: 10, 25, 45, 70; from 2: 15 (to 1), 20 (to 3), 25 (to 0), 45 (to 4)
    assert by == {0: [1, 2], 1: [0, 2], 2: [1, 3], 3: [2, 4], 4: [2, 3]}
    assert e.tolist() == sorted(e.tolist())
    # directed: 2 is among 0's nearest, 0 is not among 2's
    assert [0, 2] in e.tolist()
    assert [2, 0] not in e.tolist()


def test_knn_keeps_the_radius_and_breaks_ties_by_index():
    e = graph.directed_edges(LINE, LINE, 20.0, knn=3)
    by = {i: sorted(e[e[:, 0] == i, 1].tolist()) for i in range(5)}
    assert by == {0: [1], 1: [0, 2], 2: [1, 3], 3: [2], 4: []}
    R = np.array([[0.0, 0, 0], [-5.0, 0, 0], [5.0, 0, 0]])  # 1 and 2 equally far from 0
    e = graph.directed_edges(R, R, 150.0, knn=1)
    assert e[e[:, 0] == 0, 1].tolist() == [1]


def test_without_knn_the_relation_is_the_graph_both_ways():
    rng = np.random.default_rng(1)
    R = rng.uniform(-100, 100, (80, 3))  # over DIRECT_MAX_AGENTS: the tree path
    e = graph.directed_edges(R, R, 60.0)
    p = graph.pairs_direct(R, 60.0)
    both = np.concatenate([p, p[:, ::-1]])
    assert sorted(map(tuple, e.tolist())) == sorted(map(tuple, both.tolist()))
    np.testing.assert_array_equal(graph.symmetrised(e), p)
    small = graph.directed_edges(R[:20], R[:20], 60.0, knn=4)
    tree = graph.directed_edges(R, R, 60.0, knn=4)
    assert small.shape[0] <= 80  # direct path for 20 agents
    assert np.all(np.bincount(tree[:, 0], minlength=80) <= 4)


def test_the_directed_laplacian_and_its_connectivity():
    # Everyone follows agent 0 only: L has rows (1, -1) under a zero row: eigenvalues 0 and
    # 1 (n - 1 times), so λ2 = 1; the symmetrised star has λ2 = 1 too.
    n = 5
    e = np.array([[i, 0] for i in range(1, n)])
    assert graph.lambda2_directed(n, e) == pytest.approx(1.0)
    assert graph.lambda2(n, graph.symmetrised(e)) == pytest.approx(1.0)
    # Undirected graphs, both ways: the directed measure is the usual λ2.
    p = graph.pairs_direct(LINE, 20.0)
    both = np.concatenate([p, p[:, ::-1]])
    assert graph.lambda2_directed(5, both) == pytest.approx(graph.lambda2(5, p))
    # Two agents that only see each other one way still form a spanning tree ...
    assert graph.lambda2_directed(2, np.array([[1, 0]])) == pytest.approx(1.0)
    # ... two that see nobody do not.
    assert graph.lambda2_directed(3, np.array([[1, 0]])) == pytest.approx(0.0, abs=1e-12)


def test_knn_gain_function_counts_the_neighbours_considered():
    # Agents at x = 0, 10, 30, k = 1: N_1 = {2}, N_2 = {1}, N_3 = {2} (1-based); each
    # considers one: scale = 1 / 2 (1 - 1 / 4) = 3 / 8. Agent 3's speed consensus:
    # -kc1 (3/8) (u_3 - u_2) = -5 (3/8) (14 - 12) = -3.75.
    s = agents([[0, 0, 0], [10.0, 0, 0], [30.0, 0, 0]], [0, 0, 0], [10.0, 12.0, 14.0])
    p = ControllerParams(gains=Gains(**only(kc1=5.0)), extensions=Extensions(knn=1))
    c = compute_controls(s, FAR, np.zeros(3, bool), p)
    assert c.degree.tolist() == [1.0, 1.0, 1.0]
    assert c.terms_a[2, CONSENSUS] == pytest.approx(-3.75)
    assert c.terms_a[0, CONSENSUS] == pytest.approx(-5 * 3 / 8 * (10.0 - 12.0))
    assert c.edges is not None
    assert c.edges.tolist() == [[0, 1], [1, 0], [2, 1]]
    assert c.pairs.tolist() == [[0, 1], [1, 2]]  # symmetrised


@settings(max_examples=25, deadline=None)
@given(case=controller_cases())
def test_knn_of_everyone_is_the_thesis_law(case):
    state, target, informed, p = case
    n = state.n_agents
    pk = ControllerParams(agent=p.agent, gains=p.gains, saturation=p.saturation, model=p.model,
                          extensions=Extensions(knn=float(max(n - 1, 1))))  # fmt: skip
    a = compute_controls(state, target, informed, p)
    b = compute_controls(state, target, informed, pk)
    scale = 1.0 + float(np.abs(a.terms_a).max()) + float(np.abs(a.terms_r).max())
    for k in ("terms_a", "terms_r", "terms_q", "a", "r", "q"):
        np.testing.assert_allclose(getattr(b, k), getattr(a, k), rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_array_equal(b.pairs, a.pairs)
    *_, deg = control_terms(state, target, informed, p, a.pairs)
    np.testing.assert_array_equal(b.degree, deg)


def test_the_software_radius_shrinks_from_r_sen_to_its_end():
    ext = Extensions(shrink_to_m=50.0, shrink_time_s=10.0)
    assert ext.software_radius(150.0, 0.0) == 150.0
    assert ext.software_radius(150.0, 10.0) == pytest.approx(50.0 + 100.0 / math.e)
    assert ext.software_radius(150.0, 1e4) == pytest.approx(50.0)
    assert Extensions().software_radius(150.0, 5.0) == 150.0


def test_two_agents_drift_out_of_a_shrinking_radius():
    # 100 m apart, flying side by side with no APF: neighbours at t = 0 (λ2 = 2), no longer
    # once 50 + 100 exp(-t) < 100, i.e. after t = ln 2 = 0.69 s.
    s = agents([[0.0, 0, 0], [0.0, 100.0, 0]], [0, 0], [10.0, 10.0])
    p = ControllerParams(gains=Gains(**only(kc1=5.0, kc2=6.0)),
                         extensions=Extensions(shrink_to_m=50.0, shrink_time_s=1.0))  # fmt: skip
    pr = Problem(params=p, informed=np.array([True, False]), waypoints_m=np.array([[1e4, 0, 0]]))
    tr = simulate(pr, s, 0.01, 1.0, 10)
    assert tr.lambda2[0] == pytest.approx(2.0)
    assert tr.lambda2[6] == pytest.approx(2.0)  # t = 0.6 s
    assert tr.lambda2[7] == 0.0  # t = 0.7 s
    with pytest.raises(ValueError, match="reference"):
        simulate_fast(pr, s, 0.01, 0.1, 10)


@pytest.mark.parametrize(
    ("kw", "what"),
    [
        ({"knn": 2.5}, "whole number"),
        ({"shrink_to_m": 50.0}, "go together"),
        ({"shrink_to_m": 200.0, "shrink_time_s": 1.0}, "less than the sensing range"),
    ],
)
def test_bad_neighbour_options_are_refused(kw, what):
    with pytest.raises(ParameterError, match=what):
        ControllerParams(extensions=Extensions(**kw))


def test_scenario_errors_name_the_extensions_table():
    doc = {
        "mission": {"waypoints": [[400.0, 400.0]]},
        "initial": {"counts": [3], "radii": [40.0], "informed": [1]},
        "extensions": {"knn": 1.5},
    }
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(doc)
    assert e.value.field == "extensions"
    assert "knn" in str(e.value)
