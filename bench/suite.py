"""The benchmark cases of issue 6 and their measurement.

Each simulation case times :func:`swarm_guidance.kernel.simulate_fast` on the full duration
(λ2 and V included where computed) and the dense numpy reference
(``simulate`` with ``neighbour_method="dense"``, i.e. ``control_terms_dense``) in the same
run on a shorter duration, scaled linearly to the full one; the output says so.
"""

from __future__ import annotations

import functools
import json
import os
import platform
import resource
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from bench.cases import large_swarm, thesis_45
from swarm_guidance import graph
from swarm_guidance.control import compute_controls
from swarm_guidance.kernel import kernel_controls, simulate_fast
from swarm_guidance.scenario import Scenario
from swarm_guidance.service.adapters import make_adapter
from swarm_guidance.service.link import MavLinks
from swarm_guidance.service.replay import TelemetryReplay
from swarm_guidance.service.service import (
    GuidanceService,
    ServiceConfig,
    compiled_tick_functions,
    guide,
)
from swarm_guidance.service.setpoints import VehicleLimits
from swarm_guidance.simulate import simulate
from swarm_guidance.state import SwarmState


@dataclass
class Result:
    """One benchmark case. Times in seconds; memory in MiB."""

    case: str
    agents: int
    sim_s: float | None = None
    wall_s: float | None = None
    ref_wall_s: float | None = None  # dense reference, scaled to the full duration
    ref_note: str = ""
    target: str = ""
    met: bool | None = None
    peak_mib: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ratio(self) -> float | None:
        if self.sim_s is None or not self.wall_s:
            return None
        return self.sim_s / self.wall_s

    @property
    def speedup(self) -> float | None:
        if self.ref_wall_s is None or not self.wall_s:
            return None
        return self.ref_wall_s / self.wall_s


def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _dense(sc: Scenario, seconds: float) -> float:
    """Wall time of the dense numpy reference over ``seconds`` of the scenario."""
    problem = replace(sc.problem(), neighbour_method="dense")
    wall, _ = _timed(lambda: simulate(problem, sc.initial, sc.dt, seconds, sc.log_every))
    return wall


def warm_up() -> float:
    """Load (or compile) the kernel on a tiny run of each code path; returns the wall time."""
    sc = thesis_45()
    big = large_swarm(250, 0.01, 0.002, 1)
    t0 = time.perf_counter()
    simulate_fast(sc.problem(), sc.initial, sc.dt, 0.01, 1)
    for threads in (1, 2):
        simulate_fast(big.problem(), big.initial, big.dt, 0.01, 1, threads=threads)
    kernel_controls(big.initial, big.waypoints_m[0], big.informed, big.params)
    return time.perf_counter() - t0


def case_thesis(dense_s: float = 4.0) -> Result:
    """Thesis 3D run 2: 45 agents, 120 s at dt 2 ms (log every 10 steps, λ2 and V included);
    the kernel's wall time is the median of three runs; the target is issue 12's."""
    sc = thesis_45()
    walls = []
    for _ in range(3):  # the machine is shared: the median of three runs
        w, traj = _timed(
            lambda: simulate_fast(sc.problem(), sc.initial, sc.dt, sc.duration, sc.log_every)
        )
        walls.append(w)
    wall = float(np.median(walls))
    ref = _dense(sc, dense_s) * sc.duration / dense_s
    r = Result("thesis 3D run 2", sc.n_agents, sc.duration, wall, ref,
               f"dense numpy over {dense_s:g} s, x{sc.duration / dense_s:g}",
               "<= 1.5 s wall and >= 50x dense")  # fmt: skip
    r.met = wall <= 1.5 and (r.speedup or 0.0) >= 50.0
    r.extra["wall_s_of_three_runs"] = [round(w, 3) for w in walls]
    r.extra["waypoint_times"] = [float(t) for t in traj.waypoint_times]
    r.extra["lambda2_end"] = float(traj.lambda2[-1])
    return r


def case_1000(duration: float = 60.0, dense_s: float = 0.02) -> Result:
    """1 000 agents, 3D, r_sen 60 m, r_sep 20 m, compact start, 60 s at dt 2 ms; the target
    (issue 12) is twice real time."""
    sc = large_swarm(1000, duration, 0.002, 100)
    wall, traj = _timed(lambda: simulate_fast(sc.problem(), sc.initial, sc.dt, duration, 100))
    ref = _dense(replace(sc, log_every=100), dense_s) * duration / dense_s
    r = Result("1 000 agents", 1000, duration, wall, ref,
               f"dense numpy over {dense_s:g} s, x{duration / dense_s:g}",
               "2x real time (60 s in <= 30 s)")  # fmt: skip
    r.met = wall <= duration / 2.0
    r.extra["steps_on_both_cores"] = traj.extra["parallel_step_fraction"]
    r.extra["log_every"] = 100
    r.extra["min_distance_m"] = float(traj.min_distance_step)
    r.extra["lambda2_end"] = float(traj.lambda2[-1])
    return r


def _child_10000(duration: float) -> dict[str, Any]:
    """Run in a fresh process: the 10 000-agent case, with the process's peak memory."""
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    sc = large_swarm(10_000, duration, 0.01, 10)
    wall, traj = _timed(lambda: simulate_fast(sc.problem(), sc.initial, sc.dt, duration, 10))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    # The edge-list reference (KD-tree) on 2 steps: the dense one needs (n, n, 3) arrays.
    edge_s = 2 * sc.dt
    edge, _ = _timed(lambda: simulate(sc.problem(), sc.initial, sc.dt, edge_s, 10))
    return {
        "wall_s": wall, "peak_mib": peak, "baseline_mib": base,
        "steps_on_both_cores": traj.extra["parallel_step_fraction"],
        "edge_ref_s": edge * duration / edge_s, "edge_note": f"edge-list reference over "
        f"{edge_s:g} s, x{duration / edge_s:g}", "min_distance_m": float(traj.min_distance_step),
        "log_samples": int(traj.t.shape[0]),
    }  # fmt: skip


def case_10000(duration: float = 10.0) -> Result:
    """10 000 agents, same radii, 10 s at dt 10 ms, peak memory of a fresh process."""
    out = subprocess.run(
        [sys.executable, "-m", "bench", "--child-10000", str(duration)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    d = json.loads(out.stdout.strip().splitlines()[-1])
    r = Result(
        "10 000 agents",
        10_000,
        duration,
        d["wall_s"],
        None,
        "dense not run: one (n, n, 3) array alone is 2.4 GB",
        "completes, <= 2 GB peak",
    )
    r.peak_mib = d["peak_mib"]
    r.met = d["peak_mib"] <= 2048.0
    r.extra = {k: v for k, v in d.items() if k not in ("wall_s", "peak_mib")}
    return r


def _per_call(fn: Callable[[], Any], min_time: float = 1.0) -> float:
    """Median wall time of one call, s, over repeats filling about ``min_time`` seconds."""
    fn()
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-6)
    reps = int(min(5000, max(20, min_time / once)))
    times = np.empty(reps)
    for k in range(reps):
        t = time.perf_counter()
        fn()
        times[k] = time.perf_counter() - t
    return float(np.median(times))


#: The service's control rate in the benchmark (its default), Hz.
SERVICE_RATE_HZ = 20.0
ORIGIN = (-35.363261, 149.165230, 584.0)


def _service_run(n_agents: int, seconds: float) -> tuple[Scenario, list[SwarmState]]:
    """The swarm states a service would see at SERVICE_RATE_HZ over ``seconds`` of flight."""
    sc = thesis_45() if n_agents == 45 else large_swarm(n_agents, seconds, 0.002, 25)
    every = max(1, round(1.0 / (SERVICE_RATE_HZ * sc.dt)))
    tr = simulate_fast(sc.problem(), sc.initial, sc.dt, seconds, every, lambda2=False)
    return sc, [tr.state_at(k) for k in range(tr.t.shape[0])]


def _guide_ticks(sc: Scenario, states: list[SwarmState], law: Callable[..., Any]) -> np.ndarray:
    """Wall time of :func:`guide` at each tick (s) with the given law and the compiled V, λ2
    and setpoints, as the service computes them, with its default λ2 rule."""
    limits, tgt, inf = VehicleLimits(), sc.waypoints_m[0], sc.informed
    fns = replace(compiled_tick_functions(), law=law)
    period = 0.0 if sc.n_agents <= graph.DENSE_LAMBDA2_MAX else 1.0
    warm, last, out = graph.Lambda2Warm(), -np.inf, []
    for k, st in enumerate(states):
        t = k / SERVICE_RATE_HZ
        want = t - last >= period
        t0 = time.perf_counter()
        guide(st, tgt, inf, st.u, sc.params, limits, fns=fns, warm=warm, lambda2=want)
        out.append(time.perf_counter() - t0)
        last = t if want else last
    return np.array(out)


def _bench_service(
    sc: Scenario, law: Callable[..., Any] | None = None
) -> tuple[Any, MavLinks, list[float], GuidanceService]:
    """A GuidanceService for the scenario's swarm (system ids 1..n) on a simulated clock, its
    telemetry replay and its link, listening on loopback with no peer."""
    ids = list(range(1, sc.n_agents + 1))
    replay = TelemetryReplay(ids, ORIGIN)
    config = ServiceConfig(
        params=sc.params, waypoints_m=sc.waypoints_m, origin=ORIGIN, vehicles=tuple(ids),
        informed=frozenset(int(k) + 1 for k in np.flatnonzero(sc.informed)),
        rate_hz=SERVICE_RATE_HZ,
    )  # fmt: skip
    links = MavLinks(["udpin:127.0.0.1:0"])
    clock = [0.0]
    service = GuidanceService(config, links, make_adapter("ardupilot", "tecs"), lambda: clock[0],
                              law=law)  # fmt: skip
    return replay, links, clock, service


def _service_ticks(
    sc: Scenario, states: list[SwarmState], law: Callable[..., Any] | None = None
) -> np.ndarray:
    """TickRecord.compute_s and .diagnostics_s, (ticks, 2), of a GuidanceService fed the
    states as MAVLink telemetry (system ids 1..n, decoded by pymavlink), one tick per state on
    a simulated clock: the whole per-tick computation of the service, state estimate to
    setpoints, λ2 and V, without the decode and the send; and the part of it after the
    setpoints were sent (λ2 and V). Its link listens on loopback and has no peer, so nothing
    is sent anywhere."""
    replay, links, clock, service = _bench_service(sc, law)
    out = []
    try:
        for k, st in enumerate(states):
            clock[0] = k / SERVICE_RATE_HZ
            for m in replay.messages(st, clock[0]):
                service.handle(m, clock[0])
            rec = service.tick()
            if rec is None or not rec.active.all():
                raise RuntimeError(f"tick {k}: the service did not take every vehicle")
            out.append((rec.compute_s, rec.diagnostics_s))
    finally:
        links.close()
    return np.array(out)


def case_service(n_agents: int, seconds: float = 3.0) -> Result:
    """The guidance service's compute per tick for n vehicles at 20 Hz over ``seconds``.

    Up to MAVLink's 255 systems, the whole tick of a GuidanceService fed by MAVLink telemetry;
    for 1 000 vehicles (more than one MAVLink network holds) the tick's computation
    :func:`guide`. Against :func:`guide` with the dense numpy law on the same states."""
    sc, states = _service_run(n_agents, seconds)
    dense_law = functools.partial(compute_controls, neighbour_method="dense")
    kernel_guide = _guide_ticks(sc, states, kernel_controls)  # also loads the kernel
    kernel_guide = _guide_ticks(sc, states, kernel_controls)
    ref_states = states if n_agents <= 250 else states[:: max(1, len(states) // 8)]
    dense_guide = _guide_ticks(sc, ref_states, dense_law)
    law = _per_call(lambda: kernel_controls(states[-1], sc.waypoints_m[0], sc.informed,
                                            sc.params), 0.3)  # fmt: skip
    full = None
    if n_agents <= 255:
        both = _service_ticks(sc, states)[1:]  # (the first tick also builds the tracks)
        full, before_send = both[:, 0], both[:, 0] - both[:, 1]
        full_dense = _service_ticks(sc, states, dense_law)[1:, 0]
        tick, ref = float(np.median(full)), float(np.median(full_dense))
        what, ref_note = "service tick", "the same service with the dense numpy law"
    else:
        tick, ref = float(np.median(kernel_guide)), float(np.median(dense_guide))
        what, ref_note = "guide()", "guide() with the dense numpy law, same states"
    limit_ms = 1.0 if n_agents <= 45 else 10.0
    target = {45: "<= 1 ms", 1000: "<= 10 ms"}.get(n_agents, "")
    r = Result(f"service tick, {n_agents}", n_agents, None, tick, ref, ref_note, target)
    r.met = tick * 1e3 <= limit_ms if target else None
    r.extra["measured"] = f"median {what} over {len(states)} ticks at {SERVICE_RATE_HZ:g} Hz"
    if full is not None:
        r.extra["service_tick_max_ms"] = round(float(np.max(full)) * 1e3, 3)
        # the setpoints go out before λ2 and V are computed (they are only recorded)
        r.extra["until_setpoints_median_ms"] = round(float(np.median(before_send)) * 1e3, 3)
    r.extra["guide_median_ms"] = round(float(np.median(kernel_guide)) * 1e3, 3)
    r.extra["guide_max_ms"] = round(float(np.max(kernel_guide)) * 1e3, 3)
    r.extra["guide_dense_median_ms"] = round(float(np.median(dense_guide)) * 1e3, 3)
    r.extra["law_only_ms"] = round(law * 1e3, 3)
    r.extra["lambda2"] = (
        "every tick"
        if n_agents <= graph.DENSE_LAMBDA2_MAX
        else "once a second (the service's default above 400 vehicles)"
    )
    return r


# A fixed piece of pure-Python work (about 0.2 s on the machines of docs/speed.md), started
# at the wall time given as its argument so that the two of a pair start together.
_SPIN = ("import sys, time; time.sleep(max(0.0, float(sys.argv[1]) - time.time())); "
         "t = time.perf_counter(); x = sum(range(6_000_000)); print(time.perf_counter() - t)")


def two_process_throughput(rounds: int = 3) -> tuple[float, float]:
    """How much two busy processes get done together, as a multiple of one alone: the same
    fixed CPU-bound work run alone, then in two processes at once, ``rounds`` times; the
    median of ``2 t_alone / t_slower_of_the_pair`` (2 on two free, equal cores). Also the
    median slowdown of the slower of the pair, ``t_slower / t_alone``. On a shared host
    the two cores of a VM need not be two free cores: this is what the fly cases in worker
    processes can get from them. NaN if a measuring process fails."""

    def run(k: int) -> list[float]:
        start = str(time.time() + 0.3)  # after both interpreters have started
        procs = [subprocess.Popen([sys.executable, "-c", _SPIN, start], stdout=subprocess.PIPE,
                                  text=True) for _ in range(k)]  # fmt: skip
        outs = [p.communicate()[0] for p in procs]
        if any(p.returncode for p in procs):
            return [float("nan")] * k
        return [float(o) for o in outs]

    gains, slow = [], []
    for _ in range(rounds):
        alone = run(1)[0]
        pair = max(run(2))
        gains.append(2 * alone / pair)
        slow.append(pair / alone)
    return float(np.median(gains)), float(np.median(slow))


def machine() -> dict[str, str]:
    """A description of the machine and software the benchmark ran on."""
    import numba
    import scipy
    from llvmlite import binding

    cpu = platform.processor() or "unknown"
    flags: set[str] = set()
    try:
        with open("/proc/cpuinfo") as f:  # the first processor's lines
            pairs = (line.split(":", 1) for line in f.read().split("\n\n")[0].splitlines())
            info = {kv[0].strip(): kv[1].strip() for kv in pairs if len(kv) == 2}
        cpu = info.get("model name", cpu)
        flags = set(info.get("flags", "").split())
        with open("/proc/meminfo") as f:
            mem_kib = int(f.readline().split()[1])
        mem = f"{mem_kib / 1024 / 1024:.1f} GiB"
    except OSError:
        mem = "unknown"
    try:
        layer: str = numba.threading_layer()
    except ValueError:
        layer = "not initialised"
    # The kernel's SIMD code is compiled for this CPU, so the CPU shows in the figures: the
    # same code ran the 1 000 agents in 24.5 s on a 2-core Xeon and in 47 s on a 2-core EPYC
    # (Zen 3: AVX2, no AVX-512).
    vector = ", ".join(f"{x}: {'yes' if x in flags else 'no'}" for x in ("avx2", "fma", "avx512f"))
    return {
        "cpu": cpu,
        "cpu as LLVM compiles for it": binding.get_host_cpu_name(),
        "vector extensions": vector if flags else "unknown",
        "cores (os.cpu_count)": str(os.cpu_count()),
        "two busy processes against one (work done per second; 2 on two free cores)": (
            "{:.2f}, the slower of the pair {:.2f}x slower than alone".format(
                *two_process_throughput())
        ),
        "memory": mem,
        "os": f"{platform.system()} {platform.release()} {platform.machine()}",
        "python": platform.python_version(),
        "numpy / scipy / numba": f"{np.__version__} / {scipy.__version__} / {numba.__version__}",
        "numba threads / threading layer": f"{numba.get_num_threads()} / {layer}",
        "load average at end (other work on the machine)": " ".join(
            f"{x:.2f}" for x in os.getloadavg()
        ),
    }


def _sse_reader(url: str, counts: list[float], stop: Any) -> None:
    """Read the view's event stream as a page would, noting when each frame arrives."""
    import urllib.request

    with urllib.request.urlopen(url, timeout=10) as r:
        for line in r:
            if stop.is_set():
                return
            if line.startswith(b"data: "):
                counts.append(time.perf_counter())


def case_view(n_agents: int = 45, segment_s: float = 2.0, segments: int = 4) -> Result:
    """The service's tick with the operator's view off and on (issue 11): the thesis's 45
    vehicles as MAVLink telemetry at 20 Hz, paced on the wall clock as `serve` runs, in
    alternating segments of ``segment_s``; with the view on, its feed thread makes frames and
    a reader takes the event stream as a page would. The tick is the telemetry handled, the
    tick computed and its record published (GuidanceService.tick + ViewServer.publish)."""
    import threading

    from swarm_guidance.view.server import LiveFeed, ViewServer, live_meta

    seconds = segment_s * segments
    sc, states = _service_run(n_agents, seconds)
    replay, links, clock, service = _bench_service(sc)
    config = service.config
    feed = LiveFeed(live_meta(config, "bench"), config.informed, sc.params.agent.sensing_range)
    view = ViewServer(feed=feed)
    stop = threading.Event()
    arrivals: list[float] = []
    reader = threading.Thread(target=_sse_reader, args=(view.url + "events", arrivals, stop),
                              daemon=True)  # fmt: skip
    reader.start()
    per = round(segment_s * SERVICE_RATE_HZ)
    on_t: list[float] = []
    off_t: list[float] = []
    on_c: list[float] = []
    off_c: list[float] = []
    on_wall = 0.0
    try:
        period = 1.0 / SERVICE_RATE_HZ
        next_tick = time.perf_counter()
        for k, st in enumerate(states[: per * segments]):
            on = (k // per) % 2 == 1
            clock[0] = k / SERVICE_RATE_HZ
            msgs = replay.messages(st, clock[0])
            t0 = time.perf_counter()
            for m in msgs:
                service.handle(m, clock[0])
            rec = service.tick()
            if on and rec is not None:
                view.publish(rec)
            dt = time.perf_counter() - t0
            if k % per >= 2 and rec is not None:  # a segment's first ticks settle
                (on_t if on else off_t).append(dt)
                (on_c if on else off_c).append(rec.compute_s)
            if on:
                on_wall += period
            next_tick += period
            time.sleep(max(0.0, next_tick - time.perf_counter()))
    finally:
        stop.set()
        view.close()
        links.close()
    on_a, off_a = np.array(on_t), np.array(off_t)
    med_on, med_off = float(np.median(on_a)), float(np.median(off_a))
    # the view-off ticks are the reference here, not a dense law: they go in the notes
    r = Result(f"service tick, view on, {n_agents}", n_agents, None, med_on, None,
               "against the same ticks with the view off", "view on <= 1.2x view off (median)")
    ratio = med_on / med_off
    r.met = ratio <= 1.2
    r.extra["ratio_median"] = round(ratio, 3)
    r.extra["ratio_p99"] = round(float(np.percentile(on_a, 99) / np.percentile(off_a, 99)), 3)
    r.extra["tick_on_median_ms"] = round(med_on * 1e3, 3)
    r.extra["tick_off_median_ms"] = round(med_off * 1e3, 3)
    r.extra["tick_on_p99_ms"] = round(float(np.percentile(on_a, 99)) * 1e3, 3)
    r.extra["tick_off_p99_ms"] = round(float(np.percentile(off_a, 99)) * 1e3, 3)
    r.extra["compute_ratio_median"] = round(float(np.median(on_c) / np.median(off_c)), 3)
    r.extra["frames_per_s_received"] = round(len(arrivals) / on_wall, 2) if on_wall else 0.0
    r.extra["frame_build_median_ms"] = round(float(np.median(feed.build_s)) * 1e3, 3)
    r.extra["measured"] = (f"{len(on_t)} ticks on, {len(off_t)} off, at {SERVICE_RATE_HZ:g} Hz "
                           "on the wall clock")  # fmt: skip
    return r
