"""Airframe files: the shipped ones load, and a bad file's error names the file and field."""

from __future__ import annotations

import math

import pytest

from swarm_guidance.airframe import AIRFRAMES, AirframeError, load_airframe
from swarm_guidance.service.adapters import AttitudeStrategy, make_adapter
from swarm_guidance.service.setpoints import VehicleLimits


@pytest.mark.parametrize("name", ["x8", "px4-sih-plane"])
def test_the_shipped_airframes_load_by_name_and_by_path(name):
    a = load_airframe(name)
    assert a == load_airframe(AIRFRAMES / f"{name}.toml")
    assert a.name == name
    att, lim = a.strategy(), a.vehicle_limits()
    assert isinstance(att, AttitudeStrategy)
    assert isinstance(lim, VehicleLimits)
    # the trims are scheduled about the airframe's trim speed, which lies in its speed band
    assert lim.min_airspeed_mps < att.trim_airspeed_mps < lim.max_airspeed_mps
    assert math.isfinite(att.zero_lift_pitch_deg)


def test_px4_sih_plane_carries_the_trims_measured_in_offboard():
    a = load_airframe("px4-sih-plane")
    att = a.strategy()
    assert (att.trim_airspeed_mps, att.trim_throttle) == (11.0, 0.74)
    assert att.feed_forward(0.0, 13.7) == pytest.approx(0.99, abs=0.01)  # full throttle: 13.7
    assert att.feed_forward(0.0, 9.5) == pytest.approx(0.60, abs=0.02)  # FW_THR_TRIM: 9.5 m/s
    assert a.vehicle_limits().min_airspeed_mps == 10.0  # PX4's FW_AIRSPD_MIN


def test_overrides_win_over_the_file():
    a = load_airframe("x8")
    assert a.strategy(trim_throttle=0.6).trim_throttle == 0.6
    assert a.vehicle_limits(max_bank_deg=20.0).max_bank_deg == 20.0
    ad = make_adapter("px4", limits=a.vehicle_limits(), **a.attitude)
    assert ad.attitude == a.strategy()


@pytest.mark.parametrize(("text", "field", "match"), [
    ("colour = 1\n", "colour", "unknown key"),
    ("[attitude]\ntrim_thrust = 0.5\n", "attitude.trim_thrust", "unknown field"),
    ("[limits]\nmin_airspeed_mps = true\n", "limits.min_airspeed_mps", "finite number"),
    ("[attitude]\nk_pitch = nan\n", "attitude.k_pitch", "finite number"),
    ("attitude = 3\n", "attitude", "expected a table"),
    ("name = 3\n", "name", "expected a string"),
    ("[attitude]\nmin_throttle = 0.8\nmax_throttle = 0.2\n", "attitude", "throttle range"),
    ("[limits]\nmin_airspeed_mps = 30.0\nmax_airspeed_mps = 20.0\n", "limits", "out of order"),
])  # fmt: skip
def test_a_bad_file_names_the_file_and_the_field(tmp_path, text, field, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(AirframeError, match=match) as e:
        load_airframe(p)
    assert str(e.value).startswith(f"{p}: {field}: ")
    assert isinstance(e.value, ValueError)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(AirframeError, match="cannot read file"):
        load_airframe(tmp_path / "missing.toml")
    p = tmp_path / "x.toml"
    p.write_text("[attitude\n")
    with pytest.raises(AirframeError, match="not valid TOML"):
        load_airframe(p)
