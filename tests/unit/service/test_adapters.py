"""Setpoint encoding, field by field, for both autopilots, through real pymavlink packing."""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_guidance.service.adapters import (
    ArduPlaneAdapter,
    AttitudeStrategy,
    PX4Adapter,
    VehicleSetpoint,
    make_adapter,
)
from swarm_guidance.service.adapters.base import euler_to_quaternion, quaternion_to_euler

SP = VehicleSetpoint(
    bank_rad=-0.3,
    pitch_rad=0.05,
    airspeed_mps=14.0,
    climb_mps=1.0,
    altitude_m=120.0,
    yaw_rad=1.2,
    airspeed_now_mps=12.0,
    origin_alt_m=584.0,
)


def wire(msg):
    """Pack with a real MAVLink 2 encoder and decode again, as the vehicle would see it."""
    enc = mav.MAVLink(None, srcSystem=255, srcComponent=191)
    enc.robust_parsing = False
    data = msg.pack(enc)
    dec = mav.MAVLink(None)
    out = dec.parse_buffer(data)
    assert len(out) == 1
    return out[0]


def test_quaternion_round_trip():
    for rpy in ((0.3, -0.2, 2.5), (-1.0, 0.4, -3.0), (0.0, 0.0, 0.0)):
        q = euler_to_quaternion(*rpy)
        assert sum(x * x for x in q) == pytest.approx(1.0)
        assert quaternion_to_euler(q) == pytest.approx(rpy)


def test_ardupilot_attitude_strategy_fields():
    att = AttitudeStrategy(trim_pitch_deg=2.0, climb_full_throttle_mps=6.0)
    a = ArduPlaneAdapter(strategy="attitude", attitude=att)
    msgs = [wire(m) for m in a.setpoint_messages(4, SP, 12.345)]
    assert [m.get_type() for m in msgs] == ["SET_ATTITUDE_TARGET"]
    m = msgs[0]
    assert m.type_mask == 132  # roll + pitch + throttle, as ArduPlane reads it
    assert (m.target_system, m.target_component, m.time_boot_ms) == (4, 1, 12345)
    roll, pitch, yaw = quaternion_to_euler(list(m.q))
    assert roll == pytest.approx(-0.3, abs=1e-6)
    # the energy controller, no history, altitude unknown: ḣ_d = 1 (the commanded climb),
    # V̇_d = (14 - 12) / 2 = 1, k = 14 / g; e_T = 1 + k, e_B = 1 - k
    k = 14.0 / 9.80665
    assert pitch == pytest.approx(math.radians(2.0) + (1.0 + 0.5 * (1.0 - k)) / 14.0, abs=1e-6)
    assert yaw == pytest.approx(1.2, abs=1e-6)
    # throttle = ff(1.5 e_T) = 0.45 + (1 - 0.45) / 6 * 1.5 (1 + k) = 0.78380
    assert m.thrust == pytest.approx(0.45 + 0.55 / 6.0 * 1.5 * (1.0 + k), abs=1e-6)
    assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate) == (0.0, 0.0, 0.0)


def test_ardupilot_tecs_strategy_fields_and_speed_rate_limit():
    a = ArduPlaneAdapter(strategy="tecs")
    msgs = [wire(m) for m in a.setpoint_messages(2, SP, 10.0)]
    assert [m.get_type() for m in msgs] == [
        "SET_ATTITUDE_TARGET", "COMMAND_INT", "SET_POSITION_TARGET_GLOBAL_INT"]  # fmt: skip
    att, spd, alt = msgs
    assert att.type_mask == 198  # roll only
    roll, pitch, _ = quaternion_to_euler(list(att.q))
    assert roll == pytest.approx(-0.3, abs=1e-6)
    assert pitch == pytest.approx(0.0, abs=1e-6)
    assert spd.command == mav.MAV_CMD_GUIDED_CHANGE_SPEED
    assert (spd.param1, spd.param2, spd.target_system) == (0.0, 14.0, 2)  # 0 = airspeed
    assert alt.type_mask == 0b110111111011  # only z used
    assert alt.coordinate_frame == mav.MAV_FRAME_GLOBAL_INT
    assert alt.alt == pytest.approx(704.0)  # AMSL: origin 584 + 120
    # the acknowledged speed command is not repeated every tick
    types = [m.get_type() for m in a.setpoint_messages(2, SP, 10.05)]
    assert "COMMAND_INT" not in types
    faster = VehicleSetpoint(**{**SP.__dict__, "airspeed_mps": 16.0})
    assert "COMMAND_INT" in [m.get_type() for m in a.setpoint_messages(2, faster, 10.6)]


def test_px4_offboard_fields():
    a = PX4Adapter()
    (m,) = [wire(x) for x in a.setpoint_messages(7, SP, 1.0)]
    assert m.get_type() == "SET_ATTITUDE_TARGET"
    assert m.type_mask == 7  # body rates ignored: attitude + thrust
    roll, _, yaw = quaternion_to_euler(list(m.q))
    assert roll == pytest.approx(-0.3, abs=1e-6)
    assert yaw == pytest.approx(1.2, abs=1e-6)
    assert 0.0 <= m.thrust <= 1.0
    (mode,) = [wire(x) for x in a.take_control_messages(7)]
    assert mode.command == mav.MAV_CMD_DO_SET_MODE
    assert (mode.param1, mode.param2) == (1.0, 6.0)  # custom mode, main mode OFFBOARD
    assert a.controllable(6 << 16)
    assert not a.controllable((4 << 16) | (3 << 24))
    (back,) = [wire(x) for x in a.release_messages(7)]
    assert (back.param2, back.param3) == (4.0, 3.0)  # AUTO.LOITER


def test_ardupilot_modes_and_non_finite_setpoints():
    a = make_adapter("ardupilot", "attitude")
    (m,) = [wire(x) for x in a.take_control_messages(3)]
    assert (m.command, m.param1, m.param2) == (mav.MAV_CMD_DO_SET_MODE, 1.0, 15.0)  # GUIDED
    (m,) = [wire(x) for x in a.release_messages(3)]
    assert m.param2 == 12.0  # LOITER
    assert a.controllable(15)
    assert not a.controllable(12)
    bad = VehicleSetpoint(**{**SP.__dict__, "bank_rad": float("nan")})
    assert a.setpoint_messages(3, bad, 1.0) == []  # a NaN never reaches an aircraft
    with pytest.raises(ValueError, match="attitude setpoints only"):
        make_adapter("px4", "tecs")
    with pytest.raises(ValueError, match="unknown autopilot"):
        make_adapter("inav")


def test_make_adapter_passes_the_limits_and_the_trims():
    from swarm_guidance.errors import ParameterError
    from swarm_guidance.service.setpoints import VehicleLimits

    lim = VehicleLimits(max_bank_deg=30.0, max_altitude_m=150.0)
    a = make_adapter("ardupilot", "tecs", limits=lim, trim_pitch_deg=8.5, trim_throttle=0.55)
    assert a.limits is lim
    assert (a.attitude.trim_pitch_deg, a.attitude.trim_throttle) == (8.5, 0.55)
    assert make_adapter("px4", limits=lim).limits is lim
    assert make_adapter("px4").limits == VehicleLimits()  # the default limits
    with pytest.raises(ParameterError, match="throttle range"):
        AttitudeStrategy(min_throttle=0.6, max_throttle=0.4)
    with pytest.raises(ParameterError, match="finite"):
        AttitudeStrategy(trim_pitch_deg=float("nan"))
    with pytest.raises(ParameterError, match="within ±90"):
        VehicleLimits(max_pitch_deg=95.0)
    with pytest.raises(ParameterError, match="finite"):
        VehicleLimits(max_altitude_m=float("inf"))


def test_within_limits_carries_every_field_it_does_not_limit() -> None:
    """Every field of a setpoint inside wide limits comes out as it went in, and each field
    the limits act on is clipped: a field added to VehicleSetpoint cannot be dropped."""
    import dataclasses

    from swarm_guidance.service.adapters.base import VehicleSetpoint, within_limits
    from swarm_guidance.service.setpoints import VehicleLimits

    names = [f.name for f in dataclasses.fields(VehicleSetpoint)]
    sp = VehicleSetpoint(**{n: 0.01 * (k + 1) for k, n in enumerate(names)})
    wide = VehicleLimits(min_airspeed_mps=0.001, max_airspeed_mps=100.0,
                         min_altitude_m=-1e3, max_altitude_m=1e4)  # fmt: skip
    assert dataclasses.asdict(within_limits(sp, wide)) == dataclasses.asdict(sp)
    out = within_limits(dataclasses.replace(sp, airspeed_mps=500.0, altitude_m=1e6), wide)
    assert (out.airspeed_mps, out.altitude_m) == (100.0, 1e4)
    assert out.yaw_rad == sp.yaw_rad
    assert out.altitude_now_m == sp.altitude_now_m
