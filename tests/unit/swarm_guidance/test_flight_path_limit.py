"""The flight-path limit of law.md §10.6: no pitch rate that steepens a flight path at the
limit, any other pitch rate untouched; and in a run no agent climbs much past it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from swarm_guidance.control import flight_path_limited
from swarm_guidance.errors import ParameterError
from swarm_guidance.params import Extensions


def _frame(gamma_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    g = math.radians(gamma_deg)
    T = np.array([[math.cos(g), 0.0, math.sin(g)]])
    B = np.array([[-math.sin(g), 0.0, math.cos(g)]])  # up-ish: q > 0 pitches the nose up
    N = np.cross(B, T)  # left, level
    return T, N, B


@pytest.mark.parametrize(("gamma", "q", "kept"), [
    (16.0, +0.3, False),  # climbing past 15°, pulling up: removed
    (16.0, -0.3, True),   # pushing over: kept
    (10.0, +0.3, True),   # below the limit: kept
    (-16.0, -0.3, False),  # diving past -15°, pushing: removed
    (-16.0, +0.3, True),  # pulling out of the dive: kept
])  # fmt: skip
def test_only_a_pitch_rate_that_steepens_past_the_limit_is_removed(gamma, q, kept):
    T, N, B = _frame(gamma)
    out = flight_path_limited(np.array([q]), np.array([0.4]), T, N, B, 15.0, 1.0)
    assert out[0] == (q if kept else 0.0)  # N is level: r does not move the flight path


def test_a_turn_that_would_steepen_it_is_held_by_the_pitch_rate():
    # the frame rolled 30° about T: N has a vertical part, and r alone climbs the nose
    T, N, B = _frame(16.0)
    c, s_ = math.cos(math.radians(30)), math.sin(math.radians(30))
    N2, B2 = c * N + s_ * B, -s_ * N + c * B
    r = np.array([0.5])
    out = flight_path_limited(np.array([0.0]), r, T, N2, B2, 15.0, 2.0)
    assert r[0] * N2[0, 2] + out[0] * B2[0, 2] == pytest.approx(0.0, abs=1e-12)
    assert out[0] == pytest.approx(-0.5 * N2[0, 2] / B2[0, 2])
    # within the pitch-rate limit
    out = flight_path_limited(np.array([0.0]), r, T, N2, B2, 15.0, 0.1)
    assert out[0] == pytest.approx(-0.1)


def test_an_inverted_frame_is_judged_by_where_q_moves_the_flight_path():
    T, N, B = _frame(16.0)
    out = flight_path_limited(np.array([-0.3]), np.zeros(1), T, -N, -B, 15.0, 1.0)  # q < 0 pulls up
    assert out[0] == 0.0


def test_the_limit_is_checked():
    with pytest.raises(ParameterError, match="max_flight_path_deg"):
        Extensions(max_flight_path_deg=90.0)
    assert Extensions(max_flight_path_deg=15.0).active  # the kernel refuses it: reference


def test_a_climbing_run_stays_near_its_flight_path_limit():
    from pathlib import Path

    from swarm_guidance.runner import run
    from swarm_guidance.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[3] / "scenarios/thesis/3d-run1.toml")
    free = run(sc, duration=5.0, engine="reference").trajectory
    lim = replace(sc, params=replace(sc.params, extensions=Extensions(max_flight_path_deg=5.0)))
    held = run(lim, duration=5.0).trajectory  # auto: the reference simulator
    steepest = lambda tr: math.degrees(math.asin(np.abs(tr.T[..., 2]).max()))  # noqa: E731
    assert steepest(free) > 8.0  # this run climbs and dives steeper than 5° without it
    assert steepest(held) < 5.1  # and within a step's overshoot of 5° with it
