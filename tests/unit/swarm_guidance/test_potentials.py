import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm_guidance.params import apf_b
from swarm_guidance.potentials import J, g, pair_energy


@pytest.mark.parametrize(("c", "expected"), [(50.0, 1303.9), (35.0, 20958.0), (40.0, 6589.0)])
def test_b_matches_the_spec_check_values(c, expected):
    # docs/design/law.md §3: a = 2, r0 = 2, r_sep = 20
    assert apf_b(2.0, c, 2.0, 20.0) == pytest.approx(expected, rel=5e-5)


def test_g_is_zero_at_separation_attracts_beyond_and_repels_inside():
    b = apf_b(2.0, 50.0, 2.0, 20.0)
    assert abs(g(20.0, 2.0, b, 50.0, 2.0)) < 1e-9
    assert g(30.0, 2.0, b, 50.0, 2.0) > 0  # attraction beyond r_sep
    assert g(10.0, 2.0, b, 50.0, 2.0) < 0  # repulsion inside r_sep
    # by hand: g(10) = 10 (2 - 1303.9 e^{-64/50}) = -3605.4
    assert g(10.0, 2.0, b, 50.0, 2.0) == pytest.approx(10 * (2 - b * math.exp(-64 / 50)))
    assert g(10.0, 2.0, b, 50.0, 2.0) == pytest.approx(-3605.4, abs=0.5)


@given(st.floats(0.5, 300.0), st.sampled_from([35.0, 40.0, 50.0]))
def test_J_is_an_antiderivative_of_g(r, c):
    b = apf_b(2.0, c, 2.0, 20.0)
    h = 1e-4 * max(1.0, r)
    fd = (J(r + h, 2.0, b, c, 2.0) - J(r - h, 2.0, b, c, 2.0)) / (2 * h)
    assert fd == pytest.approx(g(r, 2.0, b, c, 2.0), rel=1e-5, abs=1e-4)


@given(st.floats(0.01, 500.0).filter(lambda r: abs(r - 20.0) > 1e-3),
       st.sampled_from([35.0, 40.0, 50.0]))  # fmt: skip
def test_pair_energy_zero_at_separation_positive_elsewhere(r, c):
    b = apf_b(2.0, c, 2.0, 20.0)
    assert abs(pair_energy(20.0, 2.0, b, c, 2.0, 20.0)) < 1e-6
    assert pair_energy(r, 2.0, b, c, 2.0, 20.0) > 0


def test_pair_energy_minimum_is_at_separation():
    b = apf_b(2.0, 50.0, 2.0, 20.0)
    r = np.linspace(2.0, 200.0, 20001)
    e = pair_energy(r, 2.0, b, 50.0, 2.0, 20.0)
    assert r[np.argmin(e)] == pytest.approx(20.0, abs=0.02)
