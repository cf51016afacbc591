"""Command-line parts of the guidance service: `serve`, `fly`, `compare`, `acmi`."""

from __future__ import annotations

import argparse
import json
import math
import signal
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from swarm_guidance.errors import ScenarioError

DEFAULT_THESIS = Path(__file__).resolve().parents[2] / "scenarios" / "thesis"


def _floats(text: str, name: str, n: int | None = None) -> list[float]:
    try:
        v = [float(x) for x in text.split(",") if x.strip()]
    except ValueError as e:
        raise ScenarioError(f"--{name}: expected comma-separated numbers, got {text!r}") from e
    if n is not None and len(v) != n:
        raise ScenarioError(f"--{name}: expected {n} numbers, got {text!r}")
    return v


def _ids(text: str, name: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo, _, hi = part.partition("-")
        try:
            a, b = int(lo), int(hi or lo)
        except ValueError as e:
            raise ScenarioError(
                f"--{name}: expected system ids like 1,5 or 1-6, got {text!r}"
            ) from e
        if not (1 <= a <= b <= 255):
            raise ScenarioError(f"--{name}: system ids must be in 1..255, got {part!r}")
        out.extend(range(a, b + 1))
    return out


def _limits(args: argparse.Namespace) -> Any:
    """The VehicleLimits fields given on the command line (see :func:`_limit_options`, whose
    dest names are the field names), and the VehicleLimits class to build them with."""
    from dataclasses import fields

    from swarm_guidance.service.setpoints import VehicleLimits

    kw = {}
    for f in fields(VehicleLimits):
        v = getattr(args, f.name, None)
        if v is not None:
            kw[f.name] = v
    return kw, VehicleLimits


def _write_flown(run: Any, out: Path, figures: bool = True) -> dict[str, Any]:
    """trajectory.npz, criteria.json and figures of a flown run, as `simulate` writes them."""
    from swarm_guidance.evaluation import evaluate, summary
    from swarm_guidance.runner import RunResult, write

    sc = run.scenario
    crit = evaluate(run.trajectory, sc.params)
    summ = summary(run.trajectory, sc.params, crit)
    ticks = np.asarray(run.tick_compute_s) * 1e3
    total = np.asarray(run.tick_total_s) * 1e3
    summ.update(
        scenario=sc.name, wall_s=run.wall_s, flown=True, real_time_factor=run.real_time_factor,
        tick_compute_ms_mean=float(ticks.mean()) if ticks.size else math.nan,
        tick_compute_ms_median=float(np.median(ticks)) if ticks.size else math.nan,
        tick_compute_ms_p99=float(np.percentile(ticks, 99)) if ticks.size else math.nan,
        tick_total_ms_mean=float(total.mean()) if total.size else math.nan,
        tick_total_ms_median=float(np.median(total)) if total.size else math.nan,
        bad_messages=run.bad_messages, unsent_messages=run.unsent_messages,
        service_counters=run.service.counters.__dict__,
        rejected_telemetry={str(s): t.counters.__dict__ for s, t in run.service.tracks.items()},
        cruise_speed_flown=sc.params.agent.cruise_speed,
    )  # fmt: skip
    res = RunResult(sc, run.trajectory, crit, summ, run.wall_s)
    write(res, out, figures=figures)
    np.savez_compressed(out / "flown.npz", **run.recorder.arrays())
    return summ


def _fly(args: argparse.Namespace) -> int:
    from swarm_guidance.runner import criteria_table
    from swarm_guidance.scenario import load_scenario
    from swarm_guidance.service.fly import FlyOptions, fly
    from swarm_guidance.service.link import read_signing_key
    from swarm_guidance.service.service import status_table

    sc = load_scenario(args.scenario)
    kw, VL = _limits(args)
    defaults = FlyOptions().limits
    limits = VL(**{**defaults.__dict__, **kw})
    opts = FlyOptions(
        aircraft=args.aircraft, home=tuple(_floats(args.home, "home", 3)),  # type: ignore[arg-type]
        altitude_offset_m=args.altitude, autopilot="ardupilot", strategy=args.strategy,
        rate_hz=args.rate, base_port=args.base_port, duration_s=args.duration, limits=limits,
        signing_key=read_signing_key(args.signing_key) if args.signing_key else None,
        rejoin=_rejoin(args), command_lead_s=args.command_lead,
        airframe_limits=args.airframe_limits, aircraft_processes=args.aircraft_processes,
        shared_port=not args.port_per_aircraft,
    )  # fmt: skip
    out = Path(args.out)
    flown_dir = out / "flown" if args.compare else out
    last = [time.monotonic()]
    view: list[Any] = []  # the live view, started on the first tick (it needs the loop)
    pace: list[float] = []  # wall and simulated time at the first tick (--real-time)

    def observe(loop: Any, rec: Any) -> None:
        if args.view is not None and not view:
            from swarm_guidance.view.server import start_live

            view.append(start_live(args.view, loop.config, name=f"fly {sc.name}",
                                   events=loop.service.control.events,
                                   started_s=loop.service.started_s))  # fmt: skip
        if rec is not None and view:
            view[0].publish(rec)
        if args.real_time:
            if not pace:
                pace.extend((time.monotonic(), loop.time_s))
            ahead = (loop.time_s - pace[1]) - (time.monotonic() - pace[0])
            if ahead > 0:
                time.sleep(ahead)
        if rec is not None and not args.quiet and time.monotonic() - last[0] >= 1.0:
            last[0] = time.monotonic()
            print(status_table(rec), flush=True)

    try:
        # it only looks: with the aircraft in workers their next period is under way meanwhile
        run = fly(sc, opts, flown_dir, on_record=observe)
    finally:
        for v in view:
            v.close()
    summ = _write_flown(run, flown_dir, figures=not args.no_figures)
    print(f"{sc.name}: {sc.n_agents} JSBSim aircraft ({args.aircraft}) flew {run.sim_s:.1f} s in "
          f"{run.wall_s:.1f} s wall (real-time factor {run.real_time_factor:.1f}x); service "
          f"compute {summ['tick_compute_ms_median']:.2f} ms per tick (median), "
          f"{summ['tick_total_ms_median']:.2f} ms with MAVLink decode and send")  # fmt: skip
    from swarm_guidance.evaluation import evaluate

    print(criteria_table(evaluate(run.trajectory, run.scenario.params)))
    print(f"flown run: {flown_dir}")
    if args.compare:
        from swarm_guidance.compare import compare
        from swarm_guidance.runner import run as run_kinematic
        from swarm_guidance.runner import write

        kin = run_kinematic(sc, progress=not args.quiet, duration=args.duration)
        write(kin, out / "kinematic", figures=not args.no_figures)
        path = compare(out / "kinematic", flown_dir, out, labels=("kinematic", "flown"))
        print()
        print(path.read_text().split("![")[0].strip())
        print(f"\ncomparison: {path}")
    return 0


def _operator_commands(queue: list[str]) -> None:
    """Read operator commands from standard input (one per line) into ``queue``."""
    import sys

    for line in sys.stdin:
        if line.strip():
            queue.append(line.strip())


def _apply_operator(service: Any, line: str, now: float) -> str:
    """``take N`` / ``take all``: the user asks for vehicles (again); ``status``: a reminder."""
    words = line.split()
    if words[:1] == ["take"] and len(words) == 2:
        if words[1] == "all":
            ids = list(service.ids or service.tracks)
        else:
            try:
                ids = _ids(words[1], "take")
            except ScenarioError as e:
                return str(e)
        return "; ".join(service.control.ask(sid, now) for sid in ids)
    return f"unknown command {line!r}: expected 'take N' or 'take all'"


def warm_up(config: Any) -> float:
    """Compile the tick's functions before any link is opened (a cold numba cache costs
    10-20 s): on three vehicles, with and without an obstacle, and on one more than the
    kernel's all-pairs pass takes (its pair-list pass). Returns the seconds it took."""
    from swarm_guidance.initial import rings
    from swarm_guidance.kernel import DIRECT_MAX_AGENTS
    from swarm_guidance.service.service import compiled_tick_functions, guide

    t0 = time.perf_counter()
    if config.engine != "reference" and not config.params.extensions.active:
        fns, params = compiled_tick_functions(), config.controller_params()
        cruise = config.params.agent.cruise_speed
        small = rings([3], [40.0], [0.0], [100.0], cruise)
        m = DIRECT_MAX_AGENTS + 1
        big = rings([m], [m * 10.0], [0.0], [100.0], cruise)
        for st, obstacles in ((small, None), (small, small.R[:1] + 5.0), (big, None)):
            guide(st, config.waypoints_m[0], np.arange(st.n_agents) == 0, st.u, params,
                  config.limits, fns=fns, obstacles_m=obstacles)  # fmt: skip
    return time.perf_counter() - t0


def run_summary(service: Any, recorder: Any, links: Any) -> list[str]:
    """The end-of-run summary: waypoints, distances, λ2, input rates, drops, authority."""
    out = []
    times = service.waypoint_times
    wp = ", ".join(f"{k + 1}: {t - service.started_s:.1f} s" if math.isfinite(t) else
                   f"{k + 1}: not reached" for k, t in enumerate(times))  # fmt: skip
    out.append(f"waypoints: {wp}")
    if recorder.rows:
        lam = np.array([r.lambda2 for r in recorder.rows])
        out.append(f"minimum pair distance (service estimate): {recorder.min_distance:.1f} m; "
                   f"λ2 min {lam.min():.2f}, end {lam[-1]:.2f}")  # fmt: skip
        hz = np.stack([r.input_hz for r in recorder.rows if r.input_hz is not None])
        ids = recorder.rows[-1].ids
        rates = ", ".join(f"{sid}: {np.median(hz[:, k]):.1f}" for k, sid in enumerate(ids))
        out.append(f"position input rate, median Hz: {rates}")
    c = service.counters
    out.append(f"dropped input: {links.counters.bad_total} bad, {c.unknown_system} unknown "
               f"systems; ticks {c.ticks}, late ticks dropped {c.late_ticks}, stalls "
               f"{c.stalls}; ACKs {c.acks} ({c.refusals} refusals); failsafes {c.failsafes}; "
               f"reboots {c.reboots}")  # fmt: skip
    if links.counters.unsent:
        why = ", ".join(f"{n} {k}" for k, n in sorted(links.counters.unsent.items()))
        out.append(f"messages not sent: {why}")
    for state, sids in sorted(service.control.summary(service.ids or service.tracks).items()):
        out.append(f"{state}: {sids}")
    return out


def _rejoin(args: argparse.Namespace) -> Any:
    from swarm_guidance.service.rejoin import RejoinConfig

    hold = None if args.no_hold else args.hold_at
    return RejoinConfig(enabled=not args.no_rejoin, after_s=args.rejoin_after, hold_at=hold)


def _flight_options(p: argparse.ArgumentParser) -> None:
    """Flight remedies shared by serve and fly."""
    p.add_argument("--no-rejoin", action="store_true",
                   help="a follower that lost every neighbour flies on (the thesis's law) "
                        "instead of steering back to where its neighbours were")
    p.add_argument("--rejoin-after", type=float, default=3.0, metavar="S",
                   help="seconds without a neighbour before a follower steers back (default 3)")
    p.add_argument("--hold-at", type=float, default=0.8, metavar="F",
                   help="a follower whose nearest neighbour is beyond F x the sensing range "
                        "steers towards its neighbours before it loses them (default 0.8)")
    p.add_argument("--no-hold", action="store_true",
                   help="no holding on: a follower steers back only once alone")
    p.add_argument("--command-lead", type=float, default=0.0, metavar="S",
                   help="dead-reckon neighbours this far beyond the tick, to when the command "
                        "acts (default 0)")
    lim = p.add_mutually_exclusive_group()
    lim.add_argument("--airframe-limits", dest="airframe_limits", action="store_true",
                     default=True,
                     help="the law's Ua, Ur, Uq from the vehicle limits (climb, bank, load "
                          "factor), clipped after the sum (the default)")
    lim.add_argument("--scenario-limits", dest="airframe_limits", action="store_false",
                     help="the law's Ua, Ur, Uq and saturation scheme as the scenario gives "
                          "them (only Ur tied to the bank limit)")  # fmt: skip


def _uplink(args: argparse.Namespace) -> float | None:
    """The uplink budget, bytes/s: ``--uplink-share`` of a radio of ``--link-baud`` (8N1: 10
    bits a byte), or of the baud rate of a serial connection string DEVICE,BAUD; None (no
    limit) for network links."""
    baud = args.link_baud
    if baud is None:
        for c in args.connect:
            head, _, tail = c.rpartition(",")
            if head and tail.isdigit() and not c.startswith(("udp", "tcp")):
                baud = float(tail)
    if baud is None:
        return None
    if not (baud > 0 and 0 < args.uplink_share <= 1):
        raise ScenarioError("--link-baud must be > 0 and --uplink-share in (0, 1]")
    return baud / 10.0 * args.uplink_share


def _switch_radius(args: argparse.Namespace, params: Any, limits: Any) -> float:
    """--switch-radius, or the larger of 20 m and the turn radius V^2 / (g tan(bank_max)) at
    the cruise speed (no smaller than the airspeed floor): a radius an aircraft can meet."""
    if args.switch_radius is not None:
        if not args.switch_radius > 0:
            raise ScenarioError(f"--switch-radius must be > 0, got {args.switch_radius}")
        return float(args.switch_radius)
    v = max(params.agent.cruise_speed, limits.min_airspeed_mps)
    return max(20.0, v * v / (9.80665 * math.tan(limits.bank_limit_rad())))


def _serve(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from mission import load_local_waypoints
    from swarm_guidance.params import ControllerParams
    from swarm_guidance.scenario import load_scenario
    from swarm_guidance.service.adapters import make_adapter
    from swarm_guidance.service.link import MavLinks, TlogWriter, read_signing_key
    from swarm_guidance.service.records import FlightRecorder
    from swarm_guidance.service.service import GuidanceService, ServiceConfig, status_table

    if bool(args.mission) == (args.mission_from_vehicle is not None):
        raise ScenarioError("give exactly one of --mission FILE or --mission-from-vehicle SYSID")
    params = load_scenario(args.scenario).params if args.scenario else ControllerParams()
    if args.model:
        params = replace(params, model=args.model)
    kw, VL = _limits(args)
    strategy = args.strategy or ("attitude" if args.autopilot == "px4" else "tecs")
    trims = {k: v for k, v in (("trim_throttle", args.trim_throttle),
                               ("trim_pitch_deg", args.trim_pitch_deg)) if v is not None}
    if args.airframe:  # the file's trims, gains and limits; the command line's win
        from swarm_guidance.airframe import load_airframe

        frame = load_airframe(args.airframe)
        kw, trims = {**frame.limits, **kw}, {**frame.attitude, **trims}
    limits = VL(**kw)
    adapter = make_adapter(args.autopilot, strategy, limits=limits, **trims)
    key = read_signing_key(args.signing_key) if args.signing_key else None
    out = Path(args.out) if args.out else None
    # the mission is read before any link is opened: a bad file costs nothing
    waypoints: Any = None
    origin_t: Any = None
    if args.mission:
        origin = tuple(_floats(args.origin, "origin", 3)) if args.origin else None
        wl = load_local_waypoints(args.mission, origin)  # type: ignore[arg-type]
        waypoints, origin_t = np.asarray(wl.enu_m), tuple(wl.origin)

    def config_for(waypoints_m: Any, origin: Any) -> Any:
        return ServiceConfig(
            params=params, waypoints_m=waypoints_m, origin=origin,
            informed=frozenset(_ids(args.informed, "informed")),
            vehicles=tuple(_ids(args.vehicles, "vehicles")) if args.vehicles else None,
            vehicle=args.vehicle, switch_radius_m=_switch_radius(args, params, limits),
            switch_rule=args.switch_rule, limits=limits,
            uplink_bytes_per_s=_uplink(args), rejoin=_rejoin(args),
            command_lead_s=args.command_lead, airframe_limits=args.airframe_limits,
            rate_hz=args.rate, link_timeout_s=args.timeout, take_control=args.take_control,
            lambda2_period_s=args.lambda2_period, stop_unused_streams=args.stop_unused_streams,
        )  # fmt: skip

    # The law is compiled before any link is opened (a cold numba cache costs 10-20 s):
    # an autopilot streaming to a listening link meanwhile would leave the first
    # tick a backlog of stale telemetry to read. A mission still to come from a vehicle has a
    # stand-in waypoint here: compiling does not depend on where the waypoints are.
    config = config_for(waypoints if waypoints is not None else np.array([[0.0, 0.0, 100.0]]),
                        origin_t if origin_t is not None else (0.0, 0.0, 0.0))  # fmt: skip
    print(f"compiling the control law before any link is opened ... "
          f"{warm_up(config):.1f} s", flush=True)  # fmt: skip
    tlog = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        tlog = TlogWriter(out / "service.tlog", time.time)
    links = MavLinks(args.connect, source_system=args.source_system, source_component=191,
                     signing_key=key, tlog=tlog)  # fmt: skip
    events_f = open(out / "events.jsonl", "w") if out is not None else None  # noqa: SIM115
    view: Any = None
    try:
        if waypoints is None:
            waypoints, origin_t = _mission_from_vehicle(links, args.mission_from_vehicle)
            config = config_for(waypoints, origin_t)
        clock: Callable[[], float]
        sleep: Callable[[float], None]
        if args.clock == "vehicles":
            from swarm_guidance.service.clock import FollowingClock

            fclock = FollowingClock()
            clock, sleep = fclock, fclock.sleep
            service = GuidanceService(config, links, adapter, clock=fclock,
                                      fix_observer=fclock.observe)  # fmt: skip
        else:
            clock, sleep = time.monotonic, time.sleep
            service = GuidanceService(config, links, adapter, clock=time.monotonic)
        recorder = FlightRecorder(config.informed, waypoints)
        if args.view is not None:
            from swarm_guidance.view.server import start_live

            view = start_live(args.view, config, name="serve", events=service.control.events,
                              started_s=service.started_s)  # fmt: skip
        stop = [False]

        def on_signal(signum: int, frame: FrameType | None) -> None:
            stop[0] = True

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        commands: list[str] = []
        if args.commands:
            import threading

            threading.Thread(target=_operator_commands, args=(commands,), daemon=True).start()
        period = 1.0 / args.rate
        t0 = clock()
        next_tick, next_status = t0, time.monotonic()
        what = ("takes each vehicle once when it is fit (armed, airborne, above the floor)"
                if args.take_control else "commands only vehicles a pilot puts in GUIDED / "
                "OFFBOARD")  # fmt: skip
        print(f"serving {len(args.connect)} link(s) at {args.rate:g} Hz ({args.autopilot}, "
              f"{strategy}); {what}; a mode change by anyone else ends its control of that "
              "vehicle; Ctrl-C releases the vehicles it took", flush=True)  # fmt: skip

        def report_events() -> None:
            for ev in service.control.new_events():
                line = f"[{ev.t - service.started_s:8.2f}s] vehicle {ev.system_id}: {ev.text}"
                print(line, flush=True)
                if events_f is not None:
                    events_f.write(json.dumps({"t": ev.t - service.started_s,
                                               "system_id": ev.system_id, "kind": ev.kind,
                                               "text": ev.text}) + "\n")  # fmt: skip
                    events_f.flush()

        while not stop[0] and (args.duration is None or clock() - t0 < args.duration):
            while commands:
                print(_apply_operator(service, commands.pop(0), service.clock()), flush=True)
            rec = service.tick()
            if rec is not None:
                recorder.add(rec)
                if view is not None:
                    view.publish(rec)  # a reference into a one-slot box: see view/server.py
            report_events()
            now = time.monotonic()
            if now >= next_status and not args.quiet:
                print(status_table(rec) if rec else "waiting for vehicles ...", flush=True)
                if args.clock == "vehicles":
                    print(f"(following the vehicles' time at {fclock.pace:.2f}x the wall clock)")
                next_status = now + 1.0
            next_tick += period
            late = clock() - next_tick
            if late > period:  # behind schedule: drop the missed ticks, never replay them
                skipped = int(late // period)
                service.counters.late_ticks += skipped
                next_tick += skipped * period
            sleep(max(0.0, next_tick - clock()))
        report = service.release(wait=sleep)
        report_events()
        for line in report.lines():
            print(line, flush=True)
        print("\nrun summary:", flush=True)
        for line in run_summary(service, recorder, links):
            print(f"  {line}", flush=True)
        if out is not None and recorder.rows:
            from swarm_guidance.evaluation import evaluate, summary

            traj = recorder.trajectory(service.waypoint_times)
            traj.save(str(out / "trajectory.npz"))
            np.savez_compressed(out / "flown.npz", **recorder.arrays())  # type: ignore[arg-type]
            summ = summary(traj, params, evaluate(traj, params))
            summ["bad_messages"] = links.counters.bad_total
            summ["unsent_messages"] = dict(links.counters.unsent)
            summ["release"] = {"released": report.released, "unconfirmed": report.unconfirmed,
                               "left": {str(k): v for k, v in report.left.items()}}
            summ["service_counters"] = service.counters.__dict__
            (out / "criteria.json").write_text(json.dumps(summ, indent=2) + "\n")
    finally:
        if view is not None:
            view.close()
        links.close()
        if events_f is not None:
            events_f.close()
    return 0


def _mission_from_vehicle(links: Any, sysid: int) -> tuple[np.ndarray, tuple[float, ...]]:
    from mission import local_waypoints
    from mission.protocol import download, mission_from_wire_items

    deadline = time.monotonic() + 10.0
    while sysid not in links.route and time.monotonic() < deadline:
        links.heartbeat()
        links.poll()
        time.sleep(0.1)
    conn = links.conns[links.route.get(sysid, 0)]
    items = download(conn, sysid)
    m = mission_from_wire_items(items)
    enu, origin, _ = local_waypoints(m)
    return np.asarray(enu), tuple(origin)


def _flight_report(args: argparse.Namespace) -> int:
    from swarm_guidance.service.flight_report import read_report

    run = Path(args.run)
    tlog = run / "service.tlog" if run.is_dir() else run
    if not tlog.exists():
        raise ScenarioError(f"{tlog}: no such tlog (give a serve --out folder or a .tlog)")
    from mission import load_local_waypoints

    if args.origin:
        o = _floats(args.origin, "origin", 3)
    elif not args.mission:
        raise ScenarioError("give --origin LAT,LON,ALT or the run's --mission FILE")
    else:
        o = list(load_local_waypoints(args.mission).origin)
    origin = (o[0], o[1], o[2])
    wps = np.asarray(load_local_waypoints(args.mission, origin).enu_m) if args.mission else None
    names = None
    if args.autopilot == "px4":
        from swarm_guidance.service.adapters import PX4Adapter

        names = PX4Adapter().mode_name
    rep = read_report(tlog, origin, mode_name=names, only_in=args.only_in, waypoints_m=wps)
    print("\n".join(rep.lines()))
    return 0


def _compare(args: argparse.Namespace) -> int:
    from swarm_guidance.compare import compare

    out = Path(args.out) if args.out else Path(args.run_b).parent / "compare"
    path = compare(Path(args.run_a), Path(args.run_b), out)
    print(path.read_text().split("![")[0].strip())
    print(f"\nreport: {path}")
    return 0


def _acmi(args: argparse.Namespace) -> int:
    from swarm_guidance.acmi import write_acmi
    from swarm_guidance.service.fly import DEFAULT_HOME
    from swarm_guidance.simulate import Trajectory

    run = Path(args.run)
    traj = Trajectory.load(str(run / "trajectory.npz"))
    o = _floats(args.origin, "origin", 3) if args.origin else list(DEFAULT_HOME)
    path = write_acmi(traj, args.output or run / "run.acmi", (o[0], o[1], o[2]),
                      every=args.every, name=run.name)  # fmt: skip
    print(f"wrote {path}")
    return 0


def _limit_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-bank-deg", dest="max_bank_deg", type=float, help="bank limit, deg")
    p.add_argument("--min-airspeed", dest="min_airspeed_mps", type=float, help="m/s")
    p.add_argument("--max-airspeed", dest="max_airspeed_mps", type=float, help="m/s")
    p.add_argument("--min-altitude", dest="min_altitude_m", type=float,
                   help="altitude floor above the origin, m")  # fmt: skip
    p.add_argument("--max-altitude", dest="max_altitude_m", type=float,
                   help="altitude ceiling above the origin, m")  # fmt: skip
    p.add_argument("--max-pitch-deg", dest="max_pitch_deg", type=float,
                   help="pitch limit, nose up, deg (> 0)")  # fmt: skip
    p.add_argument("--min-pitch-deg", dest="min_pitch_deg", type=float,
                   help="pitch limit, nose down, deg (< 0)")  # fmt: skip
    p.add_argument("--max-climb", dest="max_climb_mps", type=float, help="climb rate limit, m/s")
    p.add_argument("--max-sink", dest="max_sink_mps", type=float,
                   help="sink rate limit, m/s (> 0)")  # fmt: skip
    p.add_argument("--max-load-factor", dest="max_load_factor", type=float,
                   help="load factor limit, g (>= 1); also caps the bank")  # fmt: skip


def register(sub: Any) -> None:
    """Add `serve`, `fly`, `compare` and `acmi` to the swarm-guidance sub-commands."""
    s = sub.add_parser("serve", help="guide live aircraft over MAVLink")
    s.add_argument("--connect", action="append", required=True,
                   help="pymavlink connection, repeatable: udpout:127.0.0.1:5760")  # fmt: skip
    s.add_argument("--mission", help="mission file (.plan or WPL 110)")
    s.add_argument("--mission-from-vehicle", type=int, metavar="SYSID",
                   help="download the mission from this vehicle instead")  # fmt: skip
    s.add_argument("--origin", help="LAT,LON,ALT of the local frame (default: mission home)")
    s.add_argument("--informed", required=True, help="informed system ids, e.g. 1,5")
    s.add_argument("--vehicles", help="the swarm's system ids, e.g. 1-6 (default: discover)")
    s.add_argument("--vehicle", type=int, help="companion mode: command only this system id")
    s.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    s.add_argument("--strategy", choices=("attitude", "tecs"), default=None,
                   help="default: tecs for ardupilot, attitude for px4")
    s.add_argument("--rate", type=float, default=20.0, help="control rate, Hz (default 20)")
    s.add_argument("--scenario", help="scenario TOML to take gains and agent limits from")
    s.add_argument("--model", choices=("2d", "3d"), help="override the scenario's model")
    s.add_argument("--switch-radius", type=float, default=None,
                   help="waypoint switch radius, m (default: the larger of 20 m and the turn "
                        "radius at cruise speed and the bank limit)")
    s.add_argument("--switch-rule", choices=("pass", "horizontal", "sphere"), default="pass",
                   help="pass (default): within the horizontal radius or past the line through "
                        "the waypoint perpendicular to the leg, as ArduPlane; horizontal; "
                        "sphere: the thesis's 3D radius")  # fmt: skip
    s.add_argument("--timeout", type=float, default=1.0, help="link timeout, s (default 1)")
    s.add_argument("--lambda2-period", dest="lambda2_period", type=float, metavar="S",
                   help="recompute the λ2 diagnostic every S seconds (0: every tick; default: "
                        "every tick up to 400 vehicles, else once a second)")  # fmt: skip
    s.add_argument("--stop-unused-streams", action="store_true",
                   help="ask each vehicle to stop, on the autopilot port the service talks "
                        "to, the streams the service does not use (set back at the end); only "
                        "where no ground station shares that port")
    s.add_argument("--take-control", action="store_true",
                   help="switch each vehicle to GUIDED / OFFBOARD once it is fit to be taken; "
                        "a mode change by anyone else ends control of it for the run")
    s.add_argument("--commands", action="store_true",
                   help="read operator commands from standard input: 'take N', 'take all' "
                        "(ask again for vehicles lost to a mode change)")  # fmt: skip
    s.add_argument("--signing-key", help="file with a MAVLink 2 signing key or passphrase")
    s.add_argument("--trim-throttle", type=float, default=None,
                   help="the airframe's cruise throttle, 0..1, for the attitude strategy "
                        "(ArduPlane's TRIM_THROTTLE / 100; default 0.45)")
    s.add_argument("--trim-pitch-deg", type=float, default=None,
                   help="the airframe's cruise pitch for the attitude strategy (default 2)")
    s.add_argument("--airframe", metavar="FILE",
                   help="airframe TOML: trims and energy-controller gains of the attitude "
                        "strategy, and vehicle limits (a shipped one by name: x8, "
                        "px4-sih-plane); the trim and limit options override it")
    s.add_argument("--clock", choices=("wall", "vehicles"), default="wall",
                   help="vehicles: run at the pace of the vehicles' own time (SITL with "
                        "--speedup), estimated from their time_boot; default: the wall clock")
    s.add_argument("--link-baud", type=float, default=None,
                   help="baud rate of the radio that carries the swarm's uplink (default: the "
                        "serial connection's, none for UDP): what is sent is fitted to it")
    s.add_argument("--uplink-share", type=float, default=0.5,
                   help="share of the radio's capacity for the uplink (default 0.5)")
    s.add_argument("--source-system", type=int, default=255, help="our system id")
    s.add_argument("--out", help="folder for service.tlog, trajectory.npz, criteria.json")
    s.add_argument("--duration", type=float, help="stop after this many seconds")
    s.add_argument("--quiet", action="store_true")
    s.add_argument("--view", metavar="[HOST:]PORT",
                   help="serve the operator's page (plan view, charts, vehicle table; "
                        "read-only) on HOST:PORT, 127.0.0.1 unless a host is given")
    _limit_options(s)
    _flight_options(s)
    s.set_defaults(func=_serve)

    f = sub.add_parser("fly", help="fly a scenario with JSBSim aircraft through the service")
    f.add_argument("scenario", help="scenario TOML file")
    f.add_argument("--out", required=True, help="output folder")
    f.add_argument("--aircraft", default="x8", help="JSBSim model (default x8)")
    f.add_argument("--home", default="-35.363261,149.165230,584.0", help="LAT,LON,ALT origin")
    f.add_argument("--altitude", type=float, default=100.0,
                   help="added to the scenario's z (2D runs sit at z = 0), m")  # fmt: skip
    f.add_argument("--strategy", choices=("attitude", "tecs"), default="tecs")
    f.add_argument("--rate", type=float, default=20.0, help="control rate, Hz")
    f.add_argument("--base-port", type=int, default=15760, help="UDP port of aircraft 1")
    f.add_argument("--aircraft-processes", type=int, default=0, metavar="N",
                   help="fly the aircraft in N worker processes, in parallel (default 0: in "
                        "this process); the same records")  # fmt: skip
    f.add_argument("--port-per-aircraft", action="store_true",
                   help="a UDP port and a service link per aircraft, as one SITL instance "
                        "each (default: each process's aircraft behind one port, as behind a "
                        "MAVLink router); the same records")  # fmt: skip
    f.add_argument("--duration", type=float, help="override the scenario's duration, s")
    f.add_argument("--signing-key", help="sign the links with this key or passphrase file")
    f.add_argument("--compare", action="store_true",
                   help="also run the kinematic simulation and write the comparison")  # fmt: skip
    f.add_argument("--no-figures", action="store_true")
    f.add_argument("--quiet", action="store_true")
    f.add_argument("--view", metavar="[HOST:]PORT",
                   help="serve the operator's page on HOST:PORT (127.0.0.1 unless given)")
    f.add_argument("--real-time", action="store_true",
                   help="fly no faster than the wall clock (to watch the view)")
    _limit_options(f)
    _flight_options(f)
    f.set_defaults(func=_fly)

    fr = sub.add_parser("flight-report",
                        help="what the autopilots reported in a serve run's tlog: modes, rates, "
                             "distances, altitudes")  # fmt: skip
    fr.add_argument("run", help="serve --out folder (its service.tlog) or a .tlog file")
    fr.add_argument("--origin", help="LAT,LON,ALT of the local frame")
    fr.add_argument("--mission", help="or the run's mission file, whose home is the origin")
    fr.add_argument("--only-in", metavar="MODE",
                    help="count distances, altitudes and airspeeds only while a vehicle is in "
                         "MODE (GUIDED, OFFBOARD, ...)")  # fmt: skip
    fr.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot",
                    help="whose custom-mode names to read (default ardupilot)")
    fr.set_defaults(func=_flight_report)

    c = sub.add_parser("compare", help="side-by-side report of two runs")
    c.add_argument("run_a", help="run folder (trajectory.npz, criteria.json)")
    c.add_argument("run_b", help="run folder")
    c.add_argument("--out", help="report folder (default RUN_B/../compare)")
    c.set_defaults(func=_compare)

    a = sub.add_parser("acmi", help="export a run as a Tacview .acmi file")
    a.add_argument("run", help="run folder")
    a.add_argument("--output", help="output file (default RUN/run.acmi)")
    a.add_argument("--origin", help="LAT,LON,ALT of the run's ENU origin")
    a.add_argument("--every", type=int, default=5, help="write every k-th sample")
    a.set_defaults(func=_acmi)
