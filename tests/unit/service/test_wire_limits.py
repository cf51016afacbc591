"""Every message on the wire is within the aircraft's limits, after every correction.

Messages are packed by a real pymavlink encoder and parsed back by a fresh parser, so what is
checked is what an autopilot would read. Bounds are compared in float32, the fields' encoding:
rounding to float32 is monotone, so a float64 value within [lo, hi] packs within
[f32(lo), f32(hi)]. Only the attitude quaternion needs a tolerance: its float32 components
(about 6e-8 each) move the decoded angles by about 1e-7 / cos(pitch) rad.
"""

from __future__ import annotations

import io
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_guidance.service.adapters import (
    ArduPlaneAdapter,
    AttitudeStrategy,
    PX4Adapter,
    VehicleSetpoint,
    make_adapter,
)
from swarm_guidance.service.adapters.base import quaternion_to_euler, within_limits
from swarm_guidance.service.setpoints import G, VehicleLimits

pytestmark = pytest.mark.timeout(60)

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"
ADAPTERS = ("ardupilot-tecs", "ardupilot-attitude", "px4-attitude")


def on_the_wire(msgs: list) -> list:
    """Pack with a real MAVLink 2 encoder writing to a file, parse the bytes with a fresh one."""
    buf = io.BytesIO()
    enc = mav.MAVLink(buf, srcSystem=255, srcComponent=191)
    for m in msgs:
        enc.send(m)
    dec = mav.MAVLink(None)
    dec.robust_parsing = False
    out = dec.parse_buffer(buf.getvalue()) or []
    assert len(out) == len(msgs)
    return out


def adapter_for(kind: str, limits: VehicleLimits, attitude: AttitudeStrategy):
    if kind == "ardupilot-tecs":
        return ArduPlaneAdapter(strategy="tecs", attitude=attitude, limits=limits)
    if kind == "ardupilot-attitude":
        return ArduPlaneAdapter(strategy="attitude", attitude=attitude, limits=limits)
    return PX4Adapter(attitude=attitude, limits=limits)


def f32(x: float) -> float:
    return float(np.float32(x))


def check_within(msgs: list, sp: VehicleSetpoint, lim: VehicleLimits, att: AttitudeStrategy):
    """Roll, pitch, thrust, speed and altitude of decoded messages within the limits."""
    lo_p, hi_p = math.radians(lim.min_pitch_deg), math.radians(lim.max_pitch_deg)
    tol = 1e-6 / math.cos(max(-lo_p, hi_p))
    bank = lim.bank_limit_rad()
    for m in msgs:
        kind = m.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            roll, pitch, _ = quaternion_to_euler(list(m.q))
            assert abs(roll) <= bank + tol
            assert lo_p - tol <= pitch <= hi_p + tol
            assert f32(att.min_throttle) <= m.thrust <= f32(att.max_throttle)
        elif kind == "COMMAND_INT":
            assert m.command == mav.MAV_CMD_GUIDED_CHANGE_SPEED
            assert f32(lim.min_airspeed_mps) <= m.param2 <= f32(lim.max_airspeed_mps)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            lo_h, hi_h = sp.origin_alt_m + lim.min_altitude_m, sp.origin_alt_m + lim.max_altitude_m
            assert f32(lo_h) <= m.alt <= f32(hi_h)
        else:
            raise AssertionError(f"unexpected {kind}")
        for name in m.get_fieldnames():  # no non-finite number on the wire
            v = getattr(m, name)
            assert all(math.isfinite(x) for x in (v if isinstance(v, list) else [v]))


# ---------------------------------------------------------------- hypothesis strategies
@st.composite
def vehicle_limits(draw) -> VehicleLimits:
    """Any valid limits, low ceilings, tight airspeed bands and steep pitch limits included."""
    min_air = draw(st.floats(1.0, 40.0))
    min_alt = draw(st.floats(-200.0, 1000.0))
    lim = VehicleLimits(
        max_bank_deg=draw(st.floats(1.0, 89.0)),
        max_load_factor=draw(st.floats(1.0, 6.0)),
        max_pitch_deg=draw(st.floats(0.5, 80.0)),
        min_pitch_deg=draw(st.floats(-80.0, -0.5)),
        min_airspeed_mps=min_air,
        max_airspeed_mps=min_air + draw(st.floats(0.1, 40.0)),
        max_climb_mps=draw(st.floats(0.1, 20.0)),
        max_sink_mps=draw(st.floats(0.1, 20.0)),
        min_altitude_m=min_alt,
        max_altitude_m=min_alt + draw(st.one_of(st.floats(0.5, 5.0), st.floats(5.0, 3000.0))),
    )
    assume(lim != VehicleLimits())
    return lim


@st.composite
def attitude_strategies(draw) -> AttitudeStrategy:
    """Any valid energy controller: wild trims, schedules on or off, any gains."""
    t0, t1 = sorted(draw(st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0))))
    trim_pitch = draw(st.floats(-30.0, 30.0))
    sched = draw(st.booleans())
    return AttitudeStrategy(
        trim_pitch_deg=trim_pitch,
        trim_throttle=draw(st.floats(-0.5, 1.5)),
        trim_airspeed_mps=draw(st.floats(1.0, 60.0)) if sched else math.nan,
        throttle_per_mps=draw(st.floats(-0.2, 0.2)),
        zero_lift_pitch_deg=trim_pitch - draw(st.floats(0.1, 20.0)) if sched else math.nan,
        min_throttle=t0,
        max_throttle=t1,
        climb_full_throttle_mps=draw(st.floats(0.1, 20.0)),
        sink_idle_mps=draw(st.floats(0.1, 30.0)),
        altitude_tc_s=draw(st.floats(0.1, 30.0)),
        speed_tc_s=draw(st.floats(0.1, 30.0)),
        max_accel_mps2=draw(st.floats(0.1, 10.0)),
        k_thrust=draw(st.floats(0.0, 5.0)),
        k_pitch=draw(st.floats(0.0, 5.0)),
        floor_margin_mps=draw(st.floats(0.0, 5.0)),
        k_floor_deg=draw(st.floats(0.0, 10.0)),
        floor_pitch_deg=draw(st.floats(-60.0, 10.0)),
    )


@st.composite
def vehicle_setpoints(draw) -> VehicleSetpoint:
    """Setpoints far outside any limit, altitude errors of kilometres, airspeeds near zero."""
    alt = draw(st.floats(-5000.0, 20_000.0))
    err = draw(st.one_of(st.just(math.nan), st.floats(-3000.0, 3000.0), st.floats(-30.0, 30.0)))
    return VehicleSetpoint(
        bank_rad=draw(st.floats(-10.0, 10.0)),
        pitch_rad=draw(st.floats(-10.0, 10.0)),
        airspeed_mps=draw(st.floats(-50.0, 200.0)),
        climb_mps=draw(st.floats(-100.0, 100.0)),
        altitude_m=alt,
        yaw_rad=draw(st.floats(-10.0, 10.0)),
        airspeed_now_mps=draw(st.floats(0.0, 80.0)),
        origin_alt_m=draw(st.floats(-400.0, 9000.0)),
        altitude_now_m=alt - err,
    )


@settings(max_examples=400, deadline=None)
@given(vehicle_setpoints(), vehicle_limits(), attitude_strategies(), st.sampled_from(ADAPTERS),
       st.floats(0.0, 1e6))  # fmt: skip
def test_every_packed_message_is_within_the_limits(sp, lim, att, kind, now_s):
    a = adapter_for(kind, lim, att)
    msgs = on_the_wire(a.setpoint_messages(3, sp, now_s))
    want = {"ardupilot-tecs": 3, "ardupilot-attitude": 1, "px4-attitude": 1}[kind]
    assert len(msgs) == want  # a fresh adapter sends its first speed command at once
    check_within(msgs, sp, lim, att)


@settings(max_examples=200, deadline=None)
@given(vehicle_setpoints(), vehicle_limits(), st.sampled_from(ADAPTERS),
       st.sampled_from(["bank_rad", "pitch_rad", "airspeed_mps", "climb_mps", "altitude_m",
                        "yaw_rad", "airspeed_now_mps", "origin_alt_m"]),
       st.sampled_from([math.nan, math.inf, -math.inf]))  # fmt: skip
def test_a_non_finite_setpoint_never_produces_a_message(sp, lim, kind, name, bad):
    a = adapter_for(kind, lim, AttitudeStrategy())
    assert a.setpoint_messages(3, replace(sp, **{name: bad}), 1.0) == []


@settings(max_examples=300, deadline=None)
@given(vehicle_setpoints(), vehicle_limits(), attitude_strategies(), st.floats(0.0, 80.0),
       st.floats(0.0, 80.0))  # fmt: skip
def test_airspeed_floor_is_monotone_and_only_lowers_the_pitch(sp, lim, att, v1, v2):
    slow, fast = (replace(sp, airspeed_now_mps=v) for v in sorted((v1, v2)))
    cs, cf = att.command(slow, lim), att.command(fast, lim)
    # slower never means more nose up or less thrust
    assert cs.pitch_rad <= cf.pitch_rad
    assert cs.thrust >= cf.thrust
    plain = att.command(replace(sp, airspeed_now_mps=lim.min_airspeed_mps + 1e3), lim)
    assert not plain.floor_active
    c = att.command(sp, lim)
    assert c.pitch_rad <= plain.pitch_rad  # the floor never asks for more than the swarm
    if c.floor_active:
        assert c.thrust == att.max_throttle
        assert c.pitch_rad >= math.radians(lim.min_pitch_deg)  # bounded below
        trim = att.trim_pitch_rad(att.speed_demand(within_limits(sp, lim), lim))
        assert c.pitch_rad <= max(trim, math.radians(lim.min_pitch_deg)) + 1e-12


# ---------------------------------------------------------------- hand-worked cases
def level(**kw) -> VehicleSetpoint:
    """Level flight at 100 m, 16 m/s, well above the default airspeed floor; ``kw`` overrides."""
    base = dict(bank_rad=0.2, pitch_rad=0.0, airspeed_mps=16.0, climb_mps=0.0,
                altitude_m=100.0, yaw_rad=0.7, airspeed_now_mps=16.0, origin_alt_m=584.0,
                altitude_now_m=100.0)  # fmt: skip
    return VehicleSetpoint(**{**base, **kw})


def sent_attitude(kind: str, sp: VehicleSetpoint, lim: VehicleLimits, att: AttitudeStrategy):
    (m,) = on_the_wire(adapter_for(kind, lim, att).setpoint_messages(1, sp, 5.0))
    roll, pitch, _ = quaternion_to_euler(list(m.q))
    return roll, pitch, m.thrust


@pytest.mark.parametrize("kind", ["ardupilot-attitude", "px4-attitude"])
def test_pitch_at_its_limit_with_a_30_m_altitude_error_goes_out_at_20_deg(kind):
    # 30 m low at 16 m/s: ḣ_d = clip(30 / 4, -3, 4) = 4 m/s, pitch 2° + 1.5 * 4 / 16 rad
    # = 23.5° before the limit; the limit comes after every correction
    sp = level(pitch_rad=math.radians(20.0), altitude_m=130.0, altitude_now_m=100.0)
    _, pitch, _ = sent_attitude(kind, sp, VehicleLimits(), AttitudeStrategy())
    assert math.degrees(pitch) == pytest.approx(20.0, abs=1e-4)


@pytest.mark.parametrize("kind", ["ardupilot-attitude", "px4-attitude"])
def test_a_30_m_altitude_error_above_asks_the_sink_limit_and_the_pitch_limit_still_binds(kind):
    # 16 m/s, 30 m too high: ḣ_d = clip(-30 / 4, -3, 4) = -3 m/s, no speed error, so
    # pitch = 2° + (ḣ_d + 0.5 (ḣ_d - 0)) / 16 = 2° - 4.5 / 16 rad = -14.114°
    sp = level(pitch_rad=math.radians(-15.0), altitude_m=100.0, altitude_now_m=130.0)
    _, pitch, _ = sent_attitude(kind, sp, VehicleLimits(), AttitudeStrategy())
    assert math.degrees(pitch) == pytest.approx(2.0 - math.degrees(4.5 / 16.0), abs=1e-4)
    # with a -10° limit the limit comes after every correction
    lim = VehicleLimits(min_pitch_deg=-10.0)
    _, pitch, _ = sent_attitude(kind, sp, lim, AttitudeStrategy())
    assert math.degrees(pitch) == pytest.approx(-10.0, abs=1e-4)


@pytest.mark.parametrize("kind", ["ardupilot-attitude", "px4-attitude"])
def test_below_the_airspeed_floor_thrust_is_full_and_the_nose_goes_down(kind):
    # 9 m/s against min_airspeed 12 (+ 0.5 margin): d = 3.5 m/s; the swarm asks 10 deg of
    # flight path at 12 m/s; the speed demand is at least 12 + 2 * 0.5 = 13 m/s. The law alone
    # pitches down for the speed: V̇_d = min((13 - 9) / 2, 1.5) = 1.5, k = 13 / g, ḣ_b = 0
    # (faded), pitch = 2° + 0.5 (-k 1.5) / 13 rad = -2.38°; the floor's cap 2 - 2 * 3.5 = -5°
    lim = VehicleLimits(min_airspeed_mps=12.0)
    att = AttitudeStrategy(trim_pitch_deg=2.0, max_throttle=0.9)
    sp = level(pitch_rad=math.radians(10.0), airspeed_mps=12.0, airspeed_now_mps=9.0)
    roll, pitch, thrust = sent_attitude(kind, sp, lim, att)
    assert thrust == pytest.approx(0.9)  # max_throttle, whatever the speed law says
    assert math.degrees(pitch) == pytest.approx(-5.0, abs=1e-4)
    assert pitch < math.radians(2.0) < math.radians(12.0)  # below trim and below what was asked
    assert roll == pytest.approx(0.2, abs=1e-6)  # roll is the swarm's


def test_the_floors_pitch_cap_takes_over_from_the_law_as_the_deficit_grows():
    att = AttitudeStrategy(trim_pitch_deg=2.0, k_floor_deg=2.0, floor_pitch_deg=-10.0)
    lim = VehicleLimits(min_airspeed_mps=12.0)
    sp = level(pitch_rad=math.radians(15.0))  # 16 m/s asked, level at the target altitude
    caps = [math.degrees(att.command(replace(sp, airspeed_now_mps=v), lim).pitch_rad)
            for v in (12.0, 11.0, 9.0, 5.0, 0.0)]  # fmt: skip
    # d = 0.5, 1.5, 3.5, 7.5, 12.5: caps 1, -1, -5, -10, -10; the law itself asks
    # 2° + 0.5 (-(16 / g) 1.5) / 16 rad = -2.38° (V̇_d at its 1.5 m/s² limit)
    law = 2.0 - math.degrees(0.5 * (16.0 / G) * 1.5 / 16.0)
    assert law == pytest.approx(-2.3819, abs=1e-4)
    assert caps == pytest.approx([law, law, -5.0, -10.0, -10.0])
    # a pitch limit above the floor pitch bounds the cap
    tight = VehicleLimits(min_airspeed_mps=12.0, min_pitch_deg=-4.0)
    assert math.degrees(att.command(replace(sp, airspeed_now_mps=0.0), tight).pitch_rad) == (
        pytest.approx(-4.0))  # fmt: skip
    # and the floor never raises a lower pitch the law asked for (30 m too high)
    down = replace(sp, altitude_now_m=130.0, airspeed_now_mps=11.0)
    plain = att.command(replace(down, airspeed_now_mps=50.0), lim).pitch_rad
    assert att.command(down, lim).pitch_rad <= plain


@pytest.mark.parametrize("kind", ["ardupilot-attitude", "px4-attitude"])
def test_well_above_the_airspeed_floor_the_floor_does_nothing(kind):
    # 20 m/s against 12 + 0.5, 21 asked, 0.5 m below the target; by hand (no history):
    # ḣ_d = 0.5 / 4 = 0.125, V̇_d = (21 - 20) / 2 = 0.5, k = 21 / g = 2.14140
    # e_T = 0.125 + 1.07070 = 1.19570, e_B = 0.125 - 1.07070 = -0.94570
    # pitch  = 2° + (0.125 + 0.5 e_B) / 21 = 0.034907 - 0.016564 = 0.018342 rad
    # thrust = ff(1.5 e_T) = 0.45 + (1 - 0.45) / 3 * 1.79355 = 0.77882
    lim = VehicleLimits(min_airspeed_mps=12.0)
    sp = level(pitch_rad=0.05, airspeed_mps=21.0, airspeed_now_mps=20.0, climb_mps=0.0,
               altitude_m=100.5)  # fmt: skip
    _, pitch, thrust = sent_attitude(kind, sp, lim, AttitudeStrategy())
    k = 21.0 / G
    e_t, e_b = 0.125 + 0.5 * k, 0.125 - 0.5 * k
    assert pitch == pytest.approx(math.radians(2.0) + (0.125 + 0.5 * e_b) / 21.0, abs=1e-6)
    assert pitch == pytest.approx(0.018342, abs=1e-6)
    assert thrust == pytest.approx(0.45 + 0.55 / 3.0 * 1.5 * e_t, abs=1e-6)
    assert thrust == pytest.approx(0.77882, abs=1e-5)
    # whatever the floor's own settings
    other = AttitudeStrategy(k_floor_deg=9.0, floor_pitch_deg=-40.0, floor_margin_mps=4.0)
    assert sent_attitude(kind, sp, lim, other) == (
        sent_attitude(kind, sp, lim, AttitudeStrategy()))  # fmt: skip


def test_tecs_speed_and_altitude_are_clipped_to_the_limits():
    lim = VehicleLimits(max_airspeed_mps=18.0, min_altitude_m=40.0, max_altitude_m=60.0,
                        max_bank_deg=30.0)  # fmt: skip
    a = make_adapter("ardupilot", "tecs", limits=lim)
    att, spd, alt = on_the_wire(a.setpoint_messages(2, level(bank_rad=1.2, airspeed_mps=30.0,
                                                             altitude_m=250.0), 1.0))  # fmt: skip
    roll, _, _ = quaternion_to_euler(list(att.q))
    assert math.degrees(roll) == pytest.approx(30.0, abs=1e-4)
    assert spd.param2 == pytest.approx(18.0)
    assert alt.alt == pytest.approx(584.0 + 60.0)  # the low ceiling, AMSL
    (_, _, low) = on_the_wire(make_adapter("ardupilot", "tecs", limits=lim).setpoint_messages(
        2, level(altitude_m=-80.0, airspeed_mps=2.0), 1.0))  # fmt: skip
    assert low.alt == pytest.approx(584.0 + 40.0)


def test_the_load_factor_caps_the_bank_as_in_compute_setpoints():
    # n = 1.5 allows acos(1 / 1.5) = 48.19 deg, tighter than the 60 deg bank limit
    lim = VehicleLimits(max_bank_deg=60.0, max_load_factor=1.5)
    for kind in ADAPTERS:
        (att, *_) = on_the_wire(adapter_for(kind, lim, AttitudeStrategy()).setpoint_messages(
            1, level(bank_rad=-1.3), 1.0))  # fmt: skip
        roll, _, _ = quaternion_to_euler(list(att.q))
        assert math.degrees(roll) == pytest.approx(-math.degrees(math.acos(1 / 1.5)), abs=1e-4)


# ---------------------------------------------------------------- the command line
SERVE = ["serve", "--connect", "udpout:127.0.0.1:5760", "--informed", "1"]


def test_limit_options_reach_the_vehicle_limits():
    from swarm_guidance.cli import build_parser
    from swarm_guidance.service.cli import _limits

    args = build_parser().parse_args(
        [*SERVE, "--max-bank-deg", "30", "--min-airspeed", "14", "--max-altitude", "150",
         "--max-pitch-deg", "12", "--min-pitch-deg", "-8", "--max-climb", "3.5",
         "--max-sink", "2.5"])  # fmt: skip
    kw, VL = _limits(args)
    lim = VL(**kw)
    assert (lim.max_bank_deg, lim.min_airspeed_mps, lim.max_altitude_m) == (30.0, 14.0, 150.0)
    assert (lim.max_pitch_deg, lim.min_pitch_deg) == (12.0, -8.0)
    assert (lim.max_climb_mps, lim.max_sink_mps) == (3.5, 2.5)
    d = VehicleLimits()
    assert (lim.max_airspeed_mps, lim.min_altitude_m, lim.max_load_factor) == (
        d.max_airspeed_mps, d.min_altitude_m, d.max_load_factor)  # fmt: skip
    # nothing given: the defaults
    kw, VL = _limits(build_parser().parse_args(SERVE))
    assert VL(**kw) == VehicleLimits()


@pytest.mark.parametrize("bank_deg", [30.0, 85.0])
def test_the_bank_limit_from_the_command_line_sets_the_laws_yaw_rate_limit(bank_deg):
    from swarm_guidance.cli import build_parser
    from swarm_guidance.scenario import load_scenario
    from swarm_guidance.service.cli import _limits
    from swarm_guidance.service.service import ServiceConfig

    scenario = THESIS / "2d-run1.toml"
    args = build_parser().parse_args([*SERVE, "--scenario", str(scenario), "--max-bank-deg",
                                      str(bank_deg)])  # fmt: skip
    kw, VL = _limits(args)
    params = load_scenario(args.scenario).params
    cfg = ServiceConfig(params=params, waypoints_m=np.zeros((1, 3)), origin=(-35.36, 149.16, 584.0),
                        informed=frozenset({1}), limits=VL(**kw))  # fmt: skip
    ag = params.agent
    want = min(ag.max_yaw_rate, G * math.tan(math.radians(bank_deg)) / ag.cruise_speed)
    assert cfg.controller_params().agent.max_yaw_rate == pytest.approx(want, rel=1e-12)
    # 30 deg binds the bank (0.566 rad/s < 2); at 85 deg the scenario's Ur binds
    assert (want < ag.max_yaw_rate) == (bank_deg == 30.0)
