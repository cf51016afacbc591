"""Bishop frames from telemetry (docs/design/flight.md §1).

Telemetry gives position and ground velocity, so T (the unit velocity) is observed but N and B
are not: they are carried by parallel transport, rotating the previous (T, N, B) by the smallest
rotation that takes the old T to the new one. A new track starts with B = up and N = B x T.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
UP = np.array([0.0, 0.0, 1.0])
#: Below this ground speed (m/s) the velocity direction is not trusted.
MIN_SPEED_FOR_DIRECTION = 0.5


def initial_frame(T: Array) -> tuple[Array, Array, Array]:
    """Frames for unit tangents T (n, 3): N = normalize(up x T), B = T x N (B = up when level).

    A vertical T (no horizontal part) takes N = +y so the frame stays defined.
    """
    T = T / np.linalg.norm(T, axis=1, keepdims=True)
    N = np.cross(UP, T)
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    vertical = norm[:, 0] < 1e-9
    N = np.where(vertical[:, None], np.array([0.0, 1.0, 0.0]), N / np.maximum(norm, 1e-300))
    B = np.cross(T, N)
    return T, N, B


def parallel_transport(
    T_old: Array, N_old: Array, B_old: Array, T_new: Array
) -> tuple[Array, Array, Array]:
    """Rotate (T_old, N_old, B_old) by the smallest rotation taking T_old to T_new. (n, 3) each.

    Rodrigues' formula about k = T_old x T_new; for an (almost) reversed T the rotation is half
    a turn about N_old, which keeps the frame orthonormal.
    """
    T_old = T_old / np.linalg.norm(T_old, axis=1, keepdims=True)
    T_new = T_new / np.linalg.norm(T_new, axis=1, keepdims=True)
    k = np.cross(T_old, T_new)
    s = np.linalg.norm(k, axis=1)  # sin of the angle
    c = np.einsum("ij,ij->i", T_old, T_new)  # cos of the angle
    reversed_ = (c <= -1.0 + 1e-12) & (s < 1e-6)
    denom = np.where(reversed_, np.inf, 1.0 + c)
    out = []
    for sign, v in ((1.0, N_old), (-1.0, B_old)):
        # v' = v c + (k x v) + k (k . v) / (1 + c), with k unnormalised (|k| = sin)
        kv = np.einsum("ij,ij->i", k, v)
        rot = v * c[:, None] + np.cross(k, v) + k * (kv / denom)[:, None]
        # a reversed T: half a turn about N_old, so N stays and B reverses
        rot[reversed_] = sign * v[reversed_]
        out.append(rot)
    N, B = out
    # remove rounding drift: Gram-Schmidt as in the simulator
    N = N - np.einsum("ij,ij->i", N, T_new)[:, None] * T_new
    N = N / np.linalg.norm(N, axis=1, keepdims=True)
    B = np.cross(T_new, N)
    return T_new.copy(), N, B


def transport_one(frame: tuple[Array, Array, Array], T_new: Array) -> tuple[Array, Array, Array]:
    """:func:`parallel_transport` of a single frame ((3,) vectors), without array overhead."""
    T0, N0, _ = frame
    t0 = [float(x) for x in T0]
    tn = [float(x) for x in T_new]
    s = math.sqrt(tn[0] ** 2 + tn[1] ** 2 + tn[2] ** 2)
    tn = [x / s for x in tn]
    k = [t0[1] * tn[2] - t0[2] * tn[1], t0[2] * tn[0] - t0[0] * tn[2],
         t0[0] * tn[1] - t0[1] * tn[0]]  # fmt: skip
    c = t0[0] * tn[0] + t0[1] * tn[1] + t0[2] * tn[2]
    sin = math.sqrt(k[0] ** 2 + k[1] ** 2 + k[2] ** 2)
    n = [float(x) for x in N0]
    if c <= -1.0 + 1e-12 and sin < 1e-6:
        pass  # reversed: half a turn about N, N stays
    else:
        kv = k[0] * n[0] + k[1] * n[1] + k[2] * n[2]
        kxn = [k[1] * n[2] - k[2] * n[1], k[2] * n[0] - k[0] * n[2], k[0] * n[1] - k[1] * n[0]]
        n = [n[i] * c + kxn[i] + k[i] * kv / (1.0 + c) for i in range(3)]
    d = n[0] * tn[0] + n[1] * tn[1] + n[2] * tn[2]
    n = [n[i] - d * tn[i] for i in range(3)]
    m = math.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
    n = [x / m for x in n]
    b = [tn[1] * n[2] - tn[2] * n[1], tn[2] * n[0] - tn[0] * n[2], tn[0] * n[1] - tn[1] * n[0]]
    return np.array(tn), np.array(n), np.array(b)


def dead_reckon(R: Array, velocity: Array, age_s: Array) -> Array:
    """Extrapolate positions (n, 3) to the control instant: R + v * age (v = u T), age (n,)."""
    return R + velocity * age_s[:, None]
