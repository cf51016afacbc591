"""Initial swarm configurations (docs/design/law.md §8): agents airborne on concentric rings."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from swarm_guidance.state import SwarmState, frame_from_heading

#: Golden-ratio conjugate: fractional parts of k * PHI are evenly spread and deterministic.
_PHI = 0.6180339887498949


def irregularity(k: np.ndarray, salt: float) -> np.ndarray:
    """Deterministic pseudo-irregularity in [-1, 1) for agent numbers k (no RNG streams)."""
    return 2.0 * np.mod((k + 1) * _PHI + salt, 1.0) - 1.0


def rings(
    counts: Sequence[int],
    radii: Sequence[float],
    phases_deg: Sequence[float],
    altitudes: Sequence[float],
    speed: float,
    *,
    radius_jitter: float = 0.0,
    altitude_jitter: float = 0.0,
    phase_jitter_deg: float = 0.0,
    centre: Sequence[float] = (0.0, 0.0),
) -> SwarmState:
    """Agents on concentric circles about ``centre``, each flying tangent, counter-clockwise.

    Ring k holds counts[k] agents at even angular steps starting at phases_deg[k], radius
    radii[k], altitude altitudes[k] (ENU z, m). Agents are numbered ring by ring. The jitter
    amplitudes add small deterministic irregularities (m, m, degrees). Level flight at ``speed``.
    """
    if not (len(counts) == len(radii) == len(phases_deg) == len(altitudes)):
        raise ValueError("counts, radii, phases_deg and altitudes must have the same length")
    theta, rad, alt = [], [], []
    for c, r, p, z in zip(counts, radii, phases_deg, altitudes, strict=True):
        theta.extend(np.deg2rad(p) + 2.0 * np.pi * np.arange(c) / c)
        rad.extend([r] * c)
        alt.extend([z] * c)
    k = np.arange(len(theta), dtype=float)
    th = np.asarray(theta) + np.deg2rad(phase_jitter_deg) * irregularity(k, 0.11)
    ra = np.asarray(rad, dtype=float) + radius_jitter * irregularity(k, 0.37)
    al = np.asarray(alt, dtype=float) + altitude_jitter * irregularity(k, 0.73)
    R = np.stack([centre[0] + ra * np.cos(th), centre[1] + ra * np.sin(th), al], axis=1)
    T, N, B = frame_from_heading(th + np.pi / 2.0, np.zeros_like(th))
    return SwarmState(R=R, T=T, N=N, B=B, u=np.full(len(theta), float(speed)))
