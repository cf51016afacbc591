"""The service's per-tick law through the compiled kernel equals the reference law."""

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.csgraph
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_guidance import graph, kernel
from swarm_guidance.control import compute_controls
from swarm_guidance.energy import energy
from swarm_guidance.kernel import kernel_controls, kernel_energy, kernel_lambda2
from swarm_guidance.kernel_fiedler import BLOCK as FIEDLER_BLOCK
from swarm_guidance.params import ControllerParams, Extensions, Gains, Saturation
from swarm_guidance.service.service import ServiceConfig
from tests.unit.swarm_guidance.test_control import random_state


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 60), st.integers(0, 2**32 - 1), st.sampled_from(["2d", "3d"]),
       st.sampled_from(["none", "post", "pre", "progressive"]))  # fmt: skip
def test_kernel_controls_equal_compute_controls(n, seed, model, scheme):
    rng = np.random.default_rng(seed)
    s = random_state(n, rng)
    inf = rng.random(n) < 0.3
    p = ControllerParams(gains=Gains(kc3=4.0, kp3=0.003, ko3=0.001), model=model,
                         saturation=Saturation(scheme))  # fmt: skip
    wp = np.array([200.0, -50.0, 30.0])
    want = compute_controls(s, wp, inf, p)
    got = kernel_controls(s, wp, inf, p)
    assert got.pairs.tolist() == want.pairs.tolist()
    for key in ("a", "r", "q", "terms_a", "terms_r", "terms_q", "degree"):
        np.testing.assert_allclose(getattr(got, key), getattr(want, key), rtol=1e-12, atol=1e-12)


def test_the_kernel_is_refused_for_extensions():
    p = ControllerParams(extensions=Extensions(smooth_band_m=5.0))
    with pytest.raises(ValueError, match="reference"):
        ServiceConfig(params=p, waypoints_m=np.zeros((1, 3)), origin=(0.0, 0.0, 0.0),
                      informed=frozenset({1}), engine="kernel")  # fmt: skip


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 60), st.integers(0, 2**32 - 1))
def test_kernel_energy_equals_energy(n, seed):
    rng = np.random.default_rng(seed)
    s = random_state(n, rng)
    inf = rng.random(n) < 0.3
    p = ControllerParams()
    wp = np.array([200.0, -50.0, 30.0])
    pairs = compute_controls(s, wp, inf, p).pairs
    want = energy(s, wp, inf, p, pairs)
    got = kernel_energy(s, wp, inf, p, pairs)
    for key in ("K", "J_H", "J_F", "J_T", "V"):
        assert getattr(got, key) == pytest.approx(getattr(want, key), rel=1e-9, abs=1e-9)
    v_alone = kernel_energy(s, wp, inf, p).V  # pairs from its own cell list
    v_want = want.V
    assert v_alone == pytest.approx(v_want, rel=1e-9, abs=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 80), st.integers(0, 2**32 - 1), st.floats(20.0, 120.0))
def test_kernel_lambda2_equals_lambda2(n, seed, r_sen):
    R = np.random.default_rng(seed).uniform(0.0, 150.0, (n, 3))
    pairs = graph.pairs_direct(R, r_sen)  # connected or not
    want = graph.lambda2(n, pairs)
    assert kernel_lambda2(n, pairs) == pytest.approx(want, rel=1e-10, abs=1e-10)


def _dense_lambda2(n, pairs):
    return max(float(np.linalg.eigvalsh(graph.laplacian(n, pairs))[1]), 0.0)


@settings(max_examples=12, deadline=None)
@given(st.integers(graph.DENSE_LAMBDA2_MAX + 1, graph.DENSE_LAMBDA2_MAX + 60),
       st.integers(0, 2**32 - 1), st.floats(25.0, 60.0))  # fmt: skip
def test_kernel_lambda2_of_large_swarms_is_the_dense_value(n, seed, r_sen):
    """Above DENSE_LAMBDA2_MAX the compiled LOBPCG: within graph.lambda2's check of the dense
    eigenvalue (LOBPCG_TOL times the largest degree), and 0.0 exactly when split; the radii
    give connected and split graphs alike."""
    R = np.random.default_rng(seed).uniform(0.0, 150.0, (n, 3))
    pairs = graph.pairs_direct(R, r_sen)
    warm = graph.Lambda2Warm()
    got = kernel_lambda2(n, pairs, warm)
    want = _dense_lambda2(n, pairs)
    if scipy.sparse.csgraph.connected_components(
        scipy.sparse.coo_matrix((np.ones(len(pairs)), pairs.T), shape=(n, n)), directed=False
    )[0] > 1:
        assert got == 0.0
        return
    dmax = graph.degree(n, pairs).max()
    assert abs(got - want) <= graph.LOBPCG_TOL * dmax
    assert warm.block is not None
    assert warm.block.shape == (FIEDLER_BLOCK, n)
    assert warm.iterative == 1
    assert warm.fallback == 0


def test_kernel_lambda2_carries_its_warm_start_from_tick_to_tick(monkeypatch):
    """Along a swarm that moves a little from one tick to the next, each solve starts from
    the block the last one left (the first from the fixed pseudo-random block), and each
    value is the dense one."""
    n = graph.DENSE_LAMBDA2_MAX + 40
    rng = np.random.default_rng(3)
    R = rng.uniform(0.0, 120.0, (n, 3))
    v = rng.normal(0.0, 1.0, (n, 3))
    starts = []
    solve = kernel._lambda2_sparse

    def recorded(n_, pairs, X, tol, maxiter):
        starts.append(X.copy())
        return solve(n_, pairs, X, tol, maxiter)

    monkeypatch.setattr(kernel, "_lambda2_sparse", recorded)
    warm = graph.Lambda2Warm()
    blocks = []
    for k in range(6):
        pairs = graph.pairs_direct(R + 0.5 * k * v, 45.0)
        got = kernel_lambda2(n, pairs, warm)
        assert abs(got - _dense_lambda2(n, pairs)) <= graph.LOBPCG_TOL * graph.degree(
            n, pairs).max()  # fmt: skip
        blocks.append(warm.block.copy())
    assert warm.iterative == 6
    first = np.random.default_rng(0).standard_normal((FIEDLER_BLOCK, n))
    assert np.array_equal(starts[0], first)
    for k in range(1, 6):
        assert np.array_equal(starts[k], blocks[k - 1])
        assert not np.array_equal(blocks[k], blocks[k - 1])  # each solve moved it on


def test_kernel_lambda2_hands_a_missed_solve_to_graph_lambda2(monkeypatch):
    """A solve that misses its check (here: one iteration allowed) is done again by
    graph.lambda2 itself, with the same value."""
    n = graph.DENSE_LAMBDA2_MAX + 1
    path = np.stack([np.arange(n - 1), np.arange(1, n)], 1)
    monkeypatch.setattr(graph, "LOBPCG_MAXITER", 1)
    warm = graph.Lambda2Warm()
    got = kernel_lambda2(n, path, warm)
    assert got == pytest.approx(_dense_lambda2(n, path), rel=1e-9)
    assert warm.block is None  # the compiled solve was not taken, nor its block kept
    assert warm.iterative + warm.fallback == 1  # graph.lambda2's own count
    assert kernel_lambda2(1, np.empty((0, 2), dtype=np.intp)) == 0.0
    assert kernel_lambda2(n, np.empty((0, 2), dtype=np.intp)) == 0.0
