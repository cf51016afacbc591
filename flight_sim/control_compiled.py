"""The inner loop of :mod:`flight_sim.control`, compiled: one pass over the aircraft.

:func:`flight_sim.control.inner_loop` is written in numpy over ``(n_aircraft,)`` arrays, and
with a few dozen aircraft most of its time is numpy's cost per call (some sixty calls a step).
:func:`inner_loop` here does the same IEEE operations on each aircraft in the same order, in
a loop compiled by numba: no fused multiply-adds (numba does not contract without fastmath),
``np.maximum`` / ``np.minimum``'s NaN rule, and the sines and cosines taken by numpy before
the loop (numpy's and the C library's differ in the last bit). The surfaces and integrators
are therefore the numpy form's bit for bit, signed zeros included (``_max`` returns the
second operand where the two are equal, as numpy does), as
``tests/unit/flight_sim/test_control_compiled.py`` checks with hypothesis over states with NaN
and infinities. The numpy form stays the law's readable definition.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flight_sim.control import AttitudeCommand, FloatArray, G, Gains, Integrators, Measured

#: The gains the inner loop reads, in the order of :func:`gain_vector`.
_GAIN_FIELDS = (
    "qbar_ref_pa", "sched_min", "sched_max", "integ_limit", "integ_band_rad", "ki_roll",
    "kp_roll", "kd_roll", "integ_band_pitch_rad", "ki_pitch", "kp_pitch", "kd_pitch",
    "ki_beta", "kp_beta", "kd_yaw", "k_ari", "kp_speed", "ki_energy", "throttle_trim",
    "kp_energy", "aileron_sign", "elevator_sign", "rudder_sign",
)  # fmt: skip


def gain_vector(gains: Gains) -> FloatArray:
    """The inner loop's gains as one array (made once per :class:`Gains` by the caller)."""
    return np.array([float(getattr(gains, f)) for f in _GAIN_FIELDS], dtype=np.float64)


@njit(cache=True, nogil=True, inline="always")
def _max(a: float, b: float) -> float:  # np.maximum's vector loop: NaN if either is
    return a if (a != a or a > b) else b


@njit(cache=True, nogil=True, inline="always")
def _min(a: float, b: float) -> float:  # np.minimum's vector loop: NaN if either is
    return a if (a != a or a < b) else b


@njit(cache=True, nogil=True, inline="always")
def _clip(x: float, lo: float, hi: float) -> float:  # control.clip
    return _min(_max(x, lo), hi)


@njit(cache=True, nogil=True)
def _loop(roll, pitch, p, q, r, v_meas, v_rate, climb_meas, beta, qbar,
          cphi, sphi, cth, roll_cmd, pitch_cmd, v_cmd, climb_cmd, thr_cmd, forced, rate_cmd,
          i_roll0, i_pitch0, i_beta0, i_energy0, g, dt):  # fmt: skip
    (qbar_ref, sched_min, sched_max, lim, band_roll, ki_roll, kp_roll, kd_roll, band_pitch,
     ki_pitch, kp_pitch, kd_pitch, ki_beta, kp_beta, kd_yaw, k_ari, kp_speed, ki_energy,
     thr_trim, kp_energy, s_ail, s_ele, s_rud) = (
        g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7], g[8], g[9], g[10], g[11], g[12],
        g[13], g[14], g[15], g[16], g[17], g[18], g[19], g[20], g[21], g[22])  # fmt: skip
    n = roll.shape[0]
    has_rate, has_forced = rate_cmd.shape[0] > 0, forced.shape[0] > 0
    surfaces = np.empty((n, 4))
    i_roll, i_pitch = np.empty(n), np.empty(n)
    i_beta, i_energy = np.empty(n), np.empty(n)
    for j in range(n):
        k = _clip(qbar_ref / _max(qbar[j], 1e-3), sched_min, sched_max)
        v = _max(v_meas[j], 1.0)

        e_roll = _clip(roll_cmd[j] - roll[j], -1.0, 1.0)
        near_roll = 1.0 if abs(e_roll) < band_roll else 0.0
        ir = _clip(i_roll0[j] + near_roll * ki_roll * k * e_roll * dt, -lim, lim)
        u_roll = k * (kp_roll * e_roll - kd_roll * p[j]) + ir

        q_turn = G / v * sphi[j] * sphi[j] / _max(cphi[j], 0.2)
        e_pitch = _clip(pitch_cmd[j] - pitch[j], -1.0, 1.0)
        near_pitch = 1.0 if abs(e_pitch) < band_pitch else 0.0
        ip = _clip(i_pitch0[j] + near_pitch * ki_pitch * k * e_pitch * dt, -lim, lim)
        u_pitch = k * (kp_pitch * e_pitch - kd_pitch * (q[j] - q_turn)) + ip

        r_turn = G / v * sphi[j] * cth[j]
        ib = _clip(i_beta0[j] + ki_beta * k * beta[j] * dt, -lim, lim)
        u_yaw = k * (kp_beta * beta[j] - kd_yaw * (r[j] - r_turn)) + ib + k_ari * u_roll

        e_speed = _clip(v_cmd[j] - v_meas[j], -5.0, 5.0)
        v_dot_cmd = kp_speed * e_speed
        if has_rate:
            v_dot_cmd = v_dot_cmd + rate_cmd[j]
        e_energy = v_dot_cmd * v / G - v_rate[j] * v / G + (climb_cmd[j] - climb_meas[j])
        ie = _clip(i_energy0[j] + ki_energy * e_energy * dt, -lim, lim)
        thr = thr_trim + kp_energy * (e_energy + climb_cmd[j]) + ie
        if has_forced and forced[j]:
            thr = thr_cmd[j]
            ie = i_energy0[j]

        surfaces[j, 0] = _clip(s_ail * u_roll, -1.0, 1.0)
        surfaces[j, 1] = _clip(s_ele * u_pitch, -1.0, 1.0)
        surfaces[j, 2] = _clip(s_rud * u_yaw, -1.0, 1.0)
        surfaces[j, 3] = _clip(thr, 0.0, 1.0)
        i_roll[j], i_pitch[j], i_beta[j], i_energy[j] = ir, ip, ib, ie
    return surfaces, i_roll, i_pitch, i_beta, i_energy


def inner_loop(
    meas: Measured,
    cmd: AttitudeCommand,
    integ: Integrators,
    gains: FloatArray,
    dt_s: float,
) -> tuple[FloatArray, Integrators]:
    """:func:`flight_sim.control.inner_loop` with the gains as :func:`gain_vector`: the same
    surfaces and integrators, bit for bit."""
    m, c = meas, cmd
    cphi, sphi = np.cos(m.roll_rad), np.sin(m.roll_rad)
    cth = np.cos(m.pitch_rad)
    surfaces, i_roll, i_pitch, i_beta, i_energy = _loop(
        m.roll_rad, m.pitch_rad, m.p_rps, m.q_rps, m.r_rps, m.airspeed_mps,
        m.airspeed_rate_mps2, m.climb_mps, m.beta_rad, m.qbar_pa, cphi, sphi, cth,
        c.roll_rad, c.pitch_rad, c.airspeed_mps, c.climb_mps, c.throttle, c.throttle_forced,
        c.airspeed_rate_mps2, integ.roll, integ.pitch, integ.beta, integ.energy, gains,
        float(dt_s),
    )  # fmt: skip
    return surfaces, Integrators(i_roll, i_pitch, i_beta, i_energy, integ.climb)
