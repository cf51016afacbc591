"""Compiled neighbour search: cell lists and half neighbour lists (docs/design/law.md §2).

Agents are binned into cubic cells of side slightly above the search radius, so every pair
within the radius lies in the same or in adjacent cells. Cells are kept sparse: each agent gets
a linear cell key, agents are sorted by key, and the 3 x 3 x 3 neighbourhood of a cell is read
as nine runs of three consecutive keys found by binary search. Memory is O(n) for the grid and
O(n k) for the lists, whatever the extent of the swarm.

The neighbour relation is always decided by the exact test of :mod:`swarm_guidance.graph`,
``dx*dx + dy*dy + dz*dz <= r*r``; the cells only propose candidates. So :func:`pairs_cells` gives
bit-for-bit the neighbour set of :func:`swarm_guidance.graph.pairs_direct`.

A *half list* is CSR data (``start`` (n + 1,), ``items`` (m,)): row i holds the candidates
j > i, so each unordered pair is stored once.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from swarm_guidance import graph

#: Largest number of cells along one axis; a wider swarm gets larger cells (still correct).
_MAX_CELLS_AXIS = 1 << 19


@njit(cache=True)
def _cell_grid(
    R: NDArray[np.float64], radius: float
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], int, int]:
    """Cell coordinates of every agent and the agents sorted by cell key.

    R: (n, 3) positions, m; radius: search radius, m. Returns cell (n, 3) integer coordinates
    (from 1, so that the neighbours of any cell have coordinates >= 0), key (n,), order (n,)
    (agents sorted by key), sorted keys (n,), and the grid sizes nx, ny.
    """
    n = R.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    scale = 0.0
    for c in range(3):
        lo[c] = np.inf
        hi[c] = -np.inf
    for i in range(n):
        for c in range(3):
            x = R[i, c]
            lo[c] = min(lo[c], x)
            hi[c] = max(hi[c], x)
            scale = max(scale, abs(x))
    # Inflate the cell a little beyond the radius so that rounding in (x - lo) / h can never
    # put two agents within the radius more than one cell apart.
    h = radius * (1.0 + 1e-9) + 1e-12 * scale + 1e-300
    for c in range(3):
        h = max(h, (hi[c] - lo[c]) / (_MAX_CELLS_AXIS - 4))
    dims = np.empty(3, dtype=np.int64)
    for c in range(3):
        dims[c] = int((hi[c] - lo[c]) / h) + 3
    nx, ny = dims[0], dims[1]
    cell = np.empty((n, 3), dtype=np.int64)
    key = np.empty(n, dtype=np.int64)
    for i in range(n):
        for c in range(3):
            cell[i, c] = min(int((R[i, c] - lo[c]) / h) + 1, dims[c] - 2)
        key[i] = (cell[i, 2] * ny + cell[i, 1]) * nx + cell[i, 0]
    order = np.argsort(key, kind="mergesort")
    skeys = key[order]
    return cell, key, order, skeys, nx, ny


@njit(cache=True)
def _scan_half(
    R: NDArray[np.float64],
    radius: float,
    cell: NDArray[np.int64],
    order: NDArray[np.int64],
    skeys: NDArray[np.int64],
    nx: int,
    ny: int,
    start: NDArray[np.int64],
    items: NDArray[np.int64],
    fill: bool,
) -> None:
    """Count (fill=False, into start[i + 1]) or write (fill=True) the candidates j > i of
    every row i.

    Agents are taken as j in increasing order, and each j is appended to the rows of its
    candidates i < j: every row then receives its items in increasing order, with no sort.
    The test is that of row i, ``(R_i - R_j)^2 <= radius^2``, computed as written.
    """
    n = R.shape[0]
    r2 = radius * radius
    # fill: the next free slot of each row (start[i] on entry, left at start[i + 1]).
    pos = start[:n].copy()
    for j in range(n):
        cx, cy, cz = cell[j, 0], cell[j, 1], cell[j, 2]
        xj, yj, zj = R[j, 0], R[j, 1], R[j, 2]
        for dz in range(-1, 2):
            for dy in range(-1, 2):
                k_lo = ((cz + dz) * ny + (cy + dy)) * nx + (cx - 1)
                k_hi = k_lo + 2
                p = np.searchsorted(skeys, k_lo)
                while p < n and skeys[p] <= k_hi:
                    i = order[p]
                    p += 1
                    if i >= j:
                        continue
                    dx = R[i, 0] - xj
                    dyy = R[i, 1] - yj
                    dzz = R[i, 2] - zj
                    if dx * dx + dyy * dyy + dzz * dzz <= r2:
                        if fill:
                            items[pos[i]] = j
                            pos[i] += 1
                        else:
                            start[i + 1] += 1


@njit(cache=True)
def half_list(R: NDArray[np.float64], radius: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Half neighbour list within ``radius`` (exact test), rows sorted by j.

    R: (n, 3) positions, m. Returns start (n + 1,) and items (m,): the neighbours j > i of
    agent i are items[start[i]:start[i + 1]], in increasing order.
    """
    n = R.shape[0]
    start = np.zeros(n + 1, dtype=np.int64)
    items = np.empty(0, dtype=np.int64)
    if n < 2:
        return start, items
    cell, _key, order, skeys, nx, ny = _cell_grid(R, radius)
    _scan_half(R, radius, cell, order, skeys, nx, ny, start, items, False)
    for i in range(n):
        start[i + 1] += start[i]
    items = np.empty(start[n], dtype=np.int64)
    _scan_half(R, radius, cell, order, skeys, nx, ny, start, items, True)
    return start, items


@njit(cache=True)
def half_to_pairs(start: NDArray[np.int64], items: NDArray[np.int64]) -> NDArray[np.int64]:
    n = start.shape[0] - 1
    out = np.empty((items.shape[0], 2), dtype=np.int64)
    for i in range(n):
        for p in range(start[i], start[i + 1]):
            out[p, 0] = i
            out[p, 1] = items[p]
    return out


def compiled_arg(a: Any, dtype: Any) -> NDArray[Any]:
    """``a`` as a C-contiguous, writable array of ``dtype``: the type the kernel's compiled
    functions are compiled for (a copy only if ``a`` is not one already). numba types a
    read-only array apart, so a read-only input (a mission's waypoints are) would compile
    every function it reaches once more: 10-20 s with a cold cache, in the first call that
    meets it (seen in the service against ArduPlane SITL: a stall of 1.7-3.3 s)."""
    out = np.ascontiguousarray(a, dtype=dtype)
    return out if out.flags.writeable else out.copy()


def pairs_cells(R: NDArray[np.float64], r_sen: float) -> graph.Pairs:
    """All pairs i < j with ``dx*dx + dy*dy + dz*dz <= r_sen*r_sen``, found with a cell list.

    R: (n, 3) positions, m. Returns (n_pairs, 2) pairs sorted lexicographically, the same
    array as :func:`swarm_guidance.graph.pairs_direct`.
    """
    R = compiled_arg(R, np.float64)
    start, items = half_list(R, float(r_sen))
    return half_to_pairs(start, items).astype(np.intp)
