"""`swarm-guidance reproduce`: run every reference scenario and write REPORT.md."""

from __future__ import annotations

import hashlib
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from swarm_guidance.evaluation import Criterion, evaluate, summary
from swarm_guidance.runner import RunResult, run, without_saturation, write
from swarm_guidance.scenario import Scenario, load_scenario

#: The reference runs in report order (docs/design/law.md §8).
THESIS_RUNS = (
    "2d-run1", "2d-run2", "2d-run3", "2d-run2-as-printed", "2d-run3-as-printed", "3d-run1",
    "3d-run2", "sat-post", "sat-pre", "sat-progressive",
)  # fmt: skip


def dynamics_key(sc: Scenario) -> str:
    """A fingerprint of everything an unsaturated run's trajectory depends on.

    Without saturation the limits (Ua, Ur, Uq, u_max) only judge the run, so two scenarios that
    differ only there share one trajectory.
    """
    ag = sc.params.agent
    h = hashlib.sha256()
    h.update(repr((sc.model, sc.dt, sc.duration, sc.log_every, sc.params.gains, ag.wingspan,
                   ag.sensing_range, ag.separation, ag.cruise_speed, sc.switch_radius_m,
                   sc.params.saturation.scheme)).encode())  # fmt: skip
    for arr in (sc.initial.stacked(), sc.informed, sc.waypoints_m):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def _md_criteria(criteria: list[Criterion]) -> list[str]:
    rows = ["| # | criterion | condition | result | value | limit | per waypoint |",
            "|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in criteria:
        res = "n/a" if c.passed is None else ("pass" if c.passed else "**FAIL**")
        per = "; ".join(
            f"{j.label} ({j.t:.1f} s): {'pass' if j.passed else 'fail'} {j.value:.3g}"
            for j in c.judgements
        )
        rows.append(f"| {c.id} | {c.name} | `{c.condition}` | {res} | {c.value:.4g} | "
                    f"{c.limit:.4g} | {per} |")  # fmt: skip
    return rows


def _thesis_form(res: RunResult) -> list[str]:
    """The criteria as the thesis tabulates them: PASS / FAIL per criterion, per waypoint for
    3-5, and cohesion on the statistics reading (the per-pair reading beside it)."""
    s = res.summary["cohesion_statistics"]
    rows = ["| criterion | thesis form | |", "|---|---|---|"]
    for c in res.criteria:
        if c.passed is None:
            continue
        verdict = "PASS" if c.passed else "FAIL"
        if c.id == 2:
            stats = "PASS" if s["passed"] else "FAIL"
            rows.append(f"| 2 cohesion | {stats} (statistics: max r_end / max r_0 = "
                        f"{s['value']:.3g}) | per pair: {verdict} ({c.value:.3g}) |")  # fmt: skip
        elif c.judgements:
            per = ", ".join(f"{j.label}: {'PASS' if j.passed else 'FAIL'}" for j in c.judgements)
            rows.append(f"| {c.id} {c.name} | {verdict} | {per} |")
        else:
            rows.append(f"| {c.id} {c.name} | {verdict} | |")
    return rows


def _first_waypoint(res: RunResult) -> str:
    t = res.trajectory.waypoint_times[0]
    return "not reached" if np.isnan(t) else f"{t:.2f} s"


def reproduce(
    scenario_dir: Path, out: Path, names: tuple[str, ...] = THESIS_RUNS, *, figures: bool = True,
    progress: bool = True, dense_seconds: float = 10.0, engine: str = "reference",
) -> Path:  # fmt: skip
    """Run the named scenarios from ``scenario_dir`` and write ``out/REPORT.md``."""
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    results: dict[str, RunResult] = {}
    by_key: dict[str, RunResult] = {}
    lines = ["# Reproduction of the thesis reference runs", "",
             f"Engine: {engine} (`swarm-guidance reproduce --engine`).", ""]  # fmt: skip
    summary_rows = ["| run | agents | criteria passed | λ2 start | λ2 end | first waypoint | "
                    "wall [s] |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    sections: list[str] = []
    for name in names:
        sc = load_scenario(scenario_dir / f"{name}.toml")
        res = run(sc, progress=progress, engine=engine)
        results[name] = res
        by_key[dynamics_key(sc)] = res
        write(res, out / name, figures=figures)
        n_pass = sum(c.passed is True for c in res.criteria)
        n_appl = sum(c.passed is not None for c in res.criteria)
        s = res.summary
        summary_rows.append(
            f"| {name} | {sc.n_agents} | {n_pass}/{n_appl} | {s['lambda2_start']:.3g} | "
            f"{s['lambda2_end']:.3g} | {_first_waypoint(res)} | {res.wall_s:.1f} |"
        )
        sec = [f"## {name}", "", sc.description, "",
               f"{sc.n_agents} agents, model {sc.model}, dt = {sc.dt} s, {sc.duration} s, "
               f"saturation `{sc.params.saturation.scheme}`.", ""]  # fmt: skip
        wt = ", ".join("not reached" if np.isnan(t) else f"{t:.2f} s"
                       for t in res.trajectory.waypoint_times)  # fmt: skip
        sec += [f"Waypoints reached at: {wt}. λ2: {s['lambda2_start']:.3g} at start, "
                f"{s['lambda2_end']:.3g} at end. Minimum distance {s['min_distance']:.2f} m. "
                f"Wall time {res.wall_s:.1f} s.", ""]  # fmt: skip
        sec += ["In the thesis's form (λ2 "
                f"{s['lambda2_start']:.3g} at start, {s['lambda2_end']:.3g} at end):", ""]
        sec += _thesis_form(res)
        sec += ["", "Every criterion with its measured value:", ""]
        sec += _md_criteria(res.criteria)
        if sc.params.saturation.scheme != "none":
            base_sc = without_saturation(sc)
            base = by_key.get(dynamics_key(base_sc))
            if base is None:
                base = run(base_sc, progress=progress, engine=engine)
                by_key[dynamics_key(base_sc)] = base
            base_crit = evaluate(base.trajectory, sc.params)
            bs = summary(base.trajectory, sc.params, base_crit)
            sec += ["", f"The same run without saturation, judged against the same limits "
                    f"(Ua = {sc.agent.max_accel}, Ur = {sc.agent.max_yaw_rate}):", ""]  # fmt: skip
            sec += _md_criteria(base_crit)
            sec += ["", f"Without saturation: minimum distance {bs['min_distance']:.2f} m, "
                    f"first waypoint {_first_waypoint(base)}."]  # fmt: skip
        if name == "3d-run2" and dense_seconds > 0:
            short = min(dense_seconds, sc.duration)
            dense_sc = replace(sc, neighbour_method="dense")
            t0 = time.perf_counter()
            run(dense_sc, duration=short, engine="reference")
            dense_wall = (time.perf_counter() - t0) * sc.duration / short
            sec += ["", f"Plain dense numpy evaluation of the same law, measured in this run over "
                    f"{short:g} s of simulated time and scaled to {sc.duration:g} s: "
                    f"{dense_wall:.1f} s wall, against {res.wall_s:.1f} s for this run's {engine} "
                    f"engine (ratio {dense_wall / res.wall_s:.2f})."]  # fmt: skip
            res.summary["dense_wall_s_scaled"] = dense_wall
        if figures:
            sec += [""]
            for f in sorted((out / name / "figures").glob("*.png")):
                sec.append(f"![{f.stem}]({name}/figures/{f.name})")
        sections += [*sec, ""]
    total = time.perf_counter() - t_start
    lines += [*summary_rows, "", f"Total wall time {total:.1f} s.", "", *sections]
    path = out / "REPORT.md"
    path.write_text("\n".join(lines) + "\n")
    return path
