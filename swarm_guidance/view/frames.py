"""What the operator's view draws, as plain JSON-able data: one *frame* per moment of a run.

A frame is the swarm at one instant in columns (one list per quantity, one entry per vehicle)
so that 45 aircraft fit in a few kilobytes:

- ``t`` run time, s; ``waypoint`` the current waypoint's index; ``lambda2``, ``V`` and
  ``dmin`` (the minimum distance between two fresh vehicles, m);
- ``x``, ``y``, ``z`` ENU position, m (0.1 m); ``course`` degrees from north, clockwise;
  ``speed`` m/s;
- ``informed``, ``fresh``, ``member`` (flies the law: a node of the sensing graph),
  ``commanded`` (its setpoints reach it), ``obstacle`` (fresh but not flying the law),
  ``rejoining``: booleans;
- ``mode``, ``control`` (authority state), ``why``, ``link_age_s``, ``input_hz``,
  ``bank_deg``, ``airspeed_cmd_mps``, ``degree``: what the status table shows;
- ``edges`` the sensing graph of the members as index pairs ``[i, j]`` into the columns:
  :func:`swarm_guidance.graph.neighbour_pairs` on the members' positions, the very graph the
  law forms.

Anything a record does not hold is ``null``; so is every non-finite number (JSON has no NaN).
These are pure functions of arrays: the live server and the recorded runs both use them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_guidance import graph

Array = NDArray[np.float64]

#: Standard gravity, m/s^2 (the coordinated-turn bank of a recorded run: atan(u r / g)).
G = 9.80665


def column(x: Any, digits: int = 1) -> list[float | None]:
    """``x`` (n,) as a list of rounded floats, ``None`` where not finite."""
    a = np.asarray(x, dtype=np.float64)
    r = np.round(a, digits)
    return [float(v) if math.isfinite(v) else None for v in r.tolist()]


def flags(x: Any) -> list[bool]:
    return [bool(v) for v in np.asarray(x, dtype=bool).tolist()]


def min_pair_distance(R: Array) -> float:
    """The smallest distance between two of the positions ``R`` (m, 3), m; NaN for m < 2."""
    R = R[np.isfinite(R).all(axis=1)]
    if R.shape[0] < 2:
        return math.nan
    if R.shape[0] <= 200:
        d = R[:, None, :] - R[None, :, :]
        dist = np.einsum("ijk,ijk->ij", d, d)
        np.fill_diagonal(dist, np.inf)
        return float(np.sqrt(dist.min()))
    from scipy.spatial import cKDTree

    dd, _ = cKDTree(R).query(R, k=2)
    return float(dd[:, 1].min())


def sensing_edges(R: Array, member: NDArray[np.bool_], sensing_range_m: float | None) -> Any:
    """(e, 2) index pairs (i < j) into ``R`` of the members within the sensing range of each
    other: the law's graph (:func:`graph.neighbour_pairs`) on the members; none without a
    range."""
    idx = np.flatnonzero(member & np.isfinite(R).all(axis=1))
    if sensing_range_m is None or idx.size < 2:
        return np.zeros((0, 2), dtype=np.intp)
    pairs = graph.neighbour_pairs(R[idx], float(sensing_range_m))
    return idx[pairs]


def frame(
    *,
    t: float,
    ids: Sequence[int],
    R: Array,
    T: Array,
    u: Array,
    informed: NDArray[np.bool_],
    waypoint: int,
    lambda2: float,
    V: float,
    sensing_range_m: float | None,
    fresh: NDArray[np.bool_] | None = None,
    member: NDArray[np.bool_] | None = None,
    commanded: NDArray[np.bool_] | None = None,
    obstacle: NDArray[np.bool_] | None = None,
    rejoining: NDArray[np.bool_] | None = None,
    mode: Sequence[str] | None = None,
    control: Sequence[str] | None = None,
    why: Sequence[str] | None = None,
    link_age_s: Array | None = None,
    input_hz: Array | None = None,
    bank_deg: Array | None = None,
    airspeed_cmd_mps: Array | None = None,
    events: Sequence[str] = (),
) -> dict[str, Any]:
    """One frame (see the module docstring). R, T (n, 3) ENU; u (n,) m/s; the masks (n,)
    default to every vehicle fresh, a member and commanded (a kinematic run)."""
    n = R.shape[0]
    ones = np.ones(n, dtype=bool)
    fresh = ones if fresh is None else np.asarray(fresh, dtype=bool)
    member = fresh if member is None else np.asarray(member, dtype=bool)
    edges = sensing_edges(R, member, sensing_range_m)
    degree = np.bincount(edges.ravel(), minlength=n) if edges.size else np.zeros(n, dtype=int)
    course = np.degrees(np.arctan2(T[:, 0], T[:, 1])) % 360.0
    live = fresh & np.isfinite(R).all(axis=1)

    def opt(x: Any, fn: Any, *a: Any) -> Any:
        return None if x is None else fn(x, *a)

    return {
        "t": round(float(t), 3),
        "ids": [int(s) for s in ids],
        "waypoint": int(waypoint),
        "lambda2": column([lambda2], 4)[0],
        "V": column([V], 3)[0],
        "dmin": column([min_pair_distance(R[live])], 2)[0],
        "x": column(R[:, 0]),
        "y": column(R[:, 1]),
        "z": column(R[:, 2]),
        "course": column(course),
        "speed": column(u, 2),
        "informed": flags(informed),
        "fresh": flags(fresh),
        "member": flags(member),
        "commanded": opt(commanded, flags),
        "obstacle": opt(obstacle, flags),
        "rejoining": opt(rejoining, flags),
        "mode": None if mode is None else [str(m) for m in mode],
        "control": None if control is None else [str(c) for c in control],
        "why": None if why is None else [str(w) for w in why],
        "link_age_s": opt(link_age_s, column, 2),
        "input_hz": opt(input_hz, column, 1),
        "bank_deg": opt(bank_deg, column, 1),
        "airspeed_cmd_mps": opt(airspeed_cmd_mps, column, 2),
        "degree": [int(d) for d in degree.tolist()],
        "edges": edges.tolist(),
        "events": list(events),
    }


def frame_from_record(rec: Any, sensing_range_m: float | None, informed_ids: frozenset[int],
                      events: Sequence[str] = ()) -> dict[str, Any]:  # fmt: skip
    """The frame of a :class:`swarm_guidance.service.service.TickRecord`: run time, the
    service's estimate of every vehicle (dead-reckoned where stale), the commands it sent."""
    st = rec.state
    return frame(
        t=rec.run_s, ids=rec.ids, R=st.R, T=st.T, u=st.u,
        informed=np.array([s in informed_ids for s in rec.ids], dtype=bool),
        waypoint=rec.waypoint_index, lambda2=rec.lambda2, V=rec.V,
        sensing_range_m=sensing_range_m, fresh=rec.active,
        member=rec.member if rec.member is not None else rec.active,
        commanded=rec.commanded, obstacle=rec.obstacle, rejoining=rec.rejoining,
        mode=rec.modes, control=rec.control or None, why=rec.why or None,
        link_age_s=rec.link_age_s, input_hz=rec.input_hz,
        bank_deg=np.degrees(rec.bank_rad), airspeed_cmd_mps=rec.airspeed_cmd_mps,
        events=events,
    )  # fmt: skip


def implied_bank_deg(u: Array, r: Array) -> Array:
    """The coordinated-turn bank of a yaw rate ``r`` at speed ``u``, deg: atan(u r / g)."""
    return np.degrees(np.arctan(u * r / G))
