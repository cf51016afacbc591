"""The sensing-radius graph (docs/design/law.md §2).

N_i = { j != i : ||R_i - R_j|| <= r_sen }. The relation is evaluated everywhere with the same
arithmetic, ``dx*dx + dy*dy + dz*dz <= r_sen*r_sen``, so the fast (KD-tree) search and the
direct O(n^2) one give bit-for-bit the same neighbour sets: the tree only proposes candidates
within a slightly inflated radius, and the exact test decides.
"""

from __future__ import annotations

import contextlib
import functools
import threading
import warnings
from collections.abc import Iterator

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.csgraph
import scipy.sparse.linalg
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from threadpoolctl import ThreadpoolController

Pairs = NDArray[np.intp]  # (n_pairs, 2), i < j, sorted lexicographically
Edges = NDArray[np.intp]  # (n_edges, 2), (i, j): j is a neighbour of i; sorted lexicographically

#: Below this many agents the direct search is cheaper than building a tree.
DIRECT_MAX_AGENTS = 64
#: Above this many agents λ2 is computed with a sparse eigensolver.
DENSE_LAMBDA2_MAX = 400


@functools.lru_cache(maxsize=1)
def _blas() -> ThreadpoolController:
    return ThreadpoolController()


#: BLAS's thread count is the process's: blocks in several threads take turns (re-entrant, so
#: that a block may call code that holds one of its own).
_BLAS_LOCK = threading.RLock()


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with the BLAS / LAPACK libraries on one thread each (threadpoolctl).

    The eigen-solves of λ2 are of matrices of at most DENSE_LAMBDA2_MAX rows. OpenBLAS splits
    such a solve over all cores, and on a machine whose other core is busy (the aircraft of a
    flown run, other work) its threads wait for each other: a 250-vehicle solve that takes
    1.5 ms on one thread took 30-120 ms on two. The limit is the process's while the block
    runs (BLAS has one setting): blocks in other threads wait for it to end, BLAS calls
    outside any block in other threads run on one thread meanwhile.
    """
    with _BLAS_LOCK, _blas().limit(limits=1, user_api="blas"):
        yield


def solve_threads(n_agents: int) -> contextlib.AbstractContextManager[None]:
    """The context for λ2's solve of ``n_agents``: :func:`one_blas_thread` above
    DIRECT_MAX_AGENTS agents; below, nothing (a solve that small stays on one thread anyway,
    and setting the limit costs more than the solve of a few agents)."""
    return one_blas_thread() if n_agents > DIRECT_MAX_AGENTS else contextlib.nullcontext()


def _within(R: NDArray[np.float64], i: NDArray[np.intp], j: NDArray[np.intp], r_sen: float):
    d = R[i] - R[j]
    d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
    return d2 <= r_sen * r_sen


@functools.lru_cache(maxsize=16)
def _upper_pairs(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    i, j = np.triu_indices(n, k=1)
    i.flags.writeable = False
    j.flags.writeable = False
    return i, j


def pairs_direct(R: NDArray[np.float64], r_sen: float) -> Pairs:
    """All pairs i < j within r_sen by checking every pair. R: (n, 3)."""
    i, j = _upper_pairs(R.shape[0])
    keep = _within(R, i, j, r_sen)
    return np.stack([i[keep], j[keep]], axis=1).astype(np.intp)


def pairs_tree(R: NDArray[np.float64], r_sen: float) -> Pairs:
    """All pairs i < j within r_sen using a KD-tree for candidates: O(n log n + n k)."""
    n = R.shape[0]
    if n < 2:
        return np.empty((0, 2), dtype=np.intp)
    tree = cKDTree(R)
    cand = tree.query_pairs(r_sen * (1.0 + 1e-9) + 1e-12, output_type="ndarray")
    if cand.size == 0:
        return np.empty((0, 2), dtype=np.intp)
    cand = np.sort(cand, axis=1)
    keep = _within(R, cand[:, 0], cand[:, 1], r_sen)
    cand = cand[keep]
    order = np.lexsort((cand[:, 1], cand[:, 0]))
    return cand[order].astype(np.intp)


def neighbour_pairs(R: NDArray[np.float64], r_sen: float, method: str = "auto") -> Pairs:
    """Undirected neighbour pairs (i < j), lexicographically sorted. method: auto|direct|tree."""
    if method == "auto":
        method = "direct" if R.shape[0] <= DIRECT_MAX_AGENTS else "tree"
    if method == "direct":
        return pairs_direct(R, r_sen)
    if method == "tree":
        return pairs_tree(R, r_sen)
    raise ValueError(f"unknown neighbour method {method!r}")


def directed_edges(
    R: NDArray[np.float64], R_seen: NDArray[np.float64], r_sen: float, knn: int = 0
) -> Edges:
    """The directed neighbour relation of law.md §10.3 / §10.5: edge (i, j) when agent i sees
    j != i within r_sen, ``||R_i - R_seen_j||^2 <= r_sen^2`` (the exact test of the graph),
    and, if ``knn`` > 0, j is among the ``knn`` nearest of those (equal distances: lower j
    first). R: (n, 3) the agents' own positions, R_seen: (n, 3) their positions as sensed
    (R itself without noise or delay), ENU m. Edges sorted by (i, j).

    With R_seen = R and knn = 0 the relation is the undirected graph's, each pair both ways.
    """
    n = R.shape[0]
    if n < 2:
        return np.empty((0, 2), dtype=np.intp)
    if n <= DIRECT_MAX_AGENTS:
        i, j = np.divmod(np.arange(n * n, dtype=np.intp), n)
        keep = i != j
        i, j = i[keep], j[keep]
    else:
        cand = cKDTree(R).sparse_distance_matrix(
            cKDTree(R_seen), r_sen * (1.0 + 1e-9) + 1e-12, output_type="ndarray"
        )
        i, j = cand["i"].astype(np.intp), cand["j"].astype(np.intp)
        keep = i != j
        i, j = i[keep], j[keep]
    d = R[i] - R_seen[j]
    d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
    keep = d2 <= r_sen * r_sen
    i, j, d2 = i[keep], j[keep], d2[keep]
    if knn > 0:
        order = np.lexsort((j, d2, i))  # by agent, then distance, then index
        i, j = i[order], j[order]
        first = np.searchsorted(i, i)  # start of each agent's run
        rank = np.arange(i.size) - first
        keep = rank < knn
        i, j = i[keep], j[keep]
    order = np.lexsort((j, i))
    return np.stack([i[order], j[order]], axis=1).astype(np.intp)


def symmetrised(edges: Edges) -> Pairs:
    """The undirected pairs (i < j) of a directed relation: i ~ j when either edge is there.
    This is the graph whose λ2 is reported for a directed relation (docs/future-work.md)."""
    if edges.shape[0] == 0:
        return np.empty((0, 2), dtype=np.intp)
    p = np.unique(np.sort(edges, axis=1), axis=0)
    return p.astype(np.intp)


def lambda2_directed(n_agents: int, edges: Edges) -> float:
    """Algebraic connectivity of a directed relation: the smallest real part of the
    eigenvalues of L = D_out - A other than the zero that every Laplacian has (dense; for
    diagnostics). 0 when the relation has no spanning tree, as for the undirected λ2."""
    if n_agents < 2:
        return 0.0
    A = np.zeros((n_agents, n_agents))
    A[edges[:, 0], edges[:, 1]] = 1.0
    L = np.diag(A.sum(axis=1)) - A
    w = np.sort(np.linalg.eigvals(L).real)
    return float(max(w[1], 0.0))


def degree(n_agents: int, pairs: Pairs) -> NDArray[np.float64]:
    """Neighbour count L_ii of each agent, (n_agents,)."""
    return (
        np.bincount(pairs[:, 0], minlength=n_agents) + np.bincount(pairs[:, 1], minlength=n_agents)
    ).astype(float)


def adjacency(n_agents: int, pairs: Pairs) -> NDArray[np.float64]:
    """Dense symmetric adjacency matrix A, (n_agents, n_agents)."""
    A = np.zeros((n_agents, n_agents))
    A[pairs[:, 0], pairs[:, 1]] = 1.0
    A[pairs[:, 1], pairs[:, 0]] = 1.0
    return A


def laplacian(n_agents: int, pairs: Pairs) -> NDArray[np.float64]:
    """Dense graph Laplacian L = D - A."""
    A = adjacency(n_agents, pairs)
    return np.diag(A.sum(axis=1)) - A


class Lambda2Warm:
    """Warm start for :func:`lambda2` over a sequence of slowly changing graphs (the logged
    samples of a run, the ticks of the service): holds the last Fiedler vector."""

    def __init__(self) -> None:
        self.vector: NDArray[np.float64] | None = None
        #: The compiled solver's block of vectors, (kernel_fiedler.BLOCK, n), the first the
        #: last Fiedler vector (swarm_guidance.kernel.kernel_lambda2; None until it ran).
        self.block: NDArray[np.float64] | None = None
        self.iterative = 0  # solves done by LOBPCG
        self.fallback = 0  # solves that fell back to shift-invert Lanczos


#: LOBPCG: residual tolerance, relative to the largest degree, and iteration cap.
LOBPCG_TOL = 1e-8
LOBPCG_MAXITER = 400


def _sparse_laplacian(n_agents: int, pairs: Pairs) -> tuple[scipy.sparse.csr_matrix, NDArray]:
    rows = np.concatenate([pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0]])
    A = scipy.sparse.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n_agents,) * 2)
    deg = np.asarray(A.sum(axis=1)).ravel()
    return (scipy.sparse.diags(deg) - A).tocsr(), deg


def _lambda2_shift_invert(L: scipy.sparse.csr_matrix) -> float:
    # Shift-invert near zero finds the smallest eigenvalues reliably.
    w = scipy.sparse.linalg.eigsh(L, k=2, sigma=-1e-3, which="LM", return_eigenvectors=False)
    return float(max(np.sort(w)[1], 0.0))


def lambda2(n_agents: int, pairs: Pairs, warm: Lambda2Warm | None = None) -> float:
    """Algebraic connectivity: second-smallest eigenvalue of L (0 when disconnected).

    Up to DENSE_LAMBDA2_MAX agents, from the dense Laplacian (LAPACK). Above: 0.0 exactly if
    the graph has more than one connected component; else the smallest eigenvalue of L on the
    complement of the constant vector by LOBPCG (Jacobi preconditioner, started from
    ``warm.vector`` if given, else from a fixed pseudo-random vector), checked by its residual
    ||L v - λ v|| <= LOBPCG_TOL max degree; a solve that misses the check is redone by
    shift-invert Lanczos. Both agree with the dense value to about 1e-12 relative (tested).
    """
    if n_agents < 2:
        return 0.0
    if n_agents <= DENSE_LAMBDA2_MAX:
        L = laplacian(n_agents, pairs)
        with solve_threads(n_agents):  # OpenBLAS may split a larger solve over the cores
            w = scipy.linalg.eigvalsh(L, subset_by_index=[1, 1])
        return float(max(w[0], 0.0))
    L, deg = _sparse_laplacian(n_agents, pairs)
    n_comp, _ = scipy.sparse.csgraph.connected_components(L, directed=False)
    if n_comp > 1:
        return 0.0
    x0 = warm.vector if warm is not None and warm.vector is not None else None
    if x0 is None or x0.shape != (n_agents,):
        x0 = np.random.default_rng(0).standard_normal(n_agents)
    tol = LOBPCG_TOL * float(deg.max())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # non-convergence is caught by the residual check
        try:
            w, V = scipy.sparse.linalg.lobpcg(
                L, x0[:, None], M=scipy.sparse.diags(1.0 / deg), Y=np.ones((n_agents, 1)),
                tol=tol, maxiter=LOBPCG_MAXITER, largest=False,
            )  # fmt: skip
            lam, v = float(w[0]), V[:, 0]
            ok = bool(np.isfinite(lam)) and float(np.linalg.norm(L @ v - lam * v)) <= tol * max(
                1.0, float(np.linalg.norm(v))
            )
        except (np.linalg.LinAlgError, ValueError):
            ok = False
    if ok:
        if warm is not None:
            warm.vector = v / np.linalg.norm(v)
            warm.iterative += 1
        return max(lam, 0.0)
    if warm is not None:
        warm.vector = None
        warm.fallback += 1
    return _lambda2_shift_invert(L)
