"""The study of law.md §10's remedies: every reference run with each remedy off and on.

``swarm-guidance study`` runs every scenario of ``scenarios/thesis/`` once as the thesis flies
it and once with each remedy switched on (:data:`REMEDIES`, parameters derived from the run's
own r_sen and r_sep by :func:`remedy_extensions`), on Dask as ``sweep`` does (a local cluster
on 127.0.0.1, or ``--scheduler``), all on the reference simulator (the only one that measures
the control jumps, and the only one that carries the remedies). It writes one table of
effects: ``study.json`` (a row per run) and ``STUDY.md`` (per run: the largest jumps of a and
r from one step to the next at a change of neighbourhood, the separation error, λ2's minimum
and end value, the criteria's verdicts; and a summary per remedy against the thesis's law),
with figures. docs/future-work.md explains the remedies and quotes the table.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from swarm_guidance.evaluation import evaluate, summary
from swarm_guidance.params import Extensions
from swarm_guidance.scenario import Scenario, load_scenario
from swarm_guidance.simulate import simulate
from swarm_guidance.sweep import connect

DEFAULT_SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios" / "thesis"
#: Simulated seconds per run in ``--quick`` mode.
QUICK_DURATION_S = 1.0

#: The remedies, in the order of the table: name -> what it does.
REMEDIES: dict[str, str] = {
    "thesis": "the thesis's law, every option off",
    "blend": "§10.1 blend from the extrapolated previous control (λ = 5 /s, k = 5 steps, "
    "δ_d = 1 s)",
    "smooth": "§10.1 smooth neighbour weights over the last 10 % of r_sen",
    "deadband": "§10.2 no APF within 1 m (δr / 2) of r_sep",
    "knn": "§10.3 the 6 nearest neighbours only (directed)",
    "shrink": "§10.3 software radius shrinking from r_sen to 3 r_sep, time constant 20 s",
    "altitude": "§10.4 altitude consensus in the pitch law, k_alt = kc3 / 100 (3D runs)",
}

#: The criteria (law.md §6) by id, as the table heads them.
CRITERIA = {1: "coll", 2: "coh", 3: "speed", 4: "head", 5: "pitch", 6: "sep", 7: "umax",
            8: "amax", 9: "rmax", 10: "qmax"}  # fmt: skip


def remedy_extensions(name: str, sc: Scenario) -> Extensions | None:
    """The extensions of one remedy for one run (None where it does not apply: altitude
    consensus in 2D)."""
    ag, k = sc.params.agent, sc.params.gains
    if name == "thesis":
        return Extensions()
    if name == "blend":
        return Extensions(blend_rate=5.0, blend_steps=5.0, blend_time_s=1.0)
    if name == "smooth":
        return Extensions(smooth_band_m=0.1 * ag.sensing_range)
    if name == "deadband":
        return Extensions(apf_deadband_m=1.0)
    if name == "knn":
        return Extensions(knn=6.0)
    if name == "shrink":
        end = min(3.0 * ag.separation, 0.9 * ag.sensing_range)
        return Extensions(shrink_to_m=end, shrink_time_s=20.0)
    if name == "altitude":
        return Extensions(altitude_gain=k.kc3 / 100.0) if sc.model == "3d" else None
    raise ValueError(f"unknown remedy {name!r}; expected one of {list(REMEDIES)}")


def study_point(path: str, remedy: str, duration: float | None) -> dict[str, Any]:
    """One run of the study (on a worker): the scenario file with one remedy, its row."""
    sc = load_scenario(path)
    ext = remedy_extensions(remedy, sc)
    row: dict[str, Any] = {"scenario": sc.name, "remedy": remedy, "model": sc.model,
                           "n_agents": sc.n_agents}  # fmt: skip
    if ext is None:
        return {**row, "status": "n/a"}
    sc = replace(sc, params=replace(sc.params, extensions=ext))
    t0 = time.perf_counter()
    traj = simulate(sc.problem(), sc.initial, sc.dt, duration or sc.duration, sc.log_every)
    crit = evaluate(traj, sc.params)
    summ = summary(traj, sc.params, crit)
    lam = traj.lambda2
    row.update({
        "status": "ok",
        "extensions": {k: v for k, v in asdict(ext).items() if v != getattr(Extensions(), k)},
        "duration": float(traj.t[-1]),
        "dt": sc.dt,
        "jump_a": traj.extra["jump_a"], "jump_r": traj.extra["jump_r"],
        "jump_q": traj.extra["jump_q"], "jump_a_any": traj.extra["jump_a_any"],
        "jump_r_any": traj.extra["jump_r_any"],
        "neighbourhood_changes": int(traj.extra["neighbourhood_changes"]),
        "separation_error": float(crit[5].value),
        "min_distance": float(summ["min_distance"]),
        "lambda2_min": float(np.min(lam)), "lambda2_end": float(lam[-1]),
        "criteria": {str(c.id): c.passed for c in crit},
        "passed_all": bool(summ["passed_all"]),
        "cohesion_statistics": bool(summ["cohesion_statistics"]["passed"]),
        "waypoint_times": summ["waypoint_times"],
        "wall_s": time.perf_counter() - t0,
    })  # fmt: skip
    return row


def study_plan(
    scenarios: Path, only: tuple[str, ...] | None = None
) -> list[tuple[str, str]]:
    """(scenario file, remedy) of every run, scenarios sorted by name."""
    files = sorted(scenarios.glob("*.toml"))
    if only:
        names = {f.stem for f in files}
        missing = sorted(set(only) - names)
        if missing:
            raise ValueError(f"no scenario {missing} in {scenarios}")
        files = [f for f in files if f.stem in only]
    if not files:
        raise ValueError(f"no scenario files in {scenarios}")
    for f in files:
        load_scenario(f)  # a bad file fails here, before the cluster starts
    return [(str(f), r) for f in files for r in REMEDIES]


def run_study(
    scenarios: Path,
    out: Path,
    *,
    only: tuple[str, ...] | None = None,
    duration: float | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    figures: bool = True,
    progress: bool = True,
    client: Any = None,
) -> Path:
    """Run the study on Dask (a local cluster of ``workers`` single-threaded processes on
    127.0.0.1 unless ``scheduler`` or ``client`` is given, as :func:`sweep.run_sweep`) and
    write study.json, STUDY.md and figures/ into ``out``. Returns STUDY.md's path."""
    from distributed import as_completed

    plan = study_plan(scenarios, only)
    out.mkdir(parents=True, exist_ok=True)
    cluster = None
    own = client is None
    if client is None:
        client, cluster = connect(scheduler, workers)
    rows: list[dict[str, Any]] = []
    bar = None
    t0 = time.perf_counter()
    try:
        futures = {client.submit(study_point, p, r, duration, pure=False): (p, r)
                   for p, r in plan}  # fmt: skip
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(plan), desc="study", unit="run")
        for fut in as_completed(list(futures)):
            p, r = futures[fut]
            try:
                rows.append(fut.result())
            except Exception as e:  # a failed run is a row, not the end of the study
                rows.append({"scenario": Path(p).stem, "remedy": r, "status": "failed",
                             "error": f"{type(e).__name__}: {e}"})  # fmt: skip
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        if own and client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    order = {r: k for k, r in enumerate(REMEDIES)}
    rows.sort(key=lambda x: (x["scenario"], order.get(x["remedy"], 99)))
    meta = {"scenarios": str(scenarios), "only": list(only) if only else None,
            "duration": duration, "wall_s": time.perf_counter() - t0,
            "remedies": REMEDIES}  # fmt: skip
    (out / "study.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
    return write_report(out, figures=figures)


def write_report(out: Path, figures: bool = True) -> Path:
    """STUDY.md and figures/ from the study.json in ``out`` (without running anything)."""
    data = json.loads((out / "study.json").read_text())
    rows, meta = data["rows"], data["meta"]
    figs = study_figures(rows, out / "figures") if figures else []
    path = out / "STUDY.md"
    path.write_text(study_report(rows, meta, figs, out))
    return path


# --------------------------------------------------------------------------- the report


def _f(x: Any, fmt: str = ".3g") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return format(x, fmt)


def _verdicts(row: dict[str, Any]) -> str:
    fails = [CRITERIA[int(k)] for k, v in row["criteria"].items() if v is False]
    applies = sum(v is not None for v in row["criteria"].values())
    return f"{applies - len(fails)}/{applies}" + (f" ({', '.join(fails)})" if fails else "")


def _ratio(x: float, base: float) -> float | None:
    if base > 0 and math.isfinite(base) and math.isfinite(x):
        return x / base
    return None


def _summary_rows(rows: list[dict[str, Any]]) -> list[str]:
    """Per remedy, against the thesis's law on the same runs: the median ratio of the jumps,
    the runs whose separation error went down, the change of λ2's minimum, the criteria
    gained and lost."""
    base = {r["scenario"]: r for r in rows if r["remedy"] == "thesis" and r["status"] == "ok"}
    lines = ["| remedy | runs | max\\|Δa\\| ratio (median) | max\\|Δr\\| ratio (median) | "
             "separation error better / worse | λ2 min ratio (median) | criteria gained / "
             "lost |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for rem in REMEDIES:
        if rem == "thesis":
            continue
        mine = [r for r in rows if r["remedy"] == rem and r["status"] == "ok"
                and r["scenario"] in base]  # fmt: skip
        if not mine:
            continue
        ra = [x for r in mine if (x := _ratio(r["jump_a"], base[r["scenario"]]["jump_a"]))
              is not None]  # fmt: skip
        rr = [x for r in mine if (x := _ratio(r["jump_r"], base[r["scenario"]]["jump_r"]))
              is not None]  # fmt: skip
        rl = [x for r in mine
              if (x := _ratio(r["lambda2_min"], base[r["scenario"]]["lambda2_min"])) is not None]
        better = sum(r["separation_error"] < base[r["scenario"]]["separation_error"] - 1e-6
                     for r in mine)  # fmt: skip
        worse = sum(r["separation_error"] > base[r["scenario"]]["separation_error"] + 1e-6
                    for r in mine)  # fmt: skip
        gained = lost = 0
        for r in mine:
            b = base[r["scenario"]]["criteria"]
            for k, v in r["criteria"].items():
                gained += v is True and b.get(k) is False
                lost += v is False and b.get(k) is True
        med = (lambda xs: _f(float(np.median(xs))) if xs else "—")  # noqa: E731
        lines.append(f"| {rem} | {len(mine)} | {med(ra)} | {med(rr)} | {better} / {worse} | "
                     f"{med(rl)} | {gained} / {lost} |")  # fmt: skip
    return lines


def study_report(
    rows: list[dict[str, Any]], meta: dict[str, Any], figs: list[Path], out: Path
) -> str:
    """STUDY.md: the summary per remedy, then every run."""
    dur = meta.get("duration")
    lines = ["# Study: the thesis's future work, measured", "",
             "Every reference run with each remedy of law.md §10 off (`thesis`) and on, on the "
             "reference simulator" + (f", {dur:g} s simulated each" if dur else
                                      ", each for its scenario's duration") + ". "
             "Jumps are the largest change of an agent's applied a (m/s²) or r (rad/s) from one "
             "step to the next at a step where its neighbour set changed; separation error is "
             "criterion 6, |min r_ij(end) - r_sep| (m); λ2 of the sensing graph (for kNN, of "
             "its symmetrised graph) at the logged samples; criteria are law.md §6's, passed of "
             "those that apply.", "", "## Remedies", ""]  # fmt: skip
    lines += [f"- `{k}`: {v}" for k, v in REMEDIES.items()]
    lines += ["", "## Effect of each remedy against the thesis's law", ""]
    lines += _summary_rows(rows)
    lines += ["", "Ratios are remedy / thesis on the same run (below 1: smaller). A run "
              "without a neighbourhood change has no jump (0) and no ratio.", "",
              "## Every run", "",
              "| run | remedy | max\\|Δa\\| | max\\|Δr\\| | changes | max\\|Δa\\| any step | "
              "sep. error | min dist | λ2 min | λ2 end | criteria |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"] == "n/a":
            continue
        if r["status"] != "ok":
            lines.append(f"| {r['scenario']} | {r['remedy']} | failed: {r.get('error', '')} "
                         "| | | | | | | | |")  # fmt: skip
            continue
        lines.append(
            f"| {r['scenario']} | {r['remedy']} | {_f(r['jump_a'])} | {_f(r['jump_r'])} | "
            f"{r['neighbourhood_changes']} | {_f(r['jump_a_any'])} | "
            f"{_f(r['separation_error'])} | "
            f"{_f(r['min_distance'])} | {_f(r['lambda2_min'])} | {_f(r['lambda2_end'])} | "
            f"{_verdicts(r)} |"
        )
    if figs:
        lines += ["", "## Figures", ""]
        lines += [f"![{p.stem}]({p.relative_to(out).as_posix()})" for p in figs]
    lines += ["", f"Wall time {meta.get('wall_s', 0.0):.0f} s.", ""]
    return "\n".join(lines)


def study_figures(rows: list[dict[str, Any]], figdir: Path) -> list[Path]:
    """Grouped bars per run and remedy: jumps of a and r, separation error, λ2 minimum."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        return []
    figdir.mkdir(parents=True, exist_ok=True)
    runs = sorted({r["scenario"] for r in ok})
    rems = [m for m in REMEDIES if any(r["remedy"] == m for r in ok)]
    by = {(r["scenario"], r["remedy"]): r for r in ok}
    x = np.arange(len(runs))
    w = 0.8 / len(rems)
    paths = []
    for name, panels in (
        ("jumps", [("jump_a", "max |Δa| at changes [m/s² per step]", True),
                   ("jump_r", "max |Δr| at changes [rad/s per step]", True)]),
        ("separation", [("separation_error", "separation error [m]", False),
                        ("lambda2_min", "λ2 minimum", False)]),
    ):  # fmt: skip
        fig, axes = plt.subplots(len(panels), 1, figsize=(11, 3.3 * len(panels)), sharex=True)
        for ax, (key, label, log) in zip(np.atleast_1d(axes), panels, strict=True):
            for k, m in enumerate(rems):
                ys = [by[(s, m)][key] if (s, m) in by else np.nan for s in runs]
                if log:
                    ys = [y if y > 0 else np.nan for y in ys]
                ax.bar(x + (k - (len(rems) - 1) / 2) * w, ys, w, label=m)
            if log:
                ax.set_yscale("log")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3, axis="y")
        np.atleast_1d(axes)[0].legend(ncol=len(rems), fontsize=8, loc="upper left")
        np.atleast_1d(axes)[-1].set_xticks(x, runs, rotation=30, ha="right")
        fig.tight_layout()
        p = figdir / f"{name}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
    return paths


# --------------------------------------------------------------------------- CLI


def _main(args: argparse.Namespace) -> int:
    if args.report_only:
        path = write_report(Path(args.out), figures=not args.no_figures)
        print(f"report: {path}")
        return 0
    duration = args.duration if args.duration else (QUICK_DURATION_S if args.quick else None)
    only = tuple(args.only.split(",")) if args.only else None
    path = run_study(Path(args.scenarios), Path(args.out), only=only, duration=duration,
                     scheduler=args.scheduler, workers=args.workers,
                     figures=not args.no_figures, progress=not args.quiet)  # fmt: skip
    print(f"report: {path}")
    print(f"rows: {path.parent / 'study.json'}")
    return 0


def register(subparsers: Any) -> argparse.ArgumentParser:
    s: argparse.ArgumentParser = subparsers.add_parser(
        "study", help="every reference run with each law.md §10 remedy off and on: STUDY.md"
    )
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--scenarios", default=str(DEFAULT_SCENARIOS), help="folder of scenarios")
    s.add_argument("--only", help="comma-separated run names (default: every file)")
    s.add_argument("--quick", action="store_true",
                   help=f"{QUICK_DURATION_S:g} s simulated per run (for tests)")  # fmt: skip
    s.add_argument("--duration", type=float, help="simulated seconds per run (overrides)")
    s.add_argument("--scheduler", help="Dask scheduler tcp://HOST:PORT (default: local)")
    s.add_argument("--workers", type=int, help="local workers (default: one per core)")
    s.add_argument("--no-figures", action="store_true")
    s.add_argument("--quiet", action="store_true")
    s.add_argument("--report-only", action="store_true",
                   help="write STUDY.md and figures again from OUT/study.json, running nothing")
    s.set_defaults(func=_main)
    return s

