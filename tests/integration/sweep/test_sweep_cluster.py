"""Sweeps on a 2-worker local Dask cluster: rows, worker loss, resume, failures."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from swarm_guidance.runner import run
from swarm_guidance.scenario import scenario_from_dict
from swarm_guidance.sweep import (
    ROWS_FILE,
    read_results,
    read_rows,
    register,
    run_point,
    run_sweep,
    sweep_from_dict,
)
from swarm_guidance.sweep import perturbed as perturb_scenario
from tests.integration.sweep.conftest import same as _same
from tests.integration.sweep.conftest import short_sweep, worker_killer
from tests.integration.sweep.conftest import stable as _stable

pytestmark = pytest.mark.timeout(240)


def test_rows_equal_running_each_scenario_alone(client, tmp_path):
    sweep = sweep_from_dict(short_sweep({"gains.kc1": [4.0, 6.0]}, n_draws=2))
    assert len(sweep.runs) == 4
    res = run_sweep(sweep, tmp_path, client=client, progress=False, figures=False)
    assert [r["status"] for r in res.rows] == ["ok"] * 4
    from_file = read_results(tmp_path / "results.parquet")
    assert len(from_file) == 4
    for spec, row, stored in zip(sweep.runs, res.rows, from_file, strict=True):
        # The same scenario run alone through the ordinary runner.
        sc = perturb_scenario(scenario_from_dict(spec.scenario), spec.perturb)
        alone = run(sc, engine="reference").summary
        assert row["run_id"] == spec.run_id
        assert row["param:gains.kc1"] == spec.params["gains.kc1"]
        for c in alone["criteria"]:
            key = f"c{c['id']}_" + "_".join(c["name"].split())
            assert row[f"{key}_passed"] == c["passed"]
            assert row[f"{key}_value"] == c["value"]
        assert row["lambda2_end"] == alone["lambda2_end"]
        assert row["min_distance"] == alone["min_distance"]
        assert row["passed_all"] == alone["passed_all"]
        want_wp = [math.nan if t is None else t for t in alone["waypoint_times"]]
        got_wp = [row[f"waypoint_{k + 1}_time"] for k in range(len(want_wp))]
        assert [str(x) for x in got_wp] == [str(x) for x in want_wp]
        # ... and run_point in this process gives the very same row.
        assert _same(_stable(run_point(spec)), _stable(row))
        assert _same(_stable(stored), _stable(row))
    # The perturbation made the runs differ from each other.
    assert len({r["min_distance"] for r in res.rows}) == 4


def test_killing_a_worker_mid_sweep_still_completes(client, tmp_path):
    sweep = sweep_from_dict(short_sweep({"gains.kc1": [3.0, 4.0, 5.0, 6.0, 7.0, 8.0]},
                                        duration=2.0))  # fmt: skip
    kill_busy_worker, killed = worker_killer()

    res = run_sweep(sweep, tmp_path, client=client, progress=False, figures=False,
                    on_row=kill_busy_worker)  # fmt: skip
    assert killed, "no worker was busy when the first row came back"
    assert len(res.rows) == 6
    assert all(r["status"] == "ok" for r in res.rows), [r.get("error") for r in res.rows]
    for spec, row in zip(sweep.runs, res.rows, strict=True):
        assert _same(_stable(run_point(spec)), _stable(row))
    client.wait_for_workers(2, timeout=60)  # the nanny brought the worker back


class _Interrupt(Exception):
    pass


def test_interrupted_sweep_resumes_and_skips_finished_runs(client, tmp_path):
    doc = short_sweep({"gains.kc1": [3.0, 4.0, 5.0, 6.0, 7.0]})
    sweep = sweep_from_dict(doc)
    seen: list[str] = []

    def interrupt_after_two(row: dict[str, Any], c: Any) -> None:
        seen.append(row["run_id"])
        if len(seen) == 2:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        run_sweep(sweep, tmp_path, client=client, progress=False, figures=False,
                  on_row=interrupt_after_two)  # fmt: skip
    assert [r["run_id"] for r in read_rows(tmp_path)] == sorted(
        seen, key=lambda k: [s.run_id for s in sweep.runs].index(k)
    )
    # A torn last line (killed while writing) is ignored.
    with (tmp_path / ROWS_FILE).open("a") as f:
        f.write('{"run_id": "torn", "ind')
    ran_again: list[str] = []
    res = run_sweep(sweep, tmp_path, client=client, progress=False, figures=False,
                    on_row=lambda row, c: ran_again.append(row["run_id"]))  # fmt: skip
    assert res.skipped == 2
    assert res.ran == 3
    assert set(ran_again).isdisjoint(seen)
    assert [r["run_id"] for r in res.rows] == [s.run_id for s in sweep.runs]
    # A third time nothing runs at all; a grown sweep runs only its new points.
    assert run_sweep(sweep, tmp_path, client=client, progress=False, figures=False).ran == 0
    grown = sweep_from_dict(short_sweep({"gains.kc1": [3.0, 4.0, 5.0, 6.0, 7.0, 8.0]}))
    res = run_sweep(grown, tmp_path, client=client, progress=False, figures=False)
    assert (res.ran, res.skipped, len(res.rows)) == (1, 5, 6)


def test_a_failing_run_is_recorded_with_its_error(client, tmp_path):
    sweep = sweep_from_dict(short_sweep({"gains.kc1": [5.0, -1.0], "agent.sensing_range": [150.0]}))
    res = run_sweep(sweep, tmp_path, client=client, progress=False, figures=True)
    ok, bad = res.rows
    assert ok["status"] == "ok"
    assert bad["status"] == "failed"
    assert "kc1" in bad["error"]
    assert "ScenarioError" in bad["error"]
    rows = read_results(tmp_path / "results.parquet")
    assert [r["status"] for r in rows] == ["ok", "failed"]
    assert rows[1]["error"] == bad["error"]
    assert rows[1]["c1_collision_avoidance_passed"] is None
    report = (tmp_path / "report.md").read_text()
    assert "1 failed" in report
    assert "kc1 must be a finite number >= 0" in report
    assert (tmp_path / "figures" / "success_gains_kc1.png").stat().st_size > 1000
    # Recorded failures are not re-run on resume unless asked.
    assert run_sweep(sweep, tmp_path, client=client, progress=False, figures=False).ran == 0
    again = run_sweep(sweep, tmp_path, client=client, progress=False, figures=False,
                      retry_failed=True)  # fmt: skip
    assert again.ran == 1


def test_command_line_runs_on_its_own_local_cluster_with_the_kernel(tmp_path: Path):
    import argparse
    import tomllib

    sweep_file = tmp_path / "s.toml"
    base = Path(__file__).resolve().parents[3] / "scenarios" / "thesis" / "3d-run1.toml"
    sweep_file.write_text(
        f'base = "{base}"\nengine = "kernel"\nduration = 1.0\n'
        '[grid]\n"agent.sensing_range" = [40.0, 150.0]\n'
    )
    assert tomllib.loads(sweep_file.read_text())["engine"] == "kernel"
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["sweep", str(sweep_file), "--out", str(tmp_path / "out"),
                              "--workers", "2", "--quiet"])  # fmt: skip
    assert args.func(args) == 0
    rows = read_results(tmp_path / "out" / "results.parquet")
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert [r["engine"] for r in rows] == ["kernel", "kernel"]
    # All five agents see each other at 150 m (λ2 = n), not all at 40 m.
    assert rows[1]["lambda2_end"] == pytest.approx(5.0)
    assert rows[0]["lambda2_end"] < 5.0


def test_command_line_sends_the_sweep_to_an_existing_scheduler(tmp_path: Path):
    """`--scheduler tcp://HOST:PORT`: a cluster started by hand with the `dask scheduler` and
    `dask worker` commands (as on other hosts, here on 127.0.0.1) runs the sweep; its rows
    equal those of each scenario run alone."""
    import json
    import subprocess
    import sys
    import time

    bin_dir = Path(sys.executable).parent
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen(
        [str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
         "--no-dashboard", "--scheduler-file", str(sched_file)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )]  # fmt: skip
    try:
        deadline = time.monotonic() + 60.0
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.2)  # the file is complete once written
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen(
            [str(bin_dir / "dask"), "worker", address, "--host", "127.0.0.1", "--nworkers", "1",
             "--nthreads", "1", "--no-dashboard"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        ))  # fmt: skip
        doc = short_sweep({"gains.kc1": [4.0, 6.0]})
        sweep_file = tmp_path / "s.toml"
        grid = doc.pop("grid")
        sweep_file.write_text(
            "".join(f'{k} = {json.dumps(v)}\n' for k, v in doc.items())
            + "[grid]\n" + "".join(f'"{k}" = {json.dumps(v)}\n' for k, v in grid.items())
        )
        out = tmp_path / "out"
        done = subprocess.run(
            [str(bin_dir / "swarm-guidance"), "sweep", str(sweep_file), "--out", str(out),
             "--scheduler", address, "--quiet"],
            capture_output=True, text=True, timeout=180,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        rows = read_results(out / "results.parquet")
        assert [r["status"] for r in rows] == ["ok", "ok"]
        sweep = sweep_from_dict(short_sweep({"gains.kc1": [4.0, 6.0]}))
        for row, spec in zip(rows, sweep.runs, strict=True):
            assert row["run_id"] == spec.run_id
            assert _same(_stable(row), _stable(run_point(spec)))
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
