"""Low-level flight controller: attitude on the surfaces, energy on the throttle.

Pure functions of ``(n_aircraft,)`` arrays, run at the FDM rate (120 Hz by default):

- roll attitude on aileron: PI on the roll error with roll-rate damping;
- pitch attitude on elevator: PI on the pitch error with damping of the pitch rate left over
  after the steady-turn rate ``q_turn = (g / V) tan φ sin φ``;
- turn coordination on rudder: sideslip PI with damping of the yaw rate about the steady-turn
  rate ``r_turn = (g / V) sin φ cos θ``;
- airspeed / energy on throttle: PI on the specific-energy-rate error ``V̇/g + ḣ/V``,
  with a feedforward of the commanded climb;
- altitude to climb rate (at the navigation rate) as ArduPlane's TECS shapes it
  (:func:`height_demand`, :func:`height_to_climb`): the target rate-limited, lagged, and the
  limits shrunk while the aircraft cannot follow.

Every surface gain is scheduled on dynamic pressure: the surface effectiveness grows with
``qbar``, so gains are multiplied by ``qbar_ref / qbar`` (clipped). Sign conventions of the
aircraft's JSBSim model live in :class:`Gains` (``*_sign``), so the laws are written with
"positive = roll right, pitch up, yaw right".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

G = 9.80665
"""Standard gravity, m/s²."""

FloatArray = NDArray[np.float64]


def clip(x: ArrayLike, lo: ArrayLike, hi: ArrayLike) -> FloatArray:
    """``np.clip`` for the hot path: the same result (for lo <= hi), a third of the cost on
    small arrays."""
    return np.minimum(np.maximum(x, lo), hi)


@dataclass(frozen=True)
class Gains:
    """Controller gains of one aircraft type, tuned at dynamic pressure ``qbar_ref_pa``.

    Surface gains are in normalised command per rad (or per rad/s); throttle gains in throttle
    fraction per (m/s) of energy-rate error or per (m/s) of speed error.
    """

    qbar_ref_pa: float
    sched_min: float = 0.3
    sched_max: float = 2.5
    aileron_sign: float = 1.0
    elevator_sign: float = -1.0
    rudder_sign: float = -1.0
    kp_roll: float = 1.0
    ki_roll: float = 0.3
    kd_roll: float = 0.15
    kp_pitch: float = 2.0
    ki_pitch: float = 1.0
    kd_pitch: float = 0.3
    kp_beta: float = 1.0
    ki_beta: float = 0.5
    kd_yaw: float = 0.2
    k_ari: float = 0.0
    """Aileron-to-rudder interconnect: cancels the yaw the roll command couples in."""
    throttle_trim: float = 0.4
    kp_energy: float = 0.08
    ki_energy: float = 0.04
    kp_speed: float = 0.1
    integ_limit: float = 0.8
    """Bound of each integrator's contribution, normalised command."""
    integ_band_rad: float = float(np.radians(8.0))
    """The roll integrator runs only while the roll error is inside this band, rad."""
    integ_band_pitch_rad: float = float(np.pi)
    """Same for pitch. Wide: the elevator that trims a pitch depends on the speed, and only
    the integrator finds it."""
    pitch_trim_rad: float = 0.0
    """Pitch attitude of level flight at the cruise speed, rad."""
    cruise_mps: float = 11.0
    v_min_mps: float = 10.0
    v_max_mps: float = 22.0
    bank_max_rad: float = float(np.radians(45.0))
    pitch_min_rad: float = float(np.radians(-20.0))
    pitch_max_rad: float = float(np.radians(25.0))
    climb_max_mps: float = 3.0
    sink_max_mps: float = 3.0
    hdem_tconst_s: float = 3.0
    """Lag of the height demand behind the rate-limited altitude target, s (ArduPlane's
    TECS_HDEM_TCONST)."""
    tecs_time_const_s: float = 5.0
    """Time constant with which the climb command closes the height error, s (ArduPlane's
    TECS_TIME_CONST)."""
    k_climb_pitch: float = 0.06
    """Climb-rate error to pitch command, rad per m/s."""
    ki_climb_pitch: float = 0.03
    k_course: float = 1.2
    """Course error (rad) to bank command (rad)."""
    roll_time_constant_s: float = 0.5
    """Measured roll-attitude time constant (63 %), s; see ``flight_sim/aircraft/README.md``."""
    pitch_time_constant_s: float = 0.3
    """Measured pitch-attitude time constant (63 %), s."""


X8_GAINS = Gains(
    qbar_ref_pa=0.5 * 1.225 * 11.0**2,
    pitch_trim_rad=float(np.radians(8.5)),
    throttle_trim=0.55,
    kp_pitch=5.0,
    ki_pitch=3.0,
    kd_pitch=0.5,
    sched_min=0.15,
    kp_roll=3.0,
    ki_roll=1.0,
    kd_roll=0.35,
    kp_beta=3.0,
    ki_beta=1.0,
    kd_yaw=0.5,
    k_ari=0.3,
    kp_speed=0.8,
    kp_energy=0.4,
    ki_energy=0.2,
    k_climb_pitch=0.1,
    ki_climb_pitch=0.05,
    # Faster than ArduPlane's defaults (3 s, 5 s): with the X8's 3 m/s climb limit (the SITL
    # plane's is 5) these give a 30 m climb the time ArduPlane SITL takes (10.3 s to 90 %,
    # tests/conformance).
    hdem_tconst_s=1.5,
    tecs_time_const_s=3.0,
)
"""Gains for this project's Skywalker X8 model (``x8``)."""

C172X_GAINS = Gains(
    qbar_ref_pa=0.5 * 1.225 * 50.0**2,
    aileron_sign=1.0,
    elevator_sign=-1.0,
    rudder_sign=-1.0,
    kp_roll=2.0,
    ki_roll=0.6,
    kd_roll=0.4,
    kp_pitch=6.0,
    ki_pitch=4.0,
    kd_pitch=1.5,
    kp_beta=1.0,
    ki_beta=0.5,
    kd_yaw=0.5,
    throttle_trim=0.72,
    cruise_mps=50.0,
    v_min_mps=30.0,
    v_max_mps=60.0,
    pitch_trim_rad=float(np.radians(1.9)),
    climb_max_mps=4.0,
    sink_max_mps=4.0,
    k_climb_pitch=0.05,
    ki_climb_pitch=0.03,
    roll_time_constant_s=0.75,
    pitch_time_constant_s=0.5,
)
"""Gains for JSBSim's shipped Cessna 172 (``c172x``, also used for ``c172p``/``c172r``)."""

GAINS_BY_AIRCRAFT: dict[str, Gains] = {
    "x8": X8_GAINS,
    "c172x": C172X_GAINS,
    "c172p": C172X_GAINS,
    "c172r": C172X_GAINS,
}


def gains_for(aircraft: str) -> Gains:
    """Gains for ``aircraft``; other shipped JSBSim aircraft get the Cessna's as a start."""
    return GAINS_BY_AIRCRAFT.get(aircraft, C172X_GAINS)


@dataclass(frozen=True)
class Integrators:
    """Integrator state of the loops, each ``(n_aircraft,)``, in normalised command units
    (``climb`` in rad of pitch)."""

    roll: FloatArray
    pitch: FloatArray
    beta: FloatArray
    energy: FloatArray
    climb: FloatArray

    @classmethod
    def zeros(cls, n_aircraft: int) -> Integrators:
        """All integrators at rest."""
        z = np.zeros(n_aircraft)
        return cls(z.copy(), z.copy(), z.copy(), z.copy(), z.copy())


@dataclass(frozen=True)
class Measured:
    """What the controller reads, each ``(n_aircraft,)``: attitude (rad), body rates (rad/s),
    true airspeed and its rate (m/s, m/s²), climb rate (m/s, up positive), sideslip (rad),
    dynamic pressure (Pa)."""

    roll_rad: FloatArray
    pitch_rad: FloatArray
    p_rps: FloatArray
    q_rps: FloatArray
    r_rps: FloatArray
    airspeed_mps: FloatArray
    airspeed_rate_mps2: FloatArray
    climb_mps: FloatArray
    beta_rad: FloatArray
    qbar_pa: FloatArray


@dataclass(frozen=True)
class AttitudeCommand:
    """Inner-loop commands, each ``(n_aircraft,)``.

    ``roll_rad``/``pitch_rad`` attitude; ``throttle`` in [0, 1] used where ``throttle_forced``,
    else the energy loop tracks ``airspeed_mps`` and the climb rate ``climb_mps``.
    """

    roll_rad: FloatArray
    pitch_rad: FloatArray
    airspeed_mps: FloatArray
    climb_mps: FloatArray
    throttle: FloatArray
    throttle_forced: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    airspeed_rate_mps2: FloatArray = field(default_factory=lambda: np.zeros(0))
    """Rate of the airspeed command (a ramp), m/s², fed forward; empty means zero."""


def schedule(qbar_pa: FloatArray, gains: Gains) -> FloatArray:
    """Gain-schedule factor ``qbar_ref / qbar``, clipped to ``[sched_min, sched_max]``."""
    return clip(gains.qbar_ref_pa / np.maximum(qbar_pa, 1e-3), gains.sched_min, gains.sched_max)


def inner_loop(
    meas: Measured,
    cmd: AttitudeCommand,
    integ: Integrators,
    gains: Gains,
    dt_s: float,
) -> tuple[FloatArray, Integrators]:
    """One controller step.

    Returns ``(surfaces, integrators)``: surfaces ``(n_aircraft, 4)`` = aileron, elevator,
    rudder normalised in [-1, 1] in the model's own sign convention, throttle in [0, 1].
    """
    k = schedule(meas.qbar_pa, gains)
    v = np.maximum(meas.airspeed_mps, 1.0)
    lim = gains.integ_limit
    cphi, sphi = np.cos(meas.roll_rad), np.sin(meas.roll_rad)
    cth = np.cos(meas.pitch_rad)

    # Roll: positive u rolls right.
    e_roll = clip(cmd.roll_rad - meas.roll_rad, -1.0, 1.0)
    # Integrate only near the target, so a large step does not wind the integrator up.
    near_roll = np.abs(e_roll) < gains.integ_band_rad
    i_roll = clip(integ.roll + near_roll * gains.ki_roll * k * e_roll * dt_s, -lim, lim)
    u_roll = k * (gains.kp_roll * e_roll - gains.kd_roll * meas.p_rps) + i_roll

    # Pitch: positive u pitches up; damp the pitch rate beyond that of the steady turn.
    q_turn = G / v * sphi * sphi / np.maximum(cphi, 0.2)
    e_pitch = clip(cmd.pitch_rad - meas.pitch_rad, -1.0, 1.0)
    near_pitch = np.abs(e_pitch) < gains.integ_band_pitch_rad
    i_pitch = clip(integ.pitch + near_pitch * gains.ki_pitch * k * e_pitch * dt_s, -lim, lim)
    u_pitch = k * (gains.kp_pitch * e_pitch - gains.kd_pitch * (meas.q_rps - q_turn)) + i_pitch

    # Rudder: positive u yaws right. Positive sideslip (air from the right) needs yaw right;
    # the yaw rate is damped about the rate of the steady turn.
    r_turn = G / v * sphi * cth
    i_beta = clip(integ.beta + gains.ki_beta * k * meas.beta_rad * dt_s, -lim, lim)
    u_yaw = (
        k * (gains.kp_beta * meas.beta_rad - gains.kd_yaw * (meas.r_rps - r_turn))
        + i_beta
        + gains.k_ari * u_roll
    )

    # Throttle: specific energy rate error (m/s), commanded speed change plus climb.
    e_speed = clip(cmd.airspeed_mps - meas.airspeed_mps, -5.0, 5.0)
    v_dot_cmd = gains.kp_speed * e_speed
    if cmd.airspeed_rate_mps2.size:
        v_dot_cmd = v_dot_cmd + cmd.airspeed_rate_mps2
    e_energy = (
        v_dot_cmd * v / G - meas.airspeed_rate_mps2 * v / G + (cmd.climb_mps - meas.climb_mps)
    )
    i_energy = clip(integ.energy + gains.ki_energy * e_energy * dt_s, -lim, lim)
    thr = gains.throttle_trim + gains.kp_energy * (e_energy + cmd.climb_mps) + i_energy
    forced = cmd.throttle_forced
    if forced.size:
        thr = np.where(forced, cmd.throttle, thr)
        i_energy = np.where(forced, integ.energy, i_energy)

    surfaces = np.empty((meas.roll_rad.shape[0], 4))
    surfaces[:, 0] = clip(gains.aileron_sign * u_roll, -1.0, 1.0)
    surfaces[:, 1] = clip(gains.elevator_sign * u_pitch, -1.0, 1.0)
    surfaces[:, 2] = clip(gains.rudder_sign * u_yaw, -1.0, 1.0)
    surfaces[:, 3] = clip(thr, 0.0, 1.0)
    return surfaces, Integrators(i_roll, i_pitch, i_beta, i_energy, integ.climb)


def climb_to_pitch(
    climb_cmd_mps: FloatArray,
    meas: Measured,
    integ_climb: FloatArray,
    gains: Gains,
    dt_s: float | FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Pitch command (rad) that tracks a climb rate: trim pitch plus the flight-path angle of
    the commanded climb plus PI on the climb error. Returns ``(pitch_rad, integ_climb)``."""
    v = np.maximum(meas.airspeed_mps, 1.0)
    e = climb_cmd_mps - meas.climb_mps
    i = clip(integ_climb + gains.ki_climb_pitch * e * dt_s, -0.3, 0.3)
    gamma = np.arcsin(clip(climb_cmd_mps / v, -0.9, 0.9))
    pitch = gains.pitch_trim_rad + gamma + gains.k_climb_pitch * e + i
    return clip(pitch, gains.pitch_min_rad, gains.pitch_max_rad), i


@dataclass(frozen=True)
class HeightDemand:
    """State of the altitude command's shaping, each ``(n_aircraft,)``: the target after the
    climb / sink rate limit (m), that lagged by ``hdem_tconst_s`` (the height demand, m), and
    the shares of the climb and sink limits in use (in (0, 1]; they shrink while the aircraft
    cannot follow, as TECS's ``_max_climb_scaler`` / ``_max_sink_scaler``)."""

    limited_m: FloatArray
    demand_m: FloatArray
    climb_scale: FloatArray
    sink_scale: FloatArray

    @classmethod
    def at(cls, alt_m: ArrayLike) -> HeightDemand:
        """At rest at ``alt_m``: nothing to climb or descend."""
        a = np.array(alt_m, dtype=np.float64, ndmin=1)
        return cls(a.copy(), a.copy(), np.ones_like(a), np.ones_like(a))

    def reset_where(self, mask: NDArray[np.bool_], alt_m: FloatArray) -> HeightDemand:
        """This state with the aircraft of ``mask`` put at rest at ``alt_m``."""
        return HeightDemand(
            np.where(mask, alt_m, self.limited_m),
            np.where(mask, alt_m, self.demand_m),
            np.where(mask, 1.0, self.climb_scale),
            np.where(mask, 1.0, self.sink_scale),
        )


def height_demand(
    alt_cmd_m: FloatArray,
    hd: HeightDemand,
    climb_saturated: NDArray[np.bool_],
    sink_saturated: NDArray[np.bool_],
    gains: Gains,
    dt_s: float | FloatArray,
) -> tuple[HeightDemand, FloatArray]:
    """One step of ArduPlane's TECS height-demand shaping (``AP_TECS::_update_height_demand``):
    the altitude target is rate-limited at the climb and sink limits (each times its scale),
    then lagged by ``hdem_tconst_s``; while the aircraft is saturated (throttle or pitch at
    its limit) in the direction the demand moves, that limit's scale decays with the same
    time constant, else both recover toward 1. Returns ``(state, demand_rate_mps)``, the rate
    being that of the lag (fed forward as climb)."""
    climb_lim = gains.climb_max_mps * hd.climb_scale * dt_s
    sink_lim = gains.sink_max_mps * hd.sink_scale * dt_s
    limited = hd.limited_m + clip(alt_cmd_m - hd.limited_m, -sink_lim, climb_lim)
    tc = max(gains.hdem_tconst_s, 1e-3)
    rate = (limited - hd.demand_m) / tc
    coef = np.minimum(dt_s / (dt_s + tc), 1.0)
    demand = limited * coef + (1.0 - coef) * hd.demand_m
    rising, falling = demand > hd.demand_m, demand < hd.demand_m
    decay = 1.0 - coef
    climb_scale = np.where(
        climb_saturated & rising, hd.climb_scale * decay, hd.climb_scale * decay + coef
    )
    sink_scale = np.where(
        sink_saturated & falling, hd.sink_scale * decay, hd.sink_scale * decay + coef
    )
    # The other limit recovers only while this one is not held down.
    climb_scale = np.where(sink_saturated & falling, hd.climb_scale, climb_scale)
    sink_scale = np.where(climb_saturated & rising, hd.sink_scale, sink_scale)
    return HeightDemand(limited, demand, climb_scale, sink_scale), rate


def height_to_climb(
    demand_m: FloatArray, demand_rate_mps: FloatArray, alt_m: FloatArray, gains: Gains
) -> FloatArray:
    """Climb-rate command (m/s, up positive) that tracks the height demand: its rate plus the
    height error closed with ``tecs_time_const_s``, limited by the aircraft."""
    climb = demand_rate_mps + (demand_m - alt_m) / max(gains.tecs_time_const_s, 1e-3)
    return clip(climb, -gains.sink_max_mps, gains.climb_max_mps)


def wrap_pi(angle_rad: FloatArray) -> FloatArray:
    """Wrap angles to [-π, π)."""
    return (angle_rad + np.pi) % (2.0 * np.pi) - np.pi


def course_to_roll(
    course_cmd_rad: FloatArray,
    course_rad: FloatArray,
    roll_ff_rad: FloatArray,
    bank_max_rad: FloatArray,
    gains: Gains,
) -> FloatArray:
    """Bank command (rad, positive right) from the course error plus a feedforward bank."""
    roll = roll_ff_rad + gains.k_course * wrap_pi(course_cmd_rad - course_rad)
    return clip(roll, -bank_max_rad, bank_max_rad)
