"""The take-off sequence on plain telemetry: what it asks for, when, and when it steps back."""

from __future__ import annotations

import pytest

from swarm_guidance.sitl import (
    CMD_COMPONENT_ARM_DISARM,
    CMD_SET_MESSAGE_INTERVAL,
    MODE_LOITER,
    MODE_TAKEOFF,
    Arm,
    MessageInterval,
    Phase,
    SetMode,
    SetParam,
    Takeoff,
    Telemetry,
)


def _on_the_ground(now: float = 0.0) -> Telemetry:
    return Telemetry(heartbeat_s=now, system_id=1, mode=0, gps_fix=3, position_valid=True,
                     rel_alt_m=0.0)  # fmt: skip


def _to_arming(tk: Takeoff, tel: Telemetry) -> None:
    tel.acks.append((CMD_SET_MESSAGE_INTERVAL, 0))  # the stream rates are set
    tk.step(tel, 0.0)  # -> setting TKOFF_ALT
    tel.params["TKOFF_ALT"] = tk.altitude_m
    tk.step(tel, 0.1)  # -> mode TAKEOFF
    tel.mode = MODE_TAKEOFF
    tk.step(tel, 0.2)  # -> arming, first attempt
    assert tk.phase is Phase.ARMING


def test_nothing_is_sent_before_a_heartbeat():
    tk = Takeoff(1, 80.0)
    assert tk.step(Telemetry(), 0.0) == []
    assert tk.phase is Phase.STARTING


def test_waits_for_a_gps_position_then_sets_the_altitude_and_the_mode():
    tk, tel = Takeoff(1, 80.0), Telemetry(heartbeat_s=0.0, mode=0)
    acts = tk.step(tel, 0.0)
    assert acts == [MessageInterval(33, 4.0), MessageInterval(24, 1.0)]  # its own link only
    assert tk.phase is Phase.GPS
    tel.position_valid = True  # a position from the home, before any GPS fix
    assert tk.step(tel, 1.0) == []
    tel.gps_fix = 3
    assert tk.step(tel, 2.0) == [SetParam("TKOFF_ALT", 80.0)]
    assert tk.step(tel, 2.5) == []  # repeated only after RETRY_S
    assert tk.step(tel, 3.6) == [SetParam("TKOFF_ALT", 80.0)]
    tel.params["TKOFF_ALT"] = 50.0  # someone else's value is not ours
    assert tk.phase is Phase.ALTITUDE
    tel.params["TKOFF_ALT"] = 80.0
    tel.acks.append((CMD_SET_MESSAGE_INTERVAL, 0))
    assert tk.step(tel, 6.0) == [SetMode(MODE_TAKEOFF)]  # no more interval requests
    assert tel.acks == []  # consumed
    assert tk.phase is Phase.MODE


def test_arming_is_retried_with_a_growing_backoff_and_the_refusal_is_kept():
    tk, tel = Takeoff(2, 90.0), _on_the_ground()
    _to_arming(tk, tel)  # first attempt at 0.2 s
    arms = []
    for k in range(1, 300):  # every 50 ms up to 15 s
        t = round(0.2 + 0.05 * k, 6)
        tel.acks.append((CMD_COMPONENT_ARM_DISARM, 4))  # MAV_RESULT_FAILED: pre-arm checks
        tel.text = "Arm: Gyros inconsistent"
        if Arm() in tk.step(tel, t):
            arms.append(t)
    # waits of 1 s, 1.5 s, 2.25 s, then capped at 3 s
    assert arms == [1.2, 2.7, 4.95, 7.95, 10.95, 13.95]
    assert tk.arm_attempts == 7
    assert "arm refused (result 4): Arm: Gyros inconsistent" in tk.reason
    assert tk.status(tel) == "2 arming (try 7)"


def test_climbs_then_loiters_near_its_altitude():
    tk, tel = Takeoff(1, 80.0), _on_the_ground()
    _to_arming(tk, tel)
    tel.armed = True
    assert tk.step(tel, 5.0) == []
    assert tk.phase is Phase.CLIMBING
    tel.rel_alt_m = 77.9  # more than ALTITUDE_TOLERANCE_M (2 m) below
    assert tk.step(tel, 20.0) == []
    assert tk.status(tel) == "1 climbing 78/80 m"
    tel.rel_alt_m = 78.1
    assert tk.step(tel, 21.0) == [SetMode(MODE_LOITER)]
    assert tk.step(tel, 21.5) == []
    assert tk.step(tel, 22.6) == [SetMode(MODE_LOITER)]
    tel.mode = MODE_LOITER
    assert tk.step(tel, 23.0) == []
    assert tk.done
    assert tk.phase is Phase.AIRBORNE
    assert tk.times["airborne"] == 23.0
    assert tk.status(tel) == "1 LOITER 78 m"
    assert tk.step(tel, 30.0) == []  # never commands it again


@pytest.mark.parametrize("mode", [15, 11, 5])  # GUIDED, RTL, FBWA: someone else has it
def test_a_mode_nobody_here_asked_for_hands_the_vehicle_over(mode):
    tk, tel = Takeoff(1, 80.0), _on_the_ground()
    _to_arming(tk, tel)
    tel.armed = True
    tk.step(tel, 5.0)
    tel.mode = mode
    tel.rel_alt_m = 79.0
    assert tk.step(tel, 6.0) == []
    assert tk.phase is Phase.HANDED_OVER
    assert tk.done
    assert tk.step(tel, 7.0) == []


def test_a_mode_change_before_arming_is_undone():
    tk, tel = Takeoff(1, 80.0), _on_the_ground()
    _to_arming(tk, tel)
    tel.mode = 0
    assert tk.step(tel, 0.3) == []
    assert tk.phase is Phase.MODE
    assert tk.step(tel, 0.4) == [SetMode(MODE_TAKEOFF)]


def test_arming_gives_up_after_its_attempts():
    tk, tel = Takeoff(3, 80.0), _on_the_ground()
    tk.MAX_ARM_ATTEMPTS = 3
    _to_arming(tk, tel)
    t = 0.2
    while tk.phase is Phase.ARMING and t < 60.0:
        tel.acks.append((CMD_COMPONENT_ARM_DISARM, 4))
        tel.text = "PreArm: AHRS not healthy"
        tk.step(tel, t)
        t += 0.1
    assert tk.phase is Phase.FAILED
    assert not tk.done
    assert tk.reason.startswith("not armed after 3 attempts; last: arm refused")
    assert "PreArm: AHRS not healthy" in tk.reason


def test_an_accepted_arm_is_not_repeated_while_the_heartbeat_catches_up():
    tk, tel = Takeoff(1, 80.0), _on_the_ground()
    _to_arming(tk, tel)  # armed at 0.2 s
    tel.acks.append((CMD_COMPONENT_ARM_DISARM, 0))
    assert tk.step(tel, 1.3) == []  # the 1 s back-off is over, but the arm was accepted
    assert tk.step(tel, 3.0) == []
    tel.armed = True
    assert tk.step(tel, 3.1) == []
    assert tk.phase is Phase.CLIMBING
