"""Flown runs over real UDP with real MAVLink (issue 12): `fly`'s real-time factor.

Each case flies ``n`` JSBSim X8s through the guidance service in lock-step (``ClosedLoop``,
as ``swarm-guidance fly`` does), first ``warm_s`` simulated seconds (the service takes every
aircraft and loads its kernel), then ``seconds`` measured. Baselines in the same run: the same
flight with every datagram decoded by pymavlink's own parser (the codec path before
:mod:`mission.mavwire`), and the flight model alone (the same aircraft stepped with no MAVLink
at all, the floor of any flown run); notes give the flight with the aircraft behind one port
(the default) against a port and a service link per aircraft (``FlyOptions.shared_port =
False``, the layout before round nine), the two flown alternately in one process.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
import timeit
from pathlib import Path
from typing import Any

import numpy as np

from bench.cases import large_swarm, thesis_45
from bench.suite import Result
from mission.mavwire import DatagramDecoder, reset
from swarm_guidance.scenario import Scenario, load_scenario
from swarm_guidance.sweep import free_base_port


def _scenario(n: int) -> tuple[Scenario, float]:
    """The scenario and the altitude offset it is flown at."""
    if n == 45:
        return thesis_45(), 100.0
    return large_swarm(n, 60.0, 0.002, 25), -850.0  # the block's 1 000 m down to 150 m


def _options(n: int, offset: float, processes: int = 0) -> Any:
    """The FlyOptions of every case's flight of ``n`` aircraft, on free ports."""
    from swarm_guidance.service.fly import FlyOptions

    # above 45 vehicles λ2 once a second: recomputed every tick it is most of a 250-vehicle
    # tick, and it is only recorded (docs/speed.md)
    return FlyOptions(base_port=free_base_port(n), altitude_offset_m=offset, tlog=False,
                      lambda2_period_s=None if n <= 45 else 1.0,
                      aircraft_processes=processes)  # fmt: skip


def _flight(n: int, warm_s: float, seconds: float, one_pass: bool) -> dict[str, Any]:
    from swarm_guidance.service.fly import ClosedLoop

    sc, offset = _scenario(n)
    opts = _options(n, offset)
    before = DatagramDecoder.one_pass_default
    DatagramDecoder.one_pass_default = one_pass
    try:
        loop = ClosedLoop(sc, opts)
        try:
            loop.run(warm_s)
            k0 = len(loop.tick_total_s)
            sim0, wall0, cpu0 = loop.sim.time_s, time.perf_counter(), time.process_time()
            loop.run(seconds)
            wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
            sim = loop.sim.time_s - sim0
            rec = loop.service.last_record
            commanded = int(rec.commanded.sum()) if rec is not None else 0
            total = np.array(loop.tick_total_s[k0:])
            compute = np.array(loop.tick_compute_s[k0:])
        finally:
            loop.close()
    finally:
        DatagramDecoder.one_pass_default = before
    return {"wall_s": wall, "cpu_s": cpu, "sim_s": sim, "commanded": commanded,
            "tick_total_ms": float(np.median(total)) * 1e3,
            "tick_compute_ms": float(np.median(compute)) * 1e3}  # fmt: skip


def _ports_ab(n: int, warm_s: float, seconds: float, segment_s: float = 0.5) -> dict[str, float]:
    """The flight with the aircraft behind one port (``fly``'s default) and with a port and a
    service link per aircraft, both in this process, flown in alternate segments of
    ``segment_s`` (the machine's speed drifts within a minute): the wall time of each over
    ``seconds``."""
    from dataclasses import replace

    from swarm_guidance.service.fly import ClosedLoop

    sc, offset = _scenario(n)
    loops = {}
    try:
        for shared in (True, False):
            opts = replace(_options(n, offset), shared_port=shared)
            loops[shared] = ClosedLoop(sc, opts)
        for loop in loops.values():
            loop.run(warm_s)
        wall = dict.fromkeys(loops, 0.0)
        rounds = max(1, round(seconds / segment_s))
        for k in range(rounds):
            for shared in ((True, False) if k % 2 else (False, True)):
                t0 = time.perf_counter()
                loops[shared].run(segment_s)
                wall[shared] += time.perf_counter() - t0
    finally:
        for loop in loops.values():
            loop.close()
    sim = rounds * segment_s
    return {"shared": sim / wall[True], "per_aircraft": sim / wall[False]}


def _model_only(n: int, seconds: float) -> float:
    """Wall time of the n aircraft's flight model and low-level controllers alone."""
    from flight_sim.sim import FlightSim
    from swarm_guidance.service.fly import aircraft_start

    sc, offset = _scenario(n)
    sim = FlightSim(n)
    pos = sc.initial.R + np.array([0.0, 0.0, offset])
    start = aircraft_start("circling", pos, sc.initial.T, sc.initial.u)
    sim.place(start.pos_enu_m, start.course_rad, start.airspeed_mps, start.center_en_m,
              start.direction)  # fmt: skip
    sim.step(12)
    steps = round(seconds / sim.dt_s)
    t0 = time.perf_counter()
    sim.step(steps)
    return time.perf_counter() - t0


def decode_us() -> tuple[float, float]:
    """Microseconds per message to decode a signed datagram of GLOBAL_POSITION_INT, ATTITUDE
    and VFR_HUD: pymavlink's parser, then mavwire's one pass (signature check included)."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    key = bytes(range(32))
    tx = mav.MAVLink(None, srcSystem=3, srcComponent=1)
    tx.signing.secret_key, tx.signing.sign_outgoing, tx.signing.timestamp = key, True, 10**12
    msgs = [tx.global_position_int_encode(1, 2, 3, 4, 5, 6, 7, 8, 9),
            tx.attitude_encode(1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6),
            tx.vfr_hud_encode(1.0, 2.0, 3, 4, 5.0, 6.0)]  # fmt: skip
    data = b"".join(m.pack(tx) for m in msgs)
    rx = mav.MAVLink(None)
    rx.robust_parsing = True
    rx.signing.secret_key = key
    rx.check_signature = lambda *a: True  # the same check either way; replays allowed here
    one = DatagramDecoder(rx)

    def theirs() -> None:
        rx.parse_buffer(data)
        reset(rx)

    reps = 2000
    t_theirs = min(timeit.repeat(theirs, number=reps, repeat=3)) / reps / 3 * 1e6
    t_ours = min(timeit.repeat(lambda: one.decode(data), number=reps, repeat=3)) / reps / 3 * 1e6
    return t_theirs, t_ours


def case_fly(n: int, seconds: float, warm_s: float = 3.0) -> Result:
    """`fly` with n aircraft: measured seconds against the pymavlink-parser baseline and the
    flight model alone, all in this run."""
    new = _flight(n, warm_s, seconds, one_pass=True)
    old = _flight(n, warm_s, seconds, one_pass=False)
    ports = _ports_ab(n, warm_s, seconds)
    model = _model_only(n, seconds)
    target = 10.0 if n <= 45 else 1.0
    r = Result(f"fly, {n} aircraft", n, new["sim_s"], new["wall_s"], old["wall_s"],
               "the same flight, every datagram through pymavlink's parser",
               f">= {target:g}x real time")  # fmt: skip
    r.met = (r.ratio or 0.0) >= target
    r.extra["real_time_cpu"] = round(new["sim_s"] / new["cpu_s"], 2)
    r.extra["real_time_pymavlink_parser"] = round(old["sim_s"] / old["wall_s"], 2)
    r.extra["real_time_model_only"] = round(new["sim_s"] / model, 2)
    # the two layouts flown alternately, 0.5 s at a time
    r.extra["real_time_shared_port_alternated"] = round(ports["shared"], 2)
    r.extra["real_time_port_per_aircraft_alternated"] = round(ports["per_aircraft"], 2)
    r.extra["shared_port_speedup"] = round(ports["shared"] / ports["per_aircraft"], 3)
    r.extra["model_share_of_wall"] = round(model / new["wall_s"], 3)
    r.extra["tick_total_ms"] = round(new["tick_total_ms"], 2)
    r.extra["tick_compute_ms"] = round(new["tick_compute_ms"], 2)
    r.extra["tick_total_ms_pymavlink_parser"] = round(old["tick_total_ms"], 2)
    r.extra["commanded_at_end"] = new["commanded"]
    with contextlib.suppress(Exception):
        theirs, ours = decode_us()
        r.extra["decode_us_per_msg_pymavlink"] = round(theirs, 2)
        r.extra["decode_us_per_msg_one_pass"] = round(ours, 2)
    return r


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) process ``pid`` has used."""
    with open(f"/proc/{pid}/stat") as f:
        ticks = f.read().rsplit(") ", 1)[1].split()
    return (int(ticks[11]) + int(ticks[12])) / os.sysconf("SC_CLK_TCK")


def _split_flight(n: int, warm_s: float, seconds: float, processes: int,
                  split: bool = True) -> dict[str, Any]:  # fmt: skip
    """The flight of :func:`_flight` with the aircraft in ``processes`` worker processes (0:
    in this one), timed apart: the aircraft's advance (the parent waiting on its children)
    and the service's tick; or (``split=False``) flown as ``fly`` flies it
    (``ClosedLoop.run``, where workers start a period at the tick's last send), timed whole.
    Also returns the measured seconds' records and final states."""
    from swarm_guidance.service.fly import ClosedLoop

    sc, offset = _scenario(n)
    opts = _options(n, offset, processes)
    loop = ClosedLoop(sc, opts)
    try:
        loop.run(warm_s)
        k0 = len(loop.recorder.rows)
        period = 1.0 / opts.rate_hz
        pids = loop.aircraft_pids
        sim0, wall0, cpu0 = loop.time_s, time.perf_counter(), time.process_time()
        kids0 = [_cpu_s(p) for p in pids]
        advance_s = tick_s = math.nan
        if split:
            advance_s = tick_s = 0.0
            t_end = sim0 + seconds
            while loop.time_s < t_end - 1e-9:  # ClosedLoop.run, timed in two parts
                t0 = time.perf_counter()
                loop.advance(period)
                t1 = time.perf_counter()
                loop.tick()
                advance_s += t1 - t0
                tick_s += time.perf_counter() - t1
        else:
            loop.run(seconds)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        kids = [_cpu_s(p) - c for p, c in zip(pids, kids0, strict=True)]
        sim = loop.time_s - sim0
        rows = loop.recorder.rows[k0:]
        final = loop.aircraft_state()
    finally:
        loop.close()
    return {"wall_s": wall, "cpu_s": cpu, "children_cpu_s": kids, "sim_s": sim,
            "advance_s": advance_s, "tick_s": tick_s, "rows": rows, "final": final}  # fmt: skip


def _same_records(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two flights' tick records (every field but wall times) and final aircraft
    states are equal bit for bit."""
    from swarm_guidance.service.fly_workers import differences

    return not differences(a["rows"], b["rows"]) and not differences(a["final"], b["final"])


def case_fly_processes(n: int, seconds: float, warm_s: float = 3.0, processes: int = 2,
                       rounds: int = 2) -> Result:  # fmt: skip
    """`fly` with n aircraft in ``processes`` worker processes against the same flight with
    the aircraft in this process, alternated ``rounds`` times in this run (the best round of
    each is reported; the machine is shared): real-time factors, CPU, where the wall time
    goes (the aircraft's advance against the service's tick), and whether the records of
    every pair of flights are identical."""
    theres, heres, splits = [], [], []
    for _ in range(rounds):
        theres.append(_split_flight(n, warm_s, seconds, processes, split=False))
        heres.append(_split_flight(n, warm_s, seconds, 0))
    # where a period's time goes with the aircraft in workers: advance and tick timed apart
    # (each period then starts after its tick, not at the tick's last send)
    splits.append(_split_flight(n, warm_s, seconds, processes))
    there = min(theres, key=lambda f: f["wall_s"])
    here = min(heres, key=lambda f: f["wall_s"])
    target = 10.0 if n <= 45 else 1.0
    r = Result(f"fly, {n} aircraft in {processes} processes", n, there["sim_s"],
               there["wall_s"], here["wall_s"], "the same flight, the aircraft in-process",
               f">= {target:g}x real time")  # fmt: skip
    r.met = (r.ratio or 0.0) >= target
    sim = there["sim_s"]
    kids = there["children_cpu_s"]
    periods = len(there["rows"])
    r.extra["real_time_rounds"] = [round(f["sim_s"] / f["wall_s"], 2) for f in theres]
    r.extra["real_time_in_process_rounds"] = [round(f["sim_s"] / f["wall_s"], 2) for f in heres]
    r.extra["real_time_in_process"] = round(here["sim_s"] / here["wall_s"], 2)
    r.extra["real_time_cpu"] = round(sim / (there["cpu_s"] + sum(kids)), 2)
    r.extra["real_time_cpu_in_process"] = round(here["sim_s"] / here["cpu_s"], 2)
    # lock-step on free cores: the parent's tick, then the slowest child's advance
    r.extra["real_time_lock_step_bound"] = round(sim / (there["cpu_s"] + max(kids)), 2)
    # on two cores nothing can beat all the CPU time shared out evenly
    r.extra["real_time_cpu_bound_2_cores"] = round(2 * sim / (there["cpu_s"] + sum(kids)), 2)
    r.extra["parent_cpu_ms_per_period"] = round(there["cpu_s"] / periods * 1e3, 2)
    r.extra["children_cpu_ms_per_period"] = [round(k / periods * 1e3, 2) for k in kids]
    sp = splits[0]
    # how many cores the children had while the parent waited on them (2 if the machine's
    # two were free; other work on a shared machine takes its share)
    r.extra["children_cores_used"] = round(sum(sp["children_cpu_s"]) / sp["advance_s"], 2)
    r.extra["real_time_advance_then_tick"] = round(sp["sim_s"] / sp["wall_s"], 2)
    for key, fl in (("", sp), ("_in_process", here)):
        k = len(fl["rows"])
        r.extra[f"aircraft_ms_per_period{key}"] = round(fl["advance_s"] / k * 1e3, 2)
        r.extra[f"service_ms_per_period{key}"] = round(fl["tick_s"] / k * 1e3, 2)
    r.extra["records_identical"] = all(_same_records(a, b)
                                       for a in theres + splits for b in heres)  # fmt: skip
    r.extra["ticks_compared"] = periods
    return r


def case_fly_pair(seconds: float) -> Result:
    """Two flown runs (2D run 1, 6 X8s) in one process at once, in threads, against the same
    two one after the other: why a flown sweep runs one flight per worker process (a
    lock-step flight is CPU-bound under the GIL; measured 0.7x the throughput)."""
    import threading
    from dataclasses import replace

    from swarm_guidance.sweep import fly_scenario

    path = Path(__file__).resolve().parents[1] / "scenarios" / "thesis" / "2d-run1.toml"
    sc = replace(load_scenario(path), duration=seconds)
    fly_scenario(replace(sc, duration=1.0))  # the law compiled or loaded before timing
    t0 = time.perf_counter()
    for _ in range(2):
        fly_scenario(sc)
    one_by_one = time.perf_counter() - t0
    threads = [threading.Thread(target=fly_scenario, args=(sc,)) for _ in range(2)]
    t0 = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    together = time.perf_counter() - t0
    r = Result("two flown runs at once in one process", 6, 2 * seconds, together, one_by_one,
               "the same two flights one after the other",
               "none: one flight per worker process unless faster")  # fmt: skip
    r.extra["throughput_vs_one_after_the_other"] = round(one_by_one / together, 2)
    return r
