"""Cell-list neighbour search against the direct O(n^2) search (docs/design/law.md §2)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_guidance.graph import pairs_direct
from swarm_guidance.kernel_cells import half_list, pairs_cells

# Offsets of integer length 5 (and their sign flips): pairs exactly at a sensing radius of 5.
_EXACT = [(5, 0, 0), (0, 5, 0), (0, 0, 5), (3, 4, 0), (0, 3, 4), (4, 0, 3), (3, 0, 4)]


@st.composite
def lattice_swarms(draw: st.DrawFn) -> tuple[np.ndarray, float]:
    """Agents on an integer lattice (exact arithmetic), many of them exactly r_sen apart and on
    cell boundaries, plus copies of agents moved by an exact-length offset."""
    n = draw(st.integers(0, 60))
    span = draw(st.integers(1, 40))
    R = draw(arrays(np.int64, (n, 3), elements=st.integers(-span, span))).astype(float)
    extra = []
    for k in draw(st.lists(st.integers(0, max(n - 1, 0)), max_size=20)) if n else []:
        off = np.array(draw(st.sampled_from(_EXACT)), dtype=float)
        sign = np.array(draw(st.lists(st.sampled_from([-1.0, 1.0]), min_size=3, max_size=3)))
        scale = draw(st.sampled_from([1.0, 2.0]))
        extra.append(R[k] + scale * sign * off)
    if extra:
        R = np.concatenate([R, np.asarray(extra)])
    r_sen = draw(st.sampled_from([5.0, 10.0, 1.0, 25.0]))
    return R, r_sen


@settings(max_examples=300, deadline=None)
@given(lattice_swarms())
def test_cells_equal_direct_on_lattice_with_agents_at_the_radius(case):
    R, r_sen = case
    got = pairs_cells(R, r_sen)
    want = pairs_direct(R, r_sen)
    np.testing.assert_array_equal(got, want)


@settings(max_examples=200, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(0, 80), st.just(3)),
        elements=st.floats(-500.0, 500.0, allow_nan=False),
    ),
    st.floats(0.01, 400.0),
)
def test_cells_equal_direct_on_random_floats(R, r_sen):
    np.testing.assert_array_equal(pairs_cells(R, r_sen), pairs_direct(R, r_sen))


@settings(max_examples=100, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(2, 40), st.just(3)),
        elements=st.floats(-50.0, 50.0, allow_nan=False),
    ),
    st.floats(0.5, 60.0),
    st.integers(0, 39),
    st.integers(0, 2),
)
def test_an_agent_placed_exactly_at_the_radius_is_a_neighbour(R, r_sen, k, axis):
    """An agent at R_k + r_sen along one axis, where the sum is exact, is found by both."""
    k %= R.shape[0]
    other = R[k].copy()
    other[axis] += r_sen
    if other[axis] - R[k, axis] != r_sen:  # rounding: not exactly at the radius, skip
        return
    R2 = np.concatenate([R, other[None]])
    got = pairs_cells(R2, r_sen)
    np.testing.assert_array_equal(got, pairs_direct(R2, r_sen))
    assert [k, R.shape[0]] in got.tolist()


def test_widely_spread_swarm_keeps_the_grid_small():
    """Two clusters 1e7 m apart with a 1 m radius: still exact, without 1e7 cells per axis."""
    rng = np.random.default_rng(3)
    R = np.concatenate([rng.uniform(0, 3, (30, 3)), 1e7 + rng.uniform(0, 3, (30, 3))])
    np.testing.assert_array_equal(pairs_cells(R, 1.0), pairs_direct(R, 1.0))


def test_half_list_rows_hold_each_pair_once_sorted():
    rng = np.random.default_rng(0)
    R = rng.uniform(-100, 100, (300, 3))
    start, items = half_list(R, 40.0)
    assert start[0] == 0
    assert start[-1] == items.shape[0]
    for i in range(R.shape[0]):
        row = items[start[i] : start[i + 1]]
        assert np.all(row > i)
        assert np.all(np.diff(row) > 0)
    assert items.shape[0] == pairs_direct(R, 40.0).shape[0]
