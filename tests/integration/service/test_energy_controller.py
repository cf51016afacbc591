"""The attitude strategy's energy controller flying flight_sim's X8 in closed loop.

One aircraft in GUIDED; every 50 ms the ArduPlane adapter's SET_ATTITUDE_TARGET (mask 132:
roll, pitch and throttle forced, so the autopilot holds neither speed nor altitude) is packed
by pymavlink, parsed back and handed to the simulated autopilot; the controller sees the
aircraft as the service would: altitude every tick, airspeed at VFR_HUD's 10 Hz. Trims and
limits are the shipped X8 airframe file's (``airframes/x8.toml``).

The thresholds come from the X8's own performance, with margin over what it flew when they
were set: full throttle climbs 2.8 m/s, so 30 m take at least 11 s, plus the climb demand's
3 s ramp (1 m/s²) and the altitude loop's 4 s time constant; idle sinks only ~1.2 m/s, so a
3 m/s descent trades speed for height; the throttle that holds 16 m/s is 0.07 above the 12 m/s
trim and the speed loop's time constant is 2 s.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from flight_sim.autopilot import GUIDED, Autopilot
from flight_sim.sim import FlightSim
from swarm_guidance.airframe import load_airframe
from swarm_guidance.service.adapters import ArduPlaneAdapter, AttitudeStrategy, VehicleSetpoint
from swarm_guidance.service.setpoints import VehicleLimits

pytestmark = pytest.mark.timeout(120)

X8 = load_airframe("x8")
LIMITS = X8.vehicle_limits()
RATE_HZ = 20.0
#: (t_s) -> (altitude target m, airspeed target m/s, commanded climb m/s)
Schedule = Callable[[float], tuple[float, float, float]]


def fly(
    schedule: Schedule,
    duration_s: float,
    strategy: AttitudeStrategy | None = None,
    limits: VehicleLimits = LIMITS,
    start_mps: float = 12.0,
) -> dict[str, np.ndarray]:
    """Fly ``schedule``; returns the aircraft's truth per tick (t, h, V, pitch, thrust sent,
    floor)."""
    sim = FlightSim(1)
    sim.place(np.array([[0.0, 0.0, 100.0]]), np.array([0.0]), start_mps)
    ap = Autopilot(sim, 0, 1)
    ap.set_mode(GUIDED)
    adapter = ArduPlaneAdapter(strategy="attitude", attitude=strategy or X8.strategy(),
                               limits=limits)  # fmt: skip
    enc, dec = mav.MAVLink(None, srcSystem=255, srcComponent=191), mav.MAVLink(None)
    steps = round(1.0 / (RATE_HZ * sim.dt_s))
    out: dict[str, list[float]] = {k: [] for k in ("t", "h", "v", "pitch", "thrust", "floor")}
    air, t_air = math.nan, -math.inf
    while sim.time_s < duration_s - 1e-9:
        st = sim.state()
        t, h = st.time_s, float(st.pos_enu_m[0, 2])
        if t - t_air >= 0.1 - 1e-9:  # VFR_HUD at 10 Hz
            air, t_air = float(st.airspeed_mps[0]), t
        alt, v, climb = schedule(t)
        sp = VehicleSetpoint(bank_rad=0.0, pitch_rad=0.0, airspeed_mps=v, climb_mps=climb,
                             altitude_m=alt, yaw_rad=float(st.yaw_rad[0]), airspeed_now_mps=air,
                             origin_alt_m=sim.home[2], altitude_now_m=h)  # fmt: skip
        (msg,) = adapter.setpoint_messages(1, sp, t)
        (m,) = dec.parse_buffer(msg.pack(enc))
        assert m.type_mask == 132
        ap.attitude_target(m.type_mask, list(m.q), m.thrust, t)
        floor = adapter.energy[1].t_s == t and adapter.attitude.floor_deficit(sp, limits) > 0
        for k, val in (("t", t), ("h", h), ("v", float(st.airspeed_mps[0])),
                       ("pitch", float(st.pitch_rad[0])), ("thrust", m.thrust),
                       ("floor", float(floor))):  # fmt: skip
            out[k].append(val)
        ap.tick(t)
        sim.step(steps)
    return {k: np.asarray(v) for k, v in out.items()}


def at(run: dict[str, np.ndarray], t_s: float) -> int:
    return int(np.searchsorted(run["t"], t_s))


# ------------------------------------------------------------------ altitude steps
def test_a_30_m_altitude_step_is_climbed_at_full_power_without_overshoot_or_speed_loss():
    run = fly(lambda t: (100.0 if t < 10.0 else 130.0, 12.0, 0.0), 50.0)
    h, v = run["h"], run["v"]
    assert np.abs(h[: at(run, 10.0)] - 100.0).max() < 1.0  # held before the step
    # the climb demand ramps in at 1 m/s² (the slew limit), then takes full power
    assert 0.6 < run["thrust"][at(run, 11.0)] < 0.95
    assert run["thrust"][at(run, 13.5)] == pytest.approx(1.0)
    assert abs(h[at(run, 35.0)] - 130.0) < 3.0  # 2.8 m/s at best: 11 s + the 4 s loop
    assert np.abs(h[at(run, 45.0) :] - 130.0).max() < 1.0
    assert h.max() < 132.0  # no overshoot to speak of
    assert v.min() > LIMITS.min_airspeed_mps  # the floor is never reached
    assert v.max() < 12.0 + 1.5


def test_a_20_m_descent_trades_height_for_speed_within_bounds():
    run = fly(lambda t: (100.0 if t < 10.0 else 80.0, 12.0, 0.0), 50.0)
    h, v = run["h"], run["v"]
    assert abs(h[at(run, 35.0)] - 80.0) < 3.0
    assert np.abs(h[at(run, 45.0) :] - 80.0).max() < 1.0
    assert h.min() > 78.0
    # idle sinks 1.2 m/s: the 3 m/s sink limit is met by gaining speed, but boundedly
    assert v.max() < 12.0 + 4.0
    assert np.abs(v[at(run, 45.0) :] - 12.0).max() < 0.5
    assert np.degrees(run["pitch"]).min() > LIMITS.min_pitch_deg - 2.0


# ------------------------------------------------------------------ speed steps
@pytest.mark.parametrize(("v0", "v1"), [(12.0, 16.0), (16.0, 12.0)])
def test_a_4_mps_speed_step_is_flown_at_constant_altitude(v0, v1):
    run = fly(lambda t: (100.0, v0 if t < 15.0 else v1, 0.0), 45.0, start_mps=v0)
    h, v = run["h"], run["v"]
    assert abs(v[at(run, 14.0)] - v0) < 0.3  # settled before the step
    assert abs(v[at(run, 25.0)] - v1) < 0.5  # 10 s: five speed time constants, less the lag
    assert np.abs(v[at(run, 35.0) :] - v1).max() < 0.2
    assert np.abs(h - 100.0).max() < 2.5  # the energy balance keeps the height
    over = (v1 - v0) * (v - v1)  # beyond the new speed in the step's direction
    assert over.max() < 0.5 * abs(v1 - v0)


# ------------------------------------------------------------------ the airspeed floor
def test_below_the_floor_thrust_is_full_and_the_nose_down_until_the_speed_is_back():
    # start at 9.2 m/s (stall near 8.8, the floor acts below 10.5 + 0.5) asked to climb hard
    run = fly(lambda t: (160.0, 12.0, 3.0), 20.0, start_mps=9.2)
    v, floor = run["v"], run["floor"].astype(bool)
    assert floor[0]
    k = int(np.argmax(~floor))  # the first tick with the floor off
    assert (run["thrust"][:k] == 1.0).all()
    trim = X8.strategy().trim_pitch_rad(11.5)
    assert np.all(run["pitch"][1:k] < trim + math.radians(3.0))  # never pulled up meanwhile
    assert run["t"][k] < 1.5  # the speed is back within 1.5 s
    assert v.min() > 9.0
    assert v[at(run, 1.5) :].min() > LIMITS.min_airspeed_mps
    assert run["h"][-1] > 130.0  # and then it climbs


@pytest.mark.parametrize("max_throttle", [0.5, 0.6])
def test_with_too_little_thrust_to_climb_the_speed_is_held_and_the_height_given_up(max_throttle):
    # 0.55 holds level flight at 11 m/s: asked to climb 4 m/s on 0.5 or 0.6 of throttle, the
    # controller must not trade the speed away
    att = X8.strategy(max_throttle=max_throttle)
    run = fly(lambda t: (200.0, 11.0, 4.0), 60.0, strategy=att)
    v, h = run["v"], run["h"]
    assert v.min() > LIMITS.min_airspeed_mps - 0.2
    assert np.all(run["thrust"] <= max_throttle + 1e-6)
    assert h[-1] - h[0] < 20.0  # it cannot climb much ...
    assert np.ptp(v[at(run, 10.0) :]) < 0.5  # ... and the speed is held in a narrow band
