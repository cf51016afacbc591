"""`swarm-guidance reproduce --flown`: the gap between the kinematic swarm and the flown one.

For every reference run, three columns side by side:

- **kinematic**: the thesis's law and limits (the reference run);
- **matched**: the same law in the kinematic simulator with the aircraft's limits — its cruise
  speed (raised to what it can fly), Ua, Ur, Uq from its vehicle limits
  (:meth:`VehicleLimits.law_limits`) and clipping after the sum — so that what separates
  *matched* from *flown* is the flight-control level itself, not the limits;
- **flown**: JSBSim aircraft through the guidance service over MAVLink (``fly``).

Each column gives λ2 over time and its minimum, cohesion in both readings (every pair closer at
the end than at the start; and, as the thesis reads it off its statistics, the largest pair
distance at the end below its value at the start), the minimum distance, the final mean pair
distance, waypoint and consensus times, control usage against the limits and the criteria
verdicts; figures overlay the three.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from swarm_guidance.evaluation import Tolerances, evaluate, pair_stats
from swarm_guidance.params import ControllerParams
from swarm_guidance.runner import run
from swarm_guidance.scenario import Scenario, load_scenario
from swarm_guidance.simulate import Trajectory

COLUMNS = ("kinematic", "matched", "flown")


def matched(sc: Scenario, limits: Any, aircraft_cruise_mps: float) -> Scenario:
    """``sc`` with the aircraft's limits: its cruise speed (as ``fly`` flies it), the law's
    Ua, Ur, Uq from the vehicle limits at that speed, and post saturation."""
    from swarm_guidance.service.fly import flyable

    sc = flyable(sc, limits, aircraft_cruise_mps)
    ag = sc.params.agent
    ua, ur, uq = limits.law_limits(ag.cruise_speed)
    agent = replace(ag, max_accel=min(ag.max_accel, ua), max_yaw_rate=min(ag.max_yaw_rate, ur),
                    max_pitch_rate=min(ag.max_pitch_rate, uq))  # fmt: skip
    sat = sc.params.saturation
    if sat.scheme == "none":
        sat = replace(sat, scheme="post")
    return replace(sc, name=f"{sc.name}-matched",
                   params=replace(sc.params, agent=agent, saturation=sat))  # fmt: skip


@dataclass(frozen=True)
class Column:
    """The figures of one run of one column."""

    lambda2_min: float
    lambda2_end: float
    cohesion_pairs: float  # max over pairs of r_ij(end) / r_ij(0): cohesive below 1
    cohesion_stats: float  # max r_ij(end) / max r_ij(0)
    min_distance_m: float
    mean_pair_end_m: float
    waypoint_times: list[float]
    heading_consensus_s: float  # from when max |T_j·N_i| < δh holds to the end (NaN: never)
    heading_end: float
    usage: tuple[float, float, float]  # max |a| / Ua, |r| / Ur, |q| / Uq
    verdicts: str  # criteria 1-10: P pass, F fail, - not applicable
    wall_s: float
    sim_s: float


def _settle_time(t: np.ndarray, ok: np.ndarray) -> float:
    """The first time from which ``ok`` holds to the end (NaN if it does not at the end)."""
    if not ok.size or not ok[-1]:
        return math.nan
    bad = np.flatnonzero(~ok)
    return float(t[0] if not bad.size else t[min(bad[-1] + 1, t.size - 1)])


def column(traj: Trajectory, params: ControllerParams, wall_s: float,
           skip_s: float = 1.0) -> Column:  # fmt: skip
    """The figures of one trajectory; λ2's minimum is taken after ``skip_s`` (a flown run's
    vehicles are still being taken in its first second)."""
    crit = evaluate(traj, params)
    ps = pair_stats(traj)
    n = traj.R.shape[1]
    i, j = np.triu_indices(n, k=1)
    d0 = np.linalg.norm(traj.R[0][i] - traj.R[0][j], axis=1)
    d1 = np.linalg.norm(traj.R[-1][i] - traj.R[-1][j], axis=1)
    tol = Tolerances()
    later = traj.t >= min(skip_s, traj.t[-1])
    ag = params.agent
    lim = (ag.max_accel, ag.max_yaw_rate, ag.max_pitch_rate)
    usage = tuple(float(np.abs(x).max()) / u if u > 0 else math.nan
                  for x, u in zip((traj.a, traj.r, traj.q), lim, strict=True))  # fmt: skip
    verdicts = "".join("-" if c.passed is None else ("P" if c.passed else "F") for c in crit)
    return Column(
        lambda2_min=float(traj.lambda2[later].min()), lambda2_end=float(traj.lambda2[-1]),
        cohesion_pairs=float(np.max(d1 / d0)) if d0.size else 0.0,
        cohesion_stats=float(d1.max() / d0.max()) if d0.size else 0.0,
        min_distance_m=float(crit[0].value), mean_pair_end_m=float(d1.mean()) if d1.size else 0.0,
        waypoint_times=[float(x) for x in traj.waypoint_times],
        heading_consensus_s=_settle_time(traj.t, ps.heading[2] < tol.heading),
        heading_end=float(ps.heading[2][-1]), usage=usage,  # type: ignore[arg-type]
        verdicts=verdicts, wall_s=wall_s, sim_s=float(traj.t[-1]),
    )  # fmt: skip


def _fmt(x: float, unit: str = "", nd: int = 2) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}{unit}"


def _table(name: str, cols: dict[str, Column]) -> list[str]:
    rows = [f"### {name}", "", "| | " + " | ".join(cols) + " |",
            "|---|" + "---|" * len(cols)]  # fmt: skip

    def row(label: str, f: Any) -> None:
        rows.append(f"| {label} | " + " | ".join(f(c) for c in cols.values()) + " |")

    row("λ2 min (after 1 s) / end", lambda c: f"{c.lambda2_min:.2f} / {c.lambda2_end:.2f}")
    row("cohesion, per pair (max r_end/r_0)", lambda c: _fmt(c.cohesion_pairs))
    row("cohesion, statistics (max r_end / max r_0)", lambda c: _fmt(c.cohesion_stats))
    row("minimum distance", lambda c: _fmt(c.min_distance_m, " m", 1))
    row("mean pair distance at the end", lambda c: _fmt(c.mean_pair_end_m, " m", 1))
    row("waypoint times", lambda c: ", ".join(_fmt(t, " s", 1) for t in c.waypoint_times))
    row("heading consensus from", lambda c: _fmt(c.heading_consensus_s, " s", 1))
    row("heading max \\|T_j·N_i\\| at the end", lambda c: _fmt(c.heading_end, "", 3))
    row("control usage max \\|a\\|/Ua, \\|r\\|/Ur, \\|q\\|/Uq",
        lambda c: ", ".join(_fmt(u) for u in c.usage))  # fmt: skip
    row("criteria 1-10", lambda c: f"`{c.verdicts}`")
    row("wall time (real-time factor)",
        lambda c: f"{c.wall_s:.1f} s ({c.sim_s / max(c.wall_s, 1e-9):.1f}x)")  # fmt: skip
    return rows


def _figure(name: str, trajs: dict[str, Trajectory], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for label, tr in trajs.items():
        ax1.plot(tr.t, tr.lambda2, label=label)
        ax2.plot(tr.t, pair_stats(tr).distance[0], label=label)
    ax1.set_ylabel("λ2")
    ax1.legend()
    ax2.set_ylabel("min pair distance [m]")
    ax2.set_xlabel("t [s]")
    fig.suptitle(f"{name}: kinematic, matched and flown")
    path = out / f"{name}-gap.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def flown_gap(
    scenario_dir: Path, out: Path, names: tuple[str, ...], fly_options: Any = None,
    progress: bool = False,
) -> Path:  # fmt: skip
    """Run the three columns for each named scenario; write ``out/GAP.md`` and figures."""
    from flight_sim.sim import FlightSim
    from swarm_guidance.service.fly import FlyOptions, fly

    opts = fly_options or FlyOptions(tlog=False)
    out.mkdir(parents=True, exist_ok=True)
    cruise = FlightSim(0, aircraft=opts.aircraft).gains.cruise_mps
    lines = ["# Kinematic, matched and flown", "",
             "kinematic: the thesis's law and limits; matched: the same law with the aircraft's "
             "limits (cruise, Ua, Ur, Uq, post saturation); flown: JSBSim aircraft through the "
             f"guidance service ({opts.aircraft}, {opts.strategy}, rejoin "
             f"{'on' if opts.rejoin.enabled else 'off'}). Made by `swarm-guidance reproduce "
             "--flown`.", ""]  # fmt: skip
    data: dict[str, Any] = {}
    for name in names:
        sc = load_scenario(scenario_dir / f"{name}.toml")
        cols: dict[str, Column] = {}
        trajs: dict[str, Trajectory] = {}
        kin = run(sc, progress=progress)
        cols["kinematic"] = column(kin.trajectory, sc.params, kin.wall_s)
        trajs["kinematic"] = kin.trajectory
        msc = matched(sc, opts.limits, cruise)
        mat = run(msc, progress=progress)
        cols["matched"] = column(mat.trajectory, msc.params, mat.wall_s)
        trajs["matched"] = mat.trajectory
        fr = fly(sc, opts)
        cols["flown"] = column(fr.trajectory, fr.service.params, fr.wall_s)
        trajs["flown"] = fr.trajectory
        lines += _table(name, cols)
        fig = _figure(name, trajs, out)
        lines += ["", f"![{name}]({fig.name})", ""]
        data[name] = {k: c.__dict__ for k, c in cols.items()}
    path = out / "GAP.md"
    path.write_text("\n".join(lines) + "\n")
    (out / "gap.json").write_text(json.dumps(data, indent=2, default=float) + "\n")
    return path
