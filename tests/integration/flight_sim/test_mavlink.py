"""The MAVLink endpoint over real UDP sockets on 127.0.0.1, with a real pymavlink client."""

from __future__ import annotations

import math
import os
import socket

import numpy as np
import pytest

from mission.frames import euler_to_quaternion
from tests.integration.flight_sim.mavclient import Client, mav, swarm

pytestmark = pytest.mark.timeout(120)

GUIDED, LOITER, AUTO, RTL, MANUAL, CIRCLE = 15, 12, 10, 11, 0, 1


def quat(roll: float, pitch: float = 0.0, yaw: float = 0.0) -> list[float]:
    return euler_to_quaternion(roll, pitch, yaw)


def test_heartbeat_and_every_stream_at_the_stream_rate() -> None:
    with swarm(2, stream_rate_hz=10.0) as runner:
        c = Client(runner, index=1)
        got = c.advance(2.0)
        hb = c.of("HEARTBEAT", got)
        assert 1 <= len(hb) <= 3
        assert hb[-1].type == mav.MAV_TYPE_FIXED_WING
        assert hb[-1].autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert hb[-1].custom_mode == LOITER
        assert hb[-1].base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        assert {m.get_srcSystem() for m in got} == {2}
        for kind in (
            "SYS_STATUS", "GPS_RAW_INT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD",
            "SYSTEM_TIME", "ATTITUDE_TARGET",
        ):  # fmt: skip
            assert 18 <= len(c.of(kind, got)) <= 22, kind
        gp = c.last("GLOBAL_POSITION_INT")
        st = runner.sim.state()
        assert gp.lat / 1e7 == pytest.approx(st.lat_deg[1], abs=1e-5)
        assert gp.relative_alt / 1000 == pytest.approx(st.pos_enu_m[1, 2], abs=1.0)
        assert c.last("VFR_HUD").airspeed == pytest.approx(11.0, abs=1.0)
        c.close()


def test_unasked_a_link_streams_at_arduplanes_defaults_of_1_hz() -> None:
    with swarm(stream_rate_hz=None) as runner:
        c = Client(runner)
        got = c.advance(4.0)
        for kind in (
            "HEARTBEAT", "SYS_STATUS", "GPS_RAW_INT", "GLOBAL_POSITION_INT", "ATTITUDE",
            "VFR_HUD", "SYSTEM_TIME", "MISSION_CURRENT",
        ):  # fmt: skip
            assert 3 <= len(c.of(kind, got)) <= 5, kind
        assert c.of("ATTITUDE_TARGET", got) == []  # ArduPlane streams it in no group
        cmd = mav.MAV_CMD_SET_MESSAGE_INTERVAL
        assert c.command_long(cmd, mav.MAVLINK_MSG_ID_ATTITUDE_TARGET, 1e5).result == 0
        c.conn.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_EXTRA2, 5, 1)
        c.advance(0.1)
        got = c.advance(2.0)
        assert 18 <= len(c.of("ATTITUDE_TARGET", got)) <= 22
        assert 9 <= len(c.of("VFR_HUD", got)) <= 11
        # Interval 0 is the link's default again: 1 Hz.
        assert c.command_long(cmd, mav.MAVLINK_MSG_ID_VFR_HUD, 0).result == 0
        assert runner.endpoints[0].interval_s[mav.MAVLINK_MSG_ID_VFR_HUD] == 1.0
        c.close()


def test_message_interval_and_data_stream_requests_are_honoured() -> None:
    with swarm() as runner:
        c = Client(runner)
        ack = c.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 20000)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        c.conn.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_POSITION, 25, 1)
        c.advance(0.1)
        got = c.advance(2.0)
        assert 95 <= len(c.of("ATTITUDE", got)) <= 105
        assert 45 <= len(c.of("GLOBAL_POSITION_INT", got)) <= 55
        c.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_VFR_HUD, -1)
        got = c.advance(1.0)
        assert c.of("VFR_HUD", got) == []
        c.close()


def test_modes_and_arming_are_acknowledged_like_arduplane() -> None:
    with swarm() as runner:
        c = Client(runner)
        assert c.set_mode(GUIDED).result == mav.MAV_RESULT_ACCEPTED
        c.advance(1.1)
        assert c.last("HEARTBEAT").custom_mode == GUIDED
        # SET_MODE message, as older ground stations send it.
        c.conn.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CIRCLE)
        c.advance(1.1)
        assert c.last("HEARTBEAT").custom_mode == CIRCLE
        assert c.set_mode(99).result == mav.MAV_RESULT_DENIED
        assert c.set_mode(AUTO).result == mav.MAV_RESULT_FAILED  # no mission yet
        disarm = mav.MAV_CMD_COMPONENT_ARM_DISARM
        assert c.command_long(disarm, 0).result == mav.MAV_RESULT_FAILED  # flying
        assert c.command_long(disarm, 0, 21196).result == mav.MAV_RESULT_ACCEPTED
        c.advance(1.1)
        assert not c.last("HEARTBEAT").base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        assert c.last("VFR_HUD").throttle == 0
        assert c.command_long(disarm, 1).result == mav.MAV_RESULT_ACCEPTED
        c.advance(1.1)
        assert c.last("HEARTBEAT").base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        assert c.command_long(31999).result == mav.MAV_RESULT_UNSUPPORTED
        c.close()


def test_forced_roll_is_flown_and_expires_3_s_after_the_last_message() -> None:
    with swarm() as runner:
        c = Client(runner)
        c.set_mode(GUIDED)
        ap = runner.autopilots[0]
        bank = math.radians(30.0)
        for _ in range(40):  # 4 s of SET_ATTITUDE_TARGET at 10 Hz, roll only (mask 198)
            c.conn.mav.set_attitude_target_send(0, 1, 1, 198, quat(bank, 0.3), 0, 0, 0, 0.9)
            c.advance(0.1)
        st = runner.sim.state()
        assert math.degrees(st.roll_rad[0]) == pytest.approx(30.0, abs=3.0)
        assert ap.roll.active(runner.sim.time_s)
        assert not ap.pitch.active(runner.sim.time_s)  # mask 198 forces roll only
        assert not ap.throttle.active(runner.sim.time_s)
        w, x, y, z = c.last("ATTITUDE_TARGET").q
        roll_target = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        assert math.degrees(roll_target) == pytest.approx(30.0, abs=0.5)
        c.advance(2.8)
        assert ap.roll.active(runner.sim.time_s)
        assert runner.sim.lateral_mode[0] == 0  # still holding the forced bank
        c.advance(0.4)
        assert not ap.roll.active(runner.sim.time_s)
        assert runner.sim.lateral_mode[0] == 2  # back to loitering about the guided point
        c.close()


def test_type_mask_132_forces_roll_pitch_and_throttle_and_mode_change_clears_them() -> None:
    with swarm() as runner:
        c = Client(runner)
        c.set_mode(GUIDED)
        ap = runner.autopilots[0]
        c.conn.mav.set_attitude_target_send(0, 1, 1, 132, quat(0.2, 0.1), 0, 0, 0, 0.7)
        c.advance(0.5)
        now = runner.sim.time_s
        assert ap.roll.active(now)
        assert ap.pitch.active(now)
        assert ap.throttle.active(now)
        assert not ap.yaw.active(now)
        assert runner.sim.throttle_cmd[0] == pytest.approx(0.7)
        c.set_mode(LOITER)
        now = runner.sim.time_s
        assert not (ap.roll.active(now))
        assert not (ap.pitch.active(now))
        assert not (ap.throttle.active(now))
        # Outside GUIDED SET_ATTITUDE_TARGET is ignored.
        c.conn.mav.set_attitude_target_send(0, 1, 1, 198, quat(0.5), 0, 0, 0, 0.5)
        c.advance(0.3)
        assert not ap.roll.active(runner.sim.time_s)
        c.close()


def test_guided_change_speed_settles_within_1_mps_and_is_refused_out_of_range() -> None:
    with swarm() as runner:
        c = Client(runner)
        cmd = mav.MAV_CMD_GUIDED_CHANGE_SPEED
        assert c.command_int(cmd, 0, 15.0, 0).result == mav.MAV_RESULT_FAILED  # not GUIDED
        c.set_mode(GUIDED)
        assert c.command_int(cmd, 0, 15.0, 0).result == mav.MAV_RESULT_ACCEPTED
        c.advance(10.0)
        got = c.advance(10.0)
        speeds = np.array([m.airspeed for m in c.of("VFR_HUD", got)])
        assert len(speeds) > 50
        assert np.max(np.abs(speeds - 15.0)) <= 1.0
        assert c.command_int(cmd, 0, 40.0, 0).result == mav.MAV_RESULT_DENIED
        c.close()


def test_guided_change_heading_turns_onto_the_course_with_the_bank_of_its_acceleration() -> None:
    with swarm() as runner:
        c = Client(runner)
        c.set_mode(GUIDED)
        ack = c.command_int(mav.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 90.0, 3.0)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        got = c.advance(25.0)
        rolls = np.degrees([m.roll for m in c.of("ATTITUDE", got)])
        assert np.max(np.abs(rolls)) <= math.degrees(math.atan(3.0 / 9.80665)) + 3.0
        st = runner.sim.state()
        assert math.degrees(st.course_rad[0]) == pytest.approx(90.0, abs=5.0)
        c.close()


def test_reposition_and_mission_item_current_2_move_the_guided_point() -> None:
    with swarm() as runner:
        c = Client(runner)
        ap = runner.autopilots[0]
        lat, lon = 47.397742 + 0.002, 8.545594 + 0.002
        reposition = mav.MAV_CMD_DO_REPOSITION
        ack = c.command_int(reposition, -1, 0, 0, 0, x=int(lat * 1e7), y=int(lon * 1e7), z=80)
        assert ack.result == mav.MAV_RESULT_DENIED  # not GUIDED, no change-mode flag
        ack = c.command_int(reposition, -1, 1, 0, 0, x=int(lat * 1e7), y=int(lon * 1e7), z=80)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        assert ap.mode == GUIDED
        c.advance(70.0)
        st = runner.sim.state()
        d = math.hypot(*(st.pos_enu_m[0, :2] - np.array(ap.guided_en_m)))
        assert d == pytest.approx(ap.guided_radius_m, abs=10.0)
        assert st.pos_enu_m[0, 2] == pytest.approx(80.0, abs=3.0)
        # MISSION_ITEM_INT with current = 2 moves it again, and is acknowledged.
        lat2 = 47.397742 - 0.001
        c.conn.mav.mission_item_int_send(
            1, 1, 0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT, 2, 1,
            0, 0, 0, 0, int(lat2 * 1e7), int(8.545594 * 1e7), 90.0,
        )  # fmt: skip
        got = c.advance(0.2)
        assert c.of("MISSION_ACK", got)[-1].type == mav.MAV_MISSION_ACCEPTED
        assert ap.guided_en_m[1] == pytest.approx(-111.2, abs=1.0)
        assert ap.guided_up_m == pytest.approx(90.0)
        # SET_POSITION_TARGET_GLOBAL_INT: only the altitude is used.
        mask = 0b0000111111111000  # position only
        c.conn.mav.set_position_target_global_int_send(
            0, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask, 0, 0, 120.0,
            0, 0, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip
        c.advance(0.2)
        assert ap.guided_up_m == pytest.approx(120.0)
        assert ap.guided_en_m[1] == pytest.approx(-111.2, abs=1.0)
        c.close()


def test_parameters_are_listed_read_and_set() -> None:
    with swarm() as runner:
        c = Client(runner)
        c.conn.mav.param_request_list_send(1, 1)
        got = c.advance(0.2)
        values = {m.param_id: m.param_value for m in c.of("PARAM_VALUE", got)}
        assert {"SYSID_THISMAV", "ROLL_LIMIT_DEG", "AIRSPEED_MIN", "AIRSPEED_MAX"} <= set(values)
        assert values["SYSID_THISMAV"] == 1
        assert len(values) == c.of("PARAM_VALUE", got)[0].param_count
        c.conn.mav.param_set_send(1, 1, b"ROLL_LIMIT_DEG", 25.0, mav.MAV_PARAM_TYPE_REAL32)
        got = c.advance(0.2)
        assert c.of("PARAM_VALUE", got)[-1].param_value == pytest.approx(25.0)
        assert math.degrees(runner.sim.bank_limit_rad[0]) == pytest.approx(25.0)
        c.conn.mav.param_request_read_send(1, 1, b"AIRSPEED_MAX", -1)
        got = c.advance(0.2)
        pv = c.of("PARAM_VALUE", got)[-1]
        assert pv.param_id == "AIRSPEED_MAX"
        assert pv.param_value == pytest.approx(runner.sim.gains.v_max_mps)
        c.close()


def test_garbage_bytes_and_other_system_ids_are_ignored_and_counted() -> None:
    with swarm() as runner:
        c = Client(runner)
        ep, ap = runner.endpoints[0], runner.autopilots[0]
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = np.random.default_rng(3)
        for _ in range(50):
            raw.sendto(rng.integers(0, 256, int(rng.integers(1, 300))).astype(np.uint8).tobytes(),
                       ep.address)  # fmt: skip
        raw.sendto(b"\xfd\xff\x00\x00\x00\x01", ep.address)  # truncated v2 header, huge length
        raw.sendto(bytes(1000), ep.address)
        raw.close()
        before_other = ap.counters.other_system
        ack = c.command_long(mav.MAV_CMD_DO_SET_MODE, 1, GUIDED, target=7)
        assert ack is None
        assert ap.counters.other_system == before_other + 1
        assert ap.mode == LOITER
        c.conn.mav.rc_channels_override_send(1, 1, *([1500] * 8))  # a message we do not act on
        got = c.advance(1.0)
        assert ap.counters.bad_bytes > 0
        assert ap.counters.unknown_messages >= 1
        assert "ignored bad_bytes=" in runner.status_line(1.0)
        assert runner.ignored()["other_sysid"] == ap.counters.other_system
        # Still alive, still answering.
        assert c.of("HEARTBEAT", got)
        assert c.set_mode(GUIDED).result == mav.MAV_RESULT_ACCEPTED
        c.close()


def test_with_signing_unsigned_commands_are_refused_and_signed_ones_obeyed() -> None:
    key = os.urandom(32)
    with swarm(key=key) as runner:
        ap = runner.autopilots[0]
        plain = Client(runner)
        assert plain.set_mode(GUIDED) is None
        assert ap.mode == LOITER
        assert ap.counters.rejected_signature >= 1
        plain.close()
        wrong = Client(runner, key=os.urandom(32))
        assert wrong.set_mode(GUIDED) is None
        assert ap.mode == LOITER
        wrong.close()
        signed = Client(runner, key=key)
        ack = signed.set_mode(GUIDED)
        assert ack is not None
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        assert ap.mode == GUIDED
        got = signed.advance(0.5)
        assert got
        assert all(m._signed for m in got)
        signed.close()


def test_guided_change_altitude_climbs_to_the_new_altitude() -> None:
    with swarm() as runner:
        c = Client(runner)
        cmd = mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE
        c.set_mode(GUIDED)
        frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT
        assert c.command_int(cmd, 0, 0, 2.0, frame=frame, z=130.0).result == 0
        c.advance(25.0)
        assert c.last("GLOBAL_POSITION_INT").relative_alt / 1000 == pytest.approx(130, abs=2.0)
        # AMSL frame: home is 488 m.
        assert c.command_int(cmd, 0, 0, 2.0, frame=mav.MAV_FRAME_GLOBAL, z=598.0).result == 0
        c.advance(25.0)
        assert c.last("GLOBAL_POSITION_INT").alt / 1000 == pytest.approx(598, abs=2.0)
        c.close()


def test_home_position_and_mission_set_current() -> None:
    import pymap3d

    with swarm() as runner:
        c = Client(runner)
        assert c.command_long(mav.MAV_CMD_GET_HOME_POSITION).result == mav.MAV_RESULT_ACCEPTED
        home = c.last("HOME_POSITION")
        assert (home.latitude, home.longitude, home.altitude) == (473977420, 85455940, 488000)
        ap = runner.autopilots[0]
        pts = [(0.0, 0.0), (300.0, 0.0), (300.0, 300.0), (-200.0, 200.0)]
        items = []
        for e, n in pts:
            lat, lon, _ = pymap3d.enu2geodetic(e, n, 0.0, *runner.sim.home)
            items.append((16, 3, (0, 0, 0, 0, lat, lon, 100.0)))
        ap.load_mission(items)
        c.conn.mav.mission_set_current_send(1, 1, 3)
        got = c.advance(0.2)
        assert c.of("MISSION_CURRENT", got)[-1].seq == 3
        c.set_mode(AUTO)
        got = c.advance(60.0)
        reached = [m.seq for m in c.of("MISSION_ITEM_REACHED", got)]
        assert reached[:1] == [3]
        assert ap.mode == RTL
        c.close()


def test_a_new_sysid_thismav_takes_effect_at_once() -> None:
    with swarm() as runner:
        c = Client(runner)
        c.conn.mav.param_set_send(1, 1, b"SYSID_THISMAV", 7.0, mav.MAV_PARAM_TYPE_REAL32)
        c.advance(0.2)
        c.target = 7
        got = c.advance(1.2)
        assert {m.get_srcSystem() for m in c.of("HEARTBEAT", got)} == {7}
        assert c.set_mode(GUIDED).result == mav.MAV_RESULT_ACCEPTED
        ap = runner.autopilots[0]
        assert ap.mode == GUIDED
        # The old id is now another system's: ignored and counted.
        assert c.command_long(mav.MAV_CMD_DO_SET_MODE, 1, LOITER, target=1) is None
        assert ap.mode == GUIDED
        c.conn.mav.param_set_send(7, 1, b"SYSID_THISMAV", 300.0, mav.MAV_PARAM_TYPE_REAL32)
        c.advance(0.2)
        assert ap.system_id == 7  # out of range: refused
        c.close()


def test_auto_loiter_time_and_turns_items_then_rtl() -> None:
    import pymap3d

    with swarm() as runner:
        c = Client(runner)
        ap = runner.autopilots[0]
        home = runner.sim.home

        def geo(e: float, n: float) -> tuple[float, float]:
            lat, lon, _ = pymap3d.enu2geodetic(e, n, 0.0, *home)
            return float(lat), float(lon)

        ap.load_mission([
            (16, 0, (0, 0, 0, 0, home[0], home[1], home[2])),
            (19, 3, (20.0, 0, 50.0, 0, *geo(0.0, 0.0), 100.0)),  # LOITER_TIME 20 s, r 50 m
            (18, 3, (1.0, 0, -60.0, 0, *geo(200.0, 0.0), 100.0)),  # one turn, r 60 m CCW
        ])  # fmt: skip
        c.set_mode(AUTO)
        got = c.advance(150.0)
        assert [m.seq for m in c.of("MISSION_ITEM_REACHED", got)] == [1, 2]
        assert ap.mode == RTL
        # Sim time (from the telemetry) and distance to each loiter centre, message by message.
        t_ms, events, on_circle_1 = 0, {}, None
        for m in got:
            if m.get_type() == "GLOBAL_POSITION_INT":
                t_ms = m.time_boot_ms
                e, n, _ = pymap3d.geodetic2enu(m.lat / 1e7, m.lon / 1e7, home[2], *home)
                if on_circle_1 is None and math.hypot(e, n) <= 50.0 + 15.0:
                    on_circle_1 = t_ms
            elif m.get_type() == "MISSION_ITEM_REACHED":
                events[m.seq] = t_ms
        assert on_circle_1 is not None
        # LOITER_TIME counts 20 s from reaching its circle.
        assert events[1] - on_circle_1 == pytest.approx(20_000, abs=300)
        # One full turn of 2π x 60 m at about 11 m/s, after flying ~200 m to that circle.
        lap = 2 * math.pi * 60.0 / 11.0 * 1000
        assert lap <= events[2] - events[1] <= lap + 30_000
        c.close()


def test_manual_without_rc_flies_wings_level_at_trim_throttle() -> None:
    with swarm() as runner:
        c = Client(runner)
        assert c.set_mode(MANUAL).result == mav.MAV_RESULT_ACCEPTED
        got = c.advance(10.0)
        att = c.of("ATTITUDE", got)[-20:]
        assert max(abs(math.degrees(m.roll)) for m in att) < 3.0
        hud = c.last("VFR_HUD")
        assert hud.throttle == round(100 * runner.sim.gains.throttle_trim)
        assert c.last("HEARTBEAT").custom_mode == MANUAL
        c.close()


def test_a_crash_is_reported_and_the_vehicle_cannot_be_rearmed() -> None:
    with swarm() as runner:
        c = Client(runner)
        c.set_mode(GUIDED)
        # Nose forced 20 deg down (roll + pitch, mask 196): ArduPlane would fly into the
        # ground too. (An altitude below the ground would not do: the X8 sinks towards it at
        # its idle glide, about 1 m/s, and touches down.)
        got = []
        for _ in range(120):
            c.conn.mav.set_attitude_target_send(0, 1, 1, 196, quat(0.0, math.radians(-20.0)),
                                                0, 0, 0, 0.5)  # fmt: skip
            got += c.advance(0.5)
            if runner.sim.crashed[0]:
                break
        got += c.advance(1.0)
        assert runner.sim.crashed[0]
        assert any("Crash" in m.text for m in c.of("STATUSTEXT", got))
        hb = c.last("HEARTBEAT")
        assert hb.system_status == mav.MAV_STATE_EMERGENCY
        assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        arm = c.command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert arm.result == mav.MAV_RESULT_FAILED
        assert abs(c.last("GLOBAL_POSITION_INT").relative_alt) < 500  # on the ground, mm
        assert "CRASHED" in runner.status_line(1.0)
        c.close()
