"""The energy controller's state: measured rates, integrators and their anti-windup, resets,
schedules, one state per vehicle. Hand-worked cases; the closed loop on flight_sim is in
``tests/integration/service/test_energy_controller.py``."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from swarm_guidance.errors import ParameterError
from swarm_guidance.service.adapters import (
    AttitudeStrategy,
    EnergyState,
    VehicleSetpoint,
    make_adapter,
)
from swarm_guidance.service.setpoints import G, VehicleLimits

LIM = VehicleLimits(min_airspeed_mps=10.0, max_airspeed_mps=20.0)
SP = VehicleSetpoint(bank_rad=0.0, pitch_rad=0.0, airspeed_mps=14.0, climb_mps=0.0,
                     altitude_m=100.0, yaw_rad=0.0, airspeed_now_mps=14.0, origin_alt_m=0.0,
                     altitude_now_m=100.0)  # fmt: skip


def run(att: AttitudeStrategy, sps: list[VehicleSetpoint], dt: float = 0.05):
    """Step ``att`` through ``sps`` every ``dt``; the commands and the last state."""
    state, out = None, []
    for k, sp in enumerate(sps):
        c, state = att.step(state, sp, LIM, k * dt)
        out.append(c)
    return out, state


def test_level_at_the_demanded_speed_flies_the_trims_exactly():
    att = AttitudeStrategy(trim_pitch_deg=3.0, trim_throttle=0.5)
    cmds, state = run(att, [SP] * 40)
    assert all(c.pitch_rad == pytest.approx(math.radians(3.0)) for c in cmds)
    assert all(c.thrust == pytest.approx(0.5) for c in cmds)
    assert (state.thrust_integ, state.pitch_integ_rad) == (0.0, 0.0)


def test_the_measured_climb_rate_is_the_filtered_altitude_difference():
    # 2 m/s up, sampled at 20 Hz: a first-order filter of 0.4 s settles to 2 m/s
    sps = [replace(SP, altitude_now_m=100.0 + 2.0 * 0.05 * k) for k in range(100)]
    _, state = run(AttitudeStrategy(), sps)
    assert state.climb_mps == pytest.approx(2.0, abs=1e-4)
    assert state.accel_mps2 == pytest.approx(0.0)


def test_a_persistent_energy_error_winds_the_integrators_up_to_their_clamps_only():
    # an aircraft that does not respond: 20 m low and 2 m/s slow for 60 s
    att = AttitudeStrategy(max_thrust_integ_mps=1.0, max_pitch_integ_deg=4.0, ki_thrust=0.2,
                           ki_pitch=0.1, k_thrust=0.0, climb_full_throttle_mps=50.0)  # fmt: skip
    sp = replace(SP, altitude_now_m=80.0, airspeed_now_mps=12.0)
    cmds, state = run(att, [sp] * 1200)
    # first tick: no history, nothing integrated; second: ki e_T dt
    k = 14.0 / G
    e_t = min(20.0 / 4.0, LIM.max_climb_mps) + k * 1.0
    _, s2 = run(att, [sp] * 2)
    assert s2.thrust_integ == pytest.approx(0.2 * e_t * 0.05)
    assert state.thrust_integ == pytest.approx(1.0)  # clamped
    assert abs(state.pitch_integ_rad) <= math.radians(4.0) + 1e-12
    assert cmds[-1].thrust < att.max_throttle  # the clamp keeps it short of saturating here


def test_integrators_stop_while_the_thrust_is_saturated_in_the_errors_direction():
    att = AttitudeStrategy(climb_full_throttle_mps=0.5)  # any climb demand saturates
    sp = replace(SP, altitude_now_m=80.0)
    cmds, state = run(att, [sp] * 200)
    assert all(c.thrust == att.max_throttle for c in cmds)
    assert state.thrust_integ == 0.0


def test_integrators_stop_while_the_floor_acts():
    sp = replace(SP, altitude_now_m=80.0, airspeed_now_mps=LIM.min_airspeed_mps)  # d = 0.5
    cmds, state = run(AttitudeStrategy(), [sp] * 200)
    assert all(c.floor_active for c in cmds)
    assert (state.thrust_integ, state.pitch_integ_rad) == (0.0, 0.0)


def test_a_stale_or_future_state_starts_again_from_the_trims():
    att = AttitudeStrategy()
    wound = EnergyState(t_s=10.0, altitude_m=100.0, airspeed_mps=14.0, climb_mps=3.0,
                        accel_mps2=1.0, thrust_integ=0.3, pitch_integ_rad=0.1)  # fmt: skip
    fresh = att.step(None, SP, LIM, 0.0)[0]
    assert att.step(wound, SP, LIM, 10.0 + att.reset_after_s + 0.01)[0] == fresh
    assert att.step(wound, SP, LIM, 9.0)[0] == fresh  # a clock that went back
    kept, st = att.step(wound, SP, LIM, 10.0)  # the same instant: rates and integrators kept
    assert kept != fresh
    assert (st.thrust_integ, st.pitch_integ_rad) == (0.3, 0.1)


def test_the_trim_schedules_follow_the_demanded_speed():
    att = AttitudeStrategy(trim_pitch_deg=8.0, zero_lift_pitch_deg=-2.0, trim_airspeed_mps=11.0,
                           trim_throttle=0.5, throttle_per_mps=0.03)  # fmt: skip
    assert math.degrees(att.trim_pitch_rad(11.0)) == pytest.approx(8.0)
    assert math.degrees(att.trim_pitch_rad(22.0)) == pytest.approx(-2.0 + 10.0 / 4.0)
    assert att.feed_forward(0.0, 15.0) == pytest.approx(0.5 + 0.03 * 4.0)
    assert AttitudeStrategy(trim_pitch_deg=8.0).trim_pitch_rad(30.0) == pytest.approx(
        math.radians(8.0))  # no schedule without trim_airspeed_mps  # fmt: skip


def test_the_feed_forward_spans_idle_to_full_throttle_over_the_sink_and_climb_rates():
    att = AttitudeStrategy(trim_throttle=0.6, min_throttle=0.1, climb_full_throttle_mps=4.0,
                           sink_idle_mps=2.0)  # fmt: skip
    assert att.feed_forward(4.0, 12.0) == pytest.approx(1.0)
    assert att.feed_forward(2.0, 12.0) == pytest.approx(0.8)
    assert att.feed_forward(-2.0, 12.0) == pytest.approx(0.1)
    assert att.feed_forward(-1.0, 12.0) == pytest.approx(0.35)


def test_a_climb_fades_out_of_the_pitch_as_the_speed_falls_to_the_protection_speed():
    att = AttitudeStrategy()  # floor margin 0.5: protection 10.5, demand >= 11
    climb = replace(SP, altitude_m=130.0, airspeed_mps=11.0)
    pitches = [att.command(replace(climb, airspeed_now_mps=v), LIM).pitch_rad
               for v in (11.0, 10.75, 10.5)]  # fmt: skip
    assert pitches[0] > pitches[1] > pitches[2]
    level = att.command(replace(climb, altitude_m=100.0, airspeed_now_mps=10.5), LIM)
    assert pitches[2] == pytest.approx(level.pitch_rad)  # at V_p: no climb in the pitch at all
    thrusts = [att.command(replace(climb, airspeed_now_mps=v), LIM).thrust for v in (11.0, 10.75)]
    assert thrusts[1] >= thrusts[0]  # while thrust still serves the whole climb


def test_each_vehicle_has_its_own_state_and_a_mode_request_starts_it_afresh():
    for autopilot in ("ardupilot", "px4"):
        a = make_adapter(autopilot, "attitude", limits=LIM, climb_full_throttle_mps=50.0)
        a.setpoint_messages(1, replace(SP, altitude_now_m=80.0), 0.0)
        a.setpoint_messages(1, replace(SP, altitude_now_m=80.0), 0.05)
        a.setpoint_messages(2, SP, 0.05)
        assert a.energy[1].thrust_integ > 0.0
        assert a.energy[2].thrust_integ == 0.0
        a.mode_messages(1, a.control_mode)
        assert 1 not in a.energy
        assert 2 in a.energy


@pytest.mark.parametrize(("kw", "match"), [
    ({"altitude_tc_s": 0.0}, "time constants"),
    ({"k_pitch": -1.0}, "gains and margins"),
    ({"trim_airspeed_mps": -3.0}, "trim_airspeed_mps"),
    ({"trim_pitch_deg": 2.0, "zero_lift_pitch_deg": 5.0}, "zero_lift_pitch_deg"),
    ({"sink_idle_mps": math.inf}, "finite"),
])  # fmt: skip
def test_invalid_gains_are_refused(kw, match):
    with pytest.raises(ParameterError, match=match):
        AttitudeStrategy(**kw)


def test_the_climb_demand_moves_at_most_max_vertical_accel_per_second():
    # a climb that ends at once (a waypoint passed): ḣ_d falls 1 m/s² at most, not to 0
    att = AttitudeStrategy(max_vertical_accel_mps2=1.0)
    up = replace(SP, climb_mps=3.0)
    _, state = run(att, [up] * 5)
    assert state.climb_demand_mps == pytest.approx(3.0)  # the first tick starts where it asks
    level = replace(SP, altitude_m=100.0)
    _, s1 = att.step(state, level, LIM, 0.3)
    assert s1.climb_demand_mps == pytest.approx(3.0 - 1.0 * 0.1)
    cmds, st = [], s1
    for k in range(1, 60):
        c, st = att.step(st, level, LIM, 0.3 + 0.05 * k)
        cmds.append(c)
    assert st.climb_demand_mps == pytest.approx(0.0)
    assert cmds[-1].thrust < cmds[0].thrust  # thrust came down with the ramp, not at once
