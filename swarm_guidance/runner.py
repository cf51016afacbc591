"""Running a scenario and writing its results: trajectory.npz, criteria.json, figures/."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from swarm_guidance.evaluation import Criterion, evaluate, summary
from swarm_guidance.scenario import Scenario
from swarm_guidance.simulate import Trajectory, simulate


@dataclass
class RunResult:
    scenario: Scenario
    trajectory: Trajectory
    criteria: list[Criterion]
    summary: dict[str, Any]
    wall_s: float


ENGINES = ("auto", "kernel", "reference")


def choose_engine(sc: Scenario, engine: str = "auto") -> str:
    """``kernel`` (compiled, fast) or ``reference`` (the readable numpy law).

    ``auto`` takes the kernel unless the scenario asks for what only the reference has: the
    law.md §10 extensions of the law, sensing noise or delay, agents joining or leaving, or the
    dense law kept as a baseline. Obstacles the kernel carries.
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; expected one of {ENGINES}")
    pr = sc.problem()
    needs_reference = (
        sc.params.extensions.active
        or sc.neighbour_method == "dense"
        or pr.sensing.active
        or bool(pr.events)
        or (pr.present is not None and not bool(pr.present.all()))
    )
    if engine == "kernel" and needs_reference:
        raise ValueError(
            "the compiled kernel implements the thesis law (with obstacles) only; use "
            "--engine reference for scenarios with [extensions], [sensing], [[events]] or "
            "neighbour_method = 'dense'"
        )
    if engine == "auto":
        return "reference" if needs_reference else "kernel"
    return engine


def run(
    sc: Scenario, *, progress: bool = False, duration: float | None = None, engine: str = "auto"
) -> RunResult:
    """Simulate a scenario and judge it. ``duration`` overrides the scenario's."""
    bar = None
    cb = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round((duration or sc.duration) / sc.dt), desc=sc.name, unit="step",
                   unit_scale=True, leave=False)  # fmt: skip

        def cb(step: int, n_steps: int) -> None:
            bar.n = step
            bar.refresh()

    eng = choose_engine(sc, engine)
    sim = simulate
    if eng == "kernel":
        from swarm_guidance.kernel import simulate_fast as sim
    t0 = time.perf_counter()
    traj = sim(sc.problem(), sc.initial, sc.dt, duration or sc.duration, sc.log_every, cb)
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    crit = evaluate(traj, sc.params)
    summ = summary(traj, sc.params, crit)
    summ["wall_s"] = wall
    summ["scenario"] = sc.name
    summ["engine"] = eng
    return RunResult(sc, traj, crit, summ, wall)


def write(result: RunResult, out: Path, figures: bool = True) -> list[Path]:
    """Write trajectory.npz, criteria.json and figures/*.png into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    result.trajectory.save(str(out / "trajectory.npz"))
    (out / "criteria.json").write_text(json.dumps(result.summary, indent=2) + "\n")
    written = [out / "trajectory.npz", out / "criteria.json"]
    if figures:
        from swarm_guidance.figures import all_figures

        written += all_figures(result.trajectory, result.scenario.params, out / "figures")
    return written


def criteria_table(criteria: list[Criterion]) -> str:
    """A plain-text table of the criteria, one row each, with per-waypoint judgements."""
    lines = [f"{'#':>2}  {'criterion':<20} {'result':<6} {'value':>10} {'limit':>8}  detail"]
    for c in criteria:
        res = "n/a" if c.passed is None else ("pass" if c.passed else "FAIL")
        detail = ", ".join(
            f"{j.label} @ {j.t:.2f}s: {'pass' if j.passed else 'FAIL'} ({j.value:.3g})"
            for j in c.judgements
        )
        lines.append(f"{c.id:>2}  {c.name:<20} {res:<6} {c.value:>10.4g} {c.limit:>8.4g}  {detail}")
    return "\n".join(lines)


def without_saturation(sc: Scenario) -> Scenario:
    """The same scenario with saturation off (the saturation runs' comparison)."""
    from swarm_guidance.params import Saturation

    return replace(sc, params=replace(sc.params, saturation=Saturation()))
