"""The kernel's branch-free exponential against the C library and against exact values."""

from __future__ import annotations

import math
from decimal import Decimal, getcontext

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from swarm_guidance.kernel_math import (
    E_MAX,
    add4,
    exp_neg,
    g_over_lanes,
    row_sums,
)


@njit(cache=False, error_model="numpy")
def _exp_neg_array(e):
    out = np.empty_like(e)
    for k in range(e.shape[0]):
        out[k] = exp_neg(e[k])
    return out


def _ulps(got: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.abs(got - ref) / np.spacing(ref)


def test_hand_values():
    e = np.array([0.0, math.log(2.0), 10 * math.log(2.0), 1.0, 708.0, 709.0, np.inf, np.nan])
    got = _exp_neg_array(e)
    assert got[0] == 1.0  # exactly
    assert got[1] == pytest.approx(0.5, rel=2.0**-52)
    assert got[2] == pytest.approx(2.0**-10, rel=2.0**-52)
    assert got[3] == pytest.approx(math.exp(-1.0), rel=2.0**-52)
    assert got[4] == pytest.approx(math.exp(-708.0), rel=2.0**-52)
    assert got[5] == 0.0
    assert got[6] == 0.0
    assert math.isnan(got[7])  # a NaN is not hidden


def test_within_one_ulp_of_forty_digit_values():
    getcontext().prec = 40
    e = np.random.default_rng(3).uniform(0.0, 80.0, 3000)  # the APF's range and beyond
    exact = np.array([float((-Decimal(float(v))).exp()) for v in e])
    assert float(_ulps(_exp_neg_array(e), exact).max()) <= 1.0


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=0.0, max_value=E_MAX, allow_nan=False))
def test_within_one_ulp_of_libm_everywhere(e):
    got = float(_exp_neg_array(np.array([e]))[0])
    ref = math.exp(-e)
    assert abs(got - ref) <= np.spacing(ref)


def test_monotone_on_a_fine_grid():
    e = np.linspace(0.0, 50.0, 200_001)
    got = _exp_neg_array(e)
    assert np.all(np.diff(got) <= 0.0)


@njit(cache=False, error_model="numpy", fastmath={"contract"})
def _exp_neg_array_contracted(e):
    out = np.empty_like(e)
    for k in range(e.shape[0]):
        out[k] = exp_neg(e[k])
    return out


def test_within_one_ulp_with_fused_multiply_adds():
    """The kernel's g loops compile exp_neg with contraction (its Horner steps as fused
    multiply-adds): still within 1 ulp of exact values and of libm."""
    getcontext().prec = 40
    e = np.random.default_rng(4).uniform(0.0, 80.0, 3000)
    exact = np.array([float((-Decimal(float(v))).exp()) for v in e])
    got = _exp_neg_array_contracted(e)
    assert float(_ulps(got, exact).max()) <= 1.0
    wide = np.random.default_rng(5).uniform(0.0, E_MAX, 20000)
    assert float(_ulps(_exp_neg_array_contracted(wide), np.exp(-wide)).max()) <= 1.0
    hand = _exp_neg_array_contracted(np.array([0.0, 709.0, np.inf, np.nan]))
    assert hand[0] == 1.0
    assert hand[1] == 0.0
    assert hand[2] == 0.0
    assert math.isnan(hand[3])


@njit(cache=False, error_model="numpy")
def _scatter(acc, rows, vals, vector):
    for k in range(rows.shape[0]):
        j = np.uint64(rows[k])
        v = vals[k]
        if vector:
            add4(acc, 1, j, 0, v[0], v[1], v[2], v[3])
            add4(acc, 1, j, 4, v[4], v[5], v[6], v[7])
        else:
            for m in range(8):
                acc[1, j, m] += v[m]


def test_add4_is_the_scalar_addition_lane_by_lane():
    """add4 adds each lane as ``a[c, j, m] += v`` does, bit for bit (signed zeros, infinities
    and NaN included), touching only its four elements."""
    rng = np.random.default_rng(6)
    rows = rng.integers(0, 9, 400)
    vals = rng.normal(0.0, 1e3, (400, 8))
    vals[::7, 1] = -0.0
    vals[3, 2] = np.inf
    vals[5, 6] = np.nan
    start = rng.normal(0.0, 1.0, (3, 9, 8))
    start[1, 4, 0] = -0.0
    want = start.copy()
    got = start.copy()
    _scatter(want, rows, vals, False)
    _scatter(got, rows, vals, True)
    assert np.array_equal(want.view(np.int64), got.view(np.int64))
    assert np.array_equal(got[[0, 2]], start[[0, 2]])  # other planes untouched


@njit(cache=False, error_model="numpy")
def _row_sums_both(x, g, js, acc, c, rows, ends, vector):
    """The sums pass of the kernel's _rows over the given rows, by row_sums or by the scalar
    loop it replaces (the one before it, operation for operation), which passes over a
    candidate whose g is NaN (not a neighbour) and counts the others."""
    k0 = 0
    for r in range(rows.shape[0]):
        i = rows[r]
        k1 = ends[r]
        if vector:
            row_sums(x, g, js, acc, c, i, k0, k1)
        else:
            xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
            txi, tyi, tzi, ui = x[i, 3], x[i, 4], x[i, 5], x[i, 6]
            fx = fy = fz = sx = sy = sz = su = 0.0
            deg = 0
            for k in range(k0, k1):
                go = g[k]
                if go != go:
                    continue
                deg += 1
                j = np.uint64(js[k])
                wx = go * (xi - x[j, 0])
                wy = go * (yi - x[j, 1])
                wz = go * (zi - x[j, 2])
                fx += wx
                fy += wy
                fz += wz
                sx += x[j, 3]
                sy += x[j, 4]
                sz += x[j, 5]
                su += x[j, 6]
                add4(acc, c, j, 0, -wx, -wy, -wz, txi)
                add4(acc, c, j, 4, tyi, tzi, ui, 1.0)
            acc[c, i, 0] += fx
            acc[c, i, 1] += fy
            acc[c, i, 2] += fz
            acc[c, i, 3] += sx
            acc[c, i, 4] += sy
            acc[c, i, 5] += sz
            acc[c, i, 6] += su
            acc[c, i, 7] += deg
        k0 = k1


@settings(max_examples=200, deadline=None)
@given(st.integers(2, 60), st.integers(0, 2**32 - 1), st.booleans())
def test_row_sums_is_the_scalar_pass_bit_for_bit(n, seed, specials):
    """row_sums gives the accumulators of the scalar loop it replaced, bit for bit: rows of
    random half lists of candidates (each j > i, rows in order, some empty), a random share
    of them not neighbours (g NaN: passed over, not counted), values of every magnitude, and
    signed zeros, infinities and NaN in the state where asked; other planes untouched. NaN
    stays NaN in the same places (its sign and payload may differ: LLVM does not keep them,
    e.g. it may swap the operands of an addition)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 1.0, (n, 8)) * 10.0 ** rng.integers(-5, 6, (n, 8))
    x[:, 7] = 0.0
    rows, ends, js = [], [], []
    for i in range(n - 1):
        nb = np.flatnonzero(rng.random(n - 1 - i) < rng.random()) + i + 1
        rows.append(i)
        js.extend(nb.tolist())
        ends.append(len(js))
    g = rng.normal(0.0, 1.0, len(js)) * 10.0 ** rng.integers(-8, 3, len(js))
    g[rng.random(len(js)) < rng.random() * 0.5] = np.nan  # not neighbours
    if specials and len(js) > 3:
        x[rng.integers(0, n, 3), rng.integers(0, 7, 3)] = -0.0
        g[rng.integers(0, len(js), 2)] = -0.0
        x[rng.integers(0, n), rng.integers(0, 7)] = np.inf
    js_a = np.array(js, dtype=np.int64)
    start = rng.normal(0.0, 1.0, (3, n, 8))
    start[1, rng.integers(0, n)] = -0.0
    want, got = start.copy(), start.copy()
    args = (x, g, js_a, 1, np.array(rows, dtype=np.int64), np.array(ends, dtype=np.int64))
    _row_sums_both(args[0], args[1], args[2], want, *args[3:], False)
    _row_sums_both(args[0], args[1], args[2], got, *args[3:], True)
    nan = np.isnan(want)
    assert np.array_equal(nan, np.isnan(got))
    assert np.array_equal(want[~nan].view(np.int64), got[~nan].view(np.int64))
    assert np.array_equal(got[[0, 2]].view(np.int64), start[[0, 2]].view(np.int64))


@njit(cache=False, error_model="numpy", fastmath={"contract"})
def _g_scalar_contracted(g, w, a, b, r0, inv_c, rs2):
    """The kernel's g loop before g_over_lanes: exp_neg contracted by LLVM, 4 lanes; NaN
    for d2 beyond rs2 (not a neighbour)."""
    for k in range(w):
        d2 = g[k]
        t = math.sqrt(d2) - r0
        gk = a - b * exp_neg((t * t) * inv_c)
        g[k] = gk if d2 <= rs2 else np.nan


@njit(cache=False, error_model="numpy")
def _g_lanes(g, w, a, b, r0, inv_c, rs2):
    g_over_lanes(g, w, a, b, r0, inv_c, rs2)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 300))
def test_g_over_lanes_is_the_contracted_scalar_loop_bit_for_bit(seed, w):
    """g_over_lanes gives the values of the scalar loop compiled with contraction, bit for
    bit, for d2 from 0 to far beyond r_sen^2 (NaN beyond it, and at exactly r_sen^2 a
    neighbour), any gains, and every tail length; past w the buffer is untouched."""
    rng = np.random.default_rng(seed)
    d2 = rng.uniform(0.0, 4000.0, w + 9) * 10.0 ** rng.integers(-6, 4, w + 9)
    d2[rng.integers(0, w + 9, 3)] = 0.0
    d2[rng.integers(0, w + 9, 2)] = [np.inf, np.nan]  # not neighbours, whatever the radius
    a, b = rng.uniform(0.1, 5.0), rng.uniform(1.0, 200.0)
    r0, inv_c = rng.uniform(0.0, 30.0), 1.0 / rng.uniform(0.5, 200.0)
    # d2[0]: a candidate exactly at r_sen (or a radius that is not finite)
    rs2 = float(rng.choice([np.inf, np.median(d2[np.isfinite(d2)]), d2[0]]))
    want, got = d2.copy(), d2.copy()
    _g_scalar_contracted(want, w, a, b, r0, inv_c, rs2)
    _g_lanes(got, w, a, b, r0, inv_c, rs2)
    nan = np.isnan(want)
    assert np.array_equal(nan, np.isnan(got))
    assert np.array_equal(nan[:w], ~(d2[:w] <= rs2))
    assert np.array_equal(want[~nan].view(np.int64), got[~nan].view(np.int64))
    assert np.array_equal(got[w:].view(np.int64), d2[w:].view(np.int64))


def test_g_over_lanes_on_a_million_values():
    rng = np.random.default_rng(11)
    d2 = np.concatenate([rng.uniform(0.0, 3600.0, 1_000_000), [0.0, 5e-324, 1e-300, 1e300]])
    want, got = d2.copy(), d2.copy()
    _g_scalar_contracted(want, d2.size, 2.0, 38.0, 1.5, 1.0 / 40.0, 1800.0)
    _g_lanes(got, d2.size, 2.0, 38.0, 1.5, 1.0 / 40.0, 1800.0)
    nan = np.isnan(want)
    assert np.array_equal(nan, d2 > 1800.0)
    assert np.array_equal(nan, np.isnan(got))
    assert np.array_equal(want[~nan].view(np.int64), got[~nan].view(np.int64))
