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


def transport_one(
    frame: tuple[Array, Array, Array], T_new: Array | tuple[float, float, float]
) -> tuple[Array, Array, Array]:
    """:func:`parallel_transport` of a single frame ((3,) vectors), without array overhead
    (a fix a vehicle, many times a second: plain floats, written out per component)."""
    T0, N0, _ = frame
    a0, a1, a2 = T0.tolist()
    if isinstance(T_new, tuple):
        t0, t1, t2 = T_new
    else:
        t0, t1, t2 = np.asarray(T_new, dtype=np.float64).tolist()
    s = math.sqrt(t0**2 + t1**2 + t2**2)
    t0, t1, t2 = t0 / s, t1 / s, t2 / s
    k0, k1, k2 = a1 * t2 - a2 * t1, a2 * t0 - a0 * t2, a0 * t1 - a1 * t0
    c = a0 * t0 + a1 * t1 + a2 * t2
    sin = math.sqrt(k0**2 + k1**2 + k2**2)
    n0, n1, n2 = N0.tolist()
    if c <= -1.0 + 1e-12 and sin < 1e-6:
        pass  # reversed: half a turn about N, N stays
    else:
        kv = k0 * n0 + k1 * n1 + k2 * n2
        x0, x1, x2 = k1 * n2 - k2 * n1, k2 * n0 - k0 * n2, k0 * n1 - k1 * n0  # k x n
        n0, n1, n2 = (n0 * c + x0 + k0 * kv / (1.0 + c), n1 * c + x1 + k1 * kv / (1.0 + c),
                      n2 * c + x2 + k2 * kv / (1.0 + c))  # fmt: skip
    d = n0 * t0 + n1 * t1 + n2 * t2
    n0, n1, n2 = n0 - d * t0, n1 - d * t1, n2 - d * t2
    m = math.sqrt(n0**2 + n1**2 + n2**2)
    n0, n1, n2 = n0 / m, n1 / m, n2 / m
    b = [t1 * n2 - t2 * n1, t2 * n0 - t0 * n2, t0 * n1 - t1 * n0]
    return np.array([t0, t1, t2]), np.array([n0, n1, n2]), np.array(b)


def dead_reckon(R: Array, velocity: Array, age_s: Array) -> Array:
    """Extrapolate positions (n, 3) to the control instant: R + v * age (v = u T), age (n,)."""
    return R + velocity * age_s[:, None]
