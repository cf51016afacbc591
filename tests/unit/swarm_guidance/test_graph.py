import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_guidance import graph


@pytest.mark.parametrize("n", [2, 3, 6, 45, 450])
def test_lambda2_of_a_complete_graph_is_n(n):
    i, j = np.triu_indices(n, k=1)
    assert graph.lambda2(n, np.stack([i, j], 1)) == pytest.approx(n, rel=1e-9)


@pytest.mark.parametrize("n", [5, 30, 500])
def test_lambda2_of_a_path_and_of_a_disconnected_graph(n):
    path = np.stack([np.arange(n - 1), np.arange(1, n)], 1)
    assert graph.lambda2(n, path) == pytest.approx(2 * (1 - math.cos(math.pi / n)), rel=1e-6)
    assert graph.lambda2(n, path[: n // 2]) == pytest.approx(0.0, abs=1e-9)  # cut in two


def test_laplacian_diagonal_is_the_neighbour_count():
    pairs = np.array([[0, 1], [0, 2], [1, 2], [2, 3]])
    L = graph.laplacian(4, pairs)
    assert np.diag(L).tolist() == [2, 2, 3, 1]
    np.testing.assert_allclose(L.sum(axis=1), 0)
    assert graph.degree(4, pairs).tolist() == [2, 2, 3, 1]


def test_pair_exactly_at_the_radius_is_a_neighbour():
    R = np.array([[0.0, 0, 0], [3.0, 4.0, 0], [0, 0, 5.000000001]])
    for method in ("direct", "tree"):
        p = graph.neighbour_pairs(R, 5.0, method)
        assert p.tolist() == [[0, 1]]


@st.composite
def swarms(draw):
    """Positions on a coarse grid, so many pairs sit exactly at the sensing radius."""
    n = draw(st.integers(0, 120))
    step = draw(st.sampled_from([1.0, 2.5, 3.0, 0.1]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    R = rng.integers(-20, 21, size=(n, 3)).astype(float) * step
    r_sen = step * draw(st.sampled_from([1.0, 5.0, math.sqrt(2.0) * 3, 5.0 * math.sqrt(3.0), 13.0]))
    return R, r_sen


@settings(max_examples=150, deadline=None)
@given(swarms())
def test_tree_search_equals_direct_search(case):
    R, r_sen = case
    direct = graph.pairs_direct(R, r_sen)
    tree = graph.pairs_tree(R, r_sen)
    assert direct.tolist() == tree.tolist()


def test_tree_search_on_a_large_swarm():
    rng = np.random.default_rng(3)
    R = rng.uniform(0, 600, (3000, 3))
    assert graph.pairs_tree(R, 60.0).tolist() == graph.pairs_direct(R, 60.0).tolist()


def _geometric_pairs(n: int, side: float, r: float, seed: int) -> np.ndarray:
    R = np.random.default_rng(seed).uniform(0.0, side, (n, 3))
    return graph.pairs_tree(R, r)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sparse_lambda2_equals_the_dense_value(seed, monkeypatch):
    """Above DENSE_LAMBDA2_MAX agents λ2 comes from LOBPCG: the same value as LAPACK."""
    n = 450
    pairs = _geometric_pairs(n, 200.0, 60.0, seed)
    sparse = graph.lambda2(n, pairs)
    monkeypatch.setattr(graph, "DENSE_LAMBDA2_MAX", n)
    dense = graph.lambda2(n, pairs)
    assert dense > 0.1
    assert sparse == pytest.approx(dense, rel=1e-10)


def test_sparse_lambda2_warm_start_and_fallback_give_the_same_value(monkeypatch):
    n = 600
    pairs = _geometric_pairs(n, 250.0, 60.0, 7)
    cold = graph.lambda2(n, pairs)
    warm = graph.Lambda2Warm()
    first = graph.lambda2(n, pairs, warm)
    again = graph.lambda2(n, pairs, warm)  # from the converged vector
    assert warm.iterative == 2
    assert warm.fallback == 0
    assert first == pytest.approx(cold, rel=1e-12)
    assert again == pytest.approx(cold, rel=1e-10)
    monkeypatch.setattr(graph, "LOBPCG_MAXITER", 1)  # cannot converge: shift-invert instead
    fb = graph.Lambda2Warm()
    assert graph.lambda2(n, pairs, fb) == pytest.approx(cold, rel=1e-10)
    assert fb.fallback == 1
    assert fb.vector is None


def test_sparse_lambda2_of_a_disconnected_graph_is_exactly_zero():
    n = 500
    a = _geometric_pairs(n // 2, 100.0, 40.0, 4)
    pairs = np.concatenate([a, a + n // 2])  # two copies, no edge between them
    assert graph.lambda2(n, pairs) == 0.0


def test_one_blas_thread_limits_blas_inside_the_block_only():
    from threadpoolctl import threadpool_info

    def blas_threads():
        return [d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"]

    before = blas_threads()
    assert before  # numpy and scipy load an OpenBLAS
    with graph.one_blas_thread():
        assert blas_threads() == [1] * len(before)
        # a 250-vehicle λ2 inside gives the dense value of a ring of 250 (2 - 2 cos(2 pi / n))
        n = 250
        pairs = np.array([[k, k + 1] for k in range(n - 1)] + [[0, n - 1]])
        lam = graph.lambda2(n, pairs)
    assert lam == pytest.approx(2.0 - 2.0 * math.cos(2.0 * math.pi / n), rel=1e-9)
    assert blas_threads() == before


def test_solve_threads_limits_blas_above_the_direct_size_only():
    from threadpoolctl import threadpool_info

    def blas_threads():
        return [d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"]

    before = blas_threads()
    with graph.solve_threads(graph.DIRECT_MAX_AGENTS):
        assert blas_threads() == before
    with graph.solve_threads(graph.DIRECT_MAX_AGENTS + 1):
        assert blas_threads() == [1] * len(before)
    assert blas_threads() == before
