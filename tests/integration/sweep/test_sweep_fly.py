"""Sweeps with flown runs as the evaluator: each point flown by JSBSim aircraft through the
guidance service in a process of its own, on ports that do not collide; several flown runs per
worker at once; a worker killed mid-sweep, its flights with it, and every run recovered."""

from __future__ import annotations

import argparse
import math
import os
import signal
import threading
import time
from dataclasses import fields, replace
from typing import Any, cast

import numpy as np
import pytest

from swarm_guidance.scenario import load_scenario
from swarm_guidance.sweep import (
    FlightError,
    close_flight_process,
    connect,
    fly_in_own_process,
    fly_scenario,
    register,
    run_point,
    run_sweep,
    sweep_from_dict,
)
from tests.integration.sweep.conftest import THESIS, same, short_sweep, stable, worker_killer

pytestmark = pytest.mark.timeout(240)

CHILD_MARK = "_flight_process_main"  # in the command line of a flight process


def flight_processes() -> list[int]:
    """Pids of the flights' own processes among this process's children."""
    import psutil

    pids = []
    for p in psutil.Process().children():
        try:
            if CHILD_MARK in " ".join(p.cmdline()):
                pids.append(p.pid)
        except psutil.Error:  # ended meanwhile
            continue
    return pids


def alive(pid: int) -> bool:
    import psutil

    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def test_flown_points_on_two_workers_at_once(client, tmp_path):
    doc = short_sweep({"gains.kc2": [3.0, 6.0]}, engine="fly", duration=6.0)
    sweep = sweep_from_dict(doc)
    res = run_sweep(sweep, tmp_path / "out", client=client, progress=False, figures=False)
    rows = sorted(res.rows, key=lambda r: r["index"])
    assert [r["status"] for r in rows] == ["ok", "ok"], [r.get("error") for r in rows]
    assert all(r["engine"] == "fly" for r in rows)
    assert all(r["duration"] > 5.0 for r in rows)
    # flown, not kinematic: the same point in the kinematic simulator gives other figures
    kin = run_point(sweep_from_dict({**doc, "engine": "kernel"}).runs[0])
    assert kin["status"] == "ok"
    assert abs(kin["min_distance"] - rows[0]["min_distance"]) > 0.1
    assert abs(kin["c3_speed_consensus_value"] - rows[0]["c3_speed_consensus_value"]) > 1e-3
    assert all(math.isfinite(r["lambda2_min"]) for r in rows)
    assert len({r["host"] for r in rows}) == 1
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## Best set" in report  # the gain search names its best set and margin
    assert "criteria passed" in report
    assert "margin" in report


def test_a_run_flown_in_its_own_process_equals_it_flown_in_this_one():
    """Records identical, the first flight of a new flight process and the next one in the
    same process (kept for this thread) alike."""
    sc = replace(load_scenario(THESIS / "2d-run1.toml"), duration=3.0)
    here, sc_here = fly_scenario(sc)
    assert here.R.shape == (59, 6, 3)
    try:
        for _ in range(2):
            there, sc_there = fly_in_own_process(sc)
            for f in fields(here):
                a, b = getattr(here, f.name), getattr(there, f.name)
                if isinstance(a, np.ndarray):
                    assert np.array_equal(a, b, equal_nan=True), f.name
                elif isinstance(a, float) and math.isnan(a):
                    assert math.isnan(b), f.name
                else:
                    assert a == b, f.name
            assert sc_there.params == sc_here.params  # the cruise raised alike
            assert len(flight_processes()) == 1  # one, kept
    finally:
        close_flight_process()
    assert not flight_processes()


def test_a_flight_that_fails_overruns_or_crashes_is_an_error_not_a_hang():
    with pytest.raises(FlightError, match="in the flight's process: AttributeError") as info:
        fly_in_own_process(cast(Any, "not a scenario"), timeout_s=60.0)
    assert CHILD_MARK in "".join(info.value.__notes__)  # the child's traceback comes along
    assert not flight_processes()  # not kept after a failure
    spec = sweep_from_dict(short_sweep({"gains.kc2": [3.0]}, engine="fly", duration=60.0)).runs[0]
    t0 = time.perf_counter()
    row = run_point(spec, fly_timeout_s=1.0)
    assert time.perf_counter() - t0 < 10.0
    assert row["status"] == "failed"
    assert row["error"].startswith("FlightError: the flight's process gave no result within")
    assert not flight_processes()  # killed, not left flying
    # a flight process that dies mid-flight (a crash, the OOM killer) is an error, not a hang
    errors: list[str] = []

    def fly_long() -> None:
        sc = replace(load_scenario(THESIS / "2d-run1.toml"), duration=120.0)
        try:
            fly_in_own_process(sc, timeout_s=60.0)
        except FlightError as e:
            errors.append(str(e))

    flying = threading.Thread(target=fly_long)
    flying.start()
    deadline = time.monotonic() + 30.0
    while not flight_processes() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    os.kill(flight_processes()[0], signal.SIGKILL)
    flying.join(30.0)
    assert errors
    assert errors[0].startswith("the flight's process ended with signal 9 and no result")
    assert not flight_processes()


def test_a_flight_process_ends_with_the_process_that_started_it(tmp_path):
    """A flight of two simulated minutes (some ten wall seconds) started by a process that is
    then SIGKILLed ends within two seconds; and the pipe alone (the portable way, the parent
    alive) ends a child once the parent's end of it closes."""
    import subprocess
    import sys

    import psutil

    starter = tmp_path / "start.py"
    starter.write_text(
        "from dataclasses import replace\n"
        "from swarm_guidance.scenario import load_scenario\n"
        "from swarm_guidance.sweep import fly_in_own_process\n"
        f"sc = replace(load_scenario({str(THESIS / '2d-run1.toml')!r}), duration=120.0)\n"
        "fly_in_own_process(sc)\n"
    )
    parent = subprocess.Popen([sys.executable, str(starter)])
    try:
        deadline = time.monotonic() + 30.0
        flights: list[int] = []
        while not flights and time.monotonic() < deadline:
            time.sleep(0.1)
            flights = [c.pid for c in psutil.Process(parent.pid).children()]
        assert flights, "the flight's process did not start"
        time.sleep(1.0)  # in the air
        assert alive(flights[0])
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        t0 = time.monotonic()
        while alive(flights[0]) and time.monotonic() - t0 < 2.0:
            time.sleep(0.05)
        assert not alive(flights[0]), "the flight outlived the process that started it"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()

    r, w = os.pipe()
    child = subprocess.Popen(
        [sys.executable, "-c", "import os, sys, time\n"
         "from swarm_guidance.sweep import _die_with_parent\n"
         "_die_with_parent(int(sys.argv[1]), os.getppid())\n"
         "time.sleep(60)\n", str(r)], pass_fds=(r,),
    )  # fmt: skip
    os.close(r)
    try:
        time.sleep(1.0)
        assert child.poll() is None
        os.close(w)  # as when the parent ends, on any POSIX system
        assert child.wait(timeout=5.0) == 70
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


def test_runs_per_worker_sizes_a_local_cluster_only():
    with pytest.raises(ValueError, match="nthreads"):
        connect("tcp://127.0.0.1:1", None, runs_per_worker=2)
    with pytest.raises(ValueError, match=">= 1"):
        connect(None, None, runs_per_worker=0)
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["sweep", "s.toml", "--out", "o", "--runs-per-worker", "2",
                              "--fly-timeout", "30"])  # fmt: skip
    assert (args.runs_per_worker, args.fly_timeout) == (2, 30.0)
    assert parser.parse_args(["sweep", "s.toml", "--out", "o"]).runs_per_worker == 1


def test_killing_a_worker_mid_flown_sweep_recovers_every_run(tmp_path):
    """Two local workers of two runs each (the sweep's own cluster): each holds two flights at
    once; one worker is SIGKILLed while a flight of its is in the air; its flight processes
    end with it, Dask re-runs its runs, and every row equals that run flown alone here."""
    sweep = sweep_from_dict(short_sweep({"gains.kc2": [2.0, 3.0, 4.0, 5.0, 6.0, 7.0]},
                                        engine="fly", duration=5.0))  # fmt: skip

    def flight_processes_of(c: Any, w: str) -> list[int]:
        def mine() -> list[int]:  # runs on the worker: pickled by value
            import psutil

            out = []
            for p in psutil.Process().children():
                try:
                    if "_flight_process_main" in " ".join(p.cmdline()):
                        out.append(p.pid)
                except psutil.Error:
                    continue
            return out

        return cast(list[int], c.run(mine, workers=[w])[w])

    lost: list[int] = []
    gone_after_s: list[float] = []

    def choose(c: Any) -> str | None:  # a worker running a run, with its flight processes
        for w, keys in c.processing().items():
            pids = flight_processes_of(c, w) if keys else []
            if pids:
                lost.extend(pids)
                return str(w)
        return None

    kill, killed = worker_killer(choose)

    def on_row(row: dict[str, Any], c: Any) -> None:
        if killed:
            return
        kill(row, c)
        if killed:  # just now: its flights must end with it, not fly on to their end
            t0 = time.monotonic()
            while any(alive(p) for p in lost) and time.monotonic() - t0 < 2.0:
                time.sleep(0.02)
            gone_after_s.append(time.monotonic() - t0)

    res = run_sweep(sweep, tmp_path, workers=2, runs_per_worker=2, progress=False,
                    figures=False, on_row=on_row)  # fmt: skip
    assert killed, "no worker had a flight in the air when a row came back"
    assert lost
    assert gone_after_s[0] < 2.0, "a killed worker's flight outlived it"
    assert not any(alive(p) for p in lost)
    assert [r["status"] for r in res.rows] == ["ok"] * 6, [r.get("error") for r in res.rows]
    # a worker held two runs at once: two of its rows overlap in time
    spans: dict[int, list[tuple[float, float]]] = {}
    for r in res.rows:
        spans.setdefault(r["pid"], []).append((r["started_at"], r["started_at"] + r["wall_s"]))
    assert any(a0 < b1 and b0 < a1 for v in spans.values()
               for k, (a0, a1) in enumerate(v) for b0, b1 in v[k + 1:])  # fmt: skip
    for spec, row in zip(sweep.runs, res.rows, strict=True):
        alone = run_point(spec, own_process=False)
        assert same(stable(alone), stable(row)), spec.params
