"""flight_sim's PX4 personality over real UDP, against the PX4 facts of docs/design/flight.md
§10 (PX4 SIH fixed-wing, PX4 main 2026-03): custom modes, OFFBOARD's pre-stream rule, attitude
setpoints only in OFFBOARD, the COM_OF_LOSS_T failsafe to AUTO.RTL, the ACK to DO_SET_MODE
sent twice, REQUEST_DATA_STREAM ignored."""

from __future__ import annotations

import math

import pytest

from flight_sim.autopilot import PX4_FAILSAFE_TEXT, px4_mode
from mission.frames import euler_to_quaternion
from tests.integration.flight_sim.mavclient import Client, mav, swarm

pytestmark = pytest.mark.timeout(120)

OFFBOARD, LOITER, RTL, MISSION = px4_mode(6), px4_mode(4, 3), px4_mode(4, 5), px4_mode(4, 4)


def set_px4_mode(c: Client, main: int, sub: int = 0) -> list:
    """DO_SET_MODE as PX4 reads it (param2 main, param3 sub); every ACK that came back."""
    flag = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    c.conn.mav.command_long_send(
        c.target, 1, mav.MAV_CMD_DO_SET_MODE, 0, flag, main, sub, 0, 0, 0, 0
    )
    got = c.advance(0.05)
    return [m for m in got if m.get_type() == "COMMAND_ACK"]


def stream(c: Client, seconds: float, hz: float, roll: float = 0.3, pitch: float = 0.05,
           thrust: float = 0.7, mask: int = 7) -> None:  # fmt: skip
    """SET_ATTITUDE_TARGET at ``hz`` for ``seconds`` of simulated time."""
    q = euler_to_quaternion(roll, pitch, 0.0)
    for _ in range(round(seconds * hz)):
        c.conn.mav.set_attitude_target_send(0, c.target, 1, mask, q, 0, 0, 0, thrust)
        c.advance(1.0 / hz)


def test_heartbeat_says_px4_with_its_custom_mode_and_acks_come_twice() -> None:
    with swarm(autopilot="px4") as runner:
        c = Client(runner)
        c.advance(1.1)
        hb = c.last("HEARTBEAT")
        assert hb.autopilot == mav.MAV_AUTOPILOT_PX4
        assert hb.custom_mode == LOITER == (4 << 16) | (3 << 24)  # AUTO.LOITER
        acks = set_px4_mode(c, 4, 5)
        assert [a.result for a in acks] == [mav.MAV_RESULT_ACCEPTED] * 2  # PX4 answers twice
        c.advance(1.1)
        assert c.last("HEARTBEAT").custom_mode == RTL
        assert [a.result for a in set_px4_mode(c, 2)] == [mav.MAV_RESULT_UNSUPPORTED] * 2
        assert [a.result for a in set_px4_mode(c, 42)] == [mav.MAV_RESULT_DENIED] * 2
        assert runner.status_line(1.0).split(" | ")[1].startswith("1:AUTO.RTL")
        c.close()


def test_request_data_stream_is_ignored_and_set_message_interval_works() -> None:
    with swarm(autopilot="px4", stream_rate_hz=None) as runner:  # PX4's onboard defaults
        c = Client(runner)
        got = c.advance(2.0)
        assert len(c.of("GLOBAL_POSITION_INT", got)) >= 90  # 50 Hz on PX4's offboard link
        assert 18 <= len(c.of("VFR_HUD", got)) <= 22
        c.conn.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_EXTRA2, 1, 1)
        got = c.advance(2.0)
        assert 18 <= len(c.of("VFR_HUD", got)) <= 22  # unchanged: PX4 has no handler
        ack = c.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_VFR_HUD, 5e5)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        c.advance(0.2)
        got = c.advance(2.0)
        assert 3 <= len(c.of("VFR_HUD", got)) <= 5
        c.close()


def test_offboard_needs_a_running_stream_of_2_hz_first() -> None:
    with swarm(autopilot="px4") as runner:
        c = Client(runner)
        acks = set_px4_mode(c, 6)
        assert [a.result for a in acks] == [mav.MAV_RESULT_TEMPORARILY_REJECTED] * 2
        stream(c, 3.0, 1.0)  # 1 Hz is not enough
        assert set_px4_mode(c, 6)[0].result == mav.MAV_RESULT_TEMPORARILY_REJECTED
        stream(c, 1.0, 5.0)
        assert set_px4_mode(c, 6)[0].result == mav.MAV_RESULT_ACCEPTED
        c.advance(1.1)
        assert c.last("HEARTBEAT").custom_mode == OFFBOARD
        c.close()


def test_attitude_setpoints_fly_only_in_offboard_and_hold_without_expiry() -> None:
    with swarm(autopilot="px4") as runner:
        c, sim = Client(runner), runner.sim
        stream(c, 2.0, 20.0, roll=0.4, pitch=0.1, thrust=0.8)
        # in AUTO.LOITER the stream only counts for OFFBOARD: the loiter still flies
        assert sim.bank_cmd_rad[0] != pytest.approx(0.4)
        assert set_px4_mode(c, 6)[0].result == mav.MAV_RESULT_ACCEPTED
        stream(c, 2.0, 20.0, roll=0.4, pitch=0.1, thrust=0.8)
        assert sim.bank_cmd_rad[0] == pytest.approx(0.4, abs=1e-6)
        assert sim.pitch_cmd_rad[0] == pytest.approx(0.1, abs=1e-6)
        assert sim.throttle_cmd[0] == pytest.approx(0.8, abs=1e-6)
        assert abs(math.degrees(sim.state().roll_rad[0]) - math.degrees(0.4)) < 3.0
        # type_mask bit 6 ignores the thrust: the throttle stays
        stream(c, 0.5, 20.0, roll=-0.2, thrust=0.1, mask=7 | 64)
        assert sim.bank_cmd_rad[0] == pytest.approx(-0.2, abs=1e-6)
        assert sim.throttle_cmd[0] == pytest.approx(0.8, abs=1e-6)
        c.close()


@pytest.mark.parametrize("loss_s", [1.0, 2.0])
def test_offboard_loss_after_com_of_loss_t_fails_safe_to_rtl_with_a_status_text(loss_s) -> None:
    with swarm(autopilot="px4") as runner:
        c, ap = Client(runner), runner.autopilots[0]
        ap.params["COM_OF_LOSS_T"] = loss_s
        stream(c, 1.0, 20.0)
        assert set_px4_mode(c, 6)[0].result == mav.MAV_RESULT_ACCEPTED
        stream(c, 1.0, 20.0)
        t_last = runner.sim.time_s
        c.inbox.clear()
        c.advance(loss_s - 0.2)
        assert ap.mode_name == "OFFBOARD"  # not yet
        c.advance(0.4)
        assert ap.mode_name == "AUTO.RTL"
        texts = c.of("STATUSTEXT")
        assert [t.text for t in texts] == [PX4_FAILSAFE_TEXT]
        assert texts[0].severity == mav.MAV_SEVERITY_CRITICAL
        c.advance(1.1)
        assert c.last("HEARTBEAT").custom_mode == RTL
        assert runner.sim.time_s - t_last > loss_s
        c.close()


def test_the_ardupilot_personality_stays_the_default() -> None:
    with swarm() as runner:
        c = Client(runner)
        c.advance(1.1)
        hb = c.last("HEARTBEAT")
        assert (hb.autopilot, hb.custom_mode) == (mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 12)
        acks = set_px4_mode(c, 15)  # ArduPlane reads param2 as its mode number: GUIDED
        assert [a.result for a in acks] == [mav.MAV_RESULT_ACCEPTED]  # once
        c.close()


def test_other_commands_are_answered_once() -> None:
    # PX4 SITL answered SET_MESSAGE_INTERVAL (and NAV_TAKEOFF, arming) once, DO_SET_MODE twice
    with swarm(autopilot="px4") as runner:
        c = Client(runner)
        c.advance(1.1)
        c.conn.mav.command_long_send(c.target, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                     mav.MAVLINK_MSG_ID_SYS_STATUS, -1, 0, 0, 0, 0, 0)  # fmt: skip
        got = c.advance(0.5)
        acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
        assert [(a.command, a.result) for a in acks] == [
            (mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_RESULT_ACCEPTED)]
        c.close()
