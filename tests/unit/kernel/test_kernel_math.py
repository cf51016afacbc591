"""The kernel's branch-free exponential against the C library and against exact values."""

from __future__ import annotations

import math
from decimal import Decimal, getcontext

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from swarm_guidance.kernel_math import E_MAX, exp_neg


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
