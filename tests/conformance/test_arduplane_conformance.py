"""flight_sim against ArduPlane SITL: the conformance script's figures, compared.

The fixture (``tests/fixtures/arduplane/``, see its README) is what ArduPlane SITL sent back
while :data:`tests.conformance.script.SCRIPT` was played against it; here the same script is
played against one flight_sim X8 behind its two UDP links (lock-step, ~5 s of wall time for
210 s of flight) and both are reduced to :class:`~tests.conformance.analysis.Figures`.

Mappings: airspeeds by the ratio of the cruise speeds (X8 11 m/s / SITL plane 22 m/s = 0.5:
22 -> 11, 26 -> 13, 20 -> 10 m/s); bank angles, altitude steps and every time as recorded.

The tolerances, and why each is what it is, are in this folder's README.md; each is one
constant below.
"""

from __future__ import annotations

import json

import pytest

from tests.conformance.analysis import FIXTURE, Figures, StepResponse, figures, load_fixture
from tests.conformance.harness import play_flight_sim

pytestmark = pytest.mark.timeout(180)

ROLL_T63_REL = 0.30
ROLL_OVERSHOOT_ABS = 0.15
SPEED_TIME_FACTOR = 3.0
SPEED_OVERSHOOT_EXTRA = 0.10
CLIMB_REL = 0.30
DESCENT_TIME_FACTOR = 3.0
ALT_OVERSHOOT_EXTRA = 0.05
ALT_SPEED_HELD = 0.12
EXPIRY_ABS_S = 0.5
GCS_HEARTBEAT_S = 0.2
DEFAULT_RATE_REL = 0.30
REQUESTED_RATE_REL = 0.10

NOT_MADE = frozenset({"NAV_CONTROLLER_OUTPUT"})
"""Messages ArduPlane streams (and the fixture kept) that flight_sim does not make."""


@pytest.fixture(scope="module")
def arduplane() -> Figures:
    return figures(load_fixture())


@pytest.fixture(scope="module")
def x8() -> Figures:
    return figures(play_flight_sim())


def _ratio(a: float, b: float) -> float:
    return max(a / b, b / a)


def _pairs(ap: list[StepResponse], fs: list[StepResponse]) -> list[tuple[StepResponse, ...]]:
    assert [r.step for r in ap] == [r.step for r in fs]
    return list(zip(ap, fs, strict=True))


def test_the_fixture_is_arduplane_sitl_at_speedup_1_and_small() -> None:
    doc = json.loads((FIXTURE / "script.json").read_text())
    assert doc["speedup"] == 1.0
    assert doc["sitl"]["flight_custom_version"].startswith("90700977")
    size = sum(p.stat().st_size for p in FIXTURE.iterdir() if p.suffix in (".tlog", ".json"))
    assert size < 2_000_000


def test_roll_steps_settle_as_quickly_with_a_like_overshoot(arduplane, x8) -> None:
    for a, f in _pairs(arduplane.roll, x8.roll):
        assert f.t_s == pytest.approx(a.t_s, rel=ROLL_T63_REL), (a, f)
        assert abs(f.overshoot - a.overshoot) <= ROLL_OVERSHOOT_ABS, (a, f)
        assert abs(f.error) <= 1.5, f  # deg: it holds the bank it was given


def test_airspeed_steps_reach_the_commanded_speed_in_a_like_time(arduplane, x8) -> None:
    for a, f in _pairs(arduplane.airspeed, x8.airspeed):
        assert _ratio(f.t_stay_s, a.t_stay_s) <= SPEED_TIME_FACTOR, (a, f)
        assert f.overshoot <= a.overshoot + SPEED_OVERSHOOT_EXTRA, (a, f)
        assert abs(f.error) <= 0.05 * f.target, f


def test_a_30_m_climb_takes_as_long_at_a_like_rate(arduplane, x8) -> None:
    a, f = _pairs(arduplane.altitude, x8.altitude)[0]
    assert a.target > a.start
    assert f.t_s == pytest.approx(a.t_s, rel=CLIMB_REL), (a, f)
    assert f.climb_mps == pytest.approx(a.climb_mps, rel=CLIMB_REL), (a, f)
    assert f.overshoot <= a.overshoot + ALT_OVERSHOOT_EXTRA, (a, f)


def test_a_30_m_descent_starts_alike_and_never_dives_for_it(arduplane, x8) -> None:
    a, f = _pairs(arduplane.altitude, x8.altitude)[1]
    assert a.target < a.start
    assert f.t10_s == pytest.approx(a.t10_s, rel=CLIMB_REL), (a, f)
    assert a.t_s <= f.t_s <= DESCENT_TIME_FACTOR * a.t_s, (a, f)
    assert a.climb_mps <= f.climb_mps < 0.0, (a, f)
    assert f.overshoot <= a.overshoot + ALT_OVERSHOOT_EXTRA, (a, f)


def test_the_speed_is_held_through_the_altitude_steps(arduplane, x8) -> None:
    for a, f in _pairs(arduplane.altitude, x8.altitude):
        assert a.speed_excursion <= ALT_SPEED_HELD, a
        assert f.speed_excursion <= ALT_SPEED_HELD, f


def test_a_forced_roll_expires_3_s_after_the_last_setpoint(arduplane, x8) -> None:
    assert 3.0 <= arduplane.expiry_delay_s <= 3.5
    assert x8.expiry_delay_s == pytest.approx(arduplane.expiry_delay_s, abs=EXPIRY_ABS_S)


def test_modes_acks_and_the_pilots_change_are_exactly_arduplanes(arduplane, x8) -> None:
    a, f = arduplane.mode, x8.mode
    assert f.acks == a.acks
    assert all(ack["result"] == 0 for ack in a.acks)
    assert f.modes_in_guided == a.modes_in_guided == [15]
    assert f.modes_after_gcs == a.modes_after_gcs == [11]
    assert a.gcs_mode_seen_after_s <= GCS_HEARTBEAT_S
    assert f.gcs_mode_seen_after_s <= GCS_HEARTBEAT_S
    assert min(a.honoured_before, f.honoured_before) >= 0.9
    assert max(a.honoured_after, f.honoured_after) <= 0.1


def test_each_link_streams_arduplanes_defaults_until_asked(arduplane, x8) -> None:
    for link, ap_rates in arduplane.default_rates_hz.items():
        fs_rates = x8.default_rates_hz[link]
        assert set(fs_rates) <= set(ap_rates), (link, fs_rates)
        assert set(ap_rates) - set(fs_rates) == NOT_MADE, link
        for kind, hz in fs_rates.items():
            assert hz == pytest.approx(ap_rates[kind], rel=DEFAULT_RATE_REL), (link, kind)


def test_the_requested_rates_arrive(arduplane, x8) -> None:
    assert arduplane.requested_rates_hz == pytest.approx(
        {"GLOBAL_POSITION_INT": 20.0, "ATTITUDE": 10.0, "VFR_HUD": 10.0}, rel=0.02
    )
    assert x8.requested_rates_hz == pytest.approx(
        arduplane.requested_rates_hz, rel=REQUESTED_RATE_REL
    )
