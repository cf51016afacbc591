"""The swarm control law (controller spec §3): forward acceleration a, yaw rate r, pitch rate q.

One code path: the simulator integrates :func:`compute_controls` and the guidance service calls
the same function on live telemetry. The implementation works on the edge list of the sensing
graph, O(n k); :func:`control_terms_dense` is a plain dense O(n^2) evaluation of the same law,
kept as an independent check and as the benchmark baseline.

Obstacles (spec §10.5): aircraft that are not under the swarm's command, given as positions
only. A guided agent is repelled by every obstacle within its sensing radius (the same exact
test as the graph) through the repulsive part of the APF, min(g(r_io), 0) Rhat_io, but neither
attracted to it nor aligned with its speed or heading. That part of the APF term gets the gain
it would have if the obstacles were swarm members, gain_scale(L_ii + M_i, N + m) (M_i
obstacles in range of agent i, m obstacles in all); the agent-to-agent part keeps its own
scale, so without obstacles the law is the thesis's unchanged. Obstacles count neither in the
degree nor in the pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from swarm_guidance import graph
from swarm_guidance.params import APF, CONSENSUS, DAMPING, TARGET, ControllerParams
from swarm_guidance.potentials import g_over_r
from swarm_guidance.saturation import saturate
from swarm_guidance.state import SwarmState

Array = NDArray[np.float64]

#: Up to this many agent-obstacle combinations the obstacle search checks every one.
OBSTACLE_DIRECT_MAX = 4096


@dataclass(frozen=True)
class Controls:
    """Controls of every agent and the terms they were made from.

    a, r, q: (n_agents,) saturated controls (m/s^2, rad/s, rad/s).
    terms_a, terms_r, terms_q: (n_agents, 4) terms before saturation, order consensus, apf,
    target, damping.  pairs: (n_pairs, 2) the neighbour pairs used.  degree: (n_agents,) L_ii.
    """

    a: Array
    r: Array
    q: Array
    terms_a: Array
    terms_r: Array
    terms_q: Array
    pairs: graph.Pairs
    degree: Array


def gain_scale(degree: Array, n_agents: int) -> Array:
    """Gain function factor (spec §3): k_i = k / (N - 1) * (1 - L_ii / (N + 1)). (n,) -> (n,)."""
    if n_agents < 2:
        return np.zeros_like(degree)
    return (1.0 - degree / (n_agents + 1.0)) / (n_agents - 1.0)


def neighbour_weight(r: Array, r_sen: float, band: float) -> Array:
    """Extension §10.1: 1 up to r_sen - band, then a raised cosine down to 0 at r_sen."""
    if band <= 0:
        return np.ones_like(r)
    x = np.clip((r - (r_sen - band)) / band, 0.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * x))


def _apf_factor(r: Array, params: ControllerParams) -> Array:
    """g(r) / r with the extensions' deadband and neighbour weights applied (none by default)."""
    k, ag, ext = params.gains, params.agent, params.extensions
    f = g_over_r(r, k.apf_a, params.apf_b, k.apf_c, ag.wingspan)
    if ext.apf_deadband_m > 0:
        f = np.where(np.abs(r - ag.separation) < ext.apf_deadband_m, 0.0, f)
    return f


def finite_obstacles(obstacles_m: Array | None) -> Array:
    """The obstacles the law takes into account: the rows of ``obstacles_m`` ((m, 3), ENU m)
    whose three coordinates are finite, as a contiguous (m', 3) float64 array; (0, 3) for None
    or an empty array. Raises ValueError for any other shape."""
    if obstacles_m is None:
        return np.empty((0, 3))
    obs = np.asarray(obstacles_m, dtype=np.float64)
    if obs.size == 0:
        return np.empty((0, 3))
    if obs.ndim != 2 or obs.shape[1] != 3:
        raise ValueError(f"obstacles_m must be an (m, 3) array, got shape {obs.shape}")
    return np.ascontiguousarray(obs[np.isfinite(obs).all(axis=1)])


def obstacle_pairs(R: Array, obstacles_m: Array, r_sen: float) -> NDArray[np.intp]:
    """(k, 2) pairs (agent i, obstacle o) with ||R_i - R_o||^2 <= r_sen^2, sorted
    lexicographically. R: (n_agents, 3), obstacles_m: (m, 3) finite, both ENU m.

    The test is the graph's, dx*dx + dy*dy + dz*dz <= r_sen*r_sen, whether the candidates are
    all combinations (up to OBSTACLE_DIRECT_MAX) or proposed by KD-trees at a slightly
    inflated radius: the same pairs either way.
    """
    n, m = R.shape[0], obstacles_m.shape[0]
    if n * m <= OBSTACLE_DIRECT_MAX:
        i, o = np.divmod(np.arange(n * m, dtype=np.intp), max(m, 1))
    else:
        cand = cKDTree(R).sparse_distance_matrix(
            cKDTree(obstacles_m), r_sen * (1.0 + 1e-9) + 1e-12, output_type="ndarray"
        )
        order = np.lexsort((cand["j"], cand["i"]))
        i, o = cand["i"][order].astype(np.intp), cand["j"][order].astype(np.intp)
    d = R[i] - obstacles_m[o]
    keep = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2] <= r_sen * r_sen
    return np.stack([i[keep], o[keep]], axis=1)


def _obstacle_repulsion(
    R: Array, obstacles_m: Array, params: ControllerParams, degree: Array
) -> tuple[Array, Array]:
    """Sum over the obstacles o in range of each agent of min(g(r_io), 0) Rhat_io, (n, 3), and
    the gain factor of that sum, gain_scale(L_ii + M_i, N + m), (n,). obstacles_m: (m, 3)
    finite, m >= 1."""
    n, r_sen = R.shape[0], params.agent.sensing_range
    io = obstacle_pairs(R, obstacles_m, r_sen)
    i = io[:, 0]
    Rio = R[i] - obstacles_m[io[:, 1]]
    rio = np.sqrt(_rowdot(Rio, Rio))
    wt = neighbour_weight(rio, r_sen, params.extensions.smooth_band_m)
    w = (np.minimum(_apf_factor(rio, params), 0.0) * wt)[:, None] * Rio  # repulsion only
    in_range = np.bincount(i, minlength=n).astype(float)
    return _sum_rows(i, w, n), gain_scale(degree + in_range, n + obstacles_m.shape[0])


def _add_obstacle_apf(
    ta: Array, tr: Array, tq: Array, state: SwarmState, Fo: Array, scale_o: Array,
    params: ControllerParams,
) -> None:  # fmt: skip
    """Add the obstacles' part to the APF terms, in place: -kp*_i Fo_i . (T_i, N_i, B_i)."""
    k = params.gains
    ta[:, APF] += -k.kp1 * scale_o * _rowdot(Fo, state.T)
    tr[:, APF] += -k.kp2 * scale_o * _rowdot(Fo, state.N)
    if params.model == "3d":
        tq[:, APF] += -k.kp3 * scale_o * _rowdot(Fo, state.B)


def _rowdot(x: Array, y: Array) -> Array:
    return np.einsum("ij,ij->i", x, y)


def _sum_rows(index: NDArray[np.intp], values: Array, n: int) -> Array:
    """out[k] = sum of values[m] over m with index[m] == k; (m,), (m, 3) -> (n, 3)."""
    return np.stack([np.bincount(index, weights=values[:, c], minlength=n) for c in range(3)], 1)


def control_terms(
    state: SwarmState,
    target_m: Array,
    informed: NDArray[np.bool_],
    params: ControllerParams,
    pairs: graph.Pairs,
    obstacles_m: Array | None = None,
) -> tuple[Array, Array, Array, Array]:
    """The four terms of a, r and q for every agent, given the neighbour pairs.

    target_m: (3,) current waypoint, ENU m; informed: (n_agents,) bool; obstacles_m: None or
    (m, 3) obstacle positions, ENU m (rows with a non-finite coordinate are ignored).
    Returns terms_a, terms_r, terms_q (each (n_agents, 4)) and the degree (n_agents,).
    """
    R, T, N, B, u = state.R, state.T, state.N, state.B, state.u
    n = state.n_agents
    k, ag = params.gains, params.agent
    i, j = pairs[:, 0], pairs[:, 1]

    deg = graph.degree(n, pairs)
    scale = gain_scale(deg, n)

    # Per pair, g(r_ij) Rhat_ij = (g(r)/r) R_ij; the same with opposite sign for (j, i).
    ext = params.extensions
    Rij = R[i] - R[j]
    rij = np.sqrt(_rowdot(Rij, Rij))
    wt = neighbour_weight(rij, ag.sensing_range, ext.smooth_band_m)  # 1 without extensions
    w = (_apf_factor(rij, params) * wt)[:, None] * Rij
    src = np.concatenate([i, j])  # directed edges (src <- dst): each pair both ways
    dst = np.concatenate([j, i])
    wt2 = np.concatenate([wt, wt])
    F = _sum_rows(src, np.concatenate([w, -w]), n)  # F_i = sum_j g(r_ij) Rhat_ij
    S = _sum_rows(src, T[dst] * wt2[:, None], n)  # S_i = sum_j T_j
    sum_u = np.bincount(src, weights=u[dst] * wt2, minlength=n)  # sum_j u_j
    wdeg = np.bincount(src, weights=wt2, minlength=n)  # = deg without extensions

    # h(r_iT) Rhat_iT = R_iT for the linear target potential; zero for uninformed agents.
    RiT = np.where(informed[:, None], R - np.asarray(target_m, dtype=float)[None, :], 0.0)

    ta = np.zeros((n, 4))
    ta[:, CONSENSUS] = -k.kc1 * scale * (wdeg * u - sum_u)
    ta[:, APF] = -k.kp1 * scale * _rowdot(F, T)
    ta[:, TARGET] = -k.ko1 * _rowdot(RiT, T)
    ta[:, DAMPING] = -k.kd * (u - ag.cruise_speed)

    tr = np.zeros((n, 4))
    tr[:, CONSENSUS] = k.kc2 * scale * _rowdot(S, N)
    tr[:, APF] = -k.kp2 * scale * _rowdot(F, N)
    tr[:, TARGET] = -k.ko2 * _rowdot(RiT, N)

    tq = np.zeros((n, 4))
    if params.model == "3d":
        tq[:, CONSENSUS] = k.kc3 * scale * _rowdot(S, B)
        tq[:, APF] = -k.kp3 * scale * _rowdot(F, B)
        tq[:, TARGET] = -k.ko3 * _rowdot(RiT, B)
        if ext.altitude_gain > 0:
            sum_z = np.bincount(src, weights=R[dst, 2] * wt2, minlength=n)
            tq[:, CONSENSUS] += -ext.altitude_gain * scale * (wdeg * R[:, 2] - sum_z)
    obs = finite_obstacles(obstacles_m)
    if obs.shape[0] > 0:
        Fo, scale_o = _obstacle_repulsion(R, obs, params, deg)
        _add_obstacle_apf(ta, tr, tq, state, Fo, scale_o, params)
    return ta, tr, tq, deg


def compute_controls(
    state: SwarmState,
    target_m: Array,
    informed: NDArray[np.bool_],
    params: ControllerParams,
    pairs: graph.Pairs | None = None,
    neighbour_method: str = "auto",
    obstacles_m: Array | None = None,
) -> Controls:
    """Evaluate the control law with saturation for every agent (spec §3 and §5).

    state: n_agents guided agents; target_m: (3,) current waypoint, ENU m; informed:
    (n_agents,) bool. If ``pairs`` is not given, the sensing graph is computed from
    ``state.R``. ``neighbour_method``: auto | direct | tree for the edge-list law, or dense for
    :func:`control_terms_dense` (the O(n^2) baseline; same law, same results to rounding).
    ``obstacles_m``: None or (m, 3) positions, ENU m, of aircraft not under command: repulsion
    only (see the module docstring); rows with a non-finite coordinate are ignored. None, an
    empty array or obstacles out of everyone's range give exactly the law without obstacles.
    """
    obs = finite_obstacles(obstacles_m)
    if neighbour_method == "dense":
        if pairs is None:
            pairs = graph.pairs_direct(state.R, params.agent.sensing_range)
        ta, tr, tq = control_terms_dense(state, target_m, informed, params, obs)
        deg = graph.degree(state.n_agents, pairs)
    else:
        if pairs is None:
            pairs = graph.neighbour_pairs(state.R, params.agent.sensing_range, neighbour_method)
        ta, tr, tq, deg = control_terms(state, target_m, informed, params, pairs, obs)
    Ua, Ur, Uq = params.limits
    sat = params.saturation
    a = saturate(ta, Ua, sat)
    vmin = params.extensions.min_speed
    if vmin > 0:  # §10.5: never decelerate below the minimum speed
        a = np.where((state.u <= vmin) & (a < 0), 0.0, a)
    r = saturate(tr, Ur, sat)
    q = saturate(tq, Uq, sat) if params.model == "3d" else np.zeros(state.n_agents)
    return Controls(a, r, q, ta, tr, tq, pairs, deg)


def control_terms_dense(
    state: SwarmState,
    target_m: Array,
    informed: NDArray[np.bool_],
    params: ControllerParams,
    obstacles_m: Array | None = None,
) -> tuple[Array, Array, Array]:
    """The same law as :func:`control_terms`, written densely over all (i, j): O(n^2), and
    over all (agent, obstacle): O(n m).

    obstacles_m: None or (m, 3), ENU m, as for :func:`compute_controls`.
    Returns terms_a, terms_r, terms_q, each (n_agents, 4).
    """
    R, T, N, B, u = state.R, state.T, state.N, state.B, state.u
    n = state.n_agents
    k, ag = params.gains, params.agent
    D = R[:, None, :] - R[None, :, :]  # R_ij, (n, n, 3)
    d2 = D[..., 0] * D[..., 0] + D[..., 1] * D[..., 1] + D[..., 2] * D[..., 2]
    r_sen = ag.sensing_range
    M = (d2 <= r_sen * r_sen) & ~np.eye(n, dtype=bool)  # adjacency
    deg = M.sum(axis=1).astype(float)
    scale = gain_scale(deg, n)
    rij = np.sqrt(d2)
    Wt = np.where(M, neighbour_weight(rij, r_sen, params.extensions.smooth_band_m), 0.0)
    G = np.where(M, _apf_factor(rij, params), 0.0) * Wt
    F = np.einsum("ij,ijk->ik", G, D)
    S = Wt @ T
    du = (Wt * (u[:, None] - u[None, :])).sum(axis=1)
    RiT = (R - target_m) * informed[:, None]

    ta = np.stack(
        [
            -k.kc1 * scale * du,
            -k.kp1 * scale * np.sum(F * T, axis=1),
            -k.ko1 * np.sum(RiT * T, axis=1),
            -k.kd * (u - ag.cruise_speed),
        ],
        axis=1,
    )
    tr = np.stack(
        [
            k.kc2 * scale * np.sum(S * N, axis=1),
            -k.kp2 * scale * np.sum(F * N, axis=1),
            -k.ko2 * np.sum(RiT * N, axis=1),
            np.zeros(n),
        ],
        axis=1,
    )
    if params.model == "3d":
        dz = (Wt * (R[:, None, 2] - R[None, :, 2])).sum(axis=1)
        alt = -params.extensions.altitude_gain * scale * dz
        tq = np.stack(
            [
                k.kc3 * scale * np.sum(S * B, axis=1) + alt,
                -k.kp3 * scale * np.sum(F * B, axis=1),
                -k.ko3 * np.sum(RiT * B, axis=1),
                np.zeros(n),
            ],
            axis=1,
        )
    else:
        tq = np.zeros((n, 4))
    obs = finite_obstacles(obstacles_m)
    if obs.shape[0] > 0:
        Do = R[:, None, :] - obs[None, :, :]  # R_io, (n, m, 3)
        d2o = Do[..., 0] * Do[..., 0] + Do[..., 1] * Do[..., 1] + Do[..., 2] * Do[..., 2]
        Mo = d2o <= r_sen * r_sen
        rio = np.sqrt(d2o)
        wo = neighbour_weight(rio, r_sen, params.extensions.smooth_band_m)
        Go = np.where(Mo, np.minimum(_apf_factor(rio, params), 0.0) * wo, 0.0)
        Fo = np.einsum("io,iok->ik", Go, Do)
        scale_o = gain_scale(deg + Mo.sum(axis=1), n + obs.shape[0])
        _add_obstacle_apf(ta, tr, tq, state, Fo, scale_o, params)
    return ta, tr, tq
