"""The swarm control law (docs/design/law.md §3): forward acceleration a, yaw rate r, pitch rate q.

One code path: the simulator integrates :func:`compute_controls` and the guidance service calls
the same function on live telemetry. The implementation works on the edge list of the sensing
graph, O(n k); :func:`control_terms_dense` is a plain dense O(n^2) evaluation of the same law,
kept as an independent check and as the benchmark baseline.

Obstacles (law.md §10.5): aircraft that are not under the swarm's command, given as positions
only. A guided agent is repelled by every obstacle within its sensing radius (the same exact
test as the graph) through the repulsive part of the APF, min(g(r_io), 0) Rhat_io, but neither
attracted to it nor aligned with its speed or heading. That part of the APF term gets the gain
it would have if the obstacles were swarm members, gain_scale(L_ii + M_i, N + m) (M_i
obstacles in range of agent i, m obstacles in all); the agent-to-agent part keeps its own
scale, so without obstacles the law is the thesis's unchanged. Obstacles count neither in the
degree nor in the pairs.

Scenario obstacles (balloons, masts, other traffic) may be bodies of a radius rho_o and carry a
gain gamma_o: the potential is then measured from the surface, at d_io = max(r_io - rho_o, r0)
(held at one wingspan from the surface inside it, so that it never fades as an agent goes
deeper), the range test is r_io <= r_sen + rho_o, and the repulsion is gamma_o min(g(d_io), 0)
Rhat_io. Radius 0 and gain 1, the defaults, are the aircraft obstacles above, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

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
    edges: (n_edges, 2) the directed relation (i, j), j in N_i, when the law ran over one
    (knn or sensed states), else None.
    """

    a: Array
    r: Array
    q: Array
    terms_a: Array
    terms_r: Array
    terms_q: Array
    pairs: graph.Pairs
    degree: Array
    edges: graph.Edges | None = None


def gain_scale(degree: Array, n_agents: int) -> Array:
    """Gain function factor (law.md §3): k_i = k / (N - 1) * (1 - L_ii / (N + 1)). (n,) -> (n,)."""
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


def obstacle_set(
    obstacles_m: Array | None, radius_m: Array | None = None, gain: Array | None = None
) -> tuple[Array, Array, Array]:
    """The obstacles the law takes into account, with their radii (m) and gains: the rows of
    ``obstacles_m`` ((m, 3), ENU m) whose coordinates are finite, as contiguous (m', 3),
    (m',), (m',) float64 arrays. ``radius_m`` (default 0) and ``gain`` (default 1) are (m,)
    or scalars; radii must be >= 0 and gains >= 0 (ValueError otherwise)."""
    obs = finite_obstacles(obstacles_m)
    if obstacles_m is None or np.asarray(obstacles_m).size == 0:
        return obs, np.zeros(0), np.zeros(0)
    full = np.asarray(obstacles_m, dtype=np.float64)
    keep = np.isfinite(full).all(axis=1)
    m = full.shape[0]
    rad = np.broadcast_to(np.asarray(0.0 if radius_m is None else radius_m, float), (m,))
    gam = np.broadcast_to(np.asarray(1.0 if gain is None else gain, float), (m,))
    if not (np.all(np.isfinite(rad)) and np.all(rad >= 0)):
        raise ValueError("obstacle radii must be finite and >= 0")
    if not (np.all(np.isfinite(gam)) and np.all(gam >= 0)):
        raise ValueError("obstacle gains must be finite and >= 0")
    return obs, np.ascontiguousarray(rad[keep]), np.ascontiguousarray(gam[keep])


def obstacle_pairs(
    R: Array, obstacles_m: Array, r_sen: float, radius_m: Array | None = None
) -> NDArray[np.intp]:
    """(k, 2) pairs (agent i, obstacle o) with ||R_i - R_o||^2 <= (r_sen + rho_o)^2, sorted
    lexicographically. R: (n_agents, 3), obstacles_m: (m, 3) finite, both ENU m; radius_m:
    (m,) obstacle radii rho_o, m (default 0).

    The test is the graph's, dx*dx + dy*dy + dz*dz <= r_sen*r_sen (radius 0), whether the
    candidates are all combinations (up to OBSTACLE_DIRECT_MAX) or proposed by KD-trees at a
    slightly inflated radius: the same pairs either way.
    """
    n, m = R.shape[0], obstacles_m.shape[0]
    rad = np.zeros(m) if radius_m is None else np.asarray(radius_m, dtype=np.float64)
    if n * m <= OBSTACLE_DIRECT_MAX:
        i, o = np.divmod(np.arange(n * m, dtype=np.intp), max(m, 1))
    else:
        reach = r_sen + (float(rad.max()) if m else 0.0)
        cand = cKDTree(R).sparse_distance_matrix(
            cKDTree(obstacles_m), reach * (1.0 + 1e-9) + 1e-12, output_type="ndarray"
        )
        order = np.lexsort((cand["j"], cand["i"]))
        i, o = cand["i"][order].astype(np.intp), cand["j"][order].astype(np.intp)
    d = R[i] - obstacles_m[o]
    lim = r_sen + rad[o]
    keep = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2] <= lim * lim
    return np.stack([i[keep], o[keep]], axis=1)


def _obstacle_repulsion(
    R: Array, obstacles_m: Array, params: ControllerParams, degree: Array,
    radius_m: Array | None = None, gain: Array | None = None,
) -> tuple[Array, Array]:  # fmt: skip
    """Sum over the obstacles o in range of each agent of gamma_o min(g(d_io), 0) Rhat_io,
    (n, 3), and the gain factor of that sum, gain_scale(L_ii + M_i, N + m), (n,).
    obstacles_m: (m, 3) finite, m >= 1; radius_m, gain: (m,) (default 0 and 1); d_io is the
    distance from the surface (module docstring)."""
    n, r_sen = R.shape[0], params.agent.sensing_range
    m = obstacles_m.shape[0]
    rad = np.zeros(m) if radius_m is None else radius_m
    gam = np.ones(m) if gain is None else gain
    io = obstacle_pairs(R, obstacles_m, r_sen, rad)
    i, o = io[:, 0], io[:, 1]
    Rio = R[i] - obstacles_m[o]
    rio = np.sqrt(_rowdot(Rio, Rio))
    ro = rad[o]
    solid = ro > 0
    dio = np.where(solid, np.maximum(rio - ro, params.agent.wingspan), rio)
    ratio = np.where(solid, dio / np.where(solid, rio, 1.0), 1.0)  # g(d)/r = (g(d)/d)(d/r)
    wt = neighbour_weight(dio, r_sen, params.extensions.smooth_band_m)
    f = np.minimum(_apf_factor(dio, params), 0.0) * ratio * gam[o]  # repulsion only
    w = (f * wt)[:, None] * Rio
    in_range = np.bincount(i, minlength=n).astype(float)
    return _sum_rows(i, w, n), gain_scale(degree + in_range, n + m)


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
    obstacle_radius_m: Array | None = None,
    obstacle_gain: Array | None = None,
) -> tuple[Array, Array, Array, Array]:
    """The four terms of a, r and q for every agent, given the neighbour pairs.

    target_m: (3,) current waypoint, ENU m; informed: (n_agents,) bool; obstacles_m: None or
    (m, 3) obstacle positions, ENU m (rows with a non-finite coordinate are ignored), with
    their radii (m,) m and gains (m,) (module docstring; default 0 and 1).
    Returns terms_a, terms_r, terms_q (each (n_agents, 4)) and the degree (n_agents,).
    """
    R, T, u = state.R, state.T, state.u
    n = state.n_agents
    ag = params.agent
    i, j = pairs[:, 0], pairs[:, 1]

    deg = graph.degree(n, pairs)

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
    sum_z = None
    if params.model == "3d" and ext.altitude_gain > 0:
        sum_z = np.bincount(src, weights=R[dst, 2] * wt2, minlength=n)
    ta, tr, tq = _assemble(state, target_m, informed, params, deg, F, S, sum_u, wdeg, sum_z)
    _obstacle_terms(ta, tr, tq, state, params, deg, obstacles_m, obstacle_radius_m,
                    obstacle_gain)  # fmt: skip
    return ta, tr, tq, deg


def control_terms_directed(
    state: SwarmState,
    sensed: SwarmState,
    target_m: Array,
    informed: NDArray[np.bool_],
    params: ControllerParams,
    edges: graph.Edges,
    obstacles_m: Array | None = None,
    obstacle_radius_m: Array | None = None,
    obstacle_gain: Array | None = None,
) -> tuple[Array, Array, Array, Array]:
    """The law over a directed neighbour relation: j in N_i for each edge (i, j) of ``edges``
    ((E, 2), sorted), agent i using its own state from ``state`` and its neighbours' from
    ``sensed`` (both n_agents; sensed may be delayed and noisy, law.md §10.5). L_ii is the number
    of neighbours agent i considers (its out-degree). With sensed = state and the edges of an
    undirected graph in both directions it is :func:`control_terms` to rounding.

    Returns terms_a, terms_r, terms_q (each (n_agents, 4)) and the out-degree (n_agents,).
    """
    R = state.R
    n = state.n_agents
    ext = params.extensions
    i, j = edges[:, 0], edges[:, 1]
    deg = np.bincount(i, minlength=n).astype(float)
    Rij = R[i] - sensed.R[j]
    rij = np.sqrt(_rowdot(Rij, Rij))
    wt = neighbour_weight(rij, params.agent.sensing_range, ext.smooth_band_m)
    F = _sum_rows(i, (_apf_factor(rij, params) * wt)[:, None] * Rij, n)
    S = _sum_rows(i, sensed.T[j] * wt[:, None], n)
    sum_u = np.bincount(i, weights=sensed.u[j] * wt, minlength=n)
    wdeg = np.bincount(i, weights=wt, minlength=n)
    sum_z = None
    if params.model == "3d" and ext.altitude_gain > 0:
        sum_z = np.bincount(i, weights=sensed.R[j, 2] * wt, minlength=n)
    ta, tr, tq = _assemble(state, target_m, informed, params, deg, F, S, sum_u, wdeg, sum_z)
    _obstacle_terms(ta, tr, tq, state, params, deg, obstacles_m, obstacle_radius_m,
                    obstacle_gain)  # fmt: skip
    return ta, tr, tq, deg


def _assemble(
    state: SwarmState, target_m: Array, informed: NDArray[np.bool_], params: ControllerParams,
    deg: Array, F: Array, S: Array, sum_u: NDArray[Any], wdeg: NDArray[Any],
    sum_z: NDArray[Any] | None,
) -> tuple[Array, Array, Array]:  # fmt: skip
    """The terms (n, 4) each from the neighbour sums: F_i = sum g(r_ij) Rhat_ij, S_i = sum
    T_j, sum u_j, the weighted degree and (altitude consensus) sum z_j."""
    R, T, N, B, u = state.R, state.T, state.N, state.B, state.u
    n = state.n_agents
    k, ag, ext = params.gains, params.agent, params.extensions
    scale = gain_scale(deg, n)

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
        if sum_z is not None:
            tq[:, CONSENSUS] += -ext.altitude_gain * scale * (wdeg * R[:, 2] - sum_z)
    return ta, tr, tq


def _obstacle_terms(
    ta: Array, tr: Array, tq: Array, state: SwarmState, params: ControllerParams, deg: Array,
    obstacles_m: Array | None, radius_m: Array | None, gain: Array | None,
) -> None:  # fmt: skip
    obs, rad, gam = obstacle_set(obstacles_m, radius_m, gain)
    if obs.shape[0] > 0:
        Fo, scale_o = _obstacle_repulsion(state.R, obs, params, deg, rad, gam)
        _add_obstacle_apf(ta, tr, tq, state, Fo, scale_o, params)


def compute_controls(
    state: SwarmState,
    target_m: Array,
    informed: NDArray[np.bool_],
    params: ControllerParams,
    pairs: graph.Pairs | None = None,
    neighbour_method: str = "auto",
    obstacles_m: Array | None = None,
    *,
    obstacle_radius_m: Array | None = None,
    obstacle_gain: Array | None = None,
    sensed: SwarmState | None = None,
) -> Controls:
    """Evaluate the control law with saturation for every agent (law.md §3 and §5).

    state: n_agents guided agents; target_m: (3,) current waypoint, ENU m; informed:
    (n_agents,) bool. If ``pairs`` is not given, the sensing graph is computed from
    ``state.R``. ``neighbour_method``: auto | direct | tree for the edge-list law, or dense for
    :func:`control_terms_dense` (the O(n^2) baseline; same law, same results to rounding).
    ``obstacles_m``: None or (m, 3) positions, ENU m, of aircraft not under command: repulsion
    only (see the module docstring); rows with a non-finite coordinate are ignored. None, an
    empty array or obstacles out of everyone's range give exactly the law without obstacles.
    ``obstacle_radius_m``, ``obstacle_gain``: (m,) or scalars, default 0 and 1 (module
    docstring).

    ``sensed``: the neighbours' states as the agents sense them (noisy, delayed: law.md §10.5),
    n_agents like ``state``; with it, or with ``params.extensions.knn``, the law runs over the
    directed relation of :func:`graph.directed_edges` (:func:`control_terms_directed`), and
    ``pairs`` holds its symmetrised pairs (an edge either way), ``degree`` the out-degree.
    """
    knn = int(params.extensions.knn)
    edges: graph.Edges | None = None
    if sensed is not None or knn > 0:
        if pairs is not None or neighbour_method == "dense":
            raise ValueError("a directed neighbour relation (knn, sensed) takes no pairs and "
                             "no dense law")  # fmt: skip
        other = state if sensed is None else sensed
        if other.n_agents != state.n_agents:
            raise ValueError("sensed must hold as many agents as state")
        edges = graph.directed_edges(state.R, other.R, params.agent.sensing_range, knn)
        ta, tr, tq, deg = control_terms_directed(
            state, other, target_m, informed, params, edges, obstacles_m, obstacle_radius_m,
            obstacle_gain,
        )  # fmt: skip
        pairs = graph.symmetrised(edges)
    elif neighbour_method == "dense":
        if pairs is None:
            pairs = graph.pairs_direct(state.R, params.agent.sensing_range)
        obs, rad, gam = obstacle_set(obstacles_m, obstacle_radius_m, obstacle_gain)
        ta, tr, tq = control_terms_dense(state, target_m, informed, params, obs, rad, gam)
        deg = graph.degree(state.n_agents, pairs)
    else:
        if pairs is None:
            pairs = graph.neighbour_pairs(state.R, params.agent.sensing_range, neighbour_method)
        ta, tr, tq, deg = control_terms(state, target_m, informed, params, pairs, obstacles_m,
                                        obstacle_radius_m, obstacle_gain)  # fmt: skip
    Ua, Ur, Uq = params.limits
    sat = params.saturation
    a = saturate(ta, Ua, sat)
    vmin = params.extensions.min_speed
    if vmin > 0:  # §10.5: never decelerate below the minimum speed
        a = np.where((state.u <= vmin) & (a < 0), 0.0, a)
    r = saturate(tr, Ur, sat)
    q = saturate(tq, Uq, sat) if params.model == "3d" else np.zeros(state.n_agents)
    if params.extensions.max_flight_path_deg > 0 and params.model == "3d":
        q = flight_path_limited(q, r, state.T, state.N, state.B,
                                params.extensions.max_flight_path_deg, Uq)  # fmt: skip
    return Controls(a, r, q, ta, tr, tq, pairs, deg, edges)


def flight_path_limited(
    q: Array, r: Array, T: Array, N: Array, B: Array, max_deg: float, Uq: float
) -> Array:
    """q for a flight path held within ±max_deg (law.md §10.6). T' = r N + q B moves the
    flight path at T_z' = r N_z + q B_z: where it is at the limit and would steepen, q is
    the pitch rate that holds it (T_z' = 0, within ±Uq), or 0 if the frame is on its side."""
    s = math.sin(math.radians(max_deg))
    Tz, Nz, Bz = T[:, 2], N[:, 2], B[:, 2]
    rate = r * Nz + q * Bz
    steeper = ((Tz >= s) & (rate > 0)) | ((Tz <= -s) & (rate < 0))
    safe = np.abs(Bz) > 1e-6
    hold = np.clip(-r * Nz / np.where(safe, Bz, 1.0), -Uq, Uq)
    return np.where(steeper, np.where(safe, hold, 0.0), q)


def control_terms_dense(
    state: SwarmState,
    target_m: Array,
    informed: NDArray[np.bool_],
    params: ControllerParams,
    obstacles_m: Array | None = None,
    obstacle_radius_m: Array | None = None,
    obstacle_gain: Array | None = None,
) -> tuple[Array, Array, Array]:
    """The same law as :func:`control_terms`, written densely over all (i, j): O(n^2), and
    over all (agent, obstacle): O(n m).

    obstacles_m: None or (m, 3), ENU m, with radii and gains, as for :func:`compute_controls`.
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
    obs, rad, gam = obstacle_set(obstacles_m, obstacle_radius_m, obstacle_gain)
    if obs.shape[0] > 0:
        Do = R[:, None, :] - obs[None, :, :]  # R_io, (n, m, 3)
        d2o = Do[..., 0] * Do[..., 0] + Do[..., 1] * Do[..., 1] + Do[..., 2] * Do[..., 2]
        reach = r_sen + rad[None, :]
        Mo = d2o <= reach * reach
        rio = np.sqrt(d2o)
        solid = np.broadcast_to(rad[None, :] > 0, rio.shape)
        dio = np.where(solid, np.maximum(rio - rad[None, :], ag.wingspan), rio)
        ratio = np.where(solid, dio / np.where(solid, rio, 1.0), 1.0)
        wo = neighbour_weight(dio, r_sen, params.extensions.smooth_band_m)
        Go = np.where(Mo, np.minimum(_apf_factor(dio, params), 0.0) * ratio * gam * wo, 0.0)
        Fo = np.einsum("io,iok->ik", Go, Do)
        scale_o = gain_scale(deg + Mo.sum(axis=1), n + obs.shape[0])
        _add_obstacle_apf(ta, tr, tq, state, Fo, scale_o, params)
    return ta, tr, tq
