"""What the aircraft of one flown run did, set by set, and what the first lost follower did.

``python -m bench.flown.tracks RUN.npz [--agent N] [--every S] [--until S]`` reads the tracks
that ``bench.flown.ablation --tracks`` saves (``RUN`` = ``matched``, ``matched-no-pitch`` or
another kinematic variant: simulates it instead, airspeed = u and no throttle) and prints,
every ``--every`` seconds:

- per set (agents 1-15, 16-30, 31-45 of 3d-run2): mean true airspeed, mean airspeed command,
  mean climb rate, mean throttle, and the horizontal distance between the sets' centroids;
- for one follower (``--agent``; default the first left without a neighbour): its nearest
  neighbour and degree (true positions), airspeed commanded and flown, climb, throttle, bank
  commanded and flown.

docs/flown-gap.md quotes these tables.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from bench.flown.ablation import INNER_RING, SET_SIZE

R_SEN_M = 150.0


def _nearest(p: np.ndarray, i: int) -> tuple[float, int, int]:
    d = np.linalg.norm(p - p[i], axis=1)
    d[i] = np.inf
    j = int(np.argmin(d))
    return float(d[j]), j + 1, int(np.sum(d <= R_SEN_M))


def first_alone(t: np.ndarray, pos: np.ndarray, informed: np.ndarray) -> int | None:
    """Index of the first follower left without a neighbour after 1 s (None: none was)."""
    for k in np.flatnonzero(t >= 1.0):
        p = pos[k]
        d = np.linalg.norm(p[:, None] - p[None], axis=2)
        alone = np.flatnonzero(((d <= R_SEN_M).sum(axis=1) == 1) & ~informed)
        if alone.size:
            return int(alone[0])
    return None


def _kinematic(name: str, duration_s: float) -> dict[str, np.ndarray]:
    """A kinematic variant of bench.flown.ablation, as tracks: u stands for the airspeed
    flown and commanded, the law's own commands for bank; no throttle (NaN)."""
    from dataclasses import replace

    from bench.flown.ablation import BY_NAME, SCENARIO
    from flight_sim.sim import FlightSim
    from swarm_guidance.gap import matched
    from swarm_guidance.runner import run
    from swarm_guidance.scenario import load_scenario
    from swarm_guidance.service.fly import FlyOptions

    v = BY_NAME[name]
    if not v.kinematic:
        raise SystemExit(f"{name} is a flight: give its tracks (.npz)")
    sc = load_scenario(SCENARIO)
    sc = v.scenario(sc) if v.scenario is not None else sc
    opts = FlyOptions()
    msc = matched(sc, opts.limits, FlightSim(0, aircraft=opts.aircraft).gains.cruise_mps)
    tr = run(replace(msc), duration=duration_s).trajectory
    nan = np.full_like(tr.u, np.nan)
    return {"t": tr.t, "pos": tr.R, "vel": tr.T * tr.u[:, :, None], "air": tr.u,
            "throttle": nan, "air_cmd": tr.u, "roll": nan, "bank_cmd": nan, "r": tr.r, "q": tr.q,
            "informed": sc.informed}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.flown.tracks", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("run", type=Path, help="tracks (.npz) or a kinematic variant's name")
    ap.add_argument("--agent", type=int, default=None, help="1-based agent (default: first alone)")
    ap.add_argument("--every", type=float, default=2.5)
    ap.add_argument("--until", type=float, default=30.0)
    a = ap.parse_args(argv)
    d = _kinematic(str(a.run), a.until) if a.run.suffix != ".npz" else dict(np.load(a.run))
    t, pos, vel, air, thr = d["t"], d["pos"], d["vel"], d["air"], d["throttle"]
    cmd, roll, bank, q = d["air_cmd"], d["roll"], d["bank_cmd"], d["q"]
    r = d["r"] if "r" in d else np.full_like(q, np.nan)  # tracks saved before r was
    informed = d["informed"]
    n = pos.shape[1]
    sets = np.arange(n) // SET_SIZE
    n_sets = int(sets.max()) + 1
    rows = [k for k in range(len(t)) if t[k] <= a.until + 1e-9]
    picks, last = [], -math.inf
    for k in rows:
        if t[k] - last >= a.every - 1e-9:
            picks.append(k)
            last = t[k]
    print(f"# {a.run.name}: per set (airspeed flown / commanded m/s, climb m/s, throttle)")
    print("| t (s) | " + " | ".join(f"set {s}" for s in range(n_sets))
          + " | horizontal centroid distance 0-1 / 1-2 / 0-2 (m) |")  # fmt: skip
    print("|---|" + "---|" * (n_sets + 1))
    for k in picks:
        cells = []
        for s in range(n_sets):
            m = sets == s
            c = np.nanmean(cmd[k, m]) if np.isfinite(cmd[k, m]).any() else math.nan
            cells.append(f"{air[k, m].mean():.1f} / {c:.1f}, {vel[k, m, 2].mean():+.1f}, "
                         f"{thr[k, m].mean():.2f}")  # fmt: skip
        cen = np.array([pos[k, sets == s, :2].mean(axis=0) for s in range(n_sets)])
        hd = [np.linalg.norm(cen[i] - cen[j]) for i, j in ((0, 1), (1, 2), (0, 2))]
        print(f"| {t[k]:.1f} | " + " | ".join(cells) + " | "
              + " / ".join(f"{x:.0f}" for x in hd) + " |")  # fmt: skip
    i = a.agent - 1 if a.agent is not None else first_alone(t, pos, informed)
    if i is None:
        print("\nno follower was left without a neighbour")
        return 0
    ring = "inner" if i % SET_SIZE < INNER_RING else "outer"
    print(f"\n# agent {i + 1}: set {i // SET_SIZE}, {ring} ring, "
          f"{'informed' if informed[i] else 'follower'}")  # fmt: skip
    print("| t (s) | nearest (m, agent) | degree | below the centroid (m) | course / swarm's "
          "(deg) | airspeed flown / commanded (m/s) | climb (m/s) | flight path (deg) | r, q asked "
          "(rad/s) | throttle | bank flown / commanded (deg) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for k in picks:
        dn, j, deg = _nearest(pos[k], i)
        v = vel[k]
        course = math.degrees(math.atan2(v[i, 0], v[i, 1])) % 360
        swarm = math.degrees(math.atan2(v[:, 0].mean(), v[:, 1].mean())) % 360
        below = pos[k, :, 2].mean() - pos[k, i, 2]
        gamma = math.degrees(math.asin(max(-1.0, min(1.0, v[i, 2] / max(np.linalg.norm(v[i]),
                                                                      1e-9)))))  # fmt: skip
        print(f"| {t[k]:.1f} | {dn:.0f} ({j}) | {deg} | {below:.0f} | {course:.0f} / {swarm:.0f} "
              f"| {air[k, i]:.1f} / {cmd[k, i]:.1f} | {vel[k, i, 2]:+.1f} | {gamma:+.0f} | "
              f"{r[k, i]:+.2f}, {q[k, i]:+.2f} | {thr[k, i]:.2f} | "
              f"{math.degrees(roll[k, i]):+.0f} / {math.degrees(bank[k, i]):+.0f} |")  # fmt: skip
    span = (t > 1.0) & (t <= a.until + 1e-9)  # the first second: vehicles being taken
    e_bank = np.degrees(np.abs(roll[span, i] - bank[span, i]))
    e_air = np.abs(air[span, i] - cmd[span, i])
    if np.isfinite(e_bank).any():
        lo, hi = np.degrees(np.nanmin(bank[span, i])), np.degrees(np.nanmax(bank[span, i]))
        print(f"\nfrom 1 s to {a.until:g} s: bank commanded {lo:+.0f} to {hi:+.0f} deg, flown "
              f"within {np.nanmedian(e_bank):.1f} deg (median), "
              f"{np.nanpercentile(e_bank, 95):.1f} "
              f"(95 %), {np.nanmax(e_bank):.1f} (max); airspeed within "
              f"{np.nanmedian(e_air):.2f} / {np.nanpercentile(e_air, 95):.2f} / "
              f"{np.nanmax(e_air):.2f} m/s")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
