"""Compiled λ2 of a large sparse graph: the Fiedler value by LOBPCG (docs/design/law.md §2).

:func:`swarm_guidance.graph.lambda2` solves large graphs with SciPy's LOBPCG, whose
iterations are mostly Python overhead at these sizes (about 0.3 ms each for 1 000 agents and
60 000 pairs, 20-40 iterations a sample from a warm start). :func:`fiedler` runs the same
method compiled, on the Laplacian's neighbour rows (L x = deg x - sum over the neighbours,
no matrix stored), with the same contract: 0.0 exactly when the graph is disconnected (a
breadth-first search first); else the smallest eigenvalue of L on the complement of the
constant vector, accepted only if the residual of its normalised vector v, computed afresh,
satisfies ||L v - λ v|| <= tol (graph.LOBPCG_TOL times the largest degree), so that λ is
within tol of an eigenvalue of L (and within tol^2 / gap of it). A solve that misses the
check returns NaN and the caller falls back to graph.lambda2.

The block holds BLOCK vectors: near a crossing of λ2 and λ3 along a run, a warm start from
the previous sample's Fiedler vector alone could converge to λ3 (it is then nearly an
eigenvector of λ3, with a small residual); the block carries the second vector too, and
Rayleigh-Ritz takes the smaller. Preconditioner: Jacobi (1 / degree), as graph.lambda2's.

Vectors are rows ((b, n) arrays), each contiguous. The basis of each Rayleigh-Ritz step is
[X, P, W] made orthonormal by Gram-Schmidt (twice), with L P and L X carried along as the
same combinations, so each iteration costs one product of L with the b new vectors W.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]
Index = NDArray[np.int64]

#: Vectors in the LOBPCG block.
BLOCK = 2
#: Below this norm (relative to before the projection) a new direction is taken as
#: dependent on the basis and dropped.
_DROP = 1e-10


@njit(cache=True, nogil=True, error_model="numpy")
def neighbour_rows(n: int, start: Index, items: Index) -> tuple[Index, Index]:
    """The full neighbour rows (CSR: indptr (n + 1,), indices (2 m,), each row in increasing
    order) of the graph whose half list is (start, items): row i of the half list holds the
    neighbours j > i of i in increasing order (:func:`swarm_guidance.kernel_cells.half_list`).
    """
    indptr = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        indptr[i + 1] += start[i + 1] - start[i]
        for q in range(start[i], start[i + 1]):
            indptr[items[q] + 1] += 1
    for i in range(n):
        indptr[i + 1] += indptr[i]
    indices = np.empty(indptr[n], dtype=np.int64)
    pos = indptr[:n].copy()
    # Rows in increasing order: each row gets its j < i (from the rows of those j, taken in
    # order) before its own j > i.
    for i in range(n):
        for q in range(start[i], start[i + 1]):
            j = items[q]
            indices[pos[j]] = i
            pos[j] += 1
        for q in range(start[i], start[i + 1]):
            indices[pos[i]] = items[q]
            pos[i] += 1
    return indptr, indices


@njit(cache=True, nogil=True, error_model="numpy")
def connected(indptr: Index, indices: Index) -> bool:
    """Whether the graph of the neighbour rows is connected (breadth-first search)."""
    n = indptr.shape[0] - 1
    if n < 2:
        return True
    seen = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    queue[0] = 0
    seen[0] = True
    head, tail = 0, 1
    while head < tail:
        i = queue[head]
        head += 1
        for q in range(indptr[i], indptr[i + 1]):
            j = indices[q]
            if not seen[j]:
                seen[j] = True
                queue[tail] = j
                tail += 1
    return tail == n


@njit(cache=True, nogil=True, error_model="numpy")
def _apply(indptr: Index, indices: Index, deg: Array, X: Array, Y: Array, r0: int,
           r1: int) -> None:  # fmt: skip
    """Y[r] = L X[r] for the rows r0..r1-1 (vectors), L = D - A of the neighbour rows; two
    vectors per pass over the rows where there are two (the indices read once for both)."""
    n = deg.shape[0]
    r = r0
    while r + 1 < r1:
        x0, x1 = X[r], X[r + 1]
        y0, y1 = Y[r], Y[r + 1]
        for i in range(n):
            s0 = s1 = 0.0
            for q in range(indptr[i], indptr[i + 1]):
                j = np.uint64(indices[q])
                s0 += x0[j]
                s1 += x1[j]
            y0[i] = deg[i] * x0[i] - s0
            y1[i] = deg[i] * x1[i] - s1
        r += 2
    if r < r1:
        x = X[r]
        y = Y[r]
        for i in range(n):
            s = 0.0
            for q in range(indptr[i], indptr[i + 1]):
                s += x[np.uint64(indices[q])]
            y[i] = deg[i] * x[i] - s


@njit(cache=True, nogil=True, error_model="numpy")
def _centre(v: Array) -> None:
    """v -= mean(v): the projection onto the complement of the constant vector."""
    m = v.sum() / v.shape[0]
    for i in range(v.shape[0]):
        v[i] -= m


@njit(cache=True, nogil=True, error_model="numpy")
def _orthonormalise(S: Array, AS: Array, r0: int, r1: int, carry: bool) -> int:
    """Gram-Schmidt (two passes) of the rows r0..r1-1 of S against the rows 0..r0-1 (already
    orthonormal) and each other; rows that become dependent are dropped and the rest moved
    up. With carry, AS's rows get the same combinations (AS = L S stays true). Returns the
    number of rows kept (the new end is r0 + that number)."""
    k = r0
    for r in range(r0, r1):
        if r != k:
            S[k] = S[r]
            if carry:
                AS[k] = AS[r]
        v = S[k]
        before = math.sqrt(np.dot(v, v))
        if not before > 0.0:
            continue
        for _ in range(2):
            for s in range(k):
                c = np.dot(S[s], v)
                v -= c * S[s]
                if carry:
                    AS[k] -= c * AS[s]
        nv = math.sqrt(np.dot(v, v))
        if not nv > _DROP * before:
            continue
        v *= 1.0 / nv
        if carry:
            AS[k] *= 1.0 / nv
        k += 1
    return k - r0


@njit(cache=True, nogil=True, error_model="numpy")
def fiedler(indptr: Index, indices: Index, X: Array, tol: float, maxiter: int) -> tuple[float, int]:
    """λ2 of a connected graph given by its neighbour rows (:func:`neighbour_rows`), by
    block LOBPCG started from the rows of X (b, n) (any vectors, not all constant); X is
    overwritten with the Ritz vectors found (the warm start of the next solve), the first
    the Fiedler vector. Returns (λ2, iterations); λ2 is NaN if the solve missed the residual
    check ||L v - λ v|| <= tol for the normalised first vector v within maxiter iterations.
    """
    n = indptr.shape[0] - 1
    b = X.shape[0]
    deg = np.empty(n)
    for i in range(n):
        deg[i] = float(indptr[i + 1] - indptr[i])
    S = np.zeros((3 * b, n))
    AS = np.zeros((3 * b, n))
    for r in range(b):
        S[r] = X[r]
        _centre(S[r])
    nx = _orthonormalise(S, AS, 0, b, False)
    if nx == 0:
        return np.nan, 0
    _apply(indptr, indices, deg, S, AS, 0, nx)
    npr = 0  # rows of P (at nx..nx+npr-1)
    theta = np.zeros(3 * b)
    H = np.zeros((nx, nx))
    for a in range(nx):
        for c in range(nx):
            H[a, c] = np.dot(S[a], AS[c])
    H = 0.5 * (H + H.T)
    th, Z = np.linalg.eigh(H)
    S[0:nx] = Z.T @ S[0:nx]
    AS[0:nx] = Z.T @ AS[0:nx]
    theta[0:nx] = th
    resid = np.zeros(n)
    it = 0
    ok = False
    lam = np.nan
    while True:
        # Residual of the first vector: converged when it meets the tolerance.
        for i in range(n):
            resid[i] = AS[0, i] - theta[0] * S[0, i]
        ok = math.sqrt(np.dot(resid, resid)) <= tol
        if ok or it >= maxiter:
            break
        it += 1
        # W: the preconditioned residuals of the block, orthonormal against X and P.
        w0 = nx + npr
        for r in range(nx):
            w = S[w0 + r]
            for i in range(n):
                w[i] = (AS[r, i] - theta[r] * S[r, i]) / deg[i]
            _centre(w)
        nw = _orthonormalise(S, AS, w0, w0 + nx, False)
        if nw == 0:
            break
        _apply(indptr, indices, deg, S, AS, w0, w0 + nw)
        m = w0 + nw
        H = np.empty((m, m))
        for a in range(m):
            for c in range(a, m):
                h = 0.5 * (np.dot(S[a], AS[c]) + np.dot(S[c], AS[a]))
                H[a, c] = h
                H[c, a] = h
        th, Z = np.linalg.eigh(H)
        Zx = np.ascontiguousarray(Z[:, 0:nx])
        # New P: the parts of the new vectors along the old P and W; new X: all of them.
        Pn = Zx[nx:m].T @ S[nx:m]
        APn = Zx[nx:m].T @ AS[nx:m]
        Xn = Zx.T @ S[0:m]
        AXn = Zx.T @ AS[0:m]
        S[0:nx] = Xn
        AS[0:nx] = AXn
        S[nx : 2 * nx] = Pn
        AS[nx : 2 * nx] = APn
        theta[0:nx] = th[0:nx]
        npr = _orthonormalise(S, AS, nx, 2 * nx, True)
    if ok:
        # The check on a fresh product (the carried AS holds rounding of the iterations).
        v = S[0].copy()
        v *= 1.0 / math.sqrt(np.dot(v, v))
        Lv = np.empty((1, n))
        _apply(indptr, indices, deg, v.reshape(1, n), Lv, 0, 1)
        lam = np.dot(v, Lv[0])
        for i in range(n):
            resid[i] = Lv[0, i] - lam * v[i]
        ok = math.isfinite(lam) and math.sqrt(np.dot(resid, resid)) <= tol
    for r in range(nx):
        X[r] = S[r]
    return (max(lam, 0.0) if ok else np.nan), it
