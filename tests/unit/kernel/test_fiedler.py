"""The compiled sparse λ2 (swarm_guidance.kernel_fiedler) against dense LAPACK eigenvalues."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.csgraph
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_guidance import graph, kernel
from swarm_guidance.energy import energy
from swarm_guidance.kernel_fiedler import BLOCK, connected, fiedler, neighbour_rows
from swarm_guidance.potentials import C0
from swarm_guidance.scenario import scenario_from_dict
from swarm_guidance.state import SwarmState


def _half(n: int, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The half list (start, items) of lexicographically sorted pairs i < j."""
    start = np.zeros(n + 1, dtype=np.int64)
    np.add.at(start, pairs[:, 0] + 1, 1)
    return np.cumsum(start), np.ascontiguousarray(pairs[:, 1], dtype=np.int64)


def _dense_eigs(n: int, pairs: np.ndarray) -> np.ndarray:
    return np.linalg.eigvalsh(graph.laplacian(n, pairs))


def _solve(n: int, pairs: np.ndarray, X: np.ndarray) -> tuple[float, float]:
    """(λ2 by fiedler, its tolerance) of a connected graph, X the start (updated)."""
    indptr, indices = neighbour_rows(n, *_half(n, pairs))
    tol = graph.LOBPCG_TOL * float(np.diff(indptr).max())
    lam, _ = fiedler(indptr, indices, X, tol, graph.LOBPCG_MAXITER)
    return lam, tol


def _assert_lambda2(lam: float, tol: float, eigs: np.ndarray) -> None:
    """Within tol of λ2, the documented bound (a residual of tol puts λ within tol of an
    eigenvalue of L), plus LAPACK's own rounding."""
    assert math.isfinite(lam)
    assert abs(lam - eigs[1]) <= tol + 1e-12 * max(1.0, eigs[-1])


@st.composite
def graphs(draw):
    """Random geometric graphs in 3D (mostly connected at the larger radii), and random
    sparse graphs of any shape."""
    n = draw(st.integers(2, 160))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    if draw(st.booleans()):
        R = rng.uniform(0.0, 100.0, (n, 3))
        r = draw(st.sampled_from([15.0, 30.0, 45.0, 60.0, 200.0]))
        pairs = graph.pairs_direct(R, r)
    else:
        i, j = np.triu_indices(n, k=1)
        keep = rng.random(i.size) < draw(st.sampled_from([0.02, 0.1, 0.5, 1.0]))
        pairs = np.stack([i[keep], j[keep]], axis=1)
    return n, pairs.astype(np.int64), seed


@settings(max_examples=200, deadline=None)
@given(graphs())
def test_neighbour_rows_and_connectivity(case):
    n, pairs, _ = case
    indptr, indices = neighbour_rows(n, *_half(n, pairs))
    A = graph.adjacency(n, pairs)
    for i in range(n):
        assert indices[indptr[i] : indptr[i + 1]].tolist() == np.flatnonzero(A[i]).tolist()
    n_comp, _ = scipy.sparse.csgraph.connected_components(scipy.sparse.csr_matrix(A))
    assert connected(indptr, indices) == (n_comp == 1)


@settings(max_examples=200, deadline=None)
@given(graphs())
def test_fiedler_equals_the_dense_lambda2_of_connected_graphs(case):
    n, pairs, seed = case
    indptr, indices = neighbour_rows(n, *_half(n, pairs))
    if not connected(indptr, indices):
        return  # λ2 = 0 there, decided by connected(): the caller does not solve
    X = np.random.default_rng(seed).standard_normal((BLOCK, n))
    lam, tol = _solve(n, pairs, X)
    _assert_lambda2(lam, tol, _dense_eigs(n, pairs))


def test_fiedler_of_a_complete_graph_and_of_a_path():
    n = 500
    i, j = np.triu_indices(n, k=1)
    X = np.random.default_rng(0).standard_normal((BLOCK, n))
    lam, _ = _solve(n, np.stack([i, j], 1).astype(np.int64), X)
    assert lam == pytest.approx(n, rel=1e-9)
    # A path: λ2 about 1e-3 (n = 100) and 3e-4 apart from λ3, a slow solve that converges;
    # longer paths take more than LOBPCG_MAXITER iterations (NaN: the caller's fallback).
    n = 100
    path = np.stack([np.arange(n - 1), np.arange(1, n)], 1).astype(np.int64)
    lam, tol = _solve(n, path, np.random.default_rng(1).standard_normal((BLOCK, n)))
    assert abs(lam - 2.0 * (1.0 - math.cos(math.pi / n))) <= tol


def test_fiedler_misses_the_check_with_too_few_iterations():
    n = 600
    R = np.random.default_rng(7).uniform(0.0, 250.0, (n, 3))
    pairs = graph.pairs_tree(R, 60.0).astype(np.int64)
    indptr, indices = neighbour_rows(n, *_half(n, pairs))
    X = np.random.default_rng(0).standard_normal((BLOCK, n))
    lam, _ = fiedler(indptr, indices, X, graph.LOBPCG_TOL * np.diff(indptr).max(), 1)
    assert math.isnan(lam)


@pytest.mark.parametrize("seed", [0, 1])
def test_warm_start_over_slowly_changing_graphs(seed):
    """A cloud stretched along x that turns into one stretched along y, in small steps:
    the Fiedler vector turns from x to y, λ2 and λ3 cross on the way. Every step starts
    from the last one's block and gives the dense λ2 within the tolerance."""
    n = 420
    rng = np.random.default_rng(seed)
    unit = rng.uniform(0.0, 1.0, (n, 3))
    X = np.random.default_rng(0).standard_normal((BLOCK, n))
    crossed = False
    for s in np.linspace(0.0, 1.0, 41):
        R = unit * np.array([260.0 - 80.0 * s, 180.0 + 80.0 * s, 120.0])
        R += rng.normal(0.0, 0.5, R.shape)  # and the agents move a little
        pairs = graph.pairs_tree(R, 55.0).astype(np.int64)
        indptr, indices = neighbour_rows(n, *_half(n, pairs))
        assert connected(indptr, indices)
        eigs = _dense_eigs(n, pairs)
        lam, tol = _solve(n, pairs, X)
        _assert_lambda2(lam, tol, eigs)
        v = X[0] / np.linalg.norm(X[0])
        crossed = crossed or abs(np.corrcoef(v, R[:, 1])[0, 1]) > 0.9
    assert crossed  # the run did turn the Fiedler vector to y


def _scenario(n: int):
    """n agents in a block about 20 m apart (a dense graph at r_sen 60 m), flying +x."""
    side = math.ceil(n ** (1.0 / 3.0))
    rng = np.random.default_rng(1)
    agents = [
        {"position": [20.0 * (k % side) + rng.uniform(-1, 1), 20.0 * ((k // side) % side),
                      1000.0 + 20.0 * (k // side**2)],
         "heading_deg": 0.0, "pitch_deg": 0.0, "informed": k % 4 == 0}
        for k in range(n)
    ]  # fmt: skip
    return scenario_from_dict({
        "model": "3d", "dt": 0.002, "duration": 0.1, "log_every": 25,
        "agent": {"sensing_range": 60.0, "separation": 20.0},
        "gains": {"kc1": 6.0, "kp1": 0.08, "ko1": 0.006, "kd": 12.0, "kc2": 6.0, "kp2": 0.01,
                  "ko2": 0.001, "kc3": 6.0, "kp3": 0.01, "ko3": 0.001, "apf_a": 2.0,
                  "apf_c": 40.0},
        "mission": {"waypoints": [[3000.0, 500.0, 1200.0]]},
        "agents": agents,
    })  # fmt: skip


def test_sparse_diagnostics_over_a_moving_swarm_equal_energy_and_dense_lambda2():
    """The large-swarm diagnostics carry a Verlet list from sample to sample: over samples
    that move enough to rebuild it several times, and one that breaks the swarm in two,
    each sample's J_F is energy()'s over its own pairs and λ2 the dense value."""
    n = 420
    sc = _scenario(n)
    rng = np.random.default_rng(5)
    K = 12
    st0 = sc.initial
    R = np.empty((K, n, 3))
    R[0] = st0.R
    for k in range(1, K):
        R[k] = R[k - 1] + rng.normal(0.0, 1.5, (n, 3)) + np.array([25.0, 0.0, 0.0])
    R[K - 1, : n // 2] += np.array([0.0, 0.0, 500.0])  # two swarms apart: λ2 = 0
    T = np.broadcast_to(st0.T, (K, n, 3)).copy()
    u = np.broadcast_to(st0.u, (K, n)).copy()
    targets = np.broadcast_to(sc.waypoints_m[0], (K, 3)).copy()
    p, _ = kernel.pack_params(sc.params)
    gn, ag = sc.params.gains, sc.params.agent
    c0 = C0(gn.apf_a, sc.params.apf_b, gn.apf_c, ag.wingspan, ag.separation)
    out = np.zeros((K, 5))
    X = np.random.default_rng(0).standard_normal((BLOCK, n))
    kernel._diagnostics_sparse_run(R, T, u, targets, sc.informed, p, c0, True,
                                   0.1 * ag.sensing_range, graph.LOBPCG_TOL,
                                   graph.LOBPCG_MAXITER, X, out, 0, K)  # fmt: skip
    for k in range(K):
        pairs = graph.pairs_direct(R[k], ag.sensing_range)
        state = SwarmState(R=R[k], T=st0.T, N=st0.N, B=st0.B, u=st0.u)
        e = energy(state, sc.waypoints_m[0], sc.informed, sc.params, pairs)
        assert out[k, 2] == pytest.approx(e.J_F, rel=1e-12)
        if k == K - 1:
            assert out[k, 4] == 0.0
        else:
            eigs = _dense_eigs(n, pairs)
            tol = graph.LOBPCG_TOL * float(graph.degree(n, pairs).max())
            _assert_lambda2(float(out[k, 4]), tol, eigs)


def test_sparse_diagnostics_fall_back_where_the_solve_misses_its_check(monkeypatch):
    n = graph.DENSE_LAMBDA2_MAX + 20
    sc = _scenario(n)
    tr = kernel.simulate_fast(sc.problem(), sc.initial, sc.dt, 0.1, 25)
    monkeypatch.setattr(graph, "LOBPCG_MAXITER", 1)  # no solve converges: graph.lambda2's
    again = kernel.simulate_fast(sc.problem(), sc.initial, sc.dt, 0.1, 25)
    np.testing.assert_allclose(again.lambda2, tr.lambda2, rtol=1e-10)
    assert np.all(tr.lambda2 > 0.0)
