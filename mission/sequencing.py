"""Waypoint sequencing shared by the simulator and the guidance service (docs/design/law.md §8).

The swarm switches to the next waypoint when the informed agent closest to the current one
is within the switch radius of it. After the last waypoint the index stays on it, so the
informed agents keep circling it.

Rules (``SWITCH_RULES``):

- ``sphere``: the thesis's rule, within the radius in 3D (the kinematic reference runs).
- ``horizontal``: within the radius, altitude ignored.
- ``pass``: within the horizontal radius, or past the line through the waypoint perpendicular
  to the leg (from the leg's start to the waypoint), as ArduPlane counts a waypoint: an
  aircraft whose turn radius exceeds the switch radius still counts it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

SWITCH_RULES = ("sphere", "horizontal", "pass")


def advance_waypoint(
    index: int,
    positions_m: NDArray[np.float64],
    informed: NDArray[np.bool_],
    waypoints_m: NDArray[np.float64],
    switch_radius_m: float,
    active: NDArray[np.bool_] | None = None,
    rule: str = "sphere",
    leg_start_m: NDArray[np.float64] | None = None,
) -> int:
    """Return the waypoint index after applying the switching rule once.

    positions_m: (n_agents, 3) ENU; informed: (n_agents,) bool; waypoints_m: (n_waypoints, 3).
    active: optional (n_agents,) bool; agents not active (a stale link) are not considered.
    rule: one of SWITCH_RULES; leg_start_m: (3,) where the current leg began (``pass`` only;
    by default the previous waypoint, and for the first one the rule falls back to the radius).
    The rule is applied once per call: at most one switch per call.
    """
    if rule not in SWITCH_RULES:
        raise ValueError(f"unknown switch rule {rule!r}; expected one of {SWITCH_RULES}")
    n_waypoints = waypoints_m.shape[0]
    if index >= n_waypoints - 1:
        return index
    return index + 1 if reached(index, positions_m, informed, waypoints_m, switch_radius_m,
                                 active, rule, leg_start_m) else index  # fmt: skip


def reached(
    index: int,
    positions_m: NDArray[np.float64],
    informed: NDArray[np.bool_],
    waypoints_m: NDArray[np.float64],
    switch_radius_m: float,
    active: NDArray[np.bool_] | None = None,
    rule: str = "sphere",
    leg_start_m: NDArray[np.float64] | None = None,
) -> bool:
    """Whether the informed agents have reached waypoint ``index`` by ``rule`` (see
    :func:`advance_waypoint`)."""
    mask = informed if active is None else informed & active
    if not np.any(mask):
        return False
    d = positions_m[mask] - waypoints_m[index]
    if rule != "sphere":
        d = d[:, :2]
    nearest_sq = float(np.min(np.einsum("ij,ij->i", d, d)))
    if nearest_sq <= switch_radius_m * switch_radius_m:
        return True
    if rule != "pass":
        return False
    start = leg_start_m if leg_start_m is not None else (
        waypoints_m[index - 1] if index > 0 else None
    )  # fmt: skip
    if start is None:
        return False
    leg = (waypoints_m[index] - start)[:2]
    if float(leg @ leg) < 1e-12:
        return False
    return bool(np.any(d @ leg > 0.0))  # beyond the line through the waypoint
