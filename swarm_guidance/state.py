"""Dynamic state of a swarm: positions, Bishop frames and speeds (docs/design/law.md §1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SwarmState:
    """State of ``n_agents`` agents in the local ENU frame (x east, y north, z up).

    R: (n_agents, 3) positions, m.  T, N, B: (n_agents, 3) unit frame vectors, B = T x N.
    u: (n_agents,) speed along T, m/s.
    """

    R: Array
    T: Array
    N: Array
    B: Array
    u: Array

    @property
    def n_agents(self) -> int:
        return int(self.R.shape[0])

    def stacked(self) -> Array:
        """The state as one (n_agents, 13) array [R, T, N, B, u]."""
        return np.concatenate([self.R, self.T, self.N, self.B, self.u[:, None]], axis=1)

    @staticmethod
    def from_stacked(x: Array) -> SwarmState:
        return SwarmState(R=x[:, 0:3], T=x[:, 3:6], N=x[:, 6:9], B=x[:, 9:12], u=x[:, 12])

    def permuted(self, perm: NDArray[np.intp]) -> SwarmState:
        return SwarmState(self.R[perm], self.T[perm], self.N[perm], self.B[perm], self.u[perm])


def frame_from_heading(
    heading_rad: NDArray[np.float64], pitch_rad: NDArray[np.float64]
) -> tuple[Array, Array, Array]:
    """Frames from heading h (in the x-y plane, from +x towards +y) and pitch p (elevation of T).

    T = (cos h cos p, sin h cos p, sin p), N = (-sin h, cos h, 0), B = T x N. Shapes (n,) -> (n, 3).
    """
    h = np.asarray(heading_rad, dtype=float)
    p = np.asarray(pitch_rad, dtype=float)
    T = np.stack([np.cos(h) * np.cos(p), np.sin(h) * np.cos(p), np.sin(p)], axis=-1)
    N = np.stack([-np.sin(h), np.cos(h), np.zeros_like(h)], axis=-1)
    B = np.cross(T, N)
    return T, N, B


def orthonormalise(T: Array, N: Array) -> tuple[Array, Array, Array]:
    """Gram-Schmidt on T, then N, then B = T x N (law.md §1). Shapes (n, 3)."""
    T = T / np.linalg.norm(T, axis=1, keepdims=True)
    N = N - np.einsum("ij,ij->i", N, T)[:, None] * T
    N = N / np.linalg.norm(N, axis=1, keepdims=True)
    B = np.cross(T, N)
    return T, N, B
