"""Agent kinematic models (docs/design/law.md §1).

Both models share one right-hand side over the 3D Bishop frame:

    R' = u T,  T' = r N + q B,  N' = -r T,  B' = -q T,  u' = a.

The 2D model (unicycle) is this with q = 0 and B = up: the motion then stays in its plane.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarm_guidance.state import SwarmState

Array = NDArray[np.float64]


def derivative(state: SwarmState, a: Array, r: Array, q: Array) -> Array:
    """Time derivative of the stacked state (n_agents, 13) for controls a, r, q (n_agents,)."""
    T, N, B, u = state.T, state.N, state.B, state.u
    dR = u[:, None] * T
    dT = r[:, None] * N + q[:, None] * B
    dN = -r[:, None] * T
    dB = -q[:, None] * T
    return np.concatenate([dR, dT, dN, dB, a[:, None]], axis=1)
