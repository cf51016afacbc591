"""The in-process API flying real JSBSim aircraft: trim, bank, turn radius, speed steps."""

from __future__ import annotations

import numpy as np
import pytest

from flight_sim import FlightSim, SetpointError
from flight_sim.control import G
from flight_sim.fdm import FIELDS

pytestmark = pytest.mark.timeout(120)

ALT = 100.0


def trimmed(n: int = 1, settle_s: float = 5.0, aircraft: str = "x8") -> FlightSim:
    sim = FlightSim(n, aircraft=aircraft)
    pos = np.column_stack([np.arange(n) * 200.0, np.zeros(n), np.full(n, ALT)])
    sim.place(pos, np.zeros(n))
    sim.step(int(settle_s * 120))
    return sim


def record(sim: FlightSim, seconds: float) -> dict[str, np.ndarray]:
    out: dict[str, list[np.ndarray]] = {
        "t": [],
        "pos": [],
        "roll": [],
        "pitch": [],
        "v": [],
        "gs": [],
    }
    for _ in range(round(seconds / sim.dt_s)):
        sim.step()
        st = sim.state()
        out["t"].append(np.array(st.time_s))
        out["pos"].append(st.pos_enu_m)
        out["roll"].append(st.roll_rad)
        out["pitch"].append(st.pitch_rad)
        out["v"].append(st.airspeed_mps)
        out["gs"].append(st.ground_speed_mps)
    return {k: np.array(v) for k, v in out.items()}


def test_trim_holds_altitude_for_60_s_with_no_input() -> None:
    sim = FlightSim(1)
    sim.place([[0.0, 0.0, ALT]], [0.3])
    rec = record(sim, 60.0)
    alt = rec["pos"][:, 0, 2]
    assert np.max(np.abs(alt - ALT)) <= 2.0
    assert np.max(np.abs(rec["v"][:, 0] - sim.gains.cruise_mps)) <= 1.0
    # Wings level, course held: it flew a straight line.
    assert np.max(np.abs(np.degrees(rec["roll"][:, 0]))) < 3.0


def test_commanded_bank_within_time_constant_and_turn_radius() -> None:
    sim = trimmed()
    bank = np.radians(30.0)
    tau = sim.gains.roll_time_constant_s
    sim.set_bank(0, bank)
    rec = record(sim, 40.0)
    t = rec["t"] - rec["t"][0] + sim.dt_s
    roll = rec["roll"][:, 0]
    assert roll[t <= tau + 1e-9].max() >= 0.632 * bank
    # Settled: within 2° of the command after 5 time constants and from then on.
    assert np.max(np.abs(roll[t >= 5 * tau] - bank)) <= np.radians(2.0)
    # Coordinated turn: circle fitted to the last 25 s of ground track (about two turns).
    sel = t >= 15.0
    xy = rec["pos"][sel, 0, :2]
    a = np.column_stack([2 * xy, np.ones(len(xy))])
    c, *_ = np.linalg.lstsq(a, (xy**2).sum(axis=1), rcond=None)
    radius = float(np.sqrt(c[2] + c[0] ** 2 + c[1] ** 2))
    v = float(rec["gs"][sel, 0].mean())
    predicted = v**2 / (G * np.tan(bank))
    assert radius == pytest.approx(predicted, rel=0.10)


@pytest.mark.parametrize("target", [15.0, 20.0])
def test_airspeed_step_settles_within_1_mps(target: float) -> None:
    sim = trimmed()
    sim.set_airspeed(0, target)
    rec = record(sim, 20.0)
    v = rec["v"][:, 0]
    t = rec["t"] - rec["t"][0]
    assert np.max(np.abs(v[t >= 8.0] - target)) <= 1.0
    assert np.max(np.abs(rec["pos"][:, 0, 2] - ALT)) <= 5.0


def test_altitude_and_course_setpoints_are_reached() -> None:
    sim = trimmed()
    sim.set_altitude(0, ALT + 20.0)
    sim.set_course(0, np.radians(90.0))
    rec = record(sim, 30.0)
    assert rec["pos"][-1, 0, 2] == pytest.approx(ALT + 20.0, abs=2.0)
    st = sim.state()
    assert np.degrees(st.course_rad[0]) == pytest.approx(90.0, abs=5.0)


def test_orbit_about_a_guided_point_converges_onto_its_circle() -> None:
    sim = trimmed()
    center = np.array([[150.0, 100.0]])
    sim.set_orbit(0, center, 80.0, direction=1.0)
    rec = record(sim, 90.0)
    d = np.hypot(*(rec["pos"][-1200:, 0, :2] - center).T)
    assert np.all(np.abs(d - 80.0) <= 8.0)


def test_non_finite_setpoints_are_refused_and_never_reach_the_fdm() -> None:
    sim = trimmed(settle_s=1.0)
    for call in (
        lambda: sim.set_bank(0, np.nan),
        lambda: sim.set_pitch(0, np.inf),
        lambda: sim.set_airspeed(0, np.nan),
        lambda: sim.set_altitude(0, np.nan),
        lambda: sim.set_throttle(0, np.nan),
        lambda: sim.set_course(0, -np.inf),
        lambda: sim.set_orbit(0, [[np.nan, 0.0]], 50.0),
    ):
        with pytest.raises(SetpointError):
            call()
    sim.step(120)
    assert np.all(np.isfinite(sim.surfaces))
    assert np.all(np.isfinite(sim.state().pos_enu_m))
    # Even surfaces written directly are sanitised before JSBSim sees them.
    sim.bank.step(np.full((1, 4), np.nan))
    fdm = sim.bank.execs[0]
    assert fdm["fcs/aileron-cmd-norm"] == 0.0
    assert np.isfinite(fdm["fcs/elevator-cmd-norm"])


def test_many_aircraft_step_in_lock_step_deterministically() -> None:
    a, b = trimmed(3, settle_s=1.0), trimmed(3, settle_s=1.0)
    for sim in (a, b):
        sim.set_bank([0, 2], [np.radians(20.0), np.radians(-25.0)])
        sim.set_airspeed(1, 14.0)
        sim.step(600)
    sa, sb = a.state(), b.state()
    assert sa.time_s == sb.time_s
    np.testing.assert_array_equal(sa.pos_enu_m, sb.pos_enu_m)
    assert sa.roll_rad[0] > 0 > sa.roll_rad[2]


def test_shipped_c172x_flies_level_with_its_own_gains() -> None:
    sim = FlightSim(1, aircraft="c172x")
    sim.place([[0.0, 0.0, 300.0]], [0.0])
    rec = record(sim, 30.0)
    assert np.max(np.abs(rec["pos"][:, 0, 2] - 300.0)) <= 10.0
    assert rec["v"][-1, 0] == pytest.approx(sim.gains.cruise_mps, abs=3.0)


def test_in_wind_the_orbit_is_flown_over_the_ground() -> None:
    from flight_sim import Wind

    sim = FlightSim(1, wind=Wind(east_mps=3.0, north_mps=-1.0))
    sim.place([[0.0, 0.0, ALT]], [0.0])
    sim.set_orbit(0, [[0.0, 150.0]], 90.0, direction=-1.0)
    rec = record(sim, 120.0)
    d = np.hypot(rec["pos"][-2400:, 0, 0], rec["pos"][-2400:, 0, 1] - 150.0)
    assert np.all(np.abs(d - 90.0) <= 12.0)
    assert np.max(np.abs(rec["pos"][-2400:, 0, 2] - ALT)) <= 3.0
    # Ground speed varies by about twice the wind around the circle, airspeed does not.
    assert np.ptp(rec["gs"][-7200:, 0]) > 5.0
    assert np.ptp(rec["v"][-7200:, 0]) < 2.0


def test_shipped_c172x_banks_within_its_time_constant_and_holds_height_in_the_turn() -> None:
    sim = trimmed(aircraft="c172x")
    bank = np.radians(30.0)
    sim.set_bank(0, bank)
    rec = record(sim, 20.0)
    t = rec["t"] - rec["t"][0] + sim.dt_s
    roll = rec["roll"][:, 0]
    assert roll[t <= sim.gains.roll_time_constant_s + 1e-9].max() >= 0.632 * bank
    assert np.max(np.abs(roll[t >= 8.0] - bank)) <= np.radians(2.0)
    assert np.max(np.abs(rec["pos"][:, 0, 2] - ALT)) <= 3.0


def test_airspeed_ramps_at_the_asked_acceleration() -> None:
    sim = trimmed()
    sim.set_airspeed(0, 15.0, accel_mps2=0.5)
    rec = record(sim, 12.0)
    t = rec["t"] - rec["t"][0]
    v = rec["v"][:, 0]
    # The command ramps 11 -> 15 m/s in 8 s; the aircraft follows it closely.
    ramp = np.minimum(11.0 + 0.5 * t, 15.0)
    assert np.max(np.abs(v[t >= 1.0] - ramp[t >= 1.0])) <= 0.8
    assert v[t <= 2.0].max() < 12.5


def test_climb_rate_setpoint_is_held() -> None:
    sim = trimmed()
    sim.set_climb_rate(0, 2.0)
    rec = record(sim, 15.0)
    t = rec["t"] - rec["t"][0]
    climb = np.gradient(rec["pos"][:, 0, 2], t)
    assert np.mean(climb[t >= 5.0]) == pytest.approx(2.0, abs=0.2)
    assert rec["v"][-1, 0] == pytest.approx(11.0, abs=1.0)


def test_altitude_steps_are_shaped_as_tecs_and_never_trade_the_speed() -> None:
    sim = trimmed()
    sim.set_altitude(0, ALT + 30.0)
    up = record(sim, 25.0)
    alt, t = up["pos"][:, 0, 2], up["t"] - up["t"][0]
    # TECS-like: a gentle start (the lagged demand), 90 % in about ArduPlane SITL's 10.3 s.
    assert alt[t <= 1.0].max() - ALT < 1.0
    assert 9.0 <= t[np.argmax(alt >= ALT + 27.0)] <= 12.0
    assert alt.max() <= ALT + 31.0
    assert np.max(np.abs(up["v"][:, 0] - 11.0)) <= 1.1
    sim.set_altitude(0, ALT)
    down = record(sim, 40.0)
    alt = down["pos"][:, 0, 2]
    # Down, the X8 sinks at its idle glide: the sink limit shrinks rather than let it dive.
    assert alt[-1] < ALT + 3.0
    assert alt.min() >= ALT - 1.0
    assert np.max(np.abs(down["v"][:, 0] - 11.0)) <= 1.1


def test_launch_from_near_the_ground_climbs_to_altitude_and_never_touches_it() -> None:
    sim = FlightSim(1)
    sim.place([[0.0, 0.0, 3.0]], [0.0])
    sim.set_altitude(0, 60.0)
    rec = record(sim, 40.0)
    alt = rec["pos"][:, 0, 2]
    assert alt.min() > 1.0
    assert alt[-1] == pytest.approx(60.0, abs=2.0)
    # It climbs at about the climb limit and keeps its speed above the stall margin.
    t = rec["t"] - rec["t"][0]
    mid = (t > 5.0) & (alt < 45.0)
    climb = np.gradient(alt, t)
    assert np.mean(climb[mid]) == pytest.approx(sim.gains.climb_max_mps, abs=0.4)
    assert rec["v"][:, 0].min() >= sim.gains.v_min_mps


def test_terrain_is_at_home_altitude() -> None:
    sim = FlightSim(1, home=(47.0, 8.0, 500.0))
    sim.place([[0.0, 0.0, 50.0]], [0.0])
    fdm = sim.bank.execs[0]
    assert fdm["position/terrain-elevation-asl-ft"] * 0.3048 == pytest.approx(500.0, abs=0.5)
    assert fdm["position/h-agl-ft"] * 0.3048 == pytest.approx(50.0, abs=0.5)


@pytest.mark.parametrize("aircraft", ["x8", "c172x"])
def test_pitch_step_within_its_time_constant(aircraft: str) -> None:
    sim = trimmed(aircraft=aircraft)
    p0 = float(sim.state().pitch_rad[0])
    step = np.radians(5.0)
    sim.set_pitch(0, p0 + step)
    rec = record(sim, 4.0)
    t = rec["t"] - rec["t"][0] + sim.dt_s
    pitch = rec["pitch"][:, 0]
    assert pitch[t <= sim.gains.pitch_time_constant_s + 1e-9].max() - p0 >= 0.632 * step
    assert np.max(np.abs(pitch[t >= 3.0] - (p0 + step))) <= np.radians(1.0)


def test_flying_into_the_ground_is_a_crash_frozen_where_it_came_down() -> None:
    sim = FlightSim(2)
    sim.place([[0.0, 0.0, 30.0], [300.0, 0.0, 30.0]], np.zeros(2))
    sim.set_pitch(0, np.radians(-20.0))
    sim.set_throttle(0, 1.0)
    rec = record(sim, 20.0)
    assert sim.crashed.tolist() == [True, False]
    st = sim.state()
    assert np.all(np.isfinite(st.pos_enu_m))
    assert st.pos_enu_m[0, 2] == pytest.approx(0.1, abs=0.05)
    assert st.airspeed_mps[0] == 0.0
    np.testing.assert_array_equal(st.vel_enu_mps[0], 0.0)
    # Frozen: it stays where it came down; the other one flies on at its altitude.
    assert np.ptp(rec["pos"][-600:, 0, :], axis=0).max() < 1e-6
    assert st.pos_enu_m[1, 2] == pytest.approx(30.0, abs=2.0)
    sim.step(120)
    assert np.all(np.isfinite(sim.surfaces))


def test_stepping_and_reading_in_one_pass_gives_the_states_of_stepping_then_reading() -> None:
    a, b = trimmed(3, settle_s=0.5), trimmed(3, settle_s=0.5)
    rng = np.random.default_rng(3)
    for k in range(60):
        surfaces = rng.uniform(-0.3, 0.3, (3, 4))
        surfaces[:, 3] = rng.uniform(0.3, 0.8, 3)
        if k == 10:
            surfaces[1, 0] = np.nan  # sanitised alike
        if k == 20:
            row = a.bank.read().row(2)
            a.bank.freeze(2, row)
            b.bank.freeze(2, row)
        a.bank.step(surfaces)
        got, want = b.bank.step_read(surfaces), a.bank.read()
        for name in FIELDS:
            assert np.array_equal(getattr(got, name), getattr(want, name)), name
            assert getattr(got, name).flags.c_contiguous


def _ring(n: int, block: int) -> FlightSim:
    """``n`` aircraft on a ring of 300 m at 100 m (aircraft 5 at 25 m), flown in blocks of
    ``block``."""
    sim = FlightSim(n)
    sim.block_aircraft = block
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    alt = np.full(n, 100.0)
    alt[5:6] = 25.0
    sim.place(np.column_stack([300.0 * np.cos(ang), 300.0 * np.sin(ang), alt]), ang)
    return sim


def _setpoints(sim: FlightSim, seen: list[tuple[int, int, float, float, float]]):
    """``between`` of :meth:`FlightSim.step_blocks`: every kind of setpoint, each aircraft at
    its own steps (navigation steps and the steps between), aircraft 5 flown into the ground;
    records what each aircraft's endpoint would read (altitude, attitude commands)."""

    def between(rows: slice) -> None:
        blocks.add((rows.start, rows.stop))
        st = sim.state()
        for i in range(rows.start, rows.stop):
            k = (7 * i + sim.steps) % 23
            if i == 5 and sim.steps == 12:
                sim.set_pitch(5, np.radians(-25.0))
                sim.set_throttle(5, 1.0)
            elif i == 5:
                pass
            elif k == 0:
                sim.set_altitude(i, 100.0 + (i % 5) * 10.0)
            elif k == 5:
                sim.set_bank(i, 0.3 * ((i % 3) - 1))
            elif k == 9:
                sim.set_course(i, float((0.7 * i) % 6.0) - 3.0)
            elif k == 13:
                sim.set_airspeed(i, 16.0 + (i % 4), 0.5 if i % 2 else 0.0)
            elif k == 17:
                sim.set_orbit(i, [0.0, 0.0], 200.0 + i, -1.0 if i % 2 else 1.0)
            elif k == 19:
                sim.set_pitch(i, 0.05)
            elif k == 21:
                sim.set_climb_rate(i, 1.0)
            roll, pitch = sim.attitude_command()
            seen.append((i, sim.steps, float(st.pos_enu_m[i, 2]), float(roll[i]),
                         float(pitch[i])))  # fmt: skip
            assert st.time_s == sim.time_s

    blocks: set[tuple[int, int]] = set()
    between.blocks = blocks  # type: ignore[attr-defined]
    return between


def test_blocks_fly_what_the_whole_swarm_flies_bit_for_bit() -> None:
    """70 aircraft in blocks of at most 32 (three, of 23 and 24) against all at once,
    setpoints of every kind between batches and one crash: every aircraft's every state,
    what each saw between batches, and the commands are the same bits."""
    whole, blocks = _ring(70, 70), _ring(70, 32)
    seen_whole: list[tuple[int, int, float, float, float]] = []
    seen_blocks: list[tuple[int, int, float, float, float]] = []
    go_whole, go_blocks = _setpoints(whole, seen_whole), _setpoints(blocks, seen_blocks)
    for _ in range(100):  # 5 s in periods of 6 steps, the endpoints every 2
        whole.step_blocks(6, 2, go_whole)
        blocks.step_blocks(6, 2, go_blocks)
    assert go_whole.blocks == {(0, 70)}  # type: ignore[attr-defined]
    assert go_blocks.blocks == {(0, 23), (23, 46), (46, 70)}  # type: ignore[attr-defined]
    assert whole.crashed.tolist() == blocks.crashed.tolist()
    assert whole.crashed[5]
    assert whole.crashed.sum() == 1
    assert sorted(seen_whole) == sorted(seen_blocks)
    assert len(seen_whole) == 70 * 4 * 100
    a, b = whole.state(), blocks.state()
    assert a.time_s == b.time_s == pytest.approx(5.0)
    for name in ("pos_enu_m", "vel_enu_mps", "lat_deg", "roll_rad", "pitch_rad", "yaw_rad",
                 "p_rps", "airspeed_mps", "throttle"):  # fmt: skip
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(whole.surfaces, blocks.surfaces)
    for got, want in zip(blocks.attitude_command(), whole.attitude_command(), strict=True):
        assert np.array_equal(got, want)
    # the setpoints were taken: the aircraft are in every lateral, vertical and speed mode set
    assert set(blocks.lateral_mode.tolist()) == {0, 1, 2}  # bank, course, orbit
    assert set(blocks.vertical_mode.tolist()) == {0, 1, 2}  # pitch, altitude, climb
    assert set(blocks.speed_mode.tolist()) == {0, 1}  # throttle, airspeed


def test_a_setpoint_between_navigation_steps_changes_no_other_aircraft() -> None:
    """An aircraft given a setpoint between navigation steps runs its navigation early; the
    others fly what they fly without it, bit for bit."""
    a, b = _ring(6, 6), _ring(6, 6)
    a.step(2)
    b.step(2)  # step 2: not a navigation step (every 3)
    a.set_altitude(0, 130.0)
    assert a.navigation_due
    assert not b.navigation_due
    a.step(240)
    b.step(240)
    sa, sb = a.state(), b.state()
    assert sa.pos_enu_m[0, 2] - sb.pos_enu_m[0, 2] > 1.0
    assert np.array_equal(sa.pos_enu_m[1:], sb.pos_enu_m[1:])
    assert np.array_equal(sa.airspeed_mps[1:], sb.airspeed_mps[1:])
