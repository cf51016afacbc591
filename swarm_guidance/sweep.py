"""Parameter sweeps on Dask: ``swarm-guidance sweep SWEEP.toml --out DIR``.

A sweep file names a base scenario and the fields to vary, by dotted path into the scenario
document (``gains.kc1``, ``agent.sensing_range``, ``initial.radii``, ``saturation.scheme``,
``duration``...), plus two derived fields: ``n_agents`` (re-splits the base's rings) and
``perturb.*`` (seeded perturbation of the initial state)::

    base = "../thesis/2d-run1.toml"   # relative to this file
    engine = "auto"                   # "kernel", "reference"; auto: as runner.choose_engine
    duration = 20.0                   # any top-level scenario key may be overridden here

    [grid]                            # the cartesian product of these lists
    "gains.kc1" = [4.0, 5.0, 6.0]
    "saturation.scheme" = ["none", "post"]

    [random]                          # n seeded draws, each combined with every grid point
    n = 8
    seed = 1
    "agent.sensing_range" = { uniform = [60.0, 150.0] }
    "gains.kp1" = { loguniform = [0.01, 0.2] }
    "perturb.seed" = { integers = [0, 1000000] }

    [perturb]                         # defaults of the perturbation (sd of normal noise)
    position_m = 2.0
    heading_deg = 3.0
    pitch_deg = 0.0
    speed_mps = 0.5

Distributions: ``uniform``, ``loguniform``, ``normal`` ([mean, sd]), ``integers`` ([lo, hi],
inclusive) and ``choice`` (a list). Every run is identified by a hash of its full scenario
document, perturbation and engine, so an interrupted sweep resumes where it stopped: finished
runs (``DIR/rows.jsonl``, one JSON row per line, appended as runs finish) are skipped.
``DIR/results.parquet`` holds one row per run (parameters, every criterion, λ2, minimum
separation, waypoint times; where and when it ran: ``host``, the worker's ``pid``,
``started_at`` in epoch seconds and ``wall_s``; a failed run has ``status = "failed"`` and its
error).
``DIR/report.md`` and ``DIR/figures/`` show the success rate of each criterion over each swept
parameter.

Runs go to a local Dask cluster on 127.0.0.1 sized to the machine (one single-threaded worker
process per core; with ``--runs-per-worker K``, cores / K worker processes of K threads, or
``--workers N`` of them) or, with ``--scheduler tcp://HOST:PORT``, to an existing cluster whose
workers have this package installed (each holds as many runs at once as it has threads,
``dask worker --nthreads K``). A worker lost mid-run has its runs re-run elsewhere by Dask.

Flown runs (``engine = "fly"``) are placed as follows. Each is flown in a process of its own,
not in the worker's (:func:`fly_in_own_process`), the worker's thread only waiting on it: a
worker of K threads flies K runs at once on K cores. In threads of one process they would
share one core, since a lock-step flight is CPU-bound under the GIL (two ran at 0.7x the
throughput of one after the other; bench/fly.py, pair case). Each flight takes a block of UDP
ports on 127.0.0.1 that is free when it starts (:func:`free_base_port`). The flight's process
dies with its worker (PR_SET_PDEATHSIG on Linux; everywhere, a pipe from the worker whose
end-of-file ends it), so a killed worker leaves no flight holding ports and Dask re-runs its
runs elsewhere; a flight that fails, or runs past ``--fly-timeout`` (default
:func:`fly_time_limit`) and is killed, is a failed row with its error. A lock-step flight is
deterministic: its row is the same whichever process flies it. Starting a flight process
costs about a second (Python, imports, loading the compiled law), so each worker thread keeps
its own for the next flight, and starts a new one only after a flight failed. Kinematic runs
stay in the worker's thread, so K > 1 does not speed them up.

The option is named ``--runs-per-worker`` rather than after Dask's threads: it says what a
worker holds at once, and the flights do not run in those threads.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import itertools
import json
import math
import os
import socket
import threading
import time
import tomllib
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from swarm_guidance.errors import ScenarioError, SwarmGuidanceError
from swarm_guidance.scenario import TOP_KEYS, Scenario, load_scenario, scenario_from_dict
from swarm_guidance.state import SwarmState, frame_from_heading

ROWS_FILE = "rows.jsonl"
RESULTS_FILE = "results.parquet"
REPORT_FILE = "report.md"
PERTURB_KEYS = ("seed", "position_m", "heading_deg", "pitch_deg", "speed_mps")
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "integers", "choice")
ENGINES = ("auto", "kernel", "reference", "fly")
_SWEEP_KEYS = {"base", "name", "engine", "grid", "random", "perturb"}


class SweepError(SwarmGuidanceError, ValueError):
    """A sweep file is malformed; the message names the file and the field."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: the swept values, the scenario document and the perturbation.

    params: swept path -> value; scenario: the complete scenario document (TOML data);
    perturb: perturbation settings (empty: none).
    """

    index: int
    params: dict[str, Any]
    scenario: dict[str, Any]
    perturb: dict[str, float]
    engine: str
    run_id: str


@dataclass
class Sweep:
    """A validated sweep: its runs in order and the swept paths."""

    name: str
    engine: str
    runs: list[RunSpec]
    swept: list[str]
    source: Path | None = None
    base_name: str = ""
    notes: list[str] = field(default_factory=list)


# ------------------------------------------------------------------ reading a sweep file


def load_sweep(path: str | Path, engine: str | None = None) -> Sweep:
    """Read a sweep TOML file and expand it into its runs (``engine`` overrides the file's)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise SweepError(f"{p}: cannot read file: {e.strerror}") from e
    except tomllib.TOMLDecodeError as e:
        raise SweepError(f"{p}: not valid TOML: {e}") from e
    return sweep_from_dict(data, source=p, engine=engine)


def _err(source: Path | None, fieldname: str, msg: str) -> SweepError:
    where = ": ".join(s for s in (str(source) if source else "", fieldname) if s)
    return SweepError(f"{where}: {msg}" if where else msg)


def _base_document(data: dict[str, Any], source: Path | None) -> dict[str, Any]:
    """The base scenario as a self-contained document (mission files resolved to waypoints)."""
    base = data.get("base")
    if isinstance(base, dict):
        doc = copy.deepcopy(base)
        scenario_from_dict(copy.deepcopy(doc))
        return doc
    if not isinstance(base, str):
        raise _err(source, "base", "expected the path of a scenario file (or a table)")
    bpath = (source.parent / base) if source is not None else Path(base)
    try:
        doc = tomllib.loads(bpath.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise _err(source, "base", f"cannot read scenario {bpath}: {e}") from e
    sc = load_scenario(bpath)
    doc.setdefault("name", sc.name)
    mission = doc.get("mission", {})
    if isinstance(mission, dict) and "file" in mission:
        # Workers may not see the file: carry the waypoints instead.
        dim = 2 if sc.model == "2d" else 3
        doc["mission"] = {
            "waypoints": [list(map(float, w[:dim])) for w in sc.waypoints_m],
            "switch_radius": sc.switch_radius_m,
        }
    return doc


def sweep_from_dict(
    data: dict[str, Any], source: Path | None = None, engine: str | None = None
) -> Sweep:
    """Validate a parsed sweep document and expand it (see the module docstring)."""
    top_overrides = {k: v for k, v in data.items() if k in TOP_KEYS and k != "name"}
    unknown = sorted(set(data) - _SWEEP_KEYS - set(TOP_KEYS))
    if unknown:
        raise _err(source, unknown[0], f"unknown key; expected one of {sorted(_SWEEP_KEYS)} "
                   "or a top-level scenario key")  # fmt: skip
    base = _base_document(data, source)
    for k, v in top_overrides.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            base[k] = {**base[k], **v}  # a table in the sweep file updates the base's
        else:
            base[k] = v
    eng = engine or data.get("engine", "auto")
    if eng not in ENGINES:
        raise _err(source, "engine", f"expected one of {ENGINES}, got {eng!r}")
    name = data.get("name", source.stem if source else "sweep")
    if not isinstance(name, str):
        raise _err(source, "name", f"expected a string, got {name!r}")

    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        raise _err(source, "grid", "expected a table of path = [values]")
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise _err(source, f"grid.{k}", "expected a non-empty list of values")
    rnd = data.get("random", {})
    if not isinstance(rnd, dict):
        raise _err(source, "random", "expected a table")
    n_draws = rnd.get("n", 0 if not rnd else None)
    if isinstance(n_draws, bool) or not isinstance(n_draws, int) or n_draws < 0:
        raise _err(source, "random.n", f"expected an integer >= 0, got {n_draws!r}")
    seed = rnd.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise _err(source, "random.seed", f"expected an integer, got {seed!r}")
    dists = {k: v for k, v in rnd.items() if k not in ("n", "seed")}
    for k, v in dists.items():
        _check_distribution(source, f"random.{k}", v)
    perturb_defaults = data.get("perturb", {})
    if not isinstance(perturb_defaults, dict):
        raise _err(source, "perturb", "expected a table")
    for k, v in perturb_defaults.items():
        if k not in PERTURB_KEYS:
            raise _err(source, f"perturb.{k}", f"unknown key; expected one of {PERTURB_KEYS}")
        if isinstance(v, bool) or not isinstance(v, int | float) or v < 0:
            raise _err(source, f"perturb.{k}", f"expected a number >= 0, got {v!r}")

    paths = list(grid) + [k for k in dists if k not in grid]
    if len(paths) != len(set(grid) | set(dists)):
        raise _err(source, "random", "a path is both in [grid] and in [random]")
    for path in paths:
        _check_path(source, base, path, grid[path][0] if path in grid else _sample_one(dists[path]))

    draws: list[dict[str, Any]] = [{}]
    if dists:
        rng = np.random.default_rng(seed)
        draws = [{k: _draw(rng, dists[k]) for k in dists} for _ in range(n_draws or 0)]
    points = [dict(zip(grid, combo, strict=True)) for combo in itertools.product(*grid.values())]
    runs: list[RunSpec] = []
    for g in points:
        for d in draws:
            params = {**g, **d}
            doc, perturb = apply_overrides(base, params, perturb_defaults)
            rid = run_id(doc, perturb, eng)
            runs.append(RunSpec(len(runs), params, doc, perturb, eng, rid))
    return Sweep(name=name, engine=eng, runs=runs, swept=paths, source=source,
                 base_name=str(base.get("name", "")))  # fmt: skip


def _check_distribution(source: Path | None, where: str, v: Any) -> None:
    if not isinstance(v, dict) or len(v) != 1 or next(iter(v)) not in DISTRIBUTIONS:
        raise _err(source, where, f"expected {{ kind = [...] }} with kind one of {DISTRIBUTIONS}")
    kind, args = next(iter(v.items()))
    if not isinstance(args, list) or not args:
        raise _err(source, where, f"{kind}: expected a list of arguments")
    if kind != "choice":
        if len(args) != 2 or not all(isinstance(a, int | float) for a in args):
            raise _err(source, where, f"{kind}: expected two numbers")
        if kind in ("uniform", "loguniform", "integers") and args[0] > args[1]:
            raise _err(source, where, f"{kind}: expected low <= high")
        if kind == "loguniform" and args[0] <= 0:
            raise _err(source, where, "loguniform: expected low > 0")


def _draw(rng: np.random.Generator, dist: dict[str, Any]) -> Any:
    kind, args = next(iter(dist.items()))
    if kind == "uniform":
        return float(rng.uniform(args[0], args[1]))
    if kind == "loguniform":
        return float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))
    if kind == "normal":
        return float(rng.normal(args[0], args[1]))
    if kind == "integers":
        return int(rng.integers(int(args[0]), int(args[1]), endpoint=True))
    return args[int(rng.integers(0, len(args)))]


def _sample_one(dist: dict[str, Any]) -> Any:
    return _draw(np.random.default_rng(0), dist)


def _check_path(source: Path | None, base: dict[str, Any], path: str, value: Any) -> None:
    """A swept path must name a scenario field: try it on the base, reject unknown keys."""
    head = path.split(".")[0]
    if path == "n_agents" or head == "perturb":
        if head == "perturb" and path.split(".", 1)[-1] not in PERTURB_KEYS:
            raise _err(source, path, f"unknown perturbation; expected perturb.{PERTURB_KEYS}")
        if path == "n_agents" and "initial" not in base:
            raise _err(source, path, "n_agents needs a base scenario with an [initial] table")
        return
    if head not in TOP_KEYS or head == "name":
        raise _err(source, path, "not a scenario field")
    try:
        doc, _ = apply_overrides(base, {path: value}, {})
        scenario_from_dict(doc)
    except ScenarioError as e:
        if "unknown key" in str(e):
            raise _err(source, path, f"not a scenario field ({e})") from e
    except (ValueError, TypeError, KeyError):
        pass  # a bad value, not a bad path: that run will be recorded as failed


# ------------------------------------------------------------------ one run


def apply_overrides(
    base: dict[str, Any], params: dict[str, Any], perturb_defaults: dict[str, Any]
) -> tuple[dict[str, Any], dict[str, float]]:
    """The scenario document with the swept values set, and the perturbation settings."""
    doc = copy.deepcopy(base)
    perturb = {k: float(v) for k, v in perturb_defaults.items()}
    for path, value in params.items():
        keys = path.split(".")
        if keys[0] == "perturb":
            perturb[keys[1]] = float(value)
        elif path == "n_agents":
            _set_n_agents(doc, int(value))
        else:
            node = doc
            for k in keys[:-1]:
                node = node.setdefault(k, {})
                if not isinstance(node, dict):
                    raise ScenarioError(f"{path}: {k} is not a table")
            node[keys[-1]] = copy.deepcopy(value)
    if perturb and "seed" not in perturb:
        perturb["seed"] = 0.0
    return doc, perturb


def _set_n_agents(doc: dict[str, Any], n: int) -> None:
    """Re-split the rings of [initial] over n agents in the base's proportions; informed
    agents beyond n are dropped (agent 1 is informed if none remains)."""
    ini = doc.get("initial")
    if not isinstance(ini, dict) or "counts" not in ini:
        raise ScenarioError("n_agents needs an [initial] table with counts")
    if n < 1:
        raise ScenarioError(f"n_agents must be >= 1, got {n}")
    counts = [int(c) for c in ini["counts"]]
    total = sum(counts)
    share = [n * c / total for c in counts]
    new = [math.floor(s) for s in share]
    for k in sorted(range(len(share)), key=lambda k: new[k] - share[k])[: n - sum(new)]:
        new[k] += 1
    keep = [k for k, c in enumerate(new) if c > 0]
    ini["counts"] = [new[k] for k in keep]
    for key in ("radii", "phases_deg", "altitudes"):
        if key in ini:
            ini[key] = [ini[key][k] for k in keep]
    informed = [i for i in ini.get("informed", []) if isinstance(i, int) and i <= n]
    ini["informed"] = informed or [1]


def run_id(doc: dict[str, Any], perturb: dict[str, float], engine: str) -> str:
    """A stable identity of a run: hash of its scenario document, perturbation and engine."""
    text = json.dumps({"scenario": doc, "perturb": perturb, "engine": engine}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def perturbed(sc: Scenario, perturb: dict[str, float]) -> Scenario:
    """The scenario with its initial state perturbed by seeded normal noise.

    perturb: seed, position_m (sd per axis; horizontal only in 2D), heading_deg, pitch_deg
    (3D only) and speed_mps (speeds kept >= 0.1 m/s). The four noise arrays are always drawn,
    in this order, so a seed gives the same noise whatever the amplitudes.
    """
    if not perturb:
        return sc
    rng = np.random.default_rng(int(perturb.get("seed", 0)))
    s = sc.initial
    n = s.n_agents
    dR = rng.normal(0.0, 1.0, (n, 3)) * perturb.get("position_m", 0.0)
    dh = np.deg2rad(rng.normal(0.0, 1.0, n) * perturb.get("heading_deg", 0.0))
    dp = np.deg2rad(rng.normal(0.0, 1.0, n) * perturb.get("pitch_deg", 0.0))
    du = rng.normal(0.0, 1.0, n) * perturb.get("speed_mps", 0.0)
    if sc.model == "2d":
        dR[:, 2] = 0.0
        dp[:] = 0.0
    heading = np.arctan2(s.T[:, 1], s.T[:, 0]) + dh
    pitch = np.arcsin(np.clip(s.T[:, 2], -1.0, 1.0)) + dp
    T, N, B = frame_from_heading(heading, pitch)
    u = np.maximum(s.u + du, 0.1)
    return replace(sc, initial=SwarmState(R=s.R + dR, T=T, N=N, B=B, u=u))


def _slug(name: str) -> str:
    return "_".join(name.lower().replace("-", " ").split())


def _param_value(v: Any) -> Any:
    if isinstance(v, bool | str):
        return v
    if isinstance(v, int | float):
        return float(v)
    return json.dumps(v)


def run_point(
    spec: RunSpec, threads: int = 1, own_process: bool = True, fly_timeout_s: float | None = None
) -> dict[str, Any]:
    """Run one sweep point and return its row; any error is caught and recorded in the row.

    threads: the kernel's threads (kinematic runs). A flown run is flown in a process of its
    own (:func:`fly_in_own_process`, its time limit ``fly_timeout_s``, default
    :func:`fly_time_limit`) unless ``own_process`` is False (then in this process, as
    :func:`fly_scenario`); the row is the same either way, but for where and when it ran
    (``host``, ``pid``, ``started_at``, ``wall_s``).
    """
    from swarm_guidance.evaluation import evaluate, summary

    row: dict[str, Any] = {"run_id": spec.run_id, "index": spec.index, "engine": spec.engine}
    row.update({f"param:{k}": _param_value(v) for k, v in spec.params.items()})
    # where and when it ran: which runs a worker held at once
    row.update(pid=os.getpid(), started_at=time.time())
    t0 = time.perf_counter()
    try:
        sc = perturbed(scenario_from_dict(copy.deepcopy(spec.scenario)), spec.perturb)
        row["engine"] = resolve_engine(sc, spec.engine)
        if row["engine"] == "fly":
            traj, sc = fly_in_own_process(sc, fly_timeout_s) if own_process else fly_scenario(sc)
        else:
            traj = simulate_scenario(sc, row["engine"], threads=threads)
        crit = evaluate(traj, sc.params)
        summ = summary(traj, sc.params, crit)
        row["lambda2_min"] = float(np.min(traj.lambda2[traj.t >= min(1.0, traj.t[-1])]))
        row["min_speed"] = float(np.min(traj.u))
    except Exception as e:  # every failure of a run is data, not a crash of the sweep
        row.update(status="failed", error=f"{type(e).__name__}: {e}",
                   traceback="".join(traceback.format_exception(e))[-4000:])  # fmt: skip
        row["wall_s"] = time.perf_counter() - t0
        return row
    row.update(status="ok", error="", traceback="")
    for c in summ["criteria"]:
        key = f"c{c['id']}_{_slug(c['name'])}"
        row[f"{key}_passed"] = c["passed"]
        row[f"{key}_value"] = float(c["value"])
        row[f"{key}_limit"] = float(c["limit"])
    row["passed_all"] = bool(summ["passed_all"])
    row["lambda2_start"] = float(summ["lambda2_start"])
    row["lambda2_end"] = float(summ["lambda2_end"])
    row["min_distance"] = float(summ["min_distance"])
    row["nearest_neighbour_end_min"] = float(min(summ["nearest_neighbour_end"], default=math.nan))
    for k, t in enumerate(summ["waypoint_times"]):
        row[f"waypoint_{k + 1}_time"] = math.nan if t is None else float(t)
    row["n_agents"] = int(summ["n_agents"])
    row["duration"] = float(summ["duration"])
    row["wall_s"] = time.perf_counter() - t0
    row["host"] = socket.gethostname()
    return row


def resolve_engine(sc: Scenario, engine: str) -> str:
    """``kernel`` or ``reference`` for this scenario (``auto``: the kernel unless the scenario
    needs the reference law), as :func:`swarm_guidance.runner.choose_engine` decides; ``fly``:
    flown by JSBSim aircraft through the guidance service (:func:`fly_scenario`)."""
    if engine == "fly":
        return "fly"
    from swarm_guidance.runner import choose_engine

    return choose_engine(sc, engine)


def free_base_port(n_aircraft: int, tries: int = 50) -> int:
    """A base port whose n_aircraft ports (step 10) on 127.0.0.1 are free now, at random in
    20000-60000, so flown runs on one host's workers do not collide (a port taken between
    this check and the run's bind fails that run, recorded like any other failure)."""
    import random

    rng = random.Random()
    for _ in range(tries):
        base = rng.randrange(20000, 60000 - 10 * n_aircraft, 10)
        socks = []
        try:
            for i in range(n_aircraft):
                s_ = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s_)
                s_.bind(("127.0.0.1", base + 10 * i))
        except OSError:
            continue
        finally:
            for s_ in socks:
                s_.close()
        return base
    raise OSError("no free block of UDP ports for the flown run")


def fly_scenario(sc: Scenario) -> tuple[Any, Scenario]:
    """Fly ``sc`` with JSBSim aircraft through the service (``fly``'s defaults: X8, tecs,
    rejoin on) on free loopback ports; returns the flown trajectory and the scenario as flown
    (its cruise raised to what the aircraft can fly)."""
    from swarm_guidance.service.fly import FlyOptions, fly

    run = fly(sc, FlyOptions(tlog=False, base_port=free_base_port(sc.n_agents)))
    return run.trajectory, run.scenario


class FlightError(SwarmGuidanceError, RuntimeError):
    """A flown run's own process failed, was ended, or overran its time limit."""


# A flight process: ``python -c _CHILD REQUESTS RESULTS WATCH PPID`` (see _flight_process_main).
_CHILD = "from swarm_guidance.sweep import _flight_process_main; _flight_process_main()"
_FLIGHT_EXIT_PARENT_GONE = 70
_flight_processes = threading.local()  # .process: this thread's _FlightProcess


def fly_time_limit(sc: Scenario) -> float:
    """Wall seconds a flown run of ``sc`` may take in its own process before it is ended: two
    minutes for start-up, plus the simulated duration once per 20 aircraft (at least once).
    Measured flights run 2.5x to 4.6x real time with 45 aircraft, 0.4x to 0.9x with 250
    (docs/speed.md), so this is some five times the expected wall time or more."""
    return 120.0 + float(sc.duration) * max(1.0, sc.n_agents / 20.0)


def fly_in_own_process(sc: Scenario, timeout_s: float | None = None) -> tuple[Any, Scenario]:
    """:func:`fly_scenario` in a process of its own; the calling thread only waits.

    Why: a lock-step flight is CPU-bound under the GIL, so two flights in threads of one
    process run slower than one after the other (bench fly pair case, 0.7x); in processes of
    their own, a Dask worker with K threads flies K runs at once on K cores. Each thread has
    one flight process, started at its first flight and kept for the next ones (starting one
    costs about a second: Python, imports, loading the compiled law), and a new one after a
    flight that failed. The process dies with this one (PR_SET_PDEATHSIG on Linux, and
    everywhere a pipe whose only writer is this process, which it reads end-of-file from when
    this process ends), so a killed worker leaves no flight behind holding its ports. The
    scenario goes there and the trajectory comes back pickled through pipes. Raises FlightError
    if the flight fails (with its error and, as a note, its traceback), if the process ends
    without a result (its exit status and the end of its stderr), or if no result comes within
    ``timeout_s`` (default :func:`fly_time_limit`; the process is then killed). A lock-step
    flight is deterministic: the result equals the same flight flown in this process.
    """
    limit = fly_time_limit(sc) if timeout_s is None else float(timeout_s)
    proc: _FlightProcess | None = getattr(_flight_processes, "process", None)
    if proc is None or not proc.alive():
        if proc is not None:
            proc.close()
        proc = _flight_processes.process = _FlightProcess()
    try:
        result = proc.fly(sc, limit)
        if result[0] != "ok":
            e = FlightError(f"in the flight's process: {result[1]}")
            e.add_note(f"the flight's process's traceback:\n{result[2]}")  # kept in the row
            raise e
    except BaseException:
        close_flight_process()  # whatever state a failed flight left, the next starts clean
        raise
    traj, flown = result[1]
    return traj, flown


def close_flight_process() -> None:
    """End this thread's flight process, if it has one (the next flight starts another)."""
    proc: _FlightProcess | None = getattr(_flight_processes, "process", None)
    _flight_processes.process = None
    if proc is not None:
        proc.close()


class _FlightProcess:
    """A process that flies the scenarios sent to it one after another (fly_in_own_process).

    Three pipes: requests (pickled scenarios) to it, results (pickled tuples) from it, and a
    watch pipe nothing is written to, whose end-of-file tells it this process has ended.
    """

    def __init__(self) -> None:
        import subprocess
        import sys
        import tempfile
        from multiprocessing.connection import Connection

        req_r, req_w = os.pipe()  # all non-inheritable: no other child holds an end
        res_r, res_w = os.pipe()
        watch_r, watch_w = os.pipe()
        # a file object, so that the end closes with it if this thread ends without close()
        self._watch = os.fdopen(watch_w, "wb", buffering=0)
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 (open as long as the process)
        child_fds = (req_r, res_w, watch_r)
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", _CHILD, *map(str, child_fds), str(os.getpid())],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=self._stderr,
                pass_fds=child_fds, close_fds=True,
            )  # fmt: skip
        except BaseException:
            for fd in (req_w, res_r):
                os.close(fd)
            self._watch.close()
            self._stderr.close()
            raise
        finally:
            for fd in child_fds:
                os.close(fd)
        self._requests = Connection(req_w, readable=False)
        self._results = Connection(res_r, writable=False)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def fly(self, sc: Scenario, limit_s: float) -> tuple[Any, ...]:
        """("ok", (trajectory, scenario)) or ("failed", error, traceback)."""
        try:
            self._stderr.seek(0)  # this flight's stderr only (the offset is the child's too)
            self._stderr.truncate()
            self._requests.send(sc)
            if not self._results.poll(limit_s):
                raise FlightError(f"the flight's process gave no result within its time limit "
                                  f"of {limit_s:.0f} s and was killed")  # fmt: skip
            result: tuple[Any, ...] = self._results.recv()
            return result
        except (EOFError, OSError):  # it ended: a crash, a signal, the OOM killer
            raise FlightError(self._ended()) from None

    def _ended(self) -> str:
        import subprocess

        try:
            code = self.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            code = self.proc.wait()
        how = f"signal {-code}" if code < 0 else f"exit status {code}"
        self._stderr.seek(0, os.SEEK_END)
        self._stderr.seek(max(0, self._stderr.tell() - 1500))
        tail = self._stderr.read().decode("utf-8", "replace").strip()
        return f"the flight's process ended with {how} and no result" + (
            f"; its stderr ends: {tail}" if tail else "")  # fmt: skip

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._requests.close()
        self._results.close()
        self._watch.close()
        self._stderr.close()


def _die_with_parent(watch_fd: int, parent_pid: int) -> None:
    """End this process when its parent ends: at once by the kernel on Linux
    (PR_SET_PDEATHSIG, sent when the parent's thread that started this process ends, which
    takes a worker thread's flight process with the thread), and on any POSIX system when the
    pipe ``watch_fd`` reads end-of-file (the parent holds its only write end)."""
    import signal
    import sys

    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL))
    if os.getppid() != parent_pid:  # the parent ended before the line above
        os._exit(_FLIGHT_EXIT_PARENT_GONE)

    def watch() -> None:
        try:
            os.read(watch_fd, 1)  # nothing is ever written: returns when the writer is gone
        finally:
            os._exit(_FLIGHT_EXIT_PARENT_GONE)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _flight_process_main() -> None:
    """A flight process (see _FlightProcess): argv is REQUESTS RESULTS WATCH PPID."""
    import signal
    import sys
    from multiprocessing.connection import Connection

    req_fd, res_fd, watch_fd, ppid = (int(x) for x in sys.argv[1:5])
    # Ctrl-C at a terminal reaches the whole process group: the sweep handles it, and this
    # process ends with its worker
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent(watch_fd, ppid)
    requests = Connection(req_fd, writable=False)
    results = Connection(res_fd, readable=False)
    while True:
        try:
            sc = requests.recv()
        except EOFError:  # the parent closed its end: no more flights
            return
        try:
            result: tuple[Any, ...] = ("ok", fly_scenario(sc))
        except Exception as e:  # reported to the parent, which records it in the run's row
            result = ("failed", f"{type(e).__name__}: {e}",
                      "".join(traceback.format_exception(e))[-3000:])  # fmt: skip
        results.send(result)


def simulate_scenario(sc: Scenario, engine: str = "kernel", threads: int | None = None) -> Any:
    """Simulate a scenario with the compiled kernel or the reference simulator."""
    if engine == "kernel":
        from swarm_guidance.kernel import simulate_fast

        return simulate_fast(sc.problem(), sc.initial, sc.dt, sc.duration, sc.log_every,
                             threads=threads)  # fmt: skip
    if engine == "reference":
        from swarm_guidance.simulate import simulate

        return simulate(sc.problem(), sc.initial, sc.dt, sc.duration, sc.log_every)
    raise ValueError(f"unknown engine {engine!r}; expected one of {ENGINES}")


# ------------------------------------------------------------------ running a sweep


def read_rows(out: Path) -> list[dict[str, Any]]:
    """Rows recorded so far in out/rows.jsonl (a torn last line is ignored); last one wins."""
    path = out / ROWS_FILE
    if not path.exists():
        return []
    rows: dict[str, dict[str, Any]] = {}
    with path.open(encoding="utf-8") as f:
        for line in f:
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(row, dict) and "run_id" in row:
                rows[row["run_id"]] = row
    return sorted(rows.values(), key=lambda r: r.get("index", 0))


def _end_torn_line(path: Path) -> None:
    """Terminate a last line left unfinished by an interruption, so new rows start clean."""
    if path.exists() and path.stat().st_size > 0:
        with path.open("rb+") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                f.write(b"\n")


@dataclass
class SweepResult:
    """What a sweep produced: every row (old and new), how many ran now and were skipped."""

    rows: list[dict[str, Any]]
    ran: int
    skipped: int
    results: Path
    report: Path | None


def connect(
    scheduler: str | None, workers: int | None, runs_per_worker: int = 1
) -> tuple[Any, Any]:
    """(client, cluster): a client of the scheduler at ``scheduler`` (cluster None), or of a
    new local cluster on 127.0.0.1 with ``workers`` processes (default: one per core, divided
    by runs_per_worker) of ``runs_per_worker`` threads each, which the caller closes after the
    client. A worker runs as many runs at once as it has threads; a flown run waits in its
    thread on a process of its own, so a worker of K threads flies K runs on K cores. The
    workers of an existing cluster have the threads they were started with
    (``dask worker --nthreads K``)."""
    from distributed import Client, LocalCluster

    if type(runs_per_worker) is not int or runs_per_worker < 1:
        raise ValueError(f"runs_per_worker must be an integer >= 1, got {runs_per_worker!r}")
    if scheduler:
        if runs_per_worker != 1:
            raise ValueError("runs_per_worker sizes a local cluster; the workers of an existing "
                             "one run as many runs at once as their threads "
                             "(dask worker --nthreads K)")  # fmt: skip
        return Client(scheduler), None
    n = workers or max(1, (os.cpu_count() or 1) // runs_per_worker)
    cluster = LocalCluster(host="127.0.0.1", n_workers=n, threads_per_worker=runs_per_worker,
                           processes=True, dashboard_address="127.0.0.1:0")  # fmt: skip
    return Client(cluster), cluster


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    *,
    client: Any = None,
    scheduler: str | None = None,
    workers: int | None = None,
    runs_per_worker: int = 1,
    fly_timeout_s: float | None = None,
    progress: bool = True,
    retry_failed: bool = False,
    figures: bool = True,
    on_row: Callable[[dict[str, Any], Any], None] | None = None,
) -> SweepResult:
    """Run the sweep's unfinished runs on Dask and write rows, results.parquet and the report.

    client: an existing ``distributed.Client``; else ``scheduler`` (tcp://HOST:PORT) or a local
    cluster on 127.0.0.1 with ``workers`` processes of ``runs_per_worker`` threads (default:
    as many single-threaded processes as cores; see :func:`connect`). Each flown run is flown
    in a process of its own, killed after ``fly_timeout_s`` (default :func:`fly_time_limit`).
    on_row(row, client) is called after each row is recorded (for tests and monitoring).
    """
    from distributed import as_completed

    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    done = {r["run_id"]: r for r in read_rows(outdir)}
    wanted = {s.run_id for s in sweep.runs}
    todo = [s for s in sweep.runs if s.run_id not in done
            or (retry_failed and done[s.run_id].get("status") != "ok")]  # fmt: skip
    skipped = len(sweep.runs) - len(todo)

    cluster = None
    own_client = client is None
    if todo and client is None:
        client, cluster = connect(scheduler, workers, runs_per_worker)
    bar = None
    try:
        if todo:
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(sweep.runs), initial=skipped, desc=sweep.name, unit="run")
            futures = {
                client.submit(run_point, s, fly_timeout_s=fly_timeout_s,
                              key=f"sweep-{sweep.name}-{s.run_id}", pure=False): s
                for s in todo
            }  # fmt: skip
            _end_torn_line(outdir / ROWS_FILE)
            with (outdir / ROWS_FILE).open("a", encoding="utf-8") as journal:
                for fut in as_completed(list(futures)):
                    spec = futures[fut]
                    try:
                        row = fut.result()
                    except Exception as e:  # lost to the cluster (e.g. too many worker deaths)
                        row = {"run_id": spec.run_id, "index": spec.index,
                               "engine": spec.engine, "status": "failed",
                               "error": f"{type(e).__name__}: {e}", "traceback": ""}  # fmt: skip
                        row.update({f"param:{k}": _param_value(v) for k, v in spec.params.items()})
                    journal.write(json.dumps(row) + "\n")
                    journal.flush()
                    done[spec.run_id] = row
                    if bar is not None:
                        bar.update(1)
                    if on_row is not None:
                        on_row(row, client)
    finally:
        if bar is not None:
            bar.close()
        if own_client and client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    rows = sorted((r for k, r in done.items() if k in wanted), key=lambda r: r["index"])
    results = write_results(rows, outdir / RESULTS_FILE)
    report = write_report(sweep, rows, outdir, figures=figures)
    return SweepResult(rows=rows, ran=len(todo), skipped=skipped, results=results, report=report)


def write_results(rows: list[dict[str, Any]], path: Path) -> Path:
    """One parquet row per run; columns are the union of the rows' keys (missing: null)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols: dict[str, list[Any]] = {}
    for r in rows:
        for k in r:
            cols.setdefault(k, [])
    for r in rows:
        for k, v in cols.items():
            v.append(r.get(k))
    table = pa.table({k: pa.array(v) for k, v in cols.items()})
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a results.parquet as dicts."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


# ------------------------------------------------------------------ report


def _groups(values: list[Any]) -> list[tuple[str, float | None, list[int]]]:
    """Group row indices by parameter value: (label, x or None if categorical, members).
    Up to 12 distinct numbers are kept as they are; more are put into 6 quantile bins."""
    idx = [k for k, v in enumerate(values) if v is not None]
    distinct = sorted({values[k] for k in idx}, key=lambda v: (isinstance(v, str), v))
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in distinct)
    if not numeric or len(distinct) <= 12:
        return [(str(v), float(v) if numeric else None, [k for k in idx if values[k] == v])
                for v in distinct]  # fmt: skip
    x = np.array([float(values[k]) for k in idx])
    edges = np.unique(np.quantile(x, np.linspace(0, 1, 7)))
    out = []
    for b in range(len(edges) - 1):
        lo, hi = edges[b], edges[b + 1]
        last = b == len(edges) - 2
        members = [k for k, v in zip(idx, x, strict=True) if lo <= v < hi or (last and v == hi)]
        if members:
            out.append((f"[{lo:.4g}, {hi:.4g}{']' if last else ')'}", 0.5 * (lo + hi), members))
    return out


def write_report(sweep: Sweep, rows: list[dict[str, Any]], out: Path, figures: bool = True) -> Path:
    """report.md with success rates per criterion over each swept parameter, and figures."""
    ok = [r for r in rows if r.get("status") == "ok"]
    failed = [r for r in rows if r.get("status") != "ok"]
    crit = sorted({k[: -len("_passed")] for r in ok for k in r if k.endswith("_passed")},
                  key=lambda k: int(k[1:].split("_")[0]))  # fmt: skip
    lines = [f"# Sweep {sweep.name}", "",
             f"Base scenario {sweep.base_name!r}, engine {sweep.engine}: {len(rows)} runs, "
             f"{len(ok)} finished, {len(failed)} failed.", ""]  # fmt: skip
    if ok:
        walls = [r["wall_s"] for r in ok]
        lines += [f"Wall time per run: median {np.median(walls):.3g} s, total {sum(walls):.3g} s.",
                  "", "Success rate over all finished runs:", ""]  # fmt: skip
        for c in crit:
            vals = [bool(r[f"{c}_passed"]) for r in ok if r.get(f"{c}_passed") is not None]
            if vals:
                lines.append(f"- {c}: {np.mean(vals):.0%} of {len(vals)}")
        lines.append(f"- all criteria: {np.mean([bool(r['passed_all']) for r in ok]):.0%}")
        lines.append("")
    lines += _best_set(sweep, ok, crit)
    figdir = out / "figures"
    for path in sweep.swept:
        col = f"param:{path}"
        groups = _groups([r.get(col) for r in ok])
        if not groups:
            continue
        lines += [f"## Success rate over `{path}`", "",
                  "| value | runs | " + " | ".join(c.split("_", 1)[0] for c in crit) + " | all |",
                  "|---" * (len(crit) + 3) + "|"]  # fmt: skip
        rates: dict[str, list[float]] = {c: [] for c in [*crit, "all"]}
        for label, _x, members in groups:
            cells = []
            for c in crit:
                vals = [bool(ok[k][f"{c}_passed"]) for k in members
                        if ok[k].get(f"{c}_passed") is not None]  # fmt: skip
                rate = float(np.mean(vals)) if vals else math.nan
                rates[c].append(rate)
                cells.append("n/a" if math.isnan(rate) else f"{rate:.0%}")
            allr = float(np.mean([bool(ok[k]["passed_all"]) for k in members]))
            rates["all"].append(allr)
            lines.append(f"| {label} | {len(members)} | " + " | ".join(cells) + f" | {allr:.0%} |")
        lines.append("")
        if figures:
            fig = _plot_rates(path, groups, rates, figdir)
            lines += [f"![success rate over {path}](figures/{fig.name})", ""]
    if failed:
        lines += ["## Failed runs", ""]
        for r in failed[:50]:
            params = {k[6:]: v for k, v in r.items() if k.startswith("param:")}
            lines.append(f"- run {r['index']} ({r['run_id']}) {params}: {r.get('error', '')}")
        lines.append("")
    legend = ", ".join(c.split("_", 1)[0] + " = " + c.split("_", 1)[1].replace("_", " ")
                       for c in crit)  # fmt: skip
    if legend:
        lines += [f"Criteria: {legend} (docs/design/law.md §6).", ""]
    path_md = out / REPORT_FILE
    path_md.write_text("\n".join(lines), encoding="utf-8")
    return path_md


def criterion_slack(key: str, value: float, limit: float) -> float:
    """How far a criterion's value is inside its limit, relative to the limit (negative:
    failed by that much). Criterion 1 (collision avoidance) must stay above its limit; the
    others below theirs."""
    if not (math.isfinite(value) and math.isfinite(limit)) or limit == 0:
        return math.nan
    above = key.startswith("c1_")
    return (value - limit) / abs(limit) if above else (limit - value) / abs(limit)


def rank(rows: list[dict[str, Any]], crit: list[str]) -> list[tuple[int, float, str, int]]:
    """The finished rows best first: (criteria passed, margin, tightest criterion, row index),
    by criteria passed, then by margin: the smallest slack over the criteria it passes (how
    near it is to losing one; NaN if it passes none)."""
    out = []
    for k, r in enumerate(rows):
        passed, slacks = 0, []
        for c in crit:
            if r.get(f"{c}_passed") is None or not bool(r[f"{c}_passed"]):
                continue
            passed += 1
            sl = criterion_slack(c, r.get(f"{c}_value", math.nan), r.get(f"{c}_limit", math.nan))
            if math.isfinite(sl):
                slacks.append((sl, c))
        sl, tight = min(slacks) if slacks else (math.nan, "")
        out.append((passed, sl, tight, k))
    return sorted(out, key=lambda x: (-x[0], -(x[1] if math.isfinite(x[1]) else -math.inf)))


def _best_set(sweep: Sweep, ok: list[dict[str, Any]], crit: list[str]) -> list[str]:
    """The report's best set: the most criteria passed, then the widest margin."""
    ranked = rank(ok, crit)
    if not ranked or not sweep.swept:
        return []
    passed, margin, tight, k = ranked[0]
    best = ok[k]
    applies = [c for c in crit if best.get(f"{c}_passed") is not None]
    params = ", ".join(f"`{p} = {best.get(f'param:{p}')!r}`" for p in sweep.swept)
    lines = ["## Best set", "",
             f"{params}: {passed} of {len(applies)} criteria passed (run {best['index']}, "
             f"{best['run_id']}); margin {margin:+.1%}, on {tight.replace('_', ' ')} (the "
             "passed criterion nearest its limit, its slack relative to the limit).", ""]
    def slack(c: str) -> float:
        return criterion_slack(c, best.get(f"{c}_value", math.nan),
                               best.get(f"{c}_limit", math.nan))  # fmt: skip

    failing = [f"{c.replace('_', ' ')} ({slack(c):+.1%})"
               for c in applies if not bool(best[f"{c}_passed"])]  # fmt: skip
    if failing:
        lines += ["Failed, by how far past the limit: " + ", ".join(failing) + ".", ""]
    if len(ranked) > 1:
        p2, m2, _t2, k2 = ranked[1]
        lines += [f"Next: run {ok[k2]['index']}, {p2} passed, margin {m2:+.1%}.", ""]
    return lines


def _plot_rates(
    path: str,
    groups: list[tuple[str, float | None, list[int]]],
    rates: dict[str, list[float]],
    figdir: Path,
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figdir.mkdir(parents=True, exist_ok=True)
    numeric = all(x is not None for _l, x, _m in groups)
    xs = [float(x) if x is not None else float(k) for k, (_l, x, _m) in enumerate(groups)]
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for c, ys in rates.items():
        style = {"lw": 2.5, "color": "k"} if c == "all" else {"lw": 1.2}
        ax.plot(xs, [100.0 * y for y in ys], marker="o", label=c.split("_", 1)[0], **style)
    if not numeric:
        ax.set_xticks(xs, [lab for lab, _x, _m in groups])
    ax.set_xlabel(path)
    ax.set_ylabel("success rate, %")
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)
    ax.legend(ncol=6, fontsize=7, loc="lower left")
    fig.tight_layout()
    name = "success_" + "".join(ch if ch.isalnum() else "_" for ch in path) + ".png"
    fig.savefig(figdir / name, dpi=110)
    plt.close(fig)
    return figdir / name


# ------------------------------------------------------------------ command line


def _main(args: argparse.Namespace) -> int:
    sweep = load_sweep(args.sweep, engine=args.engine)
    if args.list:
        for s in sweep.runs:
            print(f"{s.index:5d}  {s.run_id}  {json.dumps(s.params)}")
        print(f"{len(sweep.runs)} runs")
        return 0
    res = run_sweep(sweep, args.out, scheduler=args.scheduler, workers=args.workers,
                    runs_per_worker=args.runs_per_worker, fly_timeout_s=args.fly_timeout,
                    progress=not args.quiet, retry_failed=args.retry_failed,
                    figures=not args.no_figures)  # fmt: skip
    n_failed = sum(1 for r in res.rows if r.get("status") != "ok")
    print(f"{sweep.name}: {len(res.rows)} runs ({res.ran} run now, {res.skipped} already done), "
          f"{n_failed} failed")  # fmt: skip
    print(f"results: {res.results}")
    if res.report is not None:
        print(f"report: {res.report}")
    return 0


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``sweep`` sub-command to the swarm-guidance command line."""
    s = subparsers.add_parser("sweep", help="run a parameter sweep on Dask")
    s.add_argument("sweep", help="sweep TOML file")
    s.add_argument("--out", required=True, help="output folder (resumed if it exists)")
    s.add_argument("--scheduler", help="address of an existing Dask scheduler, tcp://HOST:PORT")
    s.add_argument("--workers", type=int,
                   help="local worker processes (default: cores / runs per worker)")  # fmt: skip
    s.add_argument("--runs-per-worker", type=int, default=1, metavar="K",
                   help="runs each local worker holds at once (its threads; each flown run in a "
                        "process of its own, so K flights on K cores; default 1)")  # fmt: skip
    s.add_argument("--fly-timeout", type=float, metavar="S",
                   help="wall seconds a flown run may take before it is killed and recorded as "
                        "failed (default: 120 + duration x max(1, aircraft / 20))")  # fmt: skip
    s.add_argument("--engine", choices=ENGINES, help="override the sweep file's engine")
    s.add_argument("--retry-failed", action="store_true", help="re-run runs that failed")
    s.add_argument("--list", action="store_true", help="list the runs and exit")
    s.add_argument("--no-figures", action="store_true", help="skip the report's figures")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_main)
    return s
