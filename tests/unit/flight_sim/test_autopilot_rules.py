"""ArduPlane's reading of SET_ATTITUDE_TARGET's type_mask, and the command-line parsing."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from flight_sim import cli
from flight_sim.autopilot import forced_axes
from flight_sim.errors import ConfigError
from flight_sim.mavlink_endpoint import signing_key
from flight_sim.rings import circling_start


@pytest.mark.parametrize(
    ("mask", "expected"),
    [
        (198, (True, False, False, False)),  # roll only (docs/design/flight.md §4)
        (196, (True, True, False, False)),  # roll + pitch
        (132, (True, True, False, True)),  # roll + pitch + throttle
        (0, (True, True, True, True)),  # everything, yaw as rudder: the pitfall
        (0b01111111, (True, True, True, False)),  # attitude only: all three angles
        (255, (False, False, False, False)),  # nothing
        (0b10111111, (False, False, False, True)),  # throttle only
    ],
)
def test_type_mask_table(mask: int, expected: tuple[bool, bool, bool, bool]) -> None:
    assert forced_axes(mask) == expected


@given(st.integers(0, 255))
def test_throttle_is_forced_exactly_when_its_ignore_bit_is_clear(mask: int) -> None:
    assert forced_axes(mask)[3] == (not mask & 0b01000000)


def test_options_are_validated() -> None:
    assert cli._home("47.1,8.2,400") == (47.1, 8.2, 400.0)
    assert cli._out("udp:127.0.0.1:14550") == ("127.0.0.1", 14550)
    assert cli._speedup("max") == math.inf
    assert cli._speedup("2.5") == 2.5
    for bad in ("47,8", "x,y,z", "95,8,0"):
        with pytest.raises(ConfigError):
            cli._home(bad)
    for bad in ("udp:127.0.0.1", "udp:host:99999", "127.0.0.1:abc"):
        with pytest.raises(ConfigError):
            cli._out(bad)
    for bad in ("0", "-1", "fast"):
        with pytest.raises(ConfigError):
            cli._speedup(bad)


def test_bad_options_exit_with_status_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["--home", "1,2", "--duration", "0"]) == 2
    assert "--home" in capsys.readouterr().err
    assert cli.main(["--aircraft", "no-such-plane", "--duration", "0"]) == 2
    assert cli.main(["--count", "3", "--ring-counts", "1,1", "--duration", "0"]) == 2


def test_signing_key_from_hex_or_passphrase() -> None:
    assert signing_key("ab" * 32) == bytes([0xAB]) * 32
    assert len(signing_key("secret words")) == 32
    assert signing_key("secret words") != signing_key("other words")


def test_circling_start_circles_the_centre_in_the_sense_of_flight() -> None:
    import numpy as np

    pos = np.array([[100.0, 0.0, 50.0], [0.0, 100.0, 50.0], [1.0, 0.0, 50.0]])
    tangent = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    s = circling_start(pos, tangent, np.full(3, 11.0))
    # East of the centre flying north: counter-clockwise; north flying east: clockwise.
    assert s.direction[0] == -1.0
    assert s.direction[1] == 1.0
    # Too close to the centre: circles a point to its left instead.
    np.testing.assert_allclose(s.center_en_m[2], [1.0 - 30.0, 0.0])
    np.testing.assert_allclose(np.degrees(s.course_rad[:2]), [0.0, 90.0])
