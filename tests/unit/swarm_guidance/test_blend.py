"""The thesis's remedy for control discontinuities (docs/design/law.md §10.1): after a change of
its neighbourhood an agent blends from an extrapolation of its previous control into the new
one."""

import math

import numpy as np
import pytest

from swarm_guidance.control import compute_controls
from swarm_guidance.errors import ParameterError
from swarm_guidance.kernel import simulate_fast
from swarm_guidance.params import AgentParams, ControllerParams, Extensions, Gains
from swarm_guidance.simulate import Problem, blend, simulate

from .helpers import agents, only


def _one(new, prev, slope, tau, dt=0.01, rate=10.0, duration=1.0):
    out = blend(np.full((1, 3), new), np.full((1, 3), prev), np.full((1, 3), slope),
                np.array([tau]), dt, rate, duration)  # fmt: skip
    return float(out[0, 0])


def test_the_blend_starts_at_the_extrapolation_and_tends_to_the_new_value():
    # previous 1, slope 2 /s, dt 0.01: the extrapolation at tau = 0 is 1 + 0.01 * 2 = 1.02
    assert _one(5.0, 1.0, 2.0, 0.0) == pytest.approx(1.02)
    # tau = 0.1 s, rate 10 /s: w = 1/e, e = 1 + 0.11 * 2 = 1.22
    w = math.exp(-1.0)
    assert _one(5.0, 1.0, 2.0, 0.1) == pytest.approx(w * 1.22 + (1 - w) * 5.0)
    # later, nearer the new value; from the blend's duration on, the new value itself
    gaps = [abs(_one(5.0, 1.0, 0.0, t) - 5.0) for t in (0.0, 0.05, 0.2, 0.5, 0.9)]
    assert gaps == sorted(gaps, reverse=True)
    assert gaps[-1] < 4.0 * math.exp(-9.0) + 1e-12
    assert _one(5.0, 1.0, 2.0, 1.0) == 5.0
    assert _one(5.0, 1.0, 2.0, 3.0) == 5.0


def _head_on(ext: Extensions):
    # Agents 1 and 2 fly head on at 10 m/s, 155.1 m apart: nobody senses anybody (and no
    # term acts) until step 26 (t = 0.26 s), when they come within r_sen = 150 m.
    s = agents([[0.0, 0, 0], [155.1, 0.5, 0]], [0, 180], [10.0, 10.0])
    p = ControllerParams(agent=AgentParams(), gains=Gains(**only(kc1=5.0, kp1=0.1, kc2=6.0,
                         kp2=0.006)), extensions=ext)  # fmt: skip
    pr = Problem(params=p, informed=np.array([False, False]), waypoints_m=np.zeros((1, 3)))
    return pr, simulate(pr, s, 0.01, 1.6, 1)


def test_without_the_blend_the_control_jumps_when_a_neighbour_enters():
    _, tr = _head_on(Extensions())
    assert np.all(tr.a[:26] == 0.0)
    assert abs(tr.a[26, 0]) > 0.1
    assert tr.extra["jump_a"] == pytest.approx(np.abs(np.diff(tr.a, axis=0)).max())
    assert tr.extra["neighbourhood_changes"] == 2.0


def test_with_the_blend_the_control_starts_from_its_extrapolation():
    ext = Extensions(blend_rate=5.0, blend_steps=1.0, blend_time_s=1.0)
    pr, tr = _head_on(ext)
    _, off = _head_on(Extensions())
    # At the change the previous control (0, rate 0) is carried on: 0.
    assert np.all(tr.a[:27] == 0.0)
    assert abs(off.a[26, 0]) > 0.1
    # Then w = exp(-5 tau) of the extrapolation (0) and 1 - w of the law at that state.
    for k in (30, 36, 76):
        law = compute_controls(tr.state_at(k), np.zeros(3), pr.informed, pr.params)
        w = math.exp(-5.0 * (k - 26) * 0.01)
        np.testing.assert_allclose(tr.a[k], (1 - w) * law.a, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(tr.r[k], (1 - w) * law.r, rtol=1e-9, atol=1e-12)
    # From blend_time_s on, the law itself.
    k = 126
    law = compute_controls(tr.state_at(k), np.zeros(3), pr.informed, pr.params)
    np.testing.assert_array_equal(tr.a[k], law.a)
    assert tr.extra["jump_a"] < 0.2 * off.extra["jump_a"]


def test_the_extrapolation_follows_the_last_k_steps():
    # With controls already changing before the change, the slope is the difference over the
    # last k steps: k = 3 at the change step s takes (c[s-1] - c[s-4]) / (3 dt).
    ext = Extensions(blend_rate=5.0, blend_steps=3.0, blend_time_s=1.0)
    s = agents([[0.0, 0, 0], [155.1, 0.5, 0], [-30.0, 40.0, 0]], [0, 180, 0], [10.0, 10.0, 12.0])
    p = ControllerParams(gains=Gains(**only(kc1=5.0, kp1=0.1, kc2=6.0, kp2=0.006)),
                         extensions=ext)  # fmt: skip
    pr = Problem(params=p, informed=np.zeros(3, bool), waypoints_m=np.zeros((1, 3)))
    tr = simulate(pr, s, 0.01, 0.4, 1)
    # Agent 2 is alone until the change, when it starts from its extrapolation (0): its
    # control is not 0 from the step after.
    k = next(k for k in range(1, 40) if (tr.a[k, 1] != 0.0)) - 1
    assert k == 26
    assert abs(tr.a[k - 1, 0] - tr.a[k - 4, 0]) > 1e-3  # agent 1 was already changing
    slope = (tr.a[k - 1, 0] - tr.a[k - 4, 0]) / 0.03
    assert tr.a[k, 0] == pytest.approx(tr.a[k - 1, 0] + 0.01 * slope, rel=1e-9)


def test_the_blend_is_the_reference_simulators():
    pr, _ = _head_on(Extensions(blend_rate=5.0, blend_time_s=1.0))
    s = agents([[0.0, 0, 0], [155.1, 0.5, 0]], [0, 180], [10.0, 10.0])
    with pytest.raises(ValueError, match="reference"):
        simulate_fast(pr, s, 0.01, 0.1, 1)


@pytest.mark.parametrize(
    ("kw", "what"),
    [({"blend_rate": 5.0}, "blend_time_s"), ({"blend_steps": 0.0}, ">= 1"),
     ({"blend_steps": 1.5}, "whole number")],
)  # fmt: skip
def test_bad_blend_options_are_refused(kw, what):
    with pytest.raises(ParameterError, match=what):
        Extensions(**kw)
