"""The aircraft of a flown run in worker processes (FlyOptions.aircraft_processes).

The same flight with the aircraft in this process and in child processes must give the same
records bit for bit: the service reads its sockets only at its tick and the aircraft read
theirs only between steps, so every socket sees the same datagrams in the same order.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.fly import ClosedLoop, FlyOptions, fly
from swarm_guidance.service.fly_workers import (
    AircraftProcessError,
    differences,
    group_slices,
)

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"


def _flight(name: str, processes: int, port: int, seconds: float = 5.0,
            gcs_port: int | None = None, key: bytes | None = None,
            early: bool = False, shared: bool = True,
            cut_s: tuple[float, float] = (2.0, 3.0)):  # fmt: skip
    """A short flight; aircraft 2's link is cut from 2 to 3 s (``cut_s``). Returns the run and
    every aircraft's own state after every tick."""
    sc = load_scenario(THESIS / name)
    states = []

    def on_tick(loop, rec):
        t = loop.time_s
        if cut_s[0] <= t < cut_s[1]:
            loop.cut.add(2)
        else:
            loop.cut.discard(2)
        states.append(loop.aircraft_state())

    opts = FlyOptions(duration_s=seconds, base_port=port, tlog=False, gcs_base_port=gcs_port,
                      signing_key=key, aircraft_processes=processes,
                      early_telemetry=early, shared_port=shared)  # fmt: skip
    return fly(sc, opts, on_tick=on_tick), states


def _same(a, b, what):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, what
    assert np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"), what


@pytest.mark.parametrize(("name", "processes", "gcs", "key", "early"),
                         [("2d-run1.toml", 2, None, None, False),
                          ("3d-run1.toml", 3, 23765, None, True),
                          ("2d-run1.toml", 6, None, bytes(range(32)), True)])  # fmt: skip
def test_aircraft_in_worker_processes_give_the_same_records(name, processes, gcs, key, early):
    """Two groups; three with ground-station links; one per aircraft, signed; the last two
    with the telemetry taken in while the aircraft step."""
    t0 = time.monotonic()
    here, here_states = _flight(name, 0, 23760, gcs_port=gcs, key=key)
    there, there_states = _flight(name, processes, 23760, gcs_port=gcs, key=key, early=early)
    assert time.monotonic() - t0 < 120.0
    assert here.ticks == there.ticks == 100
    assert len(here.trajectory.t) > 50
    assert here.active.any()  # the service took the aircraft
    for f in fields(here.trajectory):
        _same(getattr(here.trajectory, f.name), getattr(there.trajectory, f.name), f.name)
    _same(here.active, there.active, "active")
    assert here.bad_messages == there.bad_messages
    assert here.unsent_messages == there.unsent_messages
    # the aircraft's own states (from the FDMs), after every tick
    assert len(here_states) == len(there_states)
    for s0, s1 in zip(here_states, there_states, strict=True):
        for f in fields(s0):
            _same(getattr(s0, f.name), getattr(s1, f.name), f.name)
    # the service's own records, tick by tick, every field but its wall times
    assert differences(here.recorder.rows, there.recorder.rows) == []
    assert differences(here.recorder.rows[:3], there.recorder.rows[1:4]) != []  # it can see


def test_aircraft_flown_in_blocks_give_the_same_records(monkeypatch):
    """The aircraft in-process flown in blocks of one (FlightSim.step_blocks: each aircraft
    flies the whole period, its endpoints serviced between its batches, before the next
    starts), with ground-station links and a link cut, against all in turn: the same
    trajectories, aircraft states and records, bit for bit."""
    import flight_sim.sim

    whole, whole_states = _flight("3d-run1.toml", 0, 24760, gcs_port=24765)
    monkeypatch.setattr(flight_sim.sim, "BLOCK_AIRCRAFT", 1)
    blocks, block_states = _flight("3d-run1.toml", 0, 24760, gcs_port=24765)
    assert whole.ticks == blocks.ticks == 100
    assert whole.active.any()
    for f in fields(whole.trajectory):
        _same(getattr(whole.trajectory, f.name), getattr(blocks.trajectory, f.name), f.name)
    _same(whole.active, blocks.active, "active")
    for s0, s1 in zip(whole_states, block_states, strict=True):
        for f in fields(s0):
            _same(getattr(s0, f.name), getattr(s1, f.name), f.name)
    assert differences(whole.recorder.rows, blocks.recorder.rows) == []


@pytest.mark.parametrize(("processes", "gcs", "key", "blocks", "cut_s"),
                         [(0, 25765, bytes(range(32)), False, (2.0, 3.0)),
                          (2, None, None, False, (2.0, 3.0)),
                          (0, None, None, True, (2.0, 3.0)),
                          (0, None, bytes(range(32)), False, (0.0, 3.0))])  # fmt: skip
def test_one_port_per_process_gives_the_records_of_a_port_per_aircraft(
    monkeypatch, processes, gcs, key, blocks, cut_s
):
    """The aircraft of each process behind one port (the default) against a port and a
    service link each, with a link cut: in-process signed with ground-station links, in two
    workers, in blocks of one, and signed with the link cut from the start (the aircraft
    hears the service only when the cut ends). The same trajectories, aircraft states and
    records, bit for bit."""
    import flight_sim.sim

    if blocks:
        monkeypatch.setattr(flight_sim.sim, "BLOCK_AIRCRAFT", 1)
    one, one_states = _flight("3d-run1.toml", processes, 25760, gcs_port=gcs, key=key,
                              cut_s=cut_s)  # fmt: skip
    each, each_states = _flight("3d-run1.toml", processes, 25760, gcs_port=gcs, key=key,
                                shared=False, cut_s=cut_s)  # fmt: skip
    assert one.ticks == each.ticks == 100
    assert one.active.any()
    n = one.scenario.n_agents
    assert len(one.service.links.conns) == max(processes, 1) < n == len(each.service.links.conns)
    for f in fields(one.trajectory):
        _same(getattr(one.trajectory, f.name), getattr(each.trajectory, f.name), f.name)
    _same(one.active, each.active, "active")
    assert one.bad_messages == each.bad_messages == 0
    assert one.unsent_messages == each.unsent_messages
    for s0, s1 in zip(one_states, each_states, strict=True):
        for f in fields(s0):
            _same(getattr(s0, f.name), getattr(s1, f.name), f.name)
    assert differences(one.recorder.rows, each.recorder.rows) == []
    sent, received = one.service.links.counters.sent, one.service.links.counters.received
    assert sent == each.service.links.counters.sent
    assert received == each.service.links.counters.received


@pytest.mark.parametrize("observer", [False, True])
def test_the_next_period_starts_at_the_ticks_last_send_and_changes_nothing(observer):
    """With nothing to run between ticks but an observer (``on_record``, as the fly command's
    status line and view), the workers start each period once the tick has sent its
    setpoints, while it finishes its record: every period but the last, and the records and
    aircraft states are those of the aircraft in-process (the telemetry taken in while they
    step). The observer sees every tick's record."""
    sc = load_scenario(THESIS / "3d-run1.toml")
    out = []
    seen: list[list[object]] = [[], []]
    for processes in (0, 2):
        loop = ClosedLoop(sc, FlyOptions(base_port=30760, tlog=False, early_telemetry=True,
                                         aircraft_processes=processes))  # fmt: skip
        early = []
        if processes:
            start = loop._start_next

            def counted(start=start, early=early, lp=loop):
                before = lp._started_steps
                start()
                early.append(before is None and lp._started_steps is not None)

            loop.service.after_sends = counted
            taken_early = []
            prefetch = loop.service.prefetch

            def counting(links, now, prefetch=prefetch, taken=taken_early):
                taken.append(len(links))
                prefetch(links, now)

            loop.service.prefetch = counting
        def look(lp, rec, mine=seen[processes // 2]):
            mine.append(rec)

        try:
            loop.run(3.0, on_record=look if observer else None)
            if processes:
                assert sum(taken_early) > 60  # telemetry was taken in while they stepped
            out.append((loop.recorder.rows, loop.aircraft_state(), loop.ticks, early))
        finally:
            loop.close()
    (rows0, state0, ticks, _), (rows1, state1, ticks1, early) = out
    assert ticks == ticks1 == 60
    assert sum(early) == len(early) - 1 >= 50  # the last tick has no period after it
    assert differences(rows0, rows1) == []
    assert differences(state0, state1) == []
    if observer:
        assert len(seen[0]) == len(seen[1]) == 60
        assert differences([r for r in seen[1] if r is not None], rows1) == []
    else:
        assert seen == [[], []]


@pytest.mark.parametrize("start", ["circling", "tangent"])
def test_the_aircraft_start_where_they_start_in_process(start):
    """Each child places its rows of the swarm's start: the same state as in-process before
    the first step (3D run 1: rings of different radii and altitudes)."""
    sc = load_scenario(THESIS / "3d-run1.toml")
    states = []
    for processes in (0, 2):
        loop = ClosedLoop(sc, FlyOptions(base_port=30760, tlog=False, start=start,
                                         aircraft_processes=processes))  # fmt: skip
        try:
            states.append(loop.aircraft_state())
        finally:
            loop.close()
    assert differences(states[0], states[1]) == []


def test_the_fly_command_takes_the_option(tmp_path):
    from swarm_guidance.cli import main

    args = ["fly", str(THESIS / "2d-run1.toml"), "--duration", "3", "--base-port", "29760",
            "--quiet", "--no-figures"]  # fmt: skip
    assert main([*args, "--out", str(tmp_path / "in"), "--aircraft-processes", "0"]) == 0
    assert main([*args, "--out", str(tmp_path / "out"), "--aircraft-processes", "2"]) == 0
    for name in ("trajectory.npz", "flown.npz"):
        a, b = np.load(tmp_path / "in" / name), np.load(tmp_path / "out" / name)
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            _same(a[k], b[k], f"{name}: {k}")
    for d in ("in", "out"):  # what could not be sent is reported, apart from bad input
        crit = json.loads((tmp_path / d / "criteria.json").read_text())
        assert crit["bad_messages"] == 0
        assert isinstance(crit["unsent_messages"], dict)


def test_group_slices_cover_the_swarm_in_order():
    assert group_slices(6, 2) == [(0, 3), (3, 3)]
    assert group_slices(5, 3) == [(0, 2), (2, 2), (4, 1)]
    assert group_slices(2, 4) == [(0, 1), (1, 1)]


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1].startswith("Z")  # a zombie has exited
    except FileNotFoundError:
        return True


def _wait_gone(pids, timeout_s=15.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not all(_gone(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if not _gone(p)]


def test_in_process_parts_name_the_option_and_children_end_with_the_loop():
    sc = load_scenario(THESIS / "2d-run1.toml")
    loop = ClosedLoop(sc, FlyOptions(base_port=24760, tlog=False, aircraft_processes=2))
    pids = loop.aircraft_pids
    try:
        assert len(pids) == 2
        for name in ("sim", "runner"):
            with pytest.raises(AircraftProcessError, match="aircraft_processes"):
                getattr(loop, name)
        loop.run(0.5)
        assert loop.time_s == pytest.approx(0.5)
        assert loop.aircraft_state().pos_enu_m.shape == (6, 3)
    finally:
        loop.close()
    assert loop.release is not None  # flown through the children
    assert _wait_gone(pids) == []


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_children_end_when_the_flight_raises(error):
    sc = load_scenario(THESIS / "2d-run1.toml")
    pids = []

    def on_tick(loop, rec):
        pids.extend(loop.aircraft_pids)
        raise error("stop")

    with pytest.raises(error):
        fly(sc, FlyOptions(base_port=25760, tlog=False, aircraft_processes=2), on_tick=on_tick)
    assert len(pids) == 2
    assert _wait_gone(pids) == []


def test_a_child_that_dies_is_reported_and_the_others_are_closed():
    import signal

    sc = load_scenario(THESIS / "2d-run1.toml")
    loop = ClosedLoop(sc, FlyOptions(base_port=28760, tlog=False, aircraft_processes=2))
    pids = loop.aircraft_pids
    try:
        loop.run(0.2)
        os.kill(pids[1], signal.SIGKILL)
        with pytest.raises(AircraftProcessError, match=r"aircraft 3\.\.5.*exited"):
            loop.run(1.0)
    finally:
        loop.close()  # no release to fly: it only closes
    assert loop.release is None
    assert _wait_gone(pids) == []


def test_a_child_that_fails_is_named_with_its_traceback():
    """The second child fails on its command (a step count that is not a number) while the
    first flies its steps: the error names the failed child and carries its traceback."""
    sc = load_scenario(THESIS / "2d-run1.toml")
    loop = ClosedLoop(sc, FlyOptions(base_port=27760, tlog=False, aircraft_processes=2))
    pids = loop.aircraft_pids
    workers = loop._workers
    assert workers is not None
    send = workers._send

    def bad_for_the_second(w, *cmd):
        if w is workers._workers[1] and cmd[0] == "advance":
            cmd = ("advance", "six", cmd[2])
        send(w, *cmd)

    try:
        loop.run(0.2)
        workers._send = bad_for_the_second  # type: ignore[method-assign]
        with pytest.raises(AircraftProcessError, match=r"(?s)aircraft 3\.\.5.*failed.*ValueError"):
            loop.run(0.2)
    finally:
        loop.close()
    assert _wait_gone(pids) == []


def test_children_die_with_a_killed_parent(tmp_path):
    script = (
        "import os, sys, time\n"
        "from swarm_guidance.scenario import load_scenario\n"
        "from swarm_guidance.service.fly import ClosedLoop, FlyOptions\n"
        f"sc = load_scenario({str(THESIS / '2d-run1.toml')!r})\n"
        "loop = ClosedLoop(sc, FlyOptions(base_port=26760, tlog=False, aircraft_processes=2))\n"
        "loop.run(0.2)\n"
        "print(*loop.aircraft_pids, flush=True)\n"
        "time.sleep(60)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout is not None
        pids = [int(p) for p in parent.stdout.readline().split()]
        assert len(pids) == 2
        assert not any(_gone(p) for p in pids)
        parent.kill()  # no clean-up at all in the parent
        parent.wait(10)
        assert _wait_gone(pids) == []
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()


def _our_workers():
    """Live processes of ours running the worker module."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit() or _gone(int(d)):
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
            cmd = Path(f"/proc/{d}/cmdline").read_bytes()
        except OSError:
            continue
        if int(stat.split(") ")[1].split()[1]) == os.getpid() and b"fly_workers" in cmd:
            out.append(int(d))
    return out


@pytest.mark.parametrize(("shared", "aircraft"), [(True, 3), (False, 4)])
def test_a_child_that_cannot_bind_its_port_is_reported_and_none_is_left(shared, aircraft):
    """The second group's port taken: its shared port (that of its first aircraft, 3), or
    aircraft 4's own."""
    import socket

    sc = load_scenario(THESIS / "2d-run1.toml")
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 27760 + 10 * aircraft))  # in the second group
    try:
        with pytest.raises(AircraftProcessError, match=r"aircraft 3\.\.5"):
            ClosedLoop(sc, FlyOptions(base_port=27760, tlog=False, aircraft_processes=2,
                                      shared_port=shared))  # fmt: skip
    finally:
        taken.close()
    assert _our_workers() == []


class _NoLinks:
    """A runner with no endpoints: AircraftGroup's socket service does nothing."""

    class config:
        io_divider = 2

    endpoints: list = []  # noqa: RUF012
    gcs_endpoints: list = []  # noqa: RUF012
    autopilots: list = []  # noqa: RUF012
    ports: list = []  # noqa: RUF012


def _sims(n_groups):
    """FlightSims of 2D run 1's six aircraft on their rings: one of all six, then the same
    six in ``n_groups`` contiguous groups."""
    from flight_sim.sim import FlightSim
    from swarm_guidance.service.fly import aircraft_start
    from swarm_guidance.service.fly_workers import start_rows

    sc = load_scenario(THESIS / "2d-run1.toml")
    start = aircraft_start("circling", sc.initial.R + np.array([0.0, 0.0, 100.0]),
                           sc.initial.T, sc.initial.u)  # fmt: skip
    out = []
    for first, k in [(0, 6), *group_slices(6, n_groups)]:
        sim = FlightSim(k)
        st = start_rows(start, first, k)
        sim.place(st.pos_enu_m, st.course_rad, st.airspeed_mps, st.center_en_m, st.direction)
        out.append(sim)
    return out


def test_groups_fly_what_one_flightsim_flies_after_a_setpoint_between_navigation_steps():
    """A setpoint on one aircraft between navigation steps makes navigation run early for
    that aircraft only: groups of the swarm's aircraft, each its own FlightSim, fly what the
    whole swarm's FlightSim flies, bit for bit, the aircraft that got the setpoint and the
    others. (Before, such a setpoint ran navigation early for every aircraft of its
    FlightSim, and the groups had to agree on it.)"""
    from swarm_guidance.service.fly_workers import AircraftGroup

    whole, *parts = _sims(2)
    groups = [AircraftGroup(sim, _NoLinks()) for sim in parts]
    one = AircraftGroup(whole, _NoLinks())

    def both(steps):
        for g in groups:
            g.advance(steps, set())
        one.advance(steps, set())

    both(2)  # step 2: no navigation step
    whole.set_altitude(0, 130.0)
    parts[0].set_altitude(0, 130.0)  # aircraft 0, in the first group only
    assert whole.navigation_due
    assert parts[0].navigation_due
    assert not parts[1].navigation_due
    both(240)
    st = whole.state()
    assert st.pos_enu_m[0, 2] - st.pos_enu_m[1, 2] > 1.0  # the setpoint is being flown
    assert np.array_equal(st.pos_enu_m[:3], parts[0].state().pos_enu_m)
    assert np.array_equal(st.pos_enu_m[3:], parts[1].state().pos_enu_m)
    assert np.array_equal(st.airspeed_mps[3:], parts[1].state().airspeed_mps)
