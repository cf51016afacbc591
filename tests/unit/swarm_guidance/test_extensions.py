"""The optional remedies of docs/design/law.md §10: off by default, each doing what it says."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_guidance.control import compute_controls, control_terms_dense, neighbour_weight
from swarm_guidance.errors import ParameterError, ScenarioError
from swarm_guidance.params import (
    APF,
    CONSENSUS,
    AgentParams,
    ControllerParams,
    Extensions,
    Gains,
)
from swarm_guidance.scenario import scenario_from_dict

from .helpers import agents, only
from .test_control import FAR, random_state


def params_ext(model="2d", **ext):
    gains = Gains(**only(kc1=1.0, kc2=1.0, kp1=0.1, kp2=0.01, kc3=1.0))
    return ControllerParams(gains=gains, model=model, extensions=Extensions(**ext))


def test_neighbour_weight_is_one_inside_and_falls_smoothly_to_zero_at_the_radius():
    r = np.array([0.0, 129.9, 130.0, 140.0, 150.0])
    w = neighbour_weight(r, 150.0, 20.0)
    np.testing.assert_allclose(w, [1.0, 1.0, 1.0, 0.5, 0.0], atol=1e-12)
    assert np.all(neighbour_weight(r, 150.0, 0.0) == 1.0)


def test_smooth_band_removes_the_jump_when_a_neighbour_leaves():
    def r_control(d, band):
        s = agents([[0, 0, 0], [0, d, 0]], [0, 90], [10.0, 10.0])
        return compute_controls(s, FAR, np.zeros(2, bool), params_ext(smooth_band_m=band)).r[0]

    jump_plain = abs(r_control(149.999, 0.0) - r_control(150.001, 0.0))
    jump_smooth = abs(r_control(149.999, 20.0) - r_control(150.001, 20.0))
    assert jump_plain > 0.1  # the thesis law jumps as the neighbour leaves
    assert jump_smooth < 1e-5


def test_apf_deadband_zeroes_the_potential_near_the_separation_only():
    for d, zero in ((21.0, True), (19.5, True), (25.0, False), (12.0, False)):
        s = agents([[0, 0, 0], [d, 0, 0]], [0, 0], [10.0, 10.0])
        c = compute_controls(s, FAR, np.zeros(2, bool), params_ext(apf_deadband_m=2.0))
        assert (c.terms_a[0, APF] == 0.0) == zero


def test_altitude_consensus_pulls_altitudes_together_in_3d():
    s = agents([[0, 0, 0], [30, 0, 40]], [0, 0], [10.0, 10.0])
    c = compute_controls(s, FAR, np.zeros(2, bool), params_ext("3d", altitude_gain=0.05))
    base = compute_controls(s, FAR, np.zeros(2, bool), params_ext("3d"))
    extra = c.terms_q[:, CONSENSUS] - base.terms_q[:, CONSENSUS]
    scale = 2 / 3  # N = 2, one neighbour
    np.testing.assert_allclose(extra, [0.05 * scale * 40, -0.05 * scale * 40])  # lower climbs


def test_min_speed_stops_deceleration_at_the_stall_margin():
    s = agents([[0, 0, 0]], [0], [9.0])
    p = ControllerParams(
        gains=Gains(**only(kd=10.0)),
        agent=AgentParams(cruise_speed=8.0),
        extensions=Extensions(min_speed=9.5),
    )
    assert compute_controls(s, FAR, np.zeros(1, bool), p).a[0] == 0.0  # would be -10
    s = agents([[0, 0, 0]], [0], [12.0])
    assert compute_controls(s, FAR, np.zeros(1, bool), p).a[0] == pytest.approx(-40.0)


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 20), st.integers(0, 2**32 - 1))
def test_edge_list_and_dense_laws_agree_with_extensions_on(n, seed):
    rng = np.random.default_rng(seed)
    s = random_state(n, rng)
    inf = rng.random(n) < 0.5
    p = params_ext("3d", smooth_band_m=30.0, apf_deadband_m=1.5, altitude_gain=0.02)
    c = compute_controls(s, np.array([50.0, 0, 0]), inf, p)
    ta, tr, tq = control_terms_dense(s, np.array([50.0, 0, 0]), inf, p)
    for got, want in ((c.terms_a, ta), (c.terms_r, tr), (c.terms_q, tq)):
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-9)


def test_extensions_in_a_scenario_file_and_their_errors():
    doc = {"mission": {"waypoints": [[1.0, 1.0]]},
           "initial": {"counts": [2], "radii": [30.0], "informed": [1]},
           "extensions": {"smooth_band_m": 10.0, "min_speed": 9.0}}  # fmt: skip
    sc = scenario_from_dict(doc)
    assert sc.params.extensions == Extensions(smooth_band_m=10.0, min_speed=9.0)
    doc["extensions"] = {"smooth_band": 10.0}
    with pytest.raises(ScenarioError, match="unknown key"):
        scenario_from_dict(doc)
    doc["extensions"] = {"smooth_band_m": 200.0}
    with pytest.raises(ScenarioError, match="less than the sensing range"):
        scenario_from_dict(doc)
    with pytest.raises(ParameterError):
        Extensions(min_speed=-1.0)
    assert not Extensions().active
