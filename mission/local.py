"""The swarm's waypoint sequence in the controller's local ENU frame, and back.

The swarm flies the mission's NAV_WAYPOINT items in order (docs/design/law.md §8); other items
(loiter, speed changes, ...) are kept in the mission but are not part of the sequence.
Altitudes: frames GLOBAL / GLOBAL_INT are AMSL, GLOBAL_RELATIVE_ALT(_INT) are above the home
position; the ENU z is then taken about the origin's altitude. Terrain-relative frames need a
terrain model and are refused with a clear error.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mission.errors import MissionFileError, MissionWarning, Problem
from mission.frames import geodetic_to_local, local_to_geodetic
from mission.io import read_mission
from mission.model import (
    AMSL_FRAMES,
    RELATIVE_FRAMES,
    TERRAIN_FRAMES,
    Command,
    Frame,
    GeoPoint,
    Mission,
    MissionItem,
    frame_name,
)


@dataclass(frozen=True, eq=False)
class LocalWaypoints:
    """The waypoint sequence of a mission in local ENU coordinates.

    enu_m: (n_waypoints, 3) float64, read-only; x east, y north, z up, metres about origin.
    origin: (lat_deg, lon_deg, alt_m AMSL) of the ENU origin.
    source: the mission file read.
    item_indices: for each waypoint, its index in the mission's item list.
    """

    enu_m: NDArray[np.float64]
    origin: tuple[float, float, float]
    source: Path
    item_indices: tuple[int, ...] = ()


def local_waypoints(
    mission: Mission, origin: Sequence[float] | None = None
) -> tuple[NDArray[np.float64], tuple[float, float, float], tuple[int, ...]]:
    """ENU positions (n, 3) of a mission's NAV_WAYPOINT items about `origin` (default: home).

    Returns (enu_m, origin, item_indices). Raises MissionFileError if there is no waypoint,
    no origin, or a waypoint's altitude cannot be resolved (terrain frame, no home).
    """
    file = mission.source or "<memory>"
    indices = tuple(
        i for i, item in enumerate(mission.items) if item.command == Command.NAV_WAYPOINT
    )
    problems: list[Problem] = []
    if not indices:
        kinds = sorted({item.name for item in mission.items})
        problems.append(
            Problem(file, "mission", "items",
                    "expected at least one NAV_WAYPOINT (command 16) for the swarm to fly, "
                    f"found none (items: {', '.join(kinds) or 'none'})")
        )
    if origin is None:
        if mission.home is None:
            problems.append(Problem(file, "mission", "origin",
                                    "expected an origin or a home position, found neither"))
            raise MissionFileError(problems)
        origin_t = (mission.home.lat_deg, mission.home.lon_deg, mission.home.alt_m)
    else:
        values = tuple(float(v) for v in origin)
        if len(values) != 3 or not all(math.isfinite(v) for v in values) \
                or abs(values[0]) > 90 or abs(values[1]) > 180:
            problems.append(Problem(file, "origin", "origin",
                                    "expected [latitude deg, longitude deg, altitude m], "
                                    f"found {list(origin)!r}"))
            raise MissionFileError(problems)
        origin_t = (values[0], values[1], values[2])

    lats, lons, alts = [], [], []
    for i in indices:
        item = mission.items[i]
        alt = _altitude_amsl(item, mission.home, file, mission.location(i), problems)
        lats.append(item.latitude_deg)
        lons.append(item.longitude_deg)
        alts.append(alt)
    if problems:
        raise MissionFileError(problems)
    enu = geodetic_to_local(np.array(lats), np.array(lons), np.array(alts), origin_t)
    enu = enu.reshape(len(indices), 3)
    enu.setflags(write=False)
    return enu, origin_t, indices


def _altitude_amsl(
    item: MissionItem, home: GeoPoint | None, file: str, where: str, problems: list[Problem]
) -> float:
    if item.frame in AMSL_FRAMES:
        return item.altitude_m
    if item.frame in RELATIVE_FRAMES:
        if home is None:
            problems.append(Problem(file, where, "frame",
                                    "expected a home position for an altitude relative to home "
                                    f"(frame {item.frame}), found none"))
            return math.nan
        return home.alt_m + item.altitude_m
    if item.frame in TERRAIN_FRAMES:
        message = (f"terrain-relative altitude (frame {item.frame}, {frame_name(item.frame)}) "
                   "is not supported: expected frame 0/5 (AMSL) or 3/6 (relative to home)")
    else:
        message = (f"expected frame 0/5 (AMSL) or 3/6 (relative to home), found {item.frame} "
                   f"({frame_name(item.frame)})")
    problems.append(Problem(file, where, "frame", message))
    return math.nan


def load_local_waypoints(
    path: str | Path, origin: tuple[float, float, float] | None = None
) -> LocalWaypoints:
    """Read a .plan or WPL 110 file and return its NAV_WAYPOINT sequence in local ENU.

    origin: (lat_deg, lon_deg, alt_m AMSL); default the plan's home (WPL index 0).
    Items kept but not flown because their command is unknown are reported as MissionWarning.
    Raises MissionFileError on a malformed file or when no waypoint can be flown.
    """
    mission = read_mission(path)
    for note in mission.notes:
        warnings.warn(MissionWarning(str(note)), stacklevel=2)
    enu, origin_t, indices = local_waypoints(mission, origin)
    return LocalWaypoints(enu_m=enu, origin=origin_t, source=Path(path), item_indices=indices)


def waypoints_mission(
    enu_m: ArrayLike,
    home: GeoPoint | Sequence[float],
    origin: Sequence[float] | None = None,
    frame: int = Frame.GLOBAL_RELATIVE_ALT,
    acceptance_radius_m: float = 20.0,
) -> Mission:
    """A mission of NAV_WAYPOINTs at the given ENU positions (n, 3) about `origin` (default:
    home). Altitudes are written relative to home (frame 3) or AMSL (frame 0); acceptance
    radius (param2) defaults to the swarm's 20 m switch radius."""
    home_p = GeoPoint(*(float(v) for v in home))
    origin_t = tuple(origin) if origin is not None else tuple(home_p)
    enu = np.asarray(enu_m, dtype=np.float64).reshape(-1, 3)
    lat, lon, alt = local_to_geodetic(enu, origin_t)
    if frame in RELATIVE_FRAMES:
        alt = alt - home_p.alt_m
    elif frame not in AMSL_FRAMES:
        raise ValueError(f"frame: expected 0, 3, 5 or 6, found {frame}")
    items = tuple(
        MissionItem(Command.NAV_WAYPOINT, frame,
                    (0.0, acceptance_radius_m, 0.0, math.nan, float(a), float(b), float(c)))
        for a, b, c in zip(lat, lon, alt, strict=True)
    )
    return Mission(items=items, home=home_p)
