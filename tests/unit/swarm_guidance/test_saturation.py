import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_guidance.errors import ParameterError
from swarm_guidance.params import Saturation
from swarm_guidance.saturation import (
    saturate,
    saturate_post,
    saturate_pre,
    saturate_progressive,
)

# term order: consensus, apf, target, damping
PRIORITY = (0, 2, 1, 3)  # consensus, target, apf, damping
ORDER = (1, 0, 2, 3)  # apf, consensus, target, damping


def test_none_is_the_plain_sum():
    terms = np.array([[3.0, -1.0, 4.0, 0.5]])
    assert saturate(terms, 1.0, Saturation("none"))[0] == pytest.approx(6.5)


def test_post_clips_the_sum():
    terms = np.array([[3.0, -1.0, 4.0, 0.0], [-3.0, -1.0, -4.0, 0.0], [1.0, 1.0, 1.0, 1.0]])
    np.testing.assert_allclose(saturate_post(terms, 5.0), [5.0, -5.0, 4.0])


def test_pre_clips_to_shares_and_hands_unused_share_down_the_priority():
    # U = 4, equal shares of 1. consensus 0.5 uses 0.5 of 1 -> target gets 1.5 and uses it all;
    # apf -2 gets its own 1 -> -1; damping 0.2 within its 1. Sum 0.5 + 1.5 - 1 + 0.2 = 1.2.
    terms = np.array([[0.5, -2.0, 3.0, 0.2]])
    out = saturate_pre(terms, 4.0, (0.25, 0.25, 0.25, 0.25), PRIORITY)
    assert out[0] == pytest.approx(1.2)
    # without reallocation target would be clipped to 1: sum 0.5 + 1 - 1 + 0.2 = 0.7
    assert out[0] != pytest.approx(0.7)


def test_pre_with_unequal_shares():
    # U = 10, shares consensus .5, apf .1, target .3, damping .1 -> budgets 5, 1, 3, 1
    terms = np.array([[1.0, 5.0, 10.0, -5.0]])
    # consensus 1 (carry 4); target budget 3 + 4 = 7 -> 7 (carry 0); apf 1 -> 1; damping -1
    out = saturate_pre(terms, 10.0, (0.5, 0.1, 0.3, 0.1), PRIORITY)
    assert out[0] == pytest.approx(1.0 + 7.0 + 1.0 - 1.0)


def test_progressive_clips_each_partial_sum_in_order():
    # U = 2, apf 3 -> 2; + consensus 1 -> 2; + target -1.5 -> 0.5; + damping 0.4 -> 0.9
    terms = np.array([[1.0, 3.0, -1.5, 0.4]])
    assert saturate_progressive(terms, 2.0, ORDER)[0] == pytest.approx(0.9)
    assert saturate_post(terms, 2.0)[0] == pytest.approx(2.0)  # the order matters


terms_strategy = arrays(np.float64, (7, 4), elements=st.floats(-50, 50))


@given(terms_strategy, st.floats(0.1, 10.0))
def test_every_scheme_respects_the_limit(terms, limit):
    for scheme in ("post", "pre", "progressive"):
        out = saturate(terms, limit, Saturation(scheme))
        assert np.all(np.abs(out) <= limit * (1 + 1e-12))


@given(arrays(np.float64, (5, 4), elements=st.floats(-0.2, 0.2)))
def test_small_terms_pass_unchanged(terms):
    # The schemes add the four terms in their priority order, numpy's sum in its own: each
    # of the three additions rounds by at most half an ulp of a partial sum, so two orders
    # differ by at most 3 eps sum|t|, which also holds where the terms cancel (a relative
    # tolerance does not: a sum of 5e-16 from terms of 0.2).
    bound = 3 * np.finfo(float).eps * np.abs(terms).sum(axis=1)
    for scheme in ("post", "pre", "progressive"):
        out = saturate(terms, 1.0, Saturation(scheme))
        assert np.all(np.abs(out - terms.sum(axis=1)) <= bound), scheme


def test_bad_configuration_is_rejected():
    with pytest.raises(ParameterError, match="sum to 1"):
        Saturation("pre", shares=(0.5, 0.5, 0.5, 0.0))
    with pytest.raises(ParameterError, match="scheme"):
        Saturation("clip")
    with pytest.raises(ParameterError, match="order"):
        Saturation("progressive", order=("apf", "apf", "target", "damping"))
