"""Evaluation of a run against the criteria of docs/design/law.md §6.

Everything here is a pure function of a :class:`~swarm_guidance.simulate.Trajectory` (or of the
same arrays from a flown run) and the controller parameters.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from swarm_guidance.params import ControllerParams
from swarm_guidance.simulate import Trajectory

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Tolerances:
    """Tolerances of law.md §6."""

    speed: float = 1.0  # δu, m/s
    heading: float = 0.1  # δh
    pitch: float = 0.1  # δq
    separation: float = 2.0  # δr, m


@dataclass
class Judgement:
    """One criterion judged at one instant: the waypoint being reached (or the end)."""

    label: str
    t: float
    passed: bool
    value: float


@dataclass
class Criterion:
    """One criterion of law.md §6. ``passed`` is None where it does not apply (2D pitch)."""

    id: int
    name: str
    condition: str
    passed: bool | None
    value: float
    limit: float
    judgements: list[Judgement] = field(default_factory=list)


@dataclass
class PairStats:
    """Min / mean / max over pairs at each logged time, (K,) each."""

    distance: tuple[Array, Array, Array]
    speed: tuple[Array, Array, Array]
    heading: tuple[Array, Array, Array]  # |T_j . N_i|, ordered pairs i != j
    pitch: tuple[Array, Array, Array]  # |T_j . B_i|


def pair_values(
    R: Array, u: Array, T: Array, N: Array, B: Array
) -> tuple[Array, Array, Array, Array]:
    """Per-pair values at one instant: distances and |u_i - u_j| over i < j, and |T_j.N_i|,
    |T_j.B_i| over ordered pairs i != j. Inputs (n, 3) / (n,)."""
    n = R.shape[0]
    i, j = np.triu_indices(n, k=1)
    d = np.linalg.norm(R[i] - R[j], axis=1)
    du = np.abs(u[i] - u[j])
    off = ~np.eye(n, dtype=bool)
    hn = np.abs(N @ T.T)[off]  # [i, j] = N_i . T_j
    hb = np.abs(B @ T.T)[off]
    return d, du, hn, hb


def _values_at(traj: Trajectory, k: int) -> tuple[Array, Array, Array, Array]:
    """pair_values at logged sample k over the agents in the air then (all, without events)."""
    if traj.present is None:
        return pair_values(traj.R[k], traj.u[k], traj.T[k], traj.N[k], traj.B[k])
    h = traj.present_at(k)
    return pair_values(traj.R[k][h], traj.u[k][h], traj.T[k][h], traj.N[k][h], traj.B[k][h])


def _start_end(traj: Trajectory) -> tuple[Array, Array]:
    """Positions at the start and at the end of the agents in the air at both, (n', 3)."""
    if traj.present is None:
        return traj.R[0], traj.R[-1]
    h = np.flatnonzero(traj.present[0] & traj.present[-1])
    return traj.R[0][h], traj.R[-1][h]


def pair_stats(traj: Trajectory) -> PairStats:
    """Relative-state statistics over all pairs at every logged sample (of the agents in the
    air, when agents join or leave)."""
    K = traj.t.shape[0]
    out = np.zeros((4, 3, K))
    for k in range(K):
        vals = _values_at(traj, k)
        for m, v in enumerate(vals):
            if v.size:
                out[m, :, k] = (v.min(), v.mean(), v.max())
    return PairStats(*(tuple(out[m]) for m in range(4)))


def judge_points(traj: Trajectory) -> list[tuple[str, int]]:
    """(label, sample index) of each instant criteria 3-5 are judged at.

    Each waypoint before the last is judged at the first logged sample at or after the time it
    was reached (the new waypoint's assignment time t_w); the end of the run counts as reaching
    the last waypoint (law.md §6).
    """
    pts: list[tuple[str, int]] = []
    last = traj.waypoints_m.shape[0] - 1
    for w in range(last):
        tw = traj.waypoint_times[w]
        if not math.isnan(tw):
            k = int(np.searchsorted(traj.t, tw - 1e-12))
            pts.append((f"waypoint {w + 1}", min(k, traj.t.shape[0] - 1)))
    pts.append(("end", traj.t.shape[0] - 1))
    return pts


def nearest_neighbour_distances(R: Array) -> Array:
    """Each agent's distance to its nearest other agent, (n,); a KD-tree, so O(n log n)."""
    if R.shape[0] < 2:
        return np.full(R.shape[0], np.inf)
    d, _ = cKDTree(R).query(R, k=2)
    return np.asarray(d[:, 1], dtype=float)


def evaluate(
    traj: Trajectory, params: ControllerParams, tol: Tolerances | None = None
) -> list[Criterion]:
    """Judge the ten criteria of law.md §6 on a trajectory."""
    tol = tol or Tolerances()
    ag = params.agent
    is3d = params.model == "3d"
    out: list[Criterion] = []

    # 1. collision avoidance, over every step (pairs outside r_sen are farther than r0).
    min_d = min(traj.min_distance_step, _min_logged_distance(traj))
    out.append(Criterion(1, "collision avoidance", "r_ij(t) > r0", bool(min_d > ag.wingspan),
                         min_d, ag.wingspan))  # fmt: skip

    # 2. cohesion (of the agents in the air at the start and at the end)
    R0, R1 = _start_end(traj)
    n = R0.shape[0]
    i, j = np.triu_indices(n, k=1)
    d0 = np.linalg.norm(R0[i] - R0[j], axis=1)
    d1 = np.linalg.norm(R1[i] - R1[j], axis=1)
    ratio = float(np.max(d1 / d0)) if d0.size else 0.0
    out.append(Criterion(2, "cohesion", "r_ij(end) < r_ij(0)", bool(np.all(d1 < d0)), ratio, 1.0))

    # 3-5 judged at each waypoint and at the end.
    pts = judge_points(traj)
    for cid, name, cond, m, limit, applies in (
        (3, "speed consensus", "|u_i - u_j| < δu", 1, tol.speed, True),
        (4, "heading consensus", "|T_j·N_i| < δh", 2, tol.heading, True),
        (5, "pitch consensus", "|T_j·B_i| < δq", 3, tol.pitch, is3d),
    ):
        js = []
        for label, k in pts:
            v = _values_at(traj, k)[m]
            worst = float(v.max()) if v.size else 0.0
            js.append(Judgement(label, float(traj.t[k]), bool(worst < limit), worst))
        worst_all = max(x.value for x in js)
        passed = all(x.passed for x in js) if applies else None
        out.append(Criterion(cid, name, cond, passed, worst_all, limit, js if applies else []))

    # 6. separation error at the end (of the agents in the air then)
    d_end = _values_at(traj, traj.t.shape[0] - 1)[0]
    dmin_end = float(d_end.min()) if d_end.size else math.inf
    err = abs(dmin_end - ag.separation)
    out.append(Criterion(6, "separation error", "|min r_ij(end) - r_sep| < δr",
                         bool(err < tol.separation), err, tol.separation))  # fmt: skip

    # 7-10 limits
    umax = float(traj.u.max())
    out.append(Criterion(7, "max speed", "u_i(t) < u_max", bool(umax < ag.max_speed), umax,
                         ag.max_speed))  # fmt: skip
    # A control held exactly on its limit is within it: saturation clips to the limit itself,
    # so the limits are judged as |a| <= Ua (to rounding), not strictly.
    amax = max(traj.max_abs_a_step, float(np.abs(traj.a).max()))
    out.append(Criterion(8, "max acceleration", "|a_i(t)| <= Ua", _within(amax, ag.max_accel),
                         amax, ag.max_accel))  # fmt: skip
    rmax = max(traj.max_abs_r_step, float(np.abs(traj.r).max()))
    out.append(Criterion(9, "max yaw rate", "|r_i(t)| <= Ur", _within(rmax, ag.max_yaw_rate),
                         rmax, ag.max_yaw_rate))  # fmt: skip
    qmax = max(traj.max_abs_q_step, float(np.abs(traj.q).max()))
    out.append(Criterion(10, "max pitch rate", "|q_i(t)| <= Uq",
                         _within(qmax, ag.max_pitch_rate) if is3d else None, qmax,
                         ag.max_pitch_rate))  # fmt: skip
    return out


def _within(value: float, limit: float) -> bool:
    return bool(value <= limit * (1.0 + 1e-12))


def _min_logged_distance(traj: Trajectory) -> float:
    """Smallest pair distance over every logged sample, O(K n log n)."""
    if traj.R.shape[1] < 2:
        return math.inf
    return float(min(nearest_neighbour_distances(traj.R[k][traj.present_at(k)]).min()
                     for k in range(traj.t.size)))  # fmt: skip


def energy_rate(traj: Trajectory) -> Array:
    """dV/dt at the logged samples (central differences; V jumps where the graph changes)."""
    if traj.t.shape[0] < 2:
        return np.zeros_like(traj.V)
    return np.gradient(traj.V, traj.t)


def cohesion_statistics(traj: Trajectory) -> tuple[bool, float]:
    """Cohesion as the thesis reads it off its relative-position statistics (docs/design/law.md
    §6): the largest pair distance at the end is below its value at the start. Returns
    (passed, max r_ij(end) / max r_ij(0))."""
    R0, R1 = _start_end(traj)
    if R0.shape[0] < 2:
        return True, 0.0
    n = R0.shape[0]
    i, j = np.triu_indices(n, k=1)
    d0 = float(np.linalg.norm(R0[i] - R0[j], axis=1).max())
    d1 = float(np.linalg.norm(R1[i] - R1[j], axis=1).max())
    return bool(d1 < d0), d1 / d0


def summary(
    traj: Trajectory, params: ControllerParams, criteria: list[Criterion]
) -> dict[str, Any]:
    """The content of criteria.json."""
    R_end = traj.R[-1][traj.present_at(traj.t.shape[0] - 1)]
    nn = nearest_neighbour_distances(R_end) if R_end.shape[0] > 1 else np.zeros(0)
    coh_ok, coh_ratio = cohesion_statistics(traj)
    return {
        "cohesion_statistics": {"passed": coh_ok, "value": coh_ratio, "limit": 1.0,
                                "condition": "max r_ij(end) < max r_ij(0)"},
        "criteria": [
            {
                **{k: v for k, v in asdict(c).items() if k != "judgements"},
                "judgements": [asdict(j) for j in c.judgements],
            }
            for c in criteria
        ],
        "passed_all": all(c.passed is not False for c in criteria),
        "waypoint_times": [None if math.isnan(x) else float(x) for x in traj.waypoint_times],
        "lambda2_start": float(traj.lambda2[0]),
        "lambda2_end": float(traj.lambda2[-1]),
        "min_distance": float(min(traj.min_distance_step, _min_logged_distance(traj))),
        "nearest_neighbour_end": [float(x) for x in nn],
        "n_agents": int(traj.R.shape[1]),
        "duration": float(traj.t[-1]),
        "model": params.model,
        "sensing_range_m": float(params.agent.sensing_range),  # the view draws the graph
        "separation_m": float(params.agent.separation),
    }
