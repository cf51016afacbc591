"""The energy (Lyapunov) function V = K + J_H + J_F + J_T of the swarm (docs/design/law.md §4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarm_guidance import graph
from swarm_guidance.params import ControllerParams
from swarm_guidance.potentials import pair_energy
from swarm_guidance.state import SwarmState


@dataclass(frozen=True)
class Energy:
    """The parts of V: speed disagreement K, heading disagreement J_H, formation J_F, target J_T."""

    K: float
    J_H: float
    J_F: float
    J_T: float

    @property
    def V(self) -> float:
        return self.K + self.J_H + self.J_F + self.J_T


def energy(
    state: SwarmState,
    target_m: NDArray[np.float64],
    informed: NDArray[np.bool_],
    params: ControllerParams,
    pairs: graph.Pairs | None = None,
) -> Energy:
    """V and its parts. K and J_H run over the complete graph in O(n) by the sum identities
    sum_{i<j} (u_i - u_j)^2 = n sum u^2 - (sum u)^2 and
    sum_{i<j} T_i.T_j = (|sum T|^2 - sum |T_i|^2) / 2; J_F over the sensing graph only."""
    n = state.n_agents
    u, T = state.u, state.T
    K = 0.5 * float(n * np.dot(u, u) - u.sum() ** 2)
    sT = T.sum(axis=0)
    J_H = n * (n - 1) / 2.0 - 0.5 * float(sT @ sT - np.einsum("ij,ij->", T, T))
    if pairs is None:
        pairs = graph.neighbour_pairs(state.R, params.agent.sensing_range)
    d = state.R[pairs[:, 0]] - state.R[pairs[:, 1]]
    rij = np.sqrt(np.einsum("ij,ij->i", d, d))
    k, ag = params.gains, params.agent
    J_F = float(
        np.sum(pair_energy(rij, k.apf_a, params.apf_b, k.apf_c, ag.wingspan, ag.separation))
    )
    dT = state.R[informed] - np.asarray(target_m, dtype=float)
    J_T = 0.5 * float(np.einsum("ij,ij->", dT, dT))
    return Energy(K=K, J_H=J_H, J_F=J_F, J_T=J_T)
