"""`python -m bench` (`make bench`): the issue-6 benchmark suite; writes bench/RESULTS.md.

Options: ``--quick`` runs every case on short durations (a smoke test, not the targets);
``--only NAME[,NAME]`` picks cases (thesis, 1000, 10000, service, view, fly: flown runs and a
flown sweep); ``--out PATH`` the report. The fly cases use UDP on loopback (free ports are
looked for).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from bench import suite

CASES = ("thesis", "1000", "10000", "service", "view", "fly")


def _fmt(x: float | None, unit: str = "", digits: int = 3) -> str:
    if x is None:
        return "-"
    return f"{x:.{digits}g}{unit}"


def _row(r: suite.Result) -> list[str]:
    is_tick = r.sim_s is None
    wall = _fmt(r.wall_s * 1e3, " ms") if is_tick and r.wall_s else _fmt(r.wall_s, " s")
    ref = r.ref_wall_s
    ref_s = (_fmt(ref * 1e3, " ms") if is_tick else _fmt(ref, " s")) if ref else "-"
    met = "-" if r.met is None else ("yes" if r.met else "NO")
    return [
        r.case, str(r.agents), _fmt(r.sim_s, " s"), wall, _fmt(r.ratio, "x"), ref_s,
        _fmt(r.speedup, "x"), _fmt(r.peak_mib, " MiB", 4), r.target or "-", met,
    ]  # fmt: skip


HEAD = ["case", "agents", "simulated", "wall (tick)", "sim/wall", "dense ref", "vs dense",
        "peak mem", "target", "met"]  # fmt: skip


def _table(results: list[suite.Result]) -> str:
    rows = [HEAD, ["---"] * len(HEAD)] + [_row(r) for r in results]
    return "\n".join("| " + " | ".join(c) + " |" for c in rows)


def _report(results: list[suite.Result], warm_s: float, total_s: float, quick: bool) -> str:
    lines = ["# Benchmark results (issue 6)", ""]
    if quick:
        lines += ["**Quick run (`--quick`): short durations, not the issue's cases.**", ""]
    lines += [
        f"Written by `make bench` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"whole suite {total_s:.0f} s, kernel load/compile {warm_s:.1f} s (not in the times).",
        "",
        "## Machine",
        "",
    ]
    lines += [f"- {k}: {v}" for k, v in suite.machine().items()]
    lines += ["", "## Results", "", _table(results), "", "## Notes", ""]
    for r in results:
        notes = [r.ref_note] + [f"{k} = {_jsonable(v)}" for k, v in r.extra.items()]
        lines.append(f"- **{r.case}**: " + "; ".join(n for n in notes if n))
    lines += [
        "",
        "Simulation wall times are those of `swarm_guidance.kernel.simulate_fast` over the "
        "full duration, logging included, and λ2 and V at every logged sample where computed "
        "(λ2 is skipped above 2 000 agents). The dense numpy reference (`simulate` with "
        '`neighbour_method = "dense"`) is run in the same process on the shorter duration '
        "given and scaled linearly; 'vs dense' is its scaled time over the kernel's. Service "
        "ticks follow a simulated swarm at 20 Hz: up to 250 vehicles, the median "
        "`TickRecord.compute_s` of a `GuidanceService` fed that swarm as MAVLink telemetry "
        "(state estimate, control law, λ2, V and setpoints; not the MAVLink decode and send), "
        "against the same service with the dense numpy law (`until_setpoints_median_ms`: the "
        "part of it before the setpoints are sent, λ2 and V coming after); for 1 000 "
        "vehicles, more than a "
        "MAVLink network's 255 systems, the median of that computation alone (`guide`), "
        "against `guide` with the dense numpy law. The 10 000-agent "
        "case runs in a fresh process; its peak memory is that process's maximum resident set "
        "(Python, numpy, numba and the logs included). The view case times the service's "
        "tick (telemetry handled, tick, record published) for 45 vehicles at 20 Hz on the "
        "wall clock in alternating segments with the operator's view off and on (its feed "
        "making frames, a reader on its event stream), and gives the ratio of the two. The "
        "machine is shared: see the load average above.",
        "",
    ]
    return "\n".join(lines)


def _jsonable(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return json.dumps(v) if isinstance(v, list | dict) else str(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    ap.add_argument("--quick", action="store_true", help="short durations (smoke test)")
    ap.add_argument("--only", help=f"comma-separated cases of {CASES}")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "RESULTS.md"))
    ap.add_argument("--child-10000", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child_10000 is not None:
        print(json.dumps(suite._child_10000(args.child_10000)))
        return 0
    only = args.only.split(",") if args.only else list(CASES)
    unknown = sorted(set(only) - set(CASES))
    if unknown:
        ap.error(f"unknown case(s) {unknown}; expected some of {CASES}")
    t_start = time.perf_counter()
    print("loading the kernel ...", flush=True)
    warm = suite.warm_up()
    print(f"kernel ready in {warm:.1f} s (compile or cache load; not counted below)")
    print(" | ".join(HEAD), flush=True)
    results: list[suite.Result] = []
    q = args.quick

    def done(r: suite.Result) -> None:
        results.append(r)
        print(" | ".join(_row(r)), flush=True)
        if r.ref_note:
            print(f"    reference: {r.ref_note}", flush=True)

    if "thesis" in only:
        done(suite.case_thesis(dense_s=1.0 if q else 4.0))
    if "1000" in only:
        done(suite.case_1000(duration=2.0 if q else 60.0, dense_s=0.01 if q else 0.02))
    if "10000" in only:
        done(suite.case_10000(duration=0.5 if q else 10.0))
    if "service" in only:
        for n in (45, 250, 1000):
            done(suite.case_service(n, seconds=1.0 if q else 3.0))
    if "view" in only:
        # short segments, many of them: the machine's speed drifts over seconds, and both
        # sides of the ratio then see the same drift
        r = suite.case_view(segment_s=0.5, segments=8 if q else 36)
        done(r)
        print(f"    tick with the view on / off: {r.extra['ratio_median']:.3f} (median), "
              f"{r.extra['ratio_p99']:.3f} (p99); {r.extra['frames_per_s_received']} frames/s "
              "received", flush=True)  # fmt: skip
    if "fly" in only:
        from bench.fly import case_fly, case_fly_pair, case_fly_processes

        done(case_fly(45, seconds=4.0 if q else 20.0, warm_s=2.0 if q else 3.0))
        done(case_fly(250, seconds=1.0 if q else 5.0, warm_s=1.0 if q else 2.0))
        done(case_fly_pair(seconds=4.0 if q else 20.0))
        # the aircraft in two worker processes against in-process, alternated
        done(case_fly_processes(45, seconds=4.0 if q else 20.0, warm_s=2.0 if q else 3.0))
        done(case_fly_processes(250, seconds=1.0 if q else 5.0, warm_s=1.0 if q else 2.0,
                                rounds=1 if q else 2))  # fmt: skip
        from bench.sweep_fly import case_sweep_fly

        # a flown sweep on one worker holding two runs at once against one at a time
        done(case_sweep_fly(seconds=8.0 if q else 20.0, repeats=1 if q else 2))
    total = time.perf_counter() - t_start
    out = Path(args.out)
    out.write_text(_report(results, warm, total, q), encoding="utf-8")
    print(f"whole suite {total:.0f} s; results written to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
