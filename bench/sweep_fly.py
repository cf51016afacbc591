"""Flown sweeps on Dask (issue 12): runs per worker at once, against one at a time.

One case: the same sweep of ``runs`` flown runs (2D run 1, 6 JSBSim X8s, ``seconds``
simulated each, ``gains.kc2`` swept so that every run is its own) on a local cluster of one
worker holding one run at a time, then on one worker holding two at once
(``--runs-per-worker 2``), in the same run of the benchmark. Each flown run is flown in a
flight process, not the worker's (:func:`swarm_guidance.sweep.fly_in_own_process`; one per
worker thread, kept from run to run), so two runs at once on one worker are two processes on
two cores; two flights in threads of one process ran at 0.7x the throughput instead
(bench/fly.py, pair case). Also in the same run: the same runs on the first worker flown in
the worker's own process, one at a time, which shows what the flight process costs (the
scenario and the trajectory pickled through pipes).

Both clusters are started and every worker thread has flown a short flight (its flight
process started) before the timing; the times are those of
:func:`swarm_guidance.sweep.run_sweep` over the whole sweep (rows, results and report written,
no figures), the two clusters taking turns ``repeats`` times, the fastest of each kept.
``python -m bench.sweep_fly [--quick]`` runs it alone.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.suite import Result

THESIS = Path(__file__).resolve().parents[1] / "scenarios" / "thesis"


def _sweep(runs: int, seconds: float, name: str) -> Any:
    from swarm_guidance.sweep import sweep_from_dict

    kc2 = [round(3.0 + 0.5 * k, 3) for k in range(runs)]
    return sweep_from_dict({"name": name, "base": str(THESIS / "2d-run1.toml"), "engine": "fly",
                            "duration": seconds, "grid": {"gains.kc2": kc2}})  # fmt: skip


def _timed_sweep(client: Any, sweep: Any) -> tuple[float, list[dict[str, Any]]]:
    from swarm_guidance.sweep import run_sweep

    with tempfile.TemporaryDirectory(prefix="bench-sweep-fly-") as out:
        t0 = time.perf_counter()
        res = run_sweep(sweep, out, client=client, progress=False, figures=False)
        wall = time.perf_counter() - t0
    failed = [r.get("error") for r in res.rows if r.get("status") != "ok"]
    if failed:
        raise RuntimeError(f"flown sweep runs failed: {failed}")
    return wall, res.rows


def _warm(client: Any, threads: int) -> None:
    """A sweep of one one-second flight per worker thread, at once: this process's imports
    (pyarrow for the results), the worker's and each thread's flight process started."""
    _timed_sweep(client, _sweep(threads, 1.0, "warm"))


def case_sweep_fly(runs: int = 4, seconds: float = 20.0, repeats: int = 2) -> Result:
    """A flown sweep of ``runs`` runs on 1 worker x 2 runs at once against 1 worker x 1 run,
    in this run, alternately ``repeats`` times (the machine is shared: the fastest of each
    is kept, every time is in extra); the throughput ratio is
    extra["throughput_2_at_once_vs_1"]."""
    from swarm_guidance.sweep import connect, run_point

    load_before = os.getloadavg()
    clusters = {k: connect(None, 1, runs_per_worker=k) for k in (1, 2)}
    walls: dict[int, list[float]] = {1: [], 2: []}
    run_walls: dict[int, list[float]] = {1: [], 2: []}  # each run's own wall time
    here: list[float] = []
    try:
        for k, (client, _cluster) in clusters.items():
            _warm(client, k)
        for rep in range(repeats):
            for k, (client, _cluster) in clusters.items():
                wall, rows = _timed_sweep(client, _sweep(runs, seconds, f"b{k}-{rep}"))
                walls[k].append(wall)
                run_walls[k] += [r["wall_s"] for r in rows]
            # the same runs flown in the worker's own process, one at a time
            specs = _sweep(runs, seconds, f"here-{rep}").runs
            t0 = time.perf_counter()
            for s in specs:
                clusters[1][0].submit(run_point, s, own_process=False, pure=False).result()
            here.append(time.perf_counter() - t0)
    finally:
        for client, cluster in clusters.values():
            client.close()
            cluster.close()
    one, two = min(walls[1]), min(walls[2])
    r = Result(f"flown sweep, {runs} runs, 1 worker x 2 runs at once", 6, runs * seconds,
               two, one, "the same sweep on 1 worker x 1 run at a time",
               "none: measured (2 cores, shared)")  # fmt: skip
    r.extra["throughput_2_at_once_vs_1"] = round(one / two, 2)
    r.extra["wall_s_1_at_a_time"] = [round(x, 2) for x in walls[1]]
    r.extra["wall_s_2_at_once"] = [round(x, 2) for x in walls[2]]
    r.extra["wall_s_1_at_a_time_in_worker_process"] = [round(x, 2) for x in here]
    r.extra["flight_process_cost_s_per_run"] = round((one - min(here)) / runs, 2)
    # a run's wall time at 2 at once over that at 1: 1 if each flight had a core of its own,
    # 2 if the two shared one (the machine's other work holding the other)
    r.extra["run_wall_s_median_1_at_a_time"] = round(float(np.median(run_walls[1])), 2)
    r.extra["run_wall_s_median_2_at_once"] = round(float(np.median(run_walls[2])), 2)
    r.extra["load_average_before"] = [round(x, 2) for x in load_before]
    r.extra["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    r.extra["cores"] = os.cpu_count()
    return r


if __name__ == "__main__":
    quick = "--quick" in sys.argv[1:]
    res = case_sweep_fly(runs=4, seconds=8.0 if quick else 20.0)
    print(f"{res.case}: {res.sim_s:g} s simulated; wall {res.wall_s:.2f} s against "
          f"{res.ref_wall_s:.2f} s ({res.ref_note})")  # fmt: skip
    for key, value in res.extra.items():
        print(f"  {key} = {value}")
