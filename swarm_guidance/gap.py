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


def matched(sc: Scenario, limits: Any, aircraft_cruise_mps: float,
            flight_path: bool = True) -> Scenario:  # fmt: skip
    """``sc`` with the aircraft's limits: its cruise speed (as ``fly`` flies it), the law's
    Ua, Ur, Uq from the vehicle limits at that speed, post saturation and, in 3D, the
    steepest flight path its climb and sink limits allow (law.md §10.6; the kinematic
    simulator's reference engine, as for every extension)."""
    from swarm_guidance.service.fly import flyable

    sc = flyable(sc, limits, aircraft_cruise_mps)
    ag = sc.params.agent
    ua, ur, uq = limits.law_limits(ag.cruise_speed)
    agent = replace(ag, max_accel=min(ag.max_accel, ua), max_yaw_rate=min(ag.max_yaw_rate, ur),
                    max_pitch_rate=min(ag.max_pitch_rate, uq))  # fmt: skip
    sat = sc.params.saturation
    if sat.scheme == "none":
        sat = replace(sat, scheme="post")
    ext = sc.params.extensions
    if sc.params.model == "3d" and flight_path:
        ext = replace(ext, max_flight_path_deg=flight_path_limit_deg(limits, ag.cruise_speed))
    return replace(sc, name=f"{sc.name}-matched",
                   params=replace(sc.params, agent=agent, saturation=sat,
                                  extensions=ext))  # fmt: skip


def flight_path_limit_deg(limits: Any, speed_mps: float) -> float:
    """The steepest flight path the limits allow at ``speed_mps``: the climb or the sink
    limit, whichever is the smaller, over the speed."""
    return math.degrees(math.asin(min(0.99, min(limits.max_climb_mps, limits.max_sink_mps)
                                      / max(speed_mps, 1e-3))))  # fmt: skip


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
    speed_consensus_s: float  # from when max |u_i - u_j| < δu holds to the end (NaN: never)
    heading_end: float
    usage: tuple[float, float, float]  # max |a| / Ua, |r| / Ur, |q| / Uq
    verdicts: str  # criteria 1-10: P pass, F fail, - not applicable
    wall_s: float
    sim_s: float
    criteria: tuple[tuple[str, float, float], ...] = ()  # each criterion's name, value, limit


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
        speed_consensus_s=_settle_time(traj.t, ps.speed[2] < tol.speed),
        heading_end=float(ps.heading[2][-1]), usage=usage,  # type: ignore[arg-type]
        verdicts=verdicts, wall_s=wall_s, sim_s=float(traj.t[-1]),
        criteria=tuple((c.name, float(c.value), float(c.limit)) for c in crit),
    )  # fmt: skip


#: The reference runs whose flown column is held to the matched one (issue targets).
MATCHED_RUNS = ("2d-run1", "2d-run2", "3d-run1", "3d-run2")
#: The run the flown swarm must keep whole on every figure.
WHOLE_RUN = "3d-run2"


def wingspan_m(aircraft: str) -> float:
    """The span of a flight_sim aircraft, from its JSBSim model (metrics/wingspan)."""
    import xml.etree.ElementTree as ET

    import flight_sim

    path = Path(flight_sim.__file__).parent / "aircraft" / aircraft / f"{aircraft}.xml"
    el = ET.parse(path).find("metrics/wingspan")
    if el is None or el.text is None:
        raise ValueError(f"{path}: no metrics/wingspan")
    unit = el.get("unit", "FT").upper()
    return float(el.text) * {"M": 1.0, "FT": 0.3048}[unit]


def _within(a: float, b: float, rel: float) -> tuple[bool, float]:
    if not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return False, math.nan
    return abs(a - b) <= rel * abs(b), (a - b) / abs(b)


def verdict_differences(fl: Column, mt: Column) -> str:
    """Where the flown and matched verdicts differ: each criterion's values and limit."""
    out = []
    for k, (vf, vm) in enumerate(zip(fl.verdicts, mt.verdicts, strict=True)):
        if vf != vm and k < len(fl.criteria) and k < len(mt.criteria):
            name, x_f, lim = fl.criteria[k]
            x_m = mt.criteria[k][1]
            out.append(f"{k + 1} {name}: flown {x_f:.3g} ({vf}), matched {x_m:.3g} ({vm}), "
                       f"limit {lim:.3g}")
    return "; differs on " + "; ".join(out) if out else ""


def targets(name: str, cols: dict[str, Column], span_m: float) -> list[tuple[str, str, bool]]:
    """The targets a run's flown column is held to: (target, measured, met)."""
    fl, out = cols["flown"], []
    if name == WHOLE_RUN:
        out += [
            ("λ2 > 0 at every sample (after 1 s)", f"min {fl.lambda2_min:.2f}",
             fl.lambda2_min > 0),
            (f"no pair closer than 2 wingspans ({2 * span_m:.1f} m)",
             f"{fl.min_distance_m:.1f} m", fl.min_distance_m >= 2 * span_m),
            ("every waypoint reached by the informed",
             ", ".join(_fmt(t, " s", 1) for t in fl.waypoint_times),
             all(math.isfinite(t) for t in fl.waypoint_times)),
            ("cohesion, statistics reading (max r_end / max r_0 < 1)",
             f"{fl.cohesion_stats:.2f}", fl.cohesion_stats < 1.0),
            ("heading consensus at the end below 0.1", f"{fl.heading_end:.3f}",
             fl.heading_end < 0.1),
        ]  # fmt: skip
    if name in MATCHED_RUNS and "matched" in cols:
        mt = cols["matched"]
        w_fl, w_mt = fl.waypoint_times[0], mt.waypoint_times[0]
        ok, d = _within(w_fl, w_mt, 0.10)
        out.append(("first waypoint within 10 % of matched",
                    f"{_fmt(w_fl, ' s', 1)} vs {_fmt(w_mt, ' s', 1)} ({d:+.1%})", ok))
        ok, d = _within(fl.mean_pair_end_m, mt.mean_pair_end_m, 0.15)
        out.append(("final mean pair distance within 15 % of matched",
                    f"{fl.mean_pair_end_m:.1f} vs {mt.mean_pair_end_m:.1f} m ({d:+.1%})", ok))
        out.append(("criteria verdicts as matched", f"`{fl.verdicts}` vs `{mt.verdicts}`"
                    + verdict_differences(fl, mt), fl.verdicts == mt.verdicts))
    return out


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
    row("speed consensus from", lambda c: _fmt(c.speed_consensus_s, " s", 1))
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
    rj = opts.rejoin
    remedies = ("rejoin off" if not rj.enabled else f"rejoin after {rj.after_s:g} s alone"
                + ("" if rj.hold_at is None else f", holding on at {rj.hold_at:g} r_sen"))
    fp = flight_path_limit_deg(opts.limits, cruise)
    lines = ["# Kinematic, matched and flown", "",
             "kinematic: the thesis's law and limits; matched: the same law with the aircraft's "
             f"limits (cruise {cruise:g} m/s, Ua, Ur, Uq from its vehicle limits, post "
             f"saturation and, in 3D, flight paths within ±{fp:.1f}° from its climb and sink "
             f"limits); flown: JSBSim aircraft through the guidance service ({opts.aircraft}, "
             f"{opts.strategy}, law limits "
             f"{'from the airframe' if opts.airframe_limits else 'as the scenario gives them'}, "
             f"{remedies}). Made by `swarm-guidance reproduce --flown`.", ""]  # fmt: skip
    data: dict[str, Any] = {}
    span = wingspan_m(opts.aircraft)
    goals: list[str] = []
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
        tg = targets(name, cols, span)
        data[name]["targets"] = [{"target": t, "measured": m, "met": ok} for t, m, ok in tg]
        goals += [f"| {name} | {t} | {m} | {'met' if ok else '**not met**'} |" for t, m, ok in tg]
    if goals:
        lines += ["## Targets", "",
                  f"Flown against matched, and {WHOLE_RUN} flown whole ({opts.aircraft}, span "
                  f"{span:.1f} m). λ2 from the service's view, sampled every record.", "",
                  "| run | target | measured | |", "|---|---|---|---|", *goals, ""]  # fmt: skip
    path = out / "GAP.md"
    path.write_text("\n".join(lines) + "\n")
    (out / "gap.json").write_text(json.dumps(data, indent=2, default=float) + "\n")
    return path
