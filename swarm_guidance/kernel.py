"""The compiled simulation kernel: the whole RK4 loop of :mod:`swarm_guidance.simulate` in numba.

The reference path (:func:`swarm_guidance.simulate.simulate` over
:func:`swarm_guidance.control.compute_controls`) stays the readable specification; this module
computes the same thing, in the same arithmetic where it matters, without returning to Python
per step:

* neighbour search: all pairs for small swarms; for larger ones a half Verlet list built with
  the cell list of :mod:`swarm_guidance.kernel_cells` at radius ``r_sen + skin`` and rebuilt as
  soon as any agent has moved more than 0.45 skin since the build, relative to the swarm's mean
  displacement (pair distances do not change when the whole swarm translates). At every RK4
  stage each listed pair is put to the exact test ``dx*dx + dy*dy + dz*dz <= r_sen*r_sen``, so
  the neighbour set is the reference's bit for bit; memory is O(n k);
* the four terms of a, r, q (docs/design/law.md §3) with the gain function, and every
  saturation scheme (law.md §5);
* RK4 with controls re-evaluated at each stage, Gram-Schmidt after each step, the waypoint rule
  of :func:`mission.sequencing.advance_waypoint` after each step, per-step extremes, and logging
  every ``log_every`` steps into preallocated arrays.

Up to DIRECT_MAX_AGENTS agents the pair sums (:func:`_direct`) take all pairs, in passes
that each compile to SIMD code and leave no scatter: the state's columns side by side
(structure of arrays), d2 of every pair i < j row after row, g over that whole list in one
loop (NaN for pairs out of range), g spread to a symmetric (n, n) matrix, and for each agent
pure reductions over its row (F, sum T_j, sum u_j, degree), added under reassociation. About
half the cost of the earlier buffered pass for 45 agents (4.0 against 7.5 µs per RK4 stage
at t = 100 s of 3D run 2); :func:`kernel_controls` runs the same pass for small swarms.

From DIRECT_MAX_AGENTS agents the half list is cut into CHUNKS row ranges of about equal
numbers of candidate pairs (re-balanced when the list is rebuilt), each with its own
accumulators, added in a fixed order afterwards, so the sums are grouped the same way whether
the chunks run one after the other or on all cores (numba ``prange``): the result does not
depend on the number of cores. Per chunk (:func:`_rows`): d2 of every candidate, in the
list's own slots; g over that run in one SIMD loop, NaN where d2 > r_sen^2 (the exact
test); then the sums in list order in 4-lane vectors, the non-neighbours passed over
(:func:`swarm_guidance.kernel_math.row_sums`: the row's own sums as two vectors, the
neighbour's eight accumulators updated by two 4-lane adds; the same additions). Nothing is
compacted: writing each neighbour to the next free slot cost more than the d2 themselves. The loop
runs in pieces of about ADAPT_CHUNK_S and measures itself, using all cores only while that is
faster (on a machine shared with other work, starting threads at every RK4 stage can cost
more than it gains). Small swarms run on one core: per stage the work is a few
microseconds, less than the cost of starting threads.

The per-agent law (:func:`_agent_range`) computes the twelve terms in a loop without branches
(the target term under a select, the gain function's factor worked out as
:func:`gain_table` does), which compiles to SIMD code, and applies the saturation scheme in a
loop of its own (45 agents: 0.7 µs per RK4 stage).

The arithmetic follows the reference's: the neighbour test bit for bit (d2 is never computed
under fast-math flags); g(r)/r = a - b exp(-(sqrt(d2) - r0)^2 / c) with 1/c as a reciprocal
and the exponential of :mod:`swarm_guidance.kernel_math` (within 1 ulp of numpy's, also with
its Horner steps contracted to fused multiply-adds, as the g loops compile it); the same RK4
and Gram-Schmidt formulas (the normalisations by one reciprocal each). Sums are added in
another order, so results differ from the reference by rounding (about 1e-14 m after one
second on the thesis scenarios).

λ2 and V are not needed by the dynamics: they are computed from the logged samples,
compiled, with the formulas of :func:`swarm_guidance.energy.energy` (equal to rounding), and
λ2 as :func:`swarm_guidance.graph.lambda2` defines it (dense up to graph.DENSE_LAMBDA2_MAX
agents; sparse above, after the loop, by the compiled LOBPCG of
:mod:`swarm_guidance.kernel_fiedler` with graph.lambda2's tolerance and check, over the exact
pairs of a Verlet list carried from sample to sample: :func:`diagnostics`). λ2 depends on
the graph alone, which changes at few logged samples: the dense diagnostics go through runs
of samples in order and reuse the previous sample's λ2 where the Laplacian is the same (the
same matrix gives the same value). A small swarm's run, on one core, is cut into
DIAG_PIECES pieces and each piece's samples are diagnosed on a worker thread beside the loop
(which releases the GIL), the last piece's on all cores after it; otherwise they are diagnosed
after the loop in DIAG_BLOCKS runs over the cores. λ2 is skipped (NaN) above
:data:`LAMBDA2_MAX_AGENTS` agents unless asked for, as each sample then costs a sparse
eigen-solve.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Literal

import numba
import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from swarm_guidance import graph
from swarm_guidance.control import Controls, obstacle_set
from swarm_guidance.energy import Energy
from swarm_guidance.kernel_cells import compiled_arg, half_list, pairs_cells
from swarm_guidance.kernel_fiedler import BLOCK as FIEDLER_BLOCK
from swarm_guidance.kernel_fiedler import connected, fiedler, neighbour_rows
from swarm_guidance.kernel_math import (
    _bits_to_float,
    exp_neg,
    g_over_lanes,
    row_sums,
)
from swarm_guidance.params import ControllerParams
from swarm_guidance.potentials import C0
from swarm_guidance.service.setpoints import Setpoints, VehicleLimits
from swarm_guidance.simulate import Problem, Trajectory, log_schedule
from swarm_guidance.state import SwarmState

Array = NDArray[np.float64]

#: Up to this many agents the kernel checks all pairs directly (as graph.neighbour_pairs does).
DIRECT_MAX_AGENTS = 64
#: From this many agents the pair loop is split over the cores (measured: below, one core wins).
PARALLEL_MIN_AGENTS = 192
#: From this many agents the per-agent loop is split over the cores too.
PARALLEL_AGENTS_MIN = 500
#: Above this many agents λ2 is not computed by default (NaN in the trajectory).
LAMBDA2_MAX_AGENTS = 2000
#: Chunks of the half list (fixed, so that the sums do not depend on the number of cores).
CHUNKS = 4
#: Runs of logged samples in the dense diagnostics (each done in order, the runs on the
#: cores): within a run, λ2 is solved again only where the graph changed.
DIAG_BLOCKS = 8
#: With several cores, the loop runs in pieces of about this wall time, each on one core or
#: on all, whichever was faster when last measured; the slower is re-measured every
#: REPROBE_EVERY pieces. On a machine shared with other work the parallel path can be much
#: slower than one core; this keeps the faster.
ADAPT_CHUNK_S = 0.2
REPROBE_EVERY = 8
#: The longest interval between probes, in pieces (about 6 s): load on a shared machine comes
#: and goes, and a probe costs about 1 / PROBE_FRACTION of a piece.
REPROBE_MAX = 32
PROBE_FRACTION = 8
#: A small swarm's run (on one core, dense diagnostics) is cut into this many pieces; the
#: diagnostics of each piece's logged samples run on a second thread while the loop goes on.
DIAG_PIECES = 8
#: Verlet skin as a fraction of the sensing range.
SKIN_FRACTION = 0.05
#: The large-swarm diagnostics: runs of logged samples (each in order, with its own Verlet
#: list and λ2 warm start; the runs on the cores) and the skin of their Verlet lists, as a
#: fraction of the sensing range (logged samples lie further apart than RK4 steps).
SPARSE_DIAG_BLOCKS = 2
SPARSE_DIAG_SKIN_FRACTION = 0.1
#: Steps per call into the compiled loop when a progress callback is given.
PROGRESS_CHUNKS = 200

# Layout of the packed float parameters.
(P_KC1, P_KP1, P_KO1, P_KD, P_KC2, P_KP2, P_KO2, P_KC3, P_KP3, P_KO3, P_A, P_B, P_C, P_R0,
 P_RSEN, P_UCRS, P_UA, P_UR, P_UQ, P_3D, P_SCHEME, P_SH0, P_SH1, P_SH2, P_SH3,
 N_PARAMS) = range(26)  # fmt: skip
_SCHEME_CODE = {"none": 0, "post": 1, "pre": 2, "progressive": 3}
# Layout of the accumulators per agent: F (3), S = sum T_j (3), sum u_j, degree.
_ACC = 8
# The bits of +inf as an int64.
_INF_BITS = int(np.array(np.inf).view(np.int64))


def check_supported(params: ControllerParams) -> None:
    """Raise ValueError if the parameters ask for what only the reference law implements
    (the law.md §10 extensions): the kernel computes the thesis law."""
    ext = getattr(params, "extensions", None)
    if ext is not None and getattr(ext, "active", False):
        raise ValueError(
            "the compiled kernel implements the thesis law only: these parameters switch on "
            "the extensions of docs/design/law.md §10; use the reference simulator"
        )


def check_problem(problem: Problem) -> None:
    """Raise ValueError if the problem asks for what only the reference simulator does:
    sensing noise or delay, agents joining or leaving (law.md §10.5). Obstacles the kernel
    carries."""
    why = []
    if problem.sensing.active:
        why.append("sensing noise or delay")
    if problem.events or (problem.present is not None and not bool(np.all(problem.present))):
        why.append("agents joining or leaving")
    if why:
        raise ValueError(
            f"the compiled kernel does not simulate {' and '.join(why)}; use the reference "
            "simulator (--engine reference)"
        )


@functools.lru_cache(maxsize=64)
def pack_params(params: ControllerParams) -> tuple[Array, NDArray[np.int64]]:
    """The controller parameters as arrays for the kernel (the thesis law: law.md §10 extensions
    are refused, see :func:`check_supported`).

    Returns p (N_PARAMS,) float64 (gains, APF a b c r0, r_sen, u_crs, limits, 3D flag, scheme
    code, pre shares) and idx (8,) int64 (pre priority, progressive order).
    """
    check_supported(params)
    k, ag, sat = params.gains, params.agent, params.saturation
    p = np.zeros(N_PARAMS)
    p[P_KC1 : P_KO3 + 1] = (k.kc1, k.kp1, k.ko1, k.kd, k.kc2, k.kp2, k.ko2, k.kc3, k.kp3, k.ko3)
    p[P_A], p[P_B], p[P_C], p[P_R0] = k.apf_a, params.apf_b, k.apf_c, ag.wingspan
    p[P_RSEN], p[P_UCRS] = ag.sensing_range, ag.cruise_speed
    p[P_UA], p[P_UR], p[P_UQ] = params.limits
    p[P_3D] = 1.0 if params.model == "3d" else 0.0
    p[P_SCHEME] = _SCHEME_CODE[sat.scheme]
    p[P_SH0 : P_SH3 + 1] = sat.shares
    idx = np.array(sat.priority_index + sat.order_index, dtype=np.int64)
    return p, idx


# --------------------------------------------------------------------------- pair sums


@njit(cache=True, error_model="numpy")
def _g_over(g: Array, w: int, p: Array) -> None:
    """g[k] = g(r)/r = a - b exp(-(sqrt(d2) - r0)^2 / c) in place over g[0:w] (the d2 of
    candidates), NaN where d2 > r_sen^2 (not a neighbour), eight lanes at a time
    (:func:`swarm_guidance.kernel_math.g_over_lanes`: :func:`swarm_guidance.kernel_math.
    exp_neg` with its Horner steps contracted to fused multiply-adds, within 1 ulp still; 1/c
    as a reciprocal). Contraction only here: the d2 are computed without."""
    rs = p[P_RSEN]
    g_over_lanes(g, w, p[P_A], p[P_B], p[P_R0], 1.0 / p[P_C], rs * rs)  # type: ignore[call-arg]


@njit(cache=True, error_model="numpy")
def _candidate_d2(x: Array, start: NDArray[np.int64], items: NDArray[np.int64], i0: int,
                  i1: int, d2: Array) -> None:  # fmt: skip
    """d2[q] = |R_i - R_j|^2 of every candidate j = items[q] of rows i0..i1-1, in its own
    slot, computed as the reference's neighbour test computes it (no fused multiply-add)."""
    for i in range(i0, i1):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        for q in range(start[i], start[i + 1]):
            j = np.uint64(items[q])  # unsigned: no negative-index wraparound on x[j, .]
            dx = xi - x[j, 0]
            dy = yi - x[j, 1]
            dz = zi - x[j, 2]
            d2[q] = dx * dx + dy * dy + dz * dz


@njit(cache=True, error_model="numpy")
def _rows(
    x: Array,
    p: Array,
    start: NDArray[np.int64],
    items: NDArray[np.int64],
    i0: int,
    i1: int,
    acc: Array,
    c: int,
    buf: Array,
    want_min: bool,
) -> float:
    """Pair sums of rows i0..i1-1 of the half list (start, items) into acc[c] (zeroed
    first): for each neighbour pair (i, j), F += g(r_ij)/r_ij R_ij (and -= for j), S += T_j,
    sum u += u_j, degree += 1.

    x: (n, 8) packed state (:func:`_pack`: R, T, u, one 64-byte row per agent); each candidate
    is put to the exact test d2 <= r_sen^2. buf: scratch as long as the candidate list, each
    candidate's d2 and then g in the candidate's own slot. Returns the smallest neighbour d2
    if want_min, else inf.

    Three passes over the chunk's candidates, so that the costly part compiles to a long SIMD
    loop: their d2 (:func:`_candidate_d2`); g over that run, NaN for a candidate that is not
    a neighbour (:func:`_g_over`); then the sums, in list order, a row at a time
    (:func:`swarm_guidance.kernel_math.row_sums`, which passes over the NaN).
    """
    n = x.shape[0]
    for i in range(n):
        for m in range(_ACC):
            acc[c, i, m] = 0.0
    # The chunk's slots as a view from its first candidate on, so that the g pass is one run.
    first, last = start[i0], start[i1]
    _candidate_d2(x, start, items, i0, i1, buf)
    g = buf[first:]
    md = _min_neighbour_d2(g[: last - first], p[P_RSEN] * p[P_RSEN]) if want_min else np.inf
    _g_over(g, last - first, p)
    for i in range(i0, i1):
        row_sums(x, buf, items, acc, c, i, start[i], start[i + 1])  # type: ignore[call-arg]
    return md


@njit(cache=True, error_model="numpy")
def _pack(x: Array, xp: Array) -> None:
    """xp (n, 8) = R, T, u of the stacked state x (n, 13): what the pair passes read, one
    cache line per agent."""
    for i in range(x.shape[0]):
        for m in range(6):
            xp[i, m] = x[i, m]
        xp[i, 6] = x[i, 12]
        xp[i, 7] = 0.0


@njit(cache=True, parallel=True, error_model="numpy")
def _rows_parallel(
    x: Array,
    p: Array,
    start: NDArray[np.int64],
    items: NDArray[np.int64],
    bounds: NDArray[np.int64],
    acc: Array,
    mind: Array,
    buf: Array,
    want_min: bool,
) -> float:
    """Pair sums on all cores: chunk c = rows bounds[c]..bounds[c+1]-1 into acc[c]."""
    nchunk = bounds.shape[0] - 1
    for c in prange(nchunk):
        mind[c] = _rows(x, p, start, items, bounds[c], bounds[c + 1], acc, c, buf, want_min)
    return mind.min()


@njit(cache=True, error_model="numpy")
def _given_pairs(x: Array, p: Array, pairs: NDArray[np.int64], acc: Array) -> None:
    """Pair sums over an explicit (m, 2) pair list into acc[0], used as given (no distance
    test), as control.control_terms does."""
    n = x.shape[0]
    for i in range(n):
        for m in range(_ACC):
            acc[0, i, m] = 0.0
    a, b, cc, r0 = p[P_A], p[P_B], p[P_C], p[P_R0]
    for q in range(pairs.shape[0]):
        i = pairs[q, 0]
        j = pairs[q, 1]
        dx = x[i, 0] - x[j, 0]
        dy = x[i, 1] - x[j, 1]
        dz = x[i, 2] - x[j, 2]
        t = math.sqrt(dx * dx + dy * dy + dz * dz) - r0
        go = a - b * exp_neg((t * t) / cc)
        acc[0, i, 0] += go * dx
        acc[0, i, 1] += go * dy
        acc[0, i, 2] += go * dz
        acc[0, j, 0] -= go * dx
        acc[0, j, 1] -= go * dy
        acc[0, j, 2] -= go * dz
        for m in range(3):
            acc[0, i, 3 + m] += x[j, 3 + m]
            acc[0, j, 3 + m] += x[i, 3 + m]
        acc[0, i, 6] += x[j, 12]
        acc[0, j, 6] += x[i, 12]
        acc[0, i, 7] += 1.0
        acc[0, j, 7] += 1.0


# --------------------------------------------------------------------------- small swarms


@njit(cache=True, error_model="numpy")
def _soa(x: Array, s: Array) -> None:
    """s[0:7, :n] = the columns X, Y, Z, TX, TY, TZ, u of the stacked state x (n, 13), each
    contiguous (what the small-swarm pair passes read); s (8, npad), row 7 scratch."""
    n = x.shape[0]
    for m in range(6):
        for i in range(n):
            s[m, i] = x[i, m]
    for i in range(n):
        s[6, i] = x[i, 12]


@njit(cache=True, error_model="numpy")
def _direct_d2(s: Array, n: int, d2: Array) -> None:
    """d2 (n (n - 1) / 2,) = squared distances of all pairs i < j, row after row (the order
    of :func:`_rows`' direct list), computed as the reference's test computes them."""
    X, Y, Z = s[0], s[1], s[2]
    k = 0
    for i in range(n):
        xi, yi, zi = X[i], Y[i], Z[i]
        Xs, Ys, Zs = X[i + 1 :], Y[i + 1 :], Z[i + 1 :]
        out = d2[k:]
        for q in range(n - 1 - i):
            dx = xi - Xs[q]
            dy = yi - Ys[q]
            dz = zi - Zs[q]
            out[q] = dx * dx + dy * dy + dz * dz
        k += n - 1 - i


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def _direct_g(d2: Array, p: Array, g: Array) -> None:
    """g[k] = g(r)/r of pair k if it is a neighbour (d2[k] <= r_sen^2), else NaN, over the
    whole list in one loop without a branch (SIMD code, no scalar tail per row). A neighbour's
    g is finite (finite state and parameters), so NaN marks exactly the non-neighbours.

    Contraction lets the exponential's Horner steps be fused multiply-adds (a third faster,
    still within 1 ulp: tests/unit/kernel/test_kernel_math.py); d2 and the neighbour test are
    computed without it, in :func:`_direct_d2`."""
    rs = p[P_RSEN]
    rs2 = rs * rs
    a, b, r0 = p[P_A], p[P_B], p[P_R0]
    inv_c = 1.0 / p[P_C]
    for k in range(d2.shape[0]):
        dk = d2[k]
        t = math.sqrt(dk) - r0
        gk = a - b * exp_neg((t * t) * inv_c)
        g[k] = gk if dk <= rs2 else np.nan


@njit(cache=True, error_model="numpy")
def _direct_spread(g: Array, n: int, G: Array) -> None:
    """The symmetric matrix G (n, npad): G[i, j] = G[j, i] = g of pair (i, j). The diagonal and
    the padding columns are never written (NaN: not neighbours)."""
    k = 0
    for i in range(n):
        row = G[i, i + 1 :]
        gs = g[k:]
        for q in range(n - 1 - i):
            row[q] = gs[q]
        for q in range(n - 1 - i):
            G[i + 1 + q, i] = gs[q]
        k += n - 1 - i


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract"})
def _direct_sums(s: Array, n: int, G: Array, acc: Array) -> None:
    """acc[0, i] = (F, S, sum u, degree) of agent i (the layout of :func:`_rows`) as pure
    reductions over row i of G: F_i = sum_j g_ij (R_i - R_j), S_i = sum_j T_j, sum u_j and
    the count over the neighbours j (G_ij not NaN). Reassociation lets LLVM add each sum in
    SIMD lanes (another order of the same terms: rounding); the neighbour set and g come
    exact from :func:`_direct_g`."""
    X, Y, Z, TX, TY, TZ, U = s[0], s[1], s[2], s[3], s[4], s[5], s[6]
    npad = G.shape[1]
    for i in range(n):
        xi, yi, zi = X[i], Y[i], Z[i]
        Gi = G[i]
        fx = fy = fz = sx = sy = sz = su = dg = 0.0
        for j in range(npad):
            gj = Gi[j]
            nb = gj == gj
            go = gj if nb else 0.0
            w = 1.0 if nb else 0.0
            fx += go * (xi - X[j])
            fy += go * (yi - Y[j])
            fz += go * (zi - Z[j])
            sx += w * TX[j]
            sy += w * TY[j]
            sz += w * TZ[j]
            su += w * U[j]
            dg += w
        acc[0, i, 0] = fx
        acc[0, i, 1] = fy
        acc[0, i, 2] = fz
        acc[0, i, 3] = sx
        acc[0, i, 4] = sy
        acc[0, i, 5] = sz
        acc[0, i, 6] = su
        acc[0, i, 7] = dg


@njit(cache=True, error_model="numpy")
def _min_neighbour_d2(d2: Array, rs2: float) -> float:
    """The smallest d2 <= rs2 in d2 (inf if none). Squared distances (>= 0, not NaN) are
    ordered as their bit patterns read as integers, and an integer minimum compiles to SIMD
    code (a floating-point one does not without fast-math)."""
    bits = d2.view(np.int64)
    m = _INF_BITS
    for k in range(d2.shape[0]):
        m = min(m, bits[k] if d2[k] <= rs2 else _INF_BITS)
    return _bits_to_float(m)  # type: ignore[call-arg]


@njit(cache=True, error_model="numpy")
def _direct(
    x: Array, p: Array, s: Array, d2: Array, g: Array, G: Array, acc: Array, want_min: bool
) -> float:
    """Pair sums of a small swarm over all pairs into acc[0] (the sums of :func:`_rows`,
    direct), in four passes without a scatter: the columns of the state (:func:`_soa`), d2 of
    every pair, g over all of them in one SIMD loop, g spread to a symmetric matrix, and per
    agent reductions over its row. Returns the smallest neighbour d2 if want_min, else inf.

    x: (n, 13) stacked state; s (8, npad), d2 and g (n (n - 1) / 2,), G (n, npad) filled
    with NaN (npad >= n, a multiple of 8): scratch from :func:`_direct_scratch`.
    """
    n = x.shape[0]
    _soa(x, s)
    _direct_d2(s, n, d2)
    _direct_g(d2, p, g)
    _direct_spread(g, n, G)
    _direct_sums(s, n, G, acc)
    if want_min:
        return _min_neighbour_d2(d2, p[P_RSEN] * p[P_RSEN])
    return np.inf


@njit(cache=True, error_model="numpy")
def _direct_scratch(n: int) -> tuple[Array, Array, Array, Array]:
    """Scratch of :func:`_direct` for n agents: s, d2, g, G."""
    npad = max(8, ((n + 7) // 8) * 8)
    m = (n * (n - 1)) // 2
    return np.zeros((8, npad)), np.zeros(m), np.zeros(m), np.full((n, npad), np.nan)


# --------------------------------------------------------------------------- per-agent law


@njit(cache=True, error_model="numpy")
def _clip(v: float, lim: float) -> float:
    return min(max(v, -lim), lim)


@njit(cache=True, error_model="numpy")
def _saturate(
    t0: float, t1: float, t2: float, t3: float, lim: float, p: Array, idx: NDArray[np.int64]
) -> float:
    """One control from its four terms and its limit lim (law.md §5; saturation.py)."""
    scheme = p[P_SCHEME]
    if scheme == 0.0:
        return t0 + t1 + t2 + t3
    if scheme == 1.0:
        return _clip(t0 + t1 + t2 + t3, lim)
    if scheme == 2.0:
        carry = 0.0
        total = 0.0
        for m in range(4):
            k = idx[m]
            tk = t0 if k == 0 else (t1 if k == 1 else (t2 if k == 2 else t3))
            budget = p[P_SH0 + k] * lim + carry
            clipped = _clip(tk, budget)
            carry = budget - abs(clipped)
            total += clipped
        return total
    partial = 0.0
    for m in range(4):
        k = idx[4 + m]
        tk = t0 if k == 0 else (t1 if k == 1 else (t2 if k == 2 else t3))
        partial = _clip(partial + tk, lim)
    return partial


@njit(cache=True, error_model="numpy")
def gain_table(n: int) -> Array:
    """The gain function factor (law.md §3) for every possible degree: (n,), entry d is
    (1 - d / (N + 1)) / (N - 1), computed as control.gain_scale does (zeros if n < 2)."""
    tab = np.zeros(max(n, 1))
    if n >= 2:
        for d in range(n):
            tab[d] = (1.0 - d / (n + 1.0)) / (n - 1.0)
    return tab


@njit(cache=True, error_model="numpy")
def _agent_range(
    i0: int,
    i1: int,
    x: Array,
    acc: Array,
    target: Array,
    informed: NDArray[np.bool_],
    p: Array,
    idx: NDArray[np.int64],
    gains: Array,
    ctrl: Array,
    terms: Array,
    deg_out: Array,
) -> None:
    """Terms and saturated controls of agents i0..i1-1 (law.md §3): ctrl[i] = (a, r, q),
    terms[i] (3, 4) in the order consensus, apf, target, damping; deg_out[i] = L_ii.

    acc: (n_chunks, n, 8) pair sums, added over the chunks here; gains: gain_table(n).
    """
    n = x.shape[0]
    nch = acc.shape[0]
    kc1, kp1, ko1, kd = p[P_KC1], p[P_KP1], p[P_KO1], p[P_KD]
    kc2, kp2, ko2 = p[P_KC2], p[P_KP2], p[P_KO2]
    kc3, kp3, ko3 = p[P_KC3], p[P_KP3], p[P_KO3]
    ucrs = p[P_UCRS]
    is3d = p[P_3D] != 0.0
    gx, gy, gz = target[0], target[1], target[2]
    # The terms first, in a loop without branches (SIMD code), then the saturation scheme
    # in a loop of its own. The gain function's factor is worked out as gain_table does
    # (the same operations on the same numbers), which also covers given pairs that repeat
    # a neighbour (degree >= n).
    big = n >= 2
    n1 = n + 1.0
    nm1 = n - 1.0
    for i in range(i0, i1):
        f0 = f1 = f2 = f3 = f4 = f5 = f6 = deg = 0.0
        for c in range(nch):
            f0 += acc[c, i, 0]
            f1 += acc[c, i, 1]
            f2 += acc[c, i, 2]
            f3 += acc[c, i, 3]
            f4 += acc[c, i, 4]
            f5 += acc[c, i, 5]
            f6 += acc[c, i, 6]
            deg += acc[c, i, 7]
        deg_out[i] = deg
        scale = (1.0 - deg / n1) / nm1 if big else 0.0
        u = x[i, 12]
        tx, ty, tz = x[i, 3], x[i, 4], x[i, 5]
        nx, ny, nz = x[i, 6], x[i, 7], x[i, 8]
        inf = informed[i]
        ex = x[i, 0] - gx if inf else 0.0
        ey = x[i, 1] - gy if inf else 0.0
        ez = x[i, 2] - gz if inf else 0.0
        terms[i, 0, 0] = -kc1 * scale * (deg * u - f6)
        terms[i, 0, 1] = -kp1 * scale * (f0 * tx + f1 * ty + f2 * tz)
        terms[i, 0, 2] = -ko1 * (ex * tx + ey * ty + ez * tz)
        terms[i, 0, 3] = -kd * (u - ucrs)
        terms[i, 1, 0] = kc2 * scale * (f3 * nx + f4 * ny + f5 * nz)
        terms[i, 1, 1] = -kp2 * scale * (f0 * nx + f1 * ny + f2 * nz)
        terms[i, 1, 2] = -ko2 * (ex * nx + ey * ny + ez * nz)
        terms[i, 1, 3] = 0.0
        bx, by, bz = x[i, 9], x[i, 10], x[i, 11]
        q0 = kc3 * scale * (f3 * bx + f4 * by + f5 * bz)
        q1 = -kp3 * scale * (f0 * bx + f1 * by + f2 * bz)
        q2 = -ko3 * (ex * bx + ey * by + ez * bz)
        terms[i, 2, 0] = q0 if is3d else 0.0
        terms[i, 2, 1] = q1 if is3d else 0.0
        terms[i, 2, 2] = q2 if is3d else 0.0
        terms[i, 2, 3] = 0.0
    scheme = p[P_SCHEME]
    for c in range(3):
        lim = p[P_UA + c]
        if c == 2 and not is3d:
            for i in range(i0, i1):
                ctrl[i, 2] = 0.0
        elif scheme == 0.0:
            for i in range(i0, i1):
                ctrl[i, c] = terms[i, c, 0] + terms[i, c, 1] + terms[i, c, 2] + terms[i, c, 3]
        elif scheme == 1.0:
            for i in range(i0, i1):
                v = terms[i, c, 0] + terms[i, c, 1] + terms[i, c, 2] + terms[i, c, 3]
                ctrl[i, c] = min(max(v, -lim), lim)
        else:
            for i in range(i0, i1):
                t = terms[i, c]
                ctrl[i, c] = _saturate(t[0], t[1], t[2], t[3], lim, p, idx)


@njit(cache=True, error_model="numpy")
def _agents(
    x: Array, acc: Array, target: Array, informed: NDArray[np.bool_], p: Array,
    idx: NDArray[np.int64], gains: Array, ctrl: Array, terms: Array, deg: Array,
) -> None:  # fmt: skip
    _agent_range(0, x.shape[0], x, acc, target, informed, p, idx, gains, ctrl, terms, deg)


@njit(cache=True, parallel=True, error_model="numpy")
def _agents_parallel(
    x: Array, acc: Array, target: Array, informed: NDArray[np.bool_], p: Array,
    idx: NDArray[np.int64], gains: Array, ctrl: Array, terms: Array, deg: Array,
) -> None:  # fmt: skip
    n = x.shape[0]
    blocks = 16
    for k in prange(blocks):
        _agent_range(k * n // blocks, (k + 1) * n // blocks, x, acc, target, informed, p, idx,
                     gains, ctrl, terms, deg)  # fmt: skip


@njit(cache=True, error_model="numpy")
def _obstacles(
    x: Array, obs: Array, orad: Array, ogain: Array, p: Array, idx: NDArray[np.int64],
    deg: Array, ctrl: Array, terms: Array,
) -> None:  # fmt: skip
    """Add the obstacles' repulsion to the APF terms of every agent and saturate again
    (control.compute_controls with obstacles_m): for each obstacle o with d2 <= (r_sen +
    rho_o)^2, gamma_o min(g(d_io), 0) Rhat_io into Fo_i (d_io = r_io for radius 0, else
    max(r_io - rho_o, r0)), and terms[i, :, 1] += -kp*_i Fo_i . (T_i, N_i, B_i) with kp*_i
    scaled by the gain function at degree L_ii + M_i and swarm size N + m.

    obs: (m, 3) finite, ENU m; orad, ogain: (m,) radii (m) and gains; deg (n,) L_ii; ctrl
    (n, 3) and terms (n, 3, 4) as _agents left them. Agents with no obstacle in range are
    left exactly as they were. O(n m): obstacles are few.
    """
    n, m = x.shape[0], obs.shape[0]
    rs = p[P_RSEN]
    a, b, cc, r0 = p[P_A], p[P_B], p[P_C], p[P_R0]
    kp1, kp2, kp3 = p[P_KP1], p[P_KP2], p[P_KP3]
    ua, ur, uq = p[P_UA], p[P_UR], p[P_UQ]
    ntot = n + m
    for i in range(n):
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        fx = fy = fz = 0.0
        cnt = 0
        for o in range(m):
            dx = xi - obs[o, 0]
            dy = yi - obs[o, 1]
            dz = zi - obs[o, 2]
            d2 = dx * dx + dy * dy + dz * dz
            lim = rs + orad[o]
            if d2 <= lim * lim:
                cnt += 1
                r = math.sqrt(d2)
                if orad[o] > 0.0:
                    d = max(r - orad[o], r0)
                    ratio = d / r
                else:
                    d = r
                    ratio = 1.0
                t = d - r0
                go = (a - b * exp_neg((t * t) / cc)) * ratio * ogain[o]
                if go < 0.0:  # repulsion only
                    fx += go * dx
                    fy += go * dy
                    fz += go * dz
        if cnt == 0:
            continue
        so = (1.0 - (deg[i] + cnt) / (ntot + 1.0)) / (ntot - 1.0)
        terms[i, 0, 1] += -kp1 * so * (fx * x[i, 3] + fy * x[i, 4] + fz * x[i, 5])
        terms[i, 1, 1] += -kp2 * so * (fx * x[i, 6] + fy * x[i, 7] + fz * x[i, 8])
        t0 = terms[i, 0]
        t1 = terms[i, 1]
        ctrl[i, 0] = _saturate(t0[0], t0[1], t0[2], t0[3], ua, p, idx)
        ctrl[i, 1] = _saturate(t1[0], t1[1], t1[2], t1[3], ur, p, idx)
        if p[P_3D] != 0.0:
            terms[i, 2, 1] += -kp3 * so * (fx * x[i, 9] + fy * x[i, 10] + fz * x[i, 11])
            t2 = terms[i, 2]
            ctrl[i, 2] = _saturate(t2[0], t2[1], t2[2], t2[3], uq, p, idx)


# --------------------------------------------------------------------------- the RK4 loop


@njit(cache=True, error_model="numpy")
def _balance(start: NDArray[np.int64], nchunk: int) -> NDArray[np.int64]:
    """Row bounds (nchunk + 1,) splitting a half list into chunks of about equal pair counts."""
    n = start.shape[0] - 1
    b = np.empty(nchunk + 1, dtype=np.int64)
    total = start[n]
    for c in range(nchunk + 1):
        b[c] = np.searchsorted(start, (total * c) // nchunk)
    b[0] = 0
    b[nchunk] = n
    for c in range(1, nchunk + 1):
        b[c] = min(max(b[c], b[c - 1]), n)
    return b


@njit(cache=True, error_model="numpy")
def _moved_too_far(x: Array, Rb: Array, limit: float) -> bool:
    """Whether any agent has moved more than ``limit`` since the list was built at Rb,
    relative to the swarm's mean displacement.

    Pair separations do not change under a common translation, so the displacements d_i are
    measured from their mean m: a pair's separation has changed by at most
    |d_i - m| + |d_j - m| <= 2 limit, less than the skin for limit = 0.45 skin. A swarm
    flying together then keeps its list for as long as its shape allows.
    """
    n = x.shape[0]
    mx = my = mz = 0.0
    for i in range(n):
        mx += x[i, 0] - Rb[i, 0]
        my += x[i, 1] - Rb[i, 1]
        mz += x[i, 2] - Rb[i, 2]
    mx /= n
    my /= n
    mz /= n
    lim2 = limit * limit
    for i in range(n):
        dx = x[i, 0] - Rb[i, 0] - mx
        dy = x[i, 1] - Rb[i, 1] - my
        dz = x[i, 2] - Rb[i, 2] - mz
        if dx * dx + dy * dy + dz * dz > lim2:
            return True
    return False


@njit(cache=True, error_model="numpy")
def _derivative(x: Array, ctrl: Array, k: Array) -> None:
    """k (n, 13) = the model right-hand side (models.derivative) at x for ctrl (n, 3)."""
    for i in range(x.shape[0]):
        a, r, q = ctrl[i, 0], ctrl[i, 1], ctrl[i, 2]
        u = x[i, 12]
        for m in range(3):
            T = x[i, 3 + m]
            k[i, m] = u * T
            k[i, 3 + m] = r * x[i, 6 + m] + q * x[i, 9 + m]
            k[i, 6 + m] = -r * T
            k[i, 9 + m] = -q * T
        k[i, 12] = a


@njit(cache=True, error_model="numpy")
def _orthonormalise(x: Array) -> None:
    """Gram-Schmidt on T, then N, then B = T x N, in place on the stacked state (state.py)."""
    for i in range(x.shape[0]):
        # One division per vector, then products by the reciprocal (rounding-level).
        it = 1.0 / math.sqrt(x[i, 3] * x[i, 3] + x[i, 4] * x[i, 4] + x[i, 5] * x[i, 5])
        tx, ty, tz = x[i, 3] * it, x[i, 4] * it, x[i, 5] * it
        d = x[i, 6] * tx + x[i, 7] * ty + x[i, 8] * tz
        nx, ny, nz = x[i, 6] - d * tx, x[i, 7] - d * ty, x[i, 8] - d * tz
        inn = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = nx * inn, ny * inn, nz * inn
        x[i, 3], x[i, 4], x[i, 5] = tx, ty, tz
        x[i, 6], x[i, 7], x[i, 8] = nx, ny, nz
        x[i, 9] = ty * nz - tz * ny
        x[i, 10] = tz * nx - tx * nz
        x[i, 11] = tx * ny - ty * nx


@njit(cache=True, error_model="numpy")
def _nearest_informed_sq(x: Array, informed: NDArray[np.bool_], w: Array) -> float:
    best = np.inf
    for i in range(x.shape[0]):
        if informed[i]:
            dx = x[i, 0] - w[0]
            dy = x[i, 1] - w[1]
            dz = x[i, 2] - w[2]
            best = min(best, dx * dx + dy * dy + dz * dz)
    return best


@njit(cache=True, nogil=True, error_model="numpy")
def _run(
    x: Array,
    informed: NDArray[np.bool_],
    wps: Array,
    switch_radius: float,
    p: Array,
    idx: NDArray[np.int64],
    dt: float,
    n_steps: int,
    step0: int,
    step1: int,
    log_steps: NDArray[np.int64],
    istate: NDArray[np.int64],
    fstate: Array,
    wp_times: Array,
    logs_f: Array,
    logs_s: Array,
    logs_t: Array,
    logs_wp: NDArray[np.int64],
    direct: bool,
    nchunk: int,
    parallel: bool,
    skin: float,
    start: NDArray[np.int64],
    items: NDArray[np.int64],
    Rb: Array,
    built: bool,
    obs0: Array,
    obsv: Array,
    orad: Array,
    ogain: Array,
) -> tuple[NDArray[np.int64], NDArray[np.int64], bool]:
    """Steps step0..step1-1 of the run (the last evaluates and logs only, as simulate does).

    obs0, obsv (m, 3), orad, ogain (m,): obstacles at t = 0 and their velocities, radii and
    gains (m = 0: none), placed at each stage's time as the reference simulator places them.

    x: (n, 13) stacked state at step0, updated in place. istate = (waypoint index, next log row,
    half-list builds so far); fstate = (min d2, max |a|, max |r|, max |q|) so far. logs_f (4, K,
    n, 3) R, T, N, B; logs_s (4, K, n) u, a, r, q; logs_t (3, K, n, 4) the terms of a, r, q;
    logs_wp (K,) (each plane a trajectory's array as it is). direct: all pairs,
    else a half Verlet list with the given skin (m), its rows split into ``nchunk`` chunks of
    balanced work with their own accumulators; parallel: the chunks on all cores (and the
    per-agent loop too from PARALLEL_AGENTS_MIN agents), else one after the other. The sums are
    the same either way, so the result does not depend on ``parallel``. The half list (start,
    items), the positions it was built at (Rb, (n, 3), updated in place) and whether it is built
    carry over from one call to the next; returns the list and the flag.
    """
    n = x.shape[0]
    nwp = wps.shape[0]
    x0 = x.copy()
    xs = np.empty_like(x)
    k1 = np.empty_like(x)
    k2 = np.empty_like(x)
    k3 = np.empty_like(x)
    k4 = np.empty_like(x)
    x0f, xsf = x0.reshape(n * 13), xs.reshape(n * 13)
    k1f, k2f = k1.reshape(n * 13), k2.reshape(n * 13)
    k3f, k4f = k3.reshape(n * 13), k4.reshape(n * 13)
    ctrl = np.zeros((n, 3))
    terms = np.zeros((n, 3, 4))
    deg = np.zeros(n)
    acc = np.zeros((nchunk, n, _ACC))
    mind = np.zeros(nchunk)
    # Scratch for the pair passes, as long as the candidate list (grown with it).
    xp = np.zeros((n, 8))
    buf = np.zeros(0 if direct else items.shape[0])
    # Scratch of the small-swarm passes (all pairs, no scatter).
    ds, dd2, dgb, dG = _direct_scratch(n if direct else 0)
    # Chunks of about equal numbers of candidate pairs of the half list, re-balanced at each
    # rebuild. The bounds follow from the list alone, and the list from the trajectory, so
    # the grouping of the sums does not depend on the number of cores nor on how the run is
    # cut into calls.
    bounds = _balance(start, nchunk)
    par_agents = parallel and n >= PARALLEL_AGENTS_MIN
    gains = gain_table(n)
    wp = istate[0]
    li = istate[1]
    half_dt = 0.5 * dt
    sixth_dt = dt / 6.0
    n_obs = obs0.shape[0]
    obs = np.empty_like(obs0)

    for step in range(step0, step1):
        target = wps[wp]
        for s in range(4):
            if s == 0:
                src = x0
            else:
                src = xs
                kk = k1 if s == 1 else (k2 if s == 2 else k3)
                h = half_dt if s < 3 else dt
                kf = kk.reshape(n * 13)
                for v in range(n * 13):  # flat views: one SIMD loop
                    xsf[v] = x0f[v] + h * kf[v]
            if not direct and (not built or _moved_too_far(src, Rb, 0.45 * skin)):
                Rb[:, :] = src[:, 0:3]
                start, items = half_list(Rb, p[P_RSEN] + skin)
                istate[2] += 1
                bounds = _balance(start, nchunk)
                if items.shape[0] > buf.shape[0]:
                    buf = np.zeros(items.shape[0] + items.shape[0] // 4)
                built = True
            if direct:
                md = _direct(src, p, ds, dd2, dgb, dG, acc, s == 0)
            elif parallel:
                _pack(src, xp)
                md = _rows_parallel(xp, p, start, items, bounds, acc, mind, buf, s == 0)
            else:
                _pack(src, xp)
                md = np.inf
                for c in range(nchunk):
                    md = min(md, _rows(xp, p, start, items, bounds[c], bounds[c + 1], acc, c,
                                       buf, s == 0))  # fmt: skip
            if par_agents:
                _agents_parallel(src, acc, target, informed, p, idx, gains, ctrl, terms, deg)
            else:
                _agents(src, acc, target, informed, p, idx, gains, ctrl, terms, deg)
            if n_obs > 0:
                tt = step * dt + (0.0 if s == 0 else (half_dt if s < 3 else dt))
                for o in range(n_obs):
                    for m in range(3):
                        obs[o, m] = obs0[o, m] + tt * obsv[o, m]
                _obstacles(src, obs, orad, ogain, p, idx, deg, ctrl, terms)
            if s == 0:
                fstate[0] = min(fstate[0], md)
                for i in range(n):
                    fstate[1] = max(fstate[1], abs(ctrl[i, 0]))
                    fstate[2] = max(fstate[2], abs(ctrl[i, 1]))
                    fstate[3] = max(fstate[3], abs(ctrl[i, 2]))
                if li < log_steps.shape[0] and step == log_steps[li]:
                    for i in range(n):
                        for m in range(3):
                            for f in range(4):
                                logs_f[f, li, i, m] = x0[i, 3 * f + m]
                            for t in range(4):
                                logs_t[m, li, i, t] = terms[i, m, t]
                            logs_s[1 + m, li, i] = ctrl[i, m]
                        logs_s[0, li, i] = x0[i, 12]
                    logs_wp[li] = wp
                    li += 1
                if step == n_steps:
                    break
            kk = k1 if s == 0 else (k2 if s == 1 else (k3 if s == 2 else k4))
            _derivative(src, ctrl, kk)
        if step == n_steps:
            break
        for v in range(n * 13):
            x0f[v] = x0f[v] + sixth_dt * (k1f[v] + 2.0 * k2f[v] + 2.0 * k3f[v] + k4f[v])
        _orthonormalise(x0)
        # Waypoint rule (mission.sequencing.advance_waypoint), then the last waypoint's time.
        if wp < nwp - 1:
            if _nearest_informed_sq(x0, informed, wps[wp]) <= switch_radius * switch_radius:
                wp_times[wp] = (step + 1) * dt
                wp += 1
        elif np.isnan(wp_times[wp]) and (
            _nearest_informed_sq(x0, informed, wps[wp]) <= switch_radius * switch_radius
        ):
            wp_times[wp] = (step + 1) * dt
    x[:, :] = x0
    istate[0] = wp
    istate[1] = li
    return start, items, built


# --------------------------------------------------------------------------- Python entries


class _CoreChooser:
    """Chooses, piece by piece, between one core and all (ADAPT_CHUNK_S, REPROBE_EVERY).

    One core is measured first, then all cores in a short probe; the faster is kept, in
    pieces of about ADAPT_CHUNK_S, and the slower is probed again after REPROBE_EVERY pieces,
    an interval that doubles each time the probe confirms it slower, up to REPROBE_MAX.
    Probes last about ADAPT_CHUNK_S / PROBE_FRACTION, so a mode that is very slow costs
    little.
    """

    def __init__(self, enabled: bool, most: int):
        self.enabled = enabled
        self.most = most
        self.chunk = min(most, 16) if enabled else most
        self.rate: dict[bool, float | None] = {False: None, True: None}  # s per step
        self.interval = REPROBE_EVERY
        self.next_probe = 0
        self.k = 0

    def next(self) -> tuple[bool, int, bool]:
        """(on all cores?, steps, is a probe?) of the next piece."""
        serial, par = self.rate[False], self.rate[True]
        if not self.enabled or serial is None:
            return False, self.chunk, False
        if par is not None and self.k < self.next_probe:
            return par < serial, self.chunk, False
        mode = True if par is None else not (par < serial)
        steps = max(1, self.chunk // PROBE_FRACTION)
        r = self.rate[mode]
        if r is not None:
            steps = max(1, min(steps, round(ADAPT_CHUNK_S / PROBE_FRACTION / r)))
        return mode, steps, True

    def record(self, parallel: bool, steps: int, seconds: float, probe: bool) -> None:
        self.k += 1
        if not self.enabled:
            return
        per = seconds / steps
        self.rate[parallel] = per
        serial, par = self.rate[False], self.rate[True]
        if probe and serial is not None and par is not None:
            slower = (par >= serial) if parallel else (serial > par)
            self.interval = min(2 * self.interval, REPROBE_MAX) if slower else REPROBE_EVERY
            self.next_probe = self.k + self.interval
        elif not probe:
            self.chunk = max(1, min(round(ADAPT_CHUNK_S / max(per, 1e-9)), self.most))


class _DiagnosticsBeside:
    """The dense diagnostics (:func:`_diagnostics_run`) of the samples logged so far, on one
    worker thread while the loop (which releases the GIL) goes on; the last samples on all
    cores when it has ended. Values as :func:`diagnostics` gives them: each run of samples
    reuses λ2 only for a Laplacian equal to the previous sample's."""

    def __init__(self, R: Array, T: Array, u: Array, problem: Problem, want_lambda2: bool):
        params = problem.params
        gn, ag = params.gains, params.agent
        self.p, _ = pack_params(params)
        self.c0 = C0(gn.apf_a, params.apf_b, gn.apf_c, ag.wingspan, ag.separation)
        self.wps = compiled_arg(problem.waypoints_m, np.float64)
        self.informed = compiled_arg(problem.informed, np.bool_)
        self.want = bool(want_lambda2)
        self.R, self.T, self.u = R, T, u  # the logs, rows final once logged
        n_log = u.shape[0]
        self.targets = np.zeros((n_log, 3))
        self.out = np.zeros((n_log, 5))
        self.done = 0
        self.pool = ThreadPoolExecutor(max_workers=1)
        self.futures: list[Future[None]] = []

    def _take(self, logs_wp: NDArray[np.int64], k1: int) -> int:
        k0 = self.done
        self.targets[k0:k1] = self.wps[logs_wp[k0:k1]]
        self.done = k1
        return k0

    def add(self, logs_wp: NDArray[np.int64], logged: int) -> None:
        """Start the diagnostics of the samples logged since the last call (``logged`` rows
        of the logs are final)."""
        if logged > self.done:
            k0 = self._take(logs_wp, logged)
            self.futures.append(self.pool.submit(
                _diagnostics_run, self.R, self.T, self.u, self.targets, self.informed, self.p,
                self.c0, self.want, self.out, k0, logged))  # fmt: skip

    def finish(self, logs_wp: NDArray[np.int64]) -> Array:
        """Wait for the worker, compute the remaining samples; returns out (K, 5): K, J_H,
        J_F, J_T, λ2."""
        try:
            for f in self.futures:
                f.result()
        finally:
            self.pool.shutdown()
        n_log = self.out.shape[0]
        if n_log > self.done:
            k0 = self._take(logs_wp, n_log)
            R, T, u, tg = self.R[k0:], self.T[k0:], self.u[k0:], self.targets[k0:]
            _diagnostics_dense(R, T, u, tg, self.informed, self.p, self.c0, self.want,
                               self.out[k0:])  # fmt: skip
        return self.out


def _fill(traj: Trajectory, out: Array) -> None:
    """traj's K_, J_H, J_F, J_T, V and λ2 from out (K, 5) (the dense diagnostics' layout)."""
    traj.K_[:], traj.J_H[:], traj.J_F[:], traj.J_T[:] = out[:, 0:4].T
    traj.V[:] = out[:, 0] + out[:, 1] + out[:, 2] + out[:, 3]
    traj.lambda2[:] = out[:, 4]


def simulate_fast(
    problem: Problem,
    initial: SwarmState,
    dt: float,
    duration: float,
    log_every: int = 10,
    progress: Callable[[int, int], None] | None = None,
    *,
    lambda2: bool | None = None,
    threads: int | None = None,
    skin_m: float | None = None,
) -> Trajectory:
    """The kernel's equivalent of :func:`swarm_guidance.simulate.simulate`, same Trajectory.

    problem, initial, dt (s), duration (s), log_every, progress: as for ``simulate``.
    lambda2: compute λ2 at the logged samples (default: if n_agents <= LAMBDA2_MAX_AGENTS,
    else NaN). threads: cores to use at most (default numba's thread count); from
    PARALLEL_MIN_AGENTS agents the loop times itself and uses them only while that is
    faster, with the same result either way. skin_m: Verlet skin, m (default
    SKIN_FRACTION * r_sen). ``problem.neighbour_method`` does not change the result
    (every method gives the same neighbour set) and is ignored.
    """
    n_steps, log_steps = log_schedule(duration, dt, log_every)
    n_log = len(log_steps)
    n = initial.n_agents
    params = problem.params
    p, idx = pack_params(params)
    check_problem(problem)
    ob = problem.obstacles
    if ob is not None and ob.count > 0:
        obs0, obsv, orad, ogain = (compiled_arg(a, np.float64) for a in (
            ob.position_m, ob.velocity_mps, ob.radius_m, ob.gain))  # fmt: skip
    else:
        obs0, obsv = np.zeros((0, 3)), np.zeros((0, 3))
        orad, ogain = np.zeros(0), np.zeros(0)
    wps = compiled_arg(problem.waypoints_m, np.float64)
    informed = compiled_arg(problem.informed, np.bool_)
    threads = numba.get_num_threads() if threads is None else max(1, int(threads))
    direct = n <= DIRECT_MAX_AGENTS
    nchunk = 1 if direct else CHUNKS
    skin = SKIN_FRACTION * params.agent.sensing_range if skin_m is None else float(skin_m)
    if not skin > 0.0:
        raise ValueError(f"skin_m must be > 0, got {skin}")

    x = np.ascontiguousarray(initial.stacked(), dtype=np.float64).copy()
    # The logs as the trajectory's arrays: each plane is one of them, C-contiguous.
    logs_f = np.zeros((4, n_log, n, 3))
    logs_s = np.zeros((4, n_log, n))
    logs_t = np.zeros((3, n_log, n, 4))
    logs_wp = np.zeros(n_log, dtype=np.int64)
    istate = np.zeros(3, dtype=np.int64)
    fstate = np.array([np.inf, 0.0, 0.0, 0.0])
    wp_times = np.full(wps.shape[0], np.nan)
    steps = np.asarray(log_steps, dtype=np.int64)

    most = n_steps + 1 if progress is None else max(1, (n_steps + 1) // PROGRESS_CHUNKS)
    cores_on = threads > 1 and n >= PARALLEL_MIN_AGENTS
    want_lambda2 = (n <= LAMBDA2_MAX_AGENTS) if lambda2 is None else bool(lambda2)
    # On one core with another free, the dense diagnostics run beside the loop.
    beside = None
    if threads > 1 and not cores_on and n <= graph.DENSE_LAMBDA2_MAX and n_log > 1:
        beside = _DiagnosticsBeside(logs_f[0], logs_f[1], logs_s[0], problem, want_lambda2)
        most = min(most, max(1, (n_steps + 1) // DIAG_PIECES))
    cores = _CoreChooser(cores_on, most)
    par_steps = 0
    vstart = np.zeros(n + 1, dtype=np.int64)  # the half Verlet list, kept across pieces
    vitems = np.empty(0, dtype=np.int64)
    Rb = np.zeros((n, 3))
    built = False
    prev = numba.get_num_threads()
    numba.set_num_threads(min(threads, int(numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
    try:
        s0 = 0
        while s0 <= n_steps:
            par, piece, probe = cores.next()
            s1 = min(s0 + piece, n_steps + 1)
            t0 = time.perf_counter()
            vstart, vitems, built = _run(
                x, informed, wps, float(problem.switch_radius_m), p, idx, float(dt), n_steps,
                s0, s1, steps, istate, fstate, wp_times, logs_f, logs_s, logs_t, logs_wp,
                direct, nchunk, par, skin, vstart, vitems, Rb, built, obs0, obsv, orad, ogain,
            )  # fmt: skip
            cores.record(par, s1 - s0, time.perf_counter() - t0, probe)
            par_steps += (s1 - s0) if par else 0
            if progress is not None:
                progress(min(s1, n_steps), n_steps)
            if beside is not None and s1 <= n_steps:  # the last piece's: on all cores, after
                beside.add(logs_wp, int(istate[1]))
            s0 = s1
        out = None if beside is None else beside.finish(logs_wp)
    finally:
        if beside is not None:
            beside.pool.shutdown()
        numba.set_num_threads(prev)

    traj_t = steps.astype(np.float64) * float(dt)
    traj = Trajectory(
        t=traj_t,
        R=logs_f[0],
        T=logs_f[1],
        N=logs_f[2],
        B=logs_f[3],
        u=logs_s[0],
        a=logs_s[1],
        r=logs_s[2],
        q=logs_s[3],
        terms_a=logs_t[0],
        terms_r=logs_t[1],
        terms_q=logs_t[2],
        waypoint_index=logs_wp,
        lambda2=np.full(n_log, np.nan),
        V=np.zeros(n_log),
        K_=np.zeros(n_log),
        J_H=np.zeros(n_log),
        J_F=np.zeros(n_log),
        J_T=np.zeros(n_log),
        informed=problem.informed.copy(),
        waypoints_m=problem.waypoints_m.copy(),
        waypoint_times=wp_times,
        dt=dt,
        min_distance_step=math.sqrt(fstate[0]),
        max_abs_a_step=float(fstate[1]),
        max_abs_r_step=float(fstate[2]),
        max_abs_q_step=float(fstate[3]),
        obstacles_R=(obs0[None] + traj_t[:, None, None] * obsv[None]) if obs0.shape[0] else None,
        obstacle_radius_m=orad.copy() if obs0.shape[0] else None,
    )
    traj.extra["parallel_step_fraction"] = par_steps / (n_steps + 1)
    traj.extra["verlet_builds"] = int(istate[2])  # 0: all pairs checked directly
    if out is not None:
        _fill(traj, out)
    else:
        diagnostics(traj, problem, lambda2=want_lambda2)
    return traj


@njit(cache=True, error_model="numpy")
def _node_parts(
    R: Array, T: Array, u: Array, target: Array, informed: NDArray[np.bool_], out: Array
) -> None:
    """The parts of V that need no pairs, for one state: out[0] = K, out[1] = J_H,
    out[3] = J_T (the sum identities of energy.energy). R, T (n, 3); u (n,); target (3,)."""
    n = u.shape[0]
    su = suu = stx = sty = stz = stt = jt = 0.0
    for i in range(n):
        su += u[i]
        suu += u[i] * u[i]
        stx += T[i, 0]
        sty += T[i, 1]
        stz += T[i, 2]
        stt += T[i, 0] ** 2 + T[i, 1] ** 2 + T[i, 2] ** 2
        if informed[i]:
            ex = R[i, 0] - target[0]
            ey = R[i, 1] - target[1]
            ez = R[i, 2] - target[2]
            jt += ex * ex + ey * ey + ez * ez
    out[0] = 0.5 * (n * suu - su * su)
    out[1] = n * (n - 1) / 2.0 - 0.5 * (stx * stx + sty * sty + stz * stz - stt)
    out[3] = 0.5 * jt


@njit(cache=True, error_model="numpy")
def _pair_energy(r: float, p: Array, c0: float) -> float:
    """One pair's term of J_F at distance r (potentials.pair_energy)."""
    a, b, c, r0 = p[P_A], p[P_B], p[P_C], p[P_R0]
    erf_k = r0 * (math.sqrt(math.pi * c) / 2.0)
    inner = -(c / 2.0) * math.exp(-((r - r0) ** 2) / c) + erf_k * math.erf(
        (r - r0) / math.sqrt(c)
    )
    return c0 + (a * r * r / 2.0 - b * inner)


@njit(cache=True, error_model="numpy")
def _energy_pairs(
    R: Array, T: Array, u: Array, target: Array, informed: NDArray[np.bool_],
    pairs: NDArray[np.int64], p: Array, c0: float, out: Array,
) -> None:  # fmt: skip
    """out[0:4] = K, J_H, J_F, J_T of one state, J_F over the given (m, 2) pairs."""
    _node_parts(R, T, u, target, informed, out)
    jf = 0.0
    for q in range(pairs.shape[0]):
        i, j = pairs[q, 0], pairs[q, 1]
        dx = R[i, 0] - R[j, 0]
        dy = R[i, 1] - R[j, 1]
        dz = R[i, 2] - R[j, 2]
        jf += _pair_energy(math.sqrt(dx * dx + dy * dy + dz * dz), p, c0)
    out[2] = jf


@njit(cache=True, nogil=True, error_model="numpy")
def _diagnostics_run(
    R: Array, T: Array, u: Array, targets: Array, informed: NDArray[np.bool_], p: Array,
    c0: float, want_lambda2: bool, out: Array, k0: int, k1: int,
) -> None:  # fmt: skip
    """K, J_H, J_F, J_T and λ2 of the logged samples k0..k1-1, in order, into out[k0:k1].

    R, T (K, n, 3); u (K, n); targets (K, 3); out (K, 5). λ2 from a dense Laplacian, for
    small swarms only (O(n^2) memory). λ2 depends on the graph alone, which changes at few of
    the logged samples: a sample whose Laplacian equals the previous one's (in this run of
    samples) takes its λ2 (the same matrix, the same eigen-solve, the same value) instead of
    solving again. Releases the GIL (the simulator runs it beside its loop).
    """
    n = u.shape[1]
    rs = p[P_RSEN]
    rs2 = rs * rs
    m = n if want_lambda2 else 1
    L = np.zeros((m, m))
    Lp = np.zeros((m, m))
    lam = np.nan
    have = False
    for k in range(k0, k1):
        _node_parts(R[k], T[k], u[k], targets[k], informed, out[k])
        if want_lambda2:
            L[:, :] = 0.0
        jf = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                dx = R[k, i, 0] - R[k, j, 0]
                dy = R[k, i, 1] - R[k, j, 1]
                dz = R[k, i, 2] - R[k, j, 2]
                d2 = dx * dx + dy * dy + dz * dz
                if d2 <= rs2:
                    jf += _pair_energy(math.sqrt(d2), p, c0)
                    if want_lambda2:
                        L[i, j] = -1.0
                        L[j, i] = -1.0
                        L[i, i] += 1.0
                        L[j, j] += 1.0
        out[k, 2] = jf
        if want_lambda2 and n >= 2:
            same = have
            if same:
                for i in range(n):
                    for j in range(n):
                        if L[i, j] != Lp[i, j]:
                            same = False
                            break
                    if not same:
                        break
            if not same:
                w = np.linalg.eigvalsh(L)
                lam = max(w[1], 0.0)
                Lp[:, :] = L
                have = True
            out[k, 4] = lam
        elif n < 2:
            out[k, 4] = 0.0
        else:
            out[k, 4] = np.nan


@njit(cache=True, parallel=True, error_model="numpy")
def _diagnostics_dense(
    R: Array, T: Array, u: Array, targets: Array, informed: NDArray[np.bool_], p: Array,
    c0: float, want_lambda2: bool, out: Array,
) -> None:  # fmt: skip
    """:func:`_diagnostics_run` over every logged sample, cut into DIAG_BLOCKS runs of
    samples spread over the cores."""
    n_log = u.shape[0]
    nb = min(DIAG_BLOCKS, n_log)
    for blk in prange(nb):
        _diagnostics_run(R, T, u, targets, informed, p, c0, want_lambda2, out,
                         blk * n_log // nb, (blk + 1) * n_log // nb)  # fmt: skip


@njit(cache=True, nogil=True, error_model="numpy")
def _diagnostics_sparse_run(
    R: Array, T: Array, u: Array, targets: Array, informed: NDArray[np.bool_], p: Array,
    c0: float, want_lambda2: bool, skin: float, tol_rel: float, maxiter: int, X: Array,
    out: Array, k0: int, k1: int,
) -> None:  # fmt: skip
    """K, J_H, J_F, J_T and λ2 of the logged samples k0..k1-1, in order, into out[k0:k1]
    (out (K, 5), the dense diagnostics' layout), for a large swarm.

    The pairs of each sample are those of a half Verlet list at r_sen + skin carried from
    sample to sample (rebuilt, as in the loop, once an agent has moved more than 0.45 skin
    relative to the swarm's mean displacement since the build) put to the exact test: the
    pairs of :func:`half_list` at r_sen, in the same order, so J_F is summed as over
    :func:`swarm_guidance.kernel_cells.half_to_pairs`. λ2: 0.0 if the graph is disconnected, else
    :func:`swarm_guidance.kernel_fiedler.fiedler` with tol = tol_rel times the largest
    degree, from the block X (b, n) (updated: each sample starts from the last one's
    vectors); NaN where that solve missed its check (the caller solves those again).
    """
    n = u.shape[1]
    rs = p[P_RSEN]
    rs2 = rs * rs
    Rb = np.zeros((n, 3))
    cstart = np.zeros(n + 1, dtype=np.int64)
    citems = np.empty(0, dtype=np.int64)
    hstart = np.zeros(n + 1, dtype=np.int64)
    hitems = np.empty(0, dtype=np.int64)
    built = False
    for k in range(k0, k1):
        Rk = R[k]
        if not built or _moved_too_far(Rk, Rb, 0.45 * skin):
            Rb[:, :] = Rk
            cstart, citems = half_list(Rb, rs + skin)
            hitems = np.empty(citems.shape[0], dtype=np.int64)
            built = True
        w = 0
        jf = 0.0
        for i in range(n):
            hstart[i] = w
            xi, yi, zi = Rk[i, 0], Rk[i, 1], Rk[i, 2]
            for q in range(cstart[i], cstart[i + 1]):
                j = citems[q]
                dx = xi - Rk[j, 0]
                dy = yi - Rk[j, 1]
                dz = zi - Rk[j, 2]
                d2 = dx * dx + dy * dy + dz * dz
                if d2 <= rs2:
                    hitems[w] = j
                    w += 1
                    jf += _pair_energy(math.sqrt(d2), p, c0)
        hstart[n] = w
        _node_parts(Rk, T[k], u[k], targets[k], informed, out[k])
        out[k, 2] = jf
        if not want_lambda2:
            out[k, 4] = np.nan
            continue
        out[k, 4] = 0.0 if n < 2 else _lambda2_half(n, hstart, hitems[:w], X, tol_rel, maxiter)


@njit(cache=True, nogil=True, error_model="numpy")
def _lambda2_half(n: int, start: NDArray[np.int64], items: NDArray[np.int64], X: Array,
                  tol_rel: float, maxiter: int) -> float:  # fmt: skip
    """λ2 of the graph of the half list (start, items) (rows in increasing order), n >= 2: 0.0
    if it is disconnected, else :func:`swarm_guidance.kernel_fiedler.fiedler` from the block
    X (overwritten with the Ritz vectors) with tol = tol_rel times the largest degree; NaN if
    that solve missed its check."""
    indptr, indices = neighbour_rows(n, start, items)
    if not connected(indptr, indices):
        return 0.0
    dmax = 0
    for i in range(n):
        dmax = max(dmax, indptr[i + 1] - indptr[i])
    lam, _ = fiedler(indptr, indices, X, tol_rel * dmax, maxiter)
    return lam


@njit(cache=True, parallel=True, error_model="numpy")
def _diagnostics_sparse(
    R: Array, T: Array, u: Array, targets: Array, informed: NDArray[np.bool_], p: Array,
    c0: float, want_lambda2: bool, skin: float, tol_rel: float, maxiter: int, X: Array,
    out: Array,
) -> None:  # fmt: skip
    """:func:`_diagnostics_sparse_run` over every logged sample, cut into X.shape[0] runs of
    samples (SPARSE_DIAG_BLOCKS, a fixed number, so that the warm starts and so the values
    do not depend on the number of cores) spread over the cores; X (blocks, b, n) the start
    of each run."""
    n_log = u.shape[0]
    nb = X.shape[0]
    for blk in prange(nb):
        _diagnostics_sparse_run(R, T, u, targets, informed, p, c0, want_lambda2, skin,
                                tol_rel, maxiter, X[blk], out, blk * n_log // nb,
                                (blk + 1) * n_log // nb)  # fmt: skip


def diagnostics(traj: Trajectory, problem: Problem, *, lambda2: bool = True) -> None:
    """Fill traj.lambda2 (if asked, else NaN) and V, K_, J_H, J_F, J_T at every logged sample.

    Compiled and spread over the cores, with the formulas of energy.energy (equal to
    rounding): up to graph.DENSE_LAMBDA2_MAX agents with λ2 from a dense Laplacian as
    graph.lambda2 does; above, over the exact pairs of a Verlet list carried from sample to
    sample, and λ2 as graph.lambda2 defines it (0 when disconnected, else LOBPCG with its
    tolerance and residual check) by the compiled :func:`swarm_guidance.kernel_fiedler.fiedler`,
    warm-started from one sample to the next; a sample whose solve misses the check is
    solved again by graph.lambda2 itself.
    """
    n = traj.R.shape[1]
    params = problem.params
    targets = np.ascontiguousarray(problem.waypoints_m[traj.waypoint_index], dtype=np.float64)
    p, _ = pack_params(params)
    gn, ag = params.gains, params.agent
    c0 = C0(gn.apf_a, params.apf_b, gn.apf_c, ag.wingspan, ag.separation)
    n_log = traj.t.shape[0]
    out = np.zeros((n_log, 5))
    R, T, u = (compiled_arg(a, np.float64) for a in (traj.R, traj.T, traj.u))
    inf = compiled_arg(problem.informed, np.bool_)
    if n <= graph.DENSE_LAMBDA2_MAX:
        _diagnostics_dense(R, T, u, targets, inf, p, c0, bool(lambda2), out)
        _fill(traj, out)
        return
    nb = max(1, min(SPARSE_DIAG_BLOCKS, n_log))
    X = np.empty((nb, FIEDLER_BLOCK, n))
    X[:] = np.random.default_rng(0).standard_normal((FIEDLER_BLOCK, n))
    skin = SPARSE_DIAG_SKIN_FRACTION * ag.sensing_range
    _diagnostics_sparse(R, T, u, targets, inf, p, c0, bool(lambda2), skin, graph.LOBPCG_TOL,
                        graph.LOBPCG_MAXITER, X, out)  # fmt: skip
    if lambda2:
        for k in np.flatnonzero(np.isnan(out[:, 4])):
            out[k, 4] = graph.lambda2(n, pairs_cells(traj.R[k], ag.sensing_range))
    _fill(traj, out)


def kernel_energy(
    state: SwarmState,
    target_m: Array,
    informed: NDArray[np.bool_],
    params: ControllerParams,
    pairs: graph.Pairs | None = None,
) -> Energy:
    """:func:`swarm_guidance.energy.energy` compiled: the same Energy (equal to rounding),
    for the guidance service's per-tick V."""
    if pairs is None:
        pairs = pairs_cells(state.R, params.agent.sensing_range)
    p, _ = pack_params(params)
    gn, ag = params.gains, params.agent
    c0 = C0(gn.apf_a, params.apf_b, gn.apf_c, ag.wingspan, ag.separation)
    out = np.zeros(4)
    f = compiled_arg
    _energy_pairs(f(state.R, np.float64), f(state.T, np.float64), f(state.u, np.float64),
                  f(target_m, np.float64), f(informed, np.bool_), f(pairs, np.int64), p, c0,
                  out)  # fmt: skip
    return Energy(K=float(out[0]), J_H=float(out[1]), J_F=float(out[2]), J_T=float(out[3]))


@njit(cache=True, error_model="numpy")
def _lambda2_dense(n: int, pairs: NDArray[np.int64]) -> float:
    L = np.zeros((n, n))
    for q in range(pairs.shape[0]):
        i, j = pairs[q, 0], pairs[q, 1]
        L[i, j] -= 1.0
        L[j, i] -= 1.0
        L[i, i] += 1.0
        L[j, j] += 1.0
    w = np.linalg.eigvalsh(L)
    return max(w[1], 0.0)


def kernel_lambda2(
    n_agents: int, pairs: graph.Pairs, warm: graph.Lambda2Warm | None = None
) -> float:
    """:func:`swarm_guidance.graph.lambda2`, compiled: up to graph.DENSE_LAMBDA2_MAX agents
    the dense solve (the same value to rounding, without Python's overhead on small swarms);
    above, as the diagnostics do (:func:`diagnostics`), 0.0 exactly when a breadth-first
    search finds the graph disconnected, else LOBPCG with graph.lambda2's tolerance and
    residual check by :func:`swarm_guidance.kernel_fiedler.fiedler`, warm-started from
    ``warm.block``; a solve that misses the check is done again by graph.lambda2 itself."""
    if n_agents < 2:
        return 0.0
    pairs64 = compiled_arg(pairs, np.int64).reshape(-1, 2)
    if n_agents <= graph.DENSE_LAMBDA2_MAX:
        with graph.solve_threads(n_agents):  # as graph.lambda2's dense solve
            return float(_lambda2_dense(n_agents, pairs64))
    block = None if warm is None else warm.block
    if block is None or block.shape != (FIEDLER_BLOCK, n_agents):
        X = np.random.default_rng(0).standard_normal((FIEDLER_BLOCK, n_agents))
    else:
        X = block.copy()  # the warm start changes only with a solve that passed its check
    lam = _lambda2_sparse(n_agents, pairs64, X, graph.LOBPCG_TOL, graph.LOBPCG_MAXITER)
    if math.isnan(lam):
        return graph.lambda2(n_agents, pairs, warm)
    if warm is not None and lam > 0.0:  # 0.0: split, found without a solve
        warm.block = X
        warm.iterative += 1
    return lam


@njit(cache=True, error_model="numpy")
def _lambda2_sparse(n: int, pairs: NDArray[np.int64], X: Array, tol_rel: float,
                    maxiter: int) -> float:  # fmt: skip
    """:func:`_lambda2_half` of the graph of ``pairs`` (m, 2) on n agents, pairs in any
    order, either way round."""
    start = np.zeros(n + 1, dtype=np.int64)
    for q in range(pairs.shape[0]):
        start[min(pairs[q, 0], pairs[q, 1]) + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    items = np.empty(pairs.shape[0], dtype=np.int64)
    pos = start[:n].copy()
    for q in range(pairs.shape[0]):
        i, j = min(pairs[q, 0], pairs[q, 1]), max(pairs[q, 0], pairs[q, 1])
        items[pos[i]] = j
        pos[i] += 1
    for i in range(n):  # the half list's rows in increasing order
        items[start[i] : start[i + 1]] = np.sort(items[start[i] : start[i + 1]])
    return _lambda2_half(n, start, items, X, tol_rel, maxiter)


@njit(cache=True, error_model="numpy")
def _setpoints(
    a: Array, r: Array, q: Array, T: Array, N: Array, B: Array, u: Array, R: Array,
    air: Array, lim: Array, out: Array, valid: NDArray[np.bool_],
) -> None:  # fmt: skip
    """compute_setpoints per vehicle: out (n, 8) = bank, pitch, load, airspeed, climb,
    altitude, flight path, course; lim = (max_bank_rad, max_load, min_pitch_rad,
    max_pitch_rad, min_airspeed, max_airspeed, max_climb, max_sink, min_alt, max_alt,
    lookahead_s)."""
    g = 9.80665
    max_bank = min(lim[0], math.acos(1.0 / lim[1]))
    look = lim[10]
    for i in range(a.shape[0]):
        ok = (math.isfinite(a[i]) and math.isfinite(r[i]) and math.isfinite(q[i])
              and math.isfinite(u[i]) and math.isfinite(air[i]))  # fmt: skip
        for m in range(3):
            ok = ok and math.isfinite(T[i, m]) and math.isfinite(N[i, m])
            ok = ok and math.isfinite(B[i, m]) and math.isfinite(R[i, m])
        valid[i] = ok
        if ok:
            ai, ri, qi, ui, vi = a[i], r[i], q[i], u[i], air[i]
            tx, ty, tz = T[i, 0], T[i, 1], T[i, 2]
            nx, ny, nz = N[i, 0], N[i, 1], N[i, 2]
            bx, by, bz = B[i, 0], B[i, 1], B[i, 2]
            rz = R[i, 2]
        else:  # the neutral stand-in of compute_setpoints (never sent)
            ai = ri = qi = ui = vi = rz = 0.0
            tx, ty, tz = 1.0, 0.0, 0.0
            nx, ny, nz = 0.0, 1.0, 0.0
            bx, by, bz = 0.0, 0.0, 1.0
        # bank_and_load
        fx = ai * tx + ui * (ri * nx + qi * bx)
        fy = ai * ty + ui * (ri * ny + qi * by)
        fz = ai * tz + ui * (ri * nz + qi * bz) + g
        ft = fx * tx + fy * ty + fz * tz
        px, py, pz = fx - ft * tx, fy - ft * ty, fz - ft * tz
        ux, uy, uz = 0.0 - tz * tx, 0.0 - tz * ty, 1.0 - tz * tz
        un = math.sqrt(ux * ux + uy * uy + uz * uz)
        if un > 1e-9:
            d = max(un, 1e-300)
            ux, uy, uz = ux / d, uy / d, uz / d
        else:
            ux, uy, uz = bx, by, bz
        rx, ry, rz_ = ty * uz - tz * uy, tz * ux - tx * uz, tx * uy - ty * ux
        bank = math.atan2(px * rx + py * ry + pz * rz_, px * ux + py * uy + pz * uz)
        load = math.sqrt(px * px + py * py + pz * pz) / g
        bank = min(max(bank, -max_bank), max_bank)
        load = min(max(load, 0.0), lim[1])
        dtz = ri * nz + qi * bz
        gamma = math.asin(min(max(tz + dtz * look, -1.0), 1.0))
        pitch = min(max(gamma, lim[2]), lim[3])
        speed = min(max(vi + ai * look, lim[4]), lim[5])
        climb = min(max(ui * math.sin(pitch), -lim[7]), lim[6])
        alt = min(max(rz + climb * look, lim[8]), lim[9])
        if rz < lim[8]:
            climb = max(climb, 0.0)
        if rz > lim[9]:
            climb = min(climb, 0.0)
        cx = tx + (ri * nx + qi * bx) * look
        cy = ty + (ri * ny + qi * by) * look
        course = math.atan2(cx, cy)
        if course < 0.0:
            course += 2.0 * math.pi
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = bank, pitch, load, speed
        out[i, 4], out[i, 5], out[i, 6], out[i, 7] = climb, alt, gamma, course


def kernel_setpoints(
    a: Array, r: Array, q: Array, T: Array, N: Array, B: Array, u: Array, R: Array,
    airspeed_mps: Array, limits: VehicleLimits,
) -> Setpoints:  # fmt: skip
    """:func:`swarm_guidance.service.setpoints.compute_setpoints` compiled, one vehicle at a
    time: the same limited Setpoints (equal to rounding, tested), the same validity."""
    lim = np.array([
        math.radians(limits.max_bank_deg), limits.max_load_factor,
        math.radians(limits.min_pitch_deg), math.radians(limits.max_pitch_deg),
        limits.min_airspeed_mps, limits.max_airspeed_mps, limits.max_climb_mps,
        limits.max_sink_mps, limits.min_altitude_m, limits.max_altitude_m, limits.lookahead_s,
    ])  # fmt: skip
    n = a.shape[0]
    out = np.zeros((n, 8))
    valid = np.zeros(n, dtype=np.bool_)
    f, d = compiled_arg, np.float64
    _setpoints(f(a, d), f(r, d), f(q, d), f(T, d), f(N, d), f(B, d), f(u, d), f(R, d),
               f(airspeed_mps, d), lim, out, valid)  # fmt: skip
    return Setpoints(bank_rad=out[:, 0].copy(), pitch_rad=out[:, 1].copy(),
                     load_factor=out[:, 2].copy(), airspeed_mps=out[:, 3].copy(),
                     climb_mps=out[:, 4].copy(), altitude_m=out[:, 5].copy(),
                     flight_path_rad=out[:, 6].copy(), course_rad=out[:, 7].copy(),
                     valid=valid)  # fmt: skip


def kernel_controls(
    state: SwarmState,
    target_m: Array,
    informed: NDArray[np.bool_],
    params: ControllerParams,
    pairs: graph.Pairs | None = None,
    neighbour_method: Literal["auto", "direct", "tree", "dense"] = "auto",
    obstacles_m: Array | None = None,
    *,
    obstacle_radius_m: Array | None = None,
    obstacle_gain: Array | None = None,
) -> Controls:
    """:func:`swarm_guidance.control.compute_controls` through the compiled kernel.

    Same inputs and the same :class:`Controls` (a, r, q (n,), terms (n, 4) each, pairs
    (n_pairs, 2) sorted, degree (n,)); for the guidance service's per-tick computation.
    ``neighbour_method`` is accepted for compatibility: every method gives the same pairs.
    Without given pairs, up to DIRECT_MAX_AGENTS agents the pair sums are the simulator's
    small-swarm pass (:func:`_direct`); otherwise over the (given or cell-list) pairs.
    ``obstacles_m``: None or (m, 3) positions, ENU m, of aircraft not under command, repelling
    only, as in compute_controls (rows with a non-finite coordinate are ignored), with their
    radii and gains (default 0 and 1).
    """
    if neighbour_method not in ("auto", "direct", "tree", "dense"):
        raise ValueError(f"unknown neighbour method {neighbour_method!r}")
    p, idx = pack_params(params)
    x = np.ascontiguousarray(state.stacked(), dtype=np.float64)
    n = x.shape[0]
    acc = np.zeros((1, n, _ACC))
    direct = pairs is None and n <= DIRECT_MAX_AGENTS
    if pairs is None:
        pairs = pairs_cells(state.R, params.agent.sensing_range)
    if direct:  # the simulator's small-swarm pass over all pairs
        ds, dd2, dgb, dG = _direct_scratch(n)
        _direct(x, p, ds, dd2, dgb, dG, acc, False)
    else:
        _given_pairs(x, p, compiled_arg(pairs, np.int64), acc)
    ctrl = np.zeros((n, 3))
    terms = np.zeros((n, 3, 4))
    deg = np.zeros(n)
    target = compiled_arg(target_m, np.float64)
    inf = compiled_arg(informed, np.bool_)
    _agents(x, acc, target, inf, p, idx, gain_table(n), ctrl, terms, deg)
    if obstacles_m is not None:
        obs, orad, ogain = obstacle_set(obstacles_m, obstacle_radius_m, obstacle_gain)
        if obs.shape[0] > 0:
            _obstacles(x, obs, orad, ogain, p, idx, deg, ctrl, terms)
    return Controls(
        a=ctrl[:, 0].copy(), r=ctrl[:, 1].copy(), q=ctrl[:, 2].copy(),
        terms_a=terms[:, 0].copy(), terms_r=terms[:, 1].copy(), terms_q=terms[:, 2].copy(),
        pairs=pairs, degree=deg,
    )  # fmt: skip
