"""Stateful property test of the autopilot's GUIDED rules on a real JSBSim aircraft.

Random sequences of mode changes, SET_ATTITUDE_TARGET, GUIDED_CHANGE_* commands and the
passing of time, checked after every step against the rules of docs/design/flight.md §4:
overrides exist only in GUIDED, each lasts 3 s after its last message, a mode change clears
everything, and without overrides GUIDED loiters about the guided point.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from flight_sim import sim as simmod
from flight_sim.autopilot import (
    AUTO,
    CIRCLE,
    CMD_GUIDED_CHANGE_HEADING,
    CMD_GUIDED_CHANGE_SPEED,
    GUIDED,
    LOITER,
    MANUAL,
    OVERRIDE_TIMEOUT_S,
    RTL,
    Autopilot,
    forced_axes,
)
from flight_sim.sim import FlightSim

pytestmark = pytest.mark.timeout(240)

_SIM = FlightSim(1)


class GuidedRules(RuleBasedStateMachine):
    @initialize()
    def start(self) -> None:
        _SIM.place([[0.0, 0.0, 120.0]], [0.0])
        self.ap = Autopilot(_SIM, 0, system_id=1)
        self.ap.set_mode(LOITER)
        self.last_sent: dict[str, float] = {}

    @rule(mode=st.sampled_from([MANUAL, CIRCLE, AUTO, RTL, LOITER, GUIDED, 7]))
    def change_mode(self, mode: int) -> None:
        before = self.ap.mode
        result = self.ap.set_mode(mode)
        if result == 0:
            self.last_sent.clear()
            assert self.ap.guided_speed is None
            assert self.ap.guided_heading is None
        else:
            assert self.ap.mode == before

    @rule(
        mask=st.sampled_from([198, 196, 132, 0, 255, 64, 127]),
        roll=st.floats(-1.0, 1.0),
        pitch=st.floats(-0.4, 0.4),
        thrust=st.floats(0.0, 1.0),
    )
    def attitude_target(self, mask: int, roll: float, pitch: float, thrust: float) -> None:
        cr, sr, cp, sp = (
            math.cos(roll / 2),
            math.sin(roll / 2),
            math.cos(pitch / 2),
            math.sin(pitch / 2),
        )
        q = [cr * cp, sr * cp, cr * sp, -sr * sp]
        taken = self.ap.attitude_target(mask, q, thrust, _SIM.time_s)
        assert taken == (self.ap.mode == GUIDED)
        if taken:
            for name, forced in zip(("roll", "pitch", "yaw", "throttle"), forced_axes(mask),
                                    strict=True):  # fmt: skip
                if forced:
                    self.last_sent[name] = _SIM.time_s

    @rule(speed=st.floats(5.0, 30.0), accel=st.floats(0.0, 3.0))
    def change_speed(self, speed: float, accel: float) -> None:
        result = self.ap.command(CMD_GUIDED_CHANGE_SPEED, [0, speed, accel], is_int=True)
        if self.ap.mode != GUIDED:
            assert result == 4  # FAILED
        elif not self.ap.params["AIRSPEED_MIN"] <= speed <= self.ap.params["AIRSPEED_MAX"]:
            assert result == 2  # DENIED
        else:
            assert result == 0
            assert self.ap.guided_speed == (speed, accel)

    @rule(course=st.floats(0.0, 359.0), accel=st.floats(0.5, 6.0))
    def change_heading(self, course: float, accel: float) -> None:
        result = self.ap.command(CMD_GUIDED_CHANGE_HEADING, [0, course, accel], is_int=True)
        assert result == (0 if self.ap.mode == GUIDED else 4)

    @rule(seconds=st.sampled_from([0.25, 1.0, 2.0, 2.9, 3.2]))
    def fly(self, seconds: float) -> None:
        t_end = _SIM.time_s + seconds
        while _SIM.time_s < t_end - 1e-9:
            _SIM.step(3)
            self.ap.tick(_SIM.time_s)

    @invariant()
    def overrides_follow_the_rules(self) -> None:
        if not hasattr(self, "ap"):
            return
        now = _SIM.time_s
        ap = self.ap
        for name in ("roll", "pitch", "yaw", "throttle"):
            o = getattr(ap, name)
            if ap.mode != GUIDED:
                assert not o.active(now)
            sent = self.last_sent.get(name)
            if o.active(now):
                assert sent is not None
                assert now - sent < OVERRIDE_TIMEOUT_S + 1e-9
        if ap.mode == GUIDED and not ap.roll.active(now) and ap.guided_heading is None:
            assert _SIM.lateral_mode[0] == simmod.ORBIT
            np.testing.assert_allclose(_SIM.orbit_center_en_m[0], ap.guided_en_m)
        if ap.mode == GUIDED and ap.roll.active(now):
            assert _SIM.lateral_mode[0] == simmod.BANK
        for arr in (_SIM.bank_cmd_rad, _SIM.throttle_cmd, _SIM.airspeed_cmd_mps, _SIM.surfaces):
            assert np.all(np.isfinite(arr))


GuidedRules.TestCase.settings = settings(
    max_examples=25, stateful_step_count=25, deadline=None,
    suppress_health_check=list(HealthCheck),
)  # fmt: skip
test_guided_rules = GuidedRules.TestCase
