"""What the autopilots themselves reported during a `serve` run, read back from its tlog.

The service's records hold its own estimate (dead-reckoned, extrapolated); this reads the
autopilots' own reports from ``service.tlog`` instead: each vehicle's GLOBAL_POSITION_INT on
a common time grid (the minimum pair distance between aircraft as they reported themselves),
its HEARTBEAT modes (how long it spent in each), the rate its position reports arrived at over
time, its altitude band, its lowest airspeed (VFR_HUD) and, given the mission's waypoints, how
close it came to each. ``swarm-guidance flight-report RUN_DIR`` prints it; ``--autopilot px4``
reads PX4's custom modes (OFFBOARD, AUTO.LOITER, ...) instead of ArduPlane's.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pymap3d

os.environ.setdefault("MAVLINK20", "1")


@dataclass
class VehicleReport:
    system_id: int
    mode_s: dict[str, float] = field(default_factory=dict)  # seconds in each mode
    rate_hz: list[tuple[float, float]] = field(default_factory=list)  # (t, reports per s)
    altitude_band_m: tuple[float, float] = (math.nan, math.nan)  # above the origin
    reports: int = 0
    min_airspeed_mps: float = math.nan  # VFR_HUD
    #: Per waypoint: (closest horizontal distance m, altitude error there m, closest 3D m).
    waypoints: list[tuple[float, float, float]] = field(default_factory=list)


@dataclass
class FlightReport:
    vehicles: dict[int, VehicleReport]
    min_pair_distance_m: float
    min_pair: tuple[int, int] | None
    duration_s: float

    def lines(self) -> list[str]:
        out = [f"minimum pair distance (autopilots' own positions): "
               f"{self.min_pair_distance_m:.1f} m between {self.min_pair}",
               f"duration of the log: {self.duration_s:.1f} s"]  # fmt: skip
        for sid, v in sorted(self.vehicles.items()):
            modes = ", ".join(f"{m} {s:.1f} s" for m, s in sorted(v.mode_s.items()))
            rates = [r for _, r in v.rate_hz]
            rate = (f"{min(rates):.1f}..{np.median(rates):.1f}..{max(rates):.1f} Hz "
                    "(min, median, max per 5 s)" if rates else "none")  # fmt: skip
            lo, hi = v.altitude_band_m
            air = v.min_airspeed_mps
            out.append(f"vehicle {sid}: {modes}; position reports {rate}; altitude "
                       f"{lo:.1f}..{hi:.1f} m; airspeed at least {air:.2f} m/s")  # fmt: skip
            for k, (dh, dz, d3) in enumerate(v.waypoints):
                out.append(f"  waypoint {k + 1}: closest {dh:.1f} m horizontally, altitude "
                           f"{dz:+.1f} m off there; closest in 3D {d3:.1f} m")  # fmt: skip
        return out


def read_report(
    tlog: str | Path,
    origin: tuple[float, float, float],
    mode_name: dict[int, str] | Callable[[int], str] | None = None,
    window_s: float = 5.0,
    only_in: str | None = None,
    waypoints_m: np.ndarray | None = None,
) -> FlightReport:
    """The report of one tlog. origin: (lat, lon, alt AMSL) of the local frame; mode_name:
    custom mode number -> name, a dict or a function (ArduPlane's names by default); only_in:
    if given, the altitude band, airspeed and distances count only while the vehicle is in that
    mode (e.g. "GUIDED", "OFFBOARD"); waypoints_m: (m, 3) ENU about ``origin``, for the closest
    approach of each vehicle to each."""
    from pymavlink import mavutil

    from swarm_guidance.service.adapters.ardupilot import MODES

    table = MODES if mode_name is None else mode_name
    if callable(table):
        name_of = table
    else:
        names = table

        def name_of(mode: int) -> str:
            return names.get(mode, str(mode))

    conn = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    pos: dict[int, list[tuple[float, float, float, float]]] = {}
    hud: dict[int, list[tuple[float, float]]] = {}
    hb: dict[int, list[tuple[float, str]]] = {}
    t_first = math.inf
    t_last = -math.inf
    while True:
        m = conn.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT", "VFR_HUD"])
        if m is None:
            break
        sid = m.get_srcSystem()
        if m.get_srcComponent() != 1 or sid == 255:
            continue  # the autopilots only (not the service's own messages)
        t = float(m._timestamp)
        t_first, t_last = min(t_first, t), max(t_last, t)
        if m.get_type() == "HEARTBEAT":
            hb.setdefault(sid, []).append((t, name_of(int(m.custom_mode))))
        elif m.get_type() == "VFR_HUD":
            hud.setdefault(sid, []).append((t, float(m.airspeed)))
        elif m.lat != 0 or m.lon != 0:
            e, n, u = pymap3d.geodetic2enu(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, *origin)
            pos.setdefault(sid, []).append((t, float(e), float(n), float(u)))
    vehicles: dict[int, VehicleReport] = {}
    for sid in sorted(set(pos) | set(hb) | set(hud)):
        v = vehicles[sid] = VehicleReport(sid)
        beats = hb.get(sid, [])
        for (t0, mode), (t1, _) in zip(beats, [*beats[1:], (t_last, "")], strict=True):
            v.mode_s[mode] = v.mode_s.get(mode, 0.0) + (t1 - t0)
        p = np.array(pos.get(sid, []), dtype=float).reshape(-1, 4)
        v.reports = len(p)
        if len(p):
            edges = np.arange(p[0, 0], p[-1, 0] + window_s, window_s)
            counts, _ = np.histogram(p[:, 0], edges)
            v.rate_hz = [(float(a - t_first), float(c / window_s))
                         for a, c in zip(edges[:-1], counts, strict=True)][:-1] or []  # fmt: skip
            keep = _in_mode(p[:, 0], beats, only_in)
            if keep.any():
                v.altitude_band_m = (float(p[keep, 3].min()), float(p[keep, 3].max()))
                for w in np.zeros((0, 3)) if waypoints_m is None else np.asarray(waypoints_m):
                    q = p[keep]
                    dh = np.hypot(q[:, 1] - w[0], q[:, 2] - w[1])
                    k = int(np.argmin(dh))
                    d3 = float(np.sqrt(dh**2 + (q[:, 3] - w[2]) ** 2).min())
                    v.waypoints.append((float(dh[k]), float(q[k, 3] - w[2]), d3))
        air = np.array(hud.get(sid, []), dtype=float).reshape(-1, 2)
        air = air[_in_mode(air[:, 0], beats, only_in)] if len(air) else air
        if len(air):
            v.min_airspeed_mps = float(air[:, 1].min())
    # pair distances on a common 0.2 s grid, each vehicle interpolated between its own reports
    grid = np.arange(t_first, t_last, 0.2) if math.isfinite(t_first) else np.zeros(0)
    tracks = {}
    for sid, rows in pos.items():
        p = np.array(rows)
        ok = (grid >= p[0, 0]) & (grid <= p[-1, 0]) & _in_mode(grid, hb.get(sid, []), only_in)
        xyz = np.stack([np.interp(grid, p[:, 0], p[:, k]) for k in (1, 2, 3)], axis=1)
        xyz[~ok] = np.nan
        tracks[sid] = xyz
    best, pair = math.inf, None
    ids = sorted(tracks)
    for a_i, a in enumerate(ids):
        for b in ids[a_i + 1 :]:
            d = np.linalg.norm(tracks[a] - tracks[b], axis=1)
            if np.isfinite(d).any() and float(np.nanmin(d)) < best:
                best, pair = float(np.nanmin(d)), (a, b)
    dur = t_last - t_first if math.isfinite(t_first) else 0.0
    return FlightReport(vehicles, best, pair, dur)


def _in_mode(t: np.ndarray, beats: list[tuple[float, str]], mode: str | None) -> np.ndarray:
    """(len(t),) bool: whether the vehicle was in ``mode`` at each time (all True if None)."""
    if mode is None:
        return np.ones(len(t), dtype=bool)
    if not beats:
        return np.zeros(len(t), dtype=bool)
    bt = np.array([b[0] for b in beats])
    k = np.searchsorted(bt, t, side="right") - 1
    names = np.array([b[1] for b in beats])
    return (k >= 0) & (names[np.maximum(k, 0)] == mode)
