"""The aircraft of a flown run in worker processes (``FlyOptions.aircraft_processes``).

:class:`AircraftGroup` is the aircraft half of :class:`~swarm_guidance.service.fly.ClosedLoop`:
a :class:`~flight_sim.sim.FlightSim` and its :class:`~flight_sim.runner.SwarmRunner`, stepped
``io_divider`` steps at a time with the endpoints serviced in between. In-process the loop
holds one group of every aircraft; with ``aircraft_processes = N`` the aircraft are split into
``N`` contiguous groups, each built and stepped by a child process (``python -m
swarm_guidance.service.fly_workers``): aircraft ``i`` keeps its system id ``i + 1``, its
ground-station port and its port ``base_port + 10 i`` (with ``FlyOptions.shared_port``, the
default, a group's aircraft share the port of its first aircraft).

The parent keeps the service and the clock. Per control period it tells every child to
advance (:class:`AircraftWorkers`), the children step in parallel, and it waits until all
report done before the service's tick. The service sends only at its tick and an aircraft
reads its sockets only between steps, so every socket sees the same datagrams in the same
order as in-process, and the records are the same bit for bit. While it waits the parent
takes in the telemetry already there (decoded, and handled where a message touches only its
own vehicle's track: ``GuidanceService.prefetch``), as its tick would at the time the
children fly to; and within ``ClosedLoop.run`` a period starts as soon as the tick has sent
its last datagram (``AircraftWorkers.start``), while the tick finishes its record.

Aircraft ``k..m`` of a small :class:`~flight_sim.sim.FlightSim` compute what they compute in
the swarm's: each has its own JSBSim FDM and its own rows of every array, nothing draws random
numbers, and a setpoint makes navigation run early for its own aircraft only
(:meth:`FlightSim.step_blocks`, which also flies a large group block by block on the same
grounds).

A child ignores SIGINT (the parent, in the same process group, handles Ctrl-C and closes
it) and ends when its command pipe closes, so it dies with its parent however that ends.
"""

from __future__ import annotations

import contextlib
import os
import select
import selectors
import signal
import socket
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, fields, is_dataclass, replace
from multiprocessing.connection import Connection, wait
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np

from swarm_guidance.errors import SwarmGuidanceError

if TYPE_CHECKING:
    from flight_sim.control import Gains
    from flight_sim.mavlink_endpoint import MavlinkEndpoint
    from flight_sim.rings import RingStart
    from flight_sim.runner import RunnerConfig, SwarmRunner
    from flight_sim.sim import AircraftState, FlightSim

#: How often the parent reads the sockets it serves while it waits on its children: every
#: quarter of the last advance's wall time, and at most every SERVE_PERIOD_S (s). Each round
#: visits every socket with datagrams waiting, so more rounds cost more than they take in.
SERVE_PERIOD_S = 0.002
SERVE_ROUNDS = 4

#: Each aircraft socket's receive buffer in a child, bytes (the kernel caps it at
#: net.core.rmem_max). Between two reads a socket gets what the service sends on its link in
#: one tick (one datagram of at most 1 200 bytes a few dozen aircraft: the tick batches its
#: sends) and a service socket the datagrams of its aircraft's telemetry each time their
#: endpoints are serviced (four times a period at 20 Hz, one datagram a few aircraft on a
#: shared port): the default buffer (212 992 bytes) holds some 90 of the largest, so this is a
#: margin, not a need.
RCVBUF_BYTES = 1 << 20
#: How long the parent waits for a child to start (imports, JSBSim models) or to advance, s.
START_TIMEOUT_S = 120.0
ADVANCE_TIMEOUT_S = 300.0
#: How long a closing child may take before it is killed, s.
CLOSE_TIMEOUT_S = 10.0


class AircraftProcessError(SwarmGuidanceError, RuntimeError):
    """An aircraft worker process failed, died or did not answer in time."""


class AircraftGroup:
    """Aircraft of a flown run and their endpoints, serviced as flight-sim services them.

    ``cut`` arguments are indices into this group's aircraft whose service link is cut.
    """

    def __init__(self, sim: FlightSim, runner: SwarmRunner) -> None:
        self.sim = sim
        self.runner = runner
        self._pollers: dict[tuple[int, int], tuple[list[MavlinkEndpoint], select.poll]] = {}

    def io(self, cut: set[int] | frozenset[int], rows: slice | None = None) -> None:
        """flight-sim's socket service (read, autopilot logic, telemetry), but datagrams to and
        from an aircraft whose link is cut are read and thrown away. A cut is the service's
        link only: an aircraft's ground-station link (``runner.gcs_endpoints``) stays up.
        ``rows``: those aircraft only (a slice of step 1; all by default)."""
        now = self.sim.time_s
        r = self.runner
        lo, hi = (0, len(r.endpoints)) if rows is None else (rows.start, rows.stop)
        eps = r.endpoints[lo:hi]
        gcs = r.gcs_endpoints[lo:hi]
        ready = self.ready(lo, hi)
        if r.ports:  # a shared port's messages wait in their endpoints' inboxes
            cut_eps = {r.endpoints[i] for i in cut if 0 <= i < len(r.endpoints)}
            for port in r.ports:
                if port.fileno() in ready:
                    port.read(cut_eps)
        for i, ep in enumerate(eps, lo):
            if ep.shared is not None:
                if i in cut:
                    ep.inbox.clear()
                elif ep.inbox:
                    ep.poll(now)
                continue
            if ep.fileno() not in ready:
                continue
            if i in cut:
                with contextlib.suppress(OSError):
                    while ep.sock.recvfrom(65535):
                        pass
            else:
                ep.poll(now)
        for ep in gcs:
            if ep.fileno() in ready:
                ep.poll(now)
        for ap in r.autopilots[lo:hi]:
            ap.tick(now)
        live = [ep for i, ep in enumerate(eps, lo) if i not in cut]
        for ep in live + gcs:
            ep.tick(now)
            ep.send_due(now)
        for port in r.ports:
            port.flush()

    def ready(self, lo: int = 0, hi: int | None = None) -> set[int]:
        """File descriptors of aircraft ``lo .. hi - 1``'s sockets with datagrams waiting
        (loopback delivers a datagram as it is sent): only those are read."""
        r = self.runner
        hi = len(r.endpoints) if hi is None else hi
        eps = r.endpoints[lo:hi] + r.gcs_endpoints[lo:hi]
        poller = self._pollers.get((lo, hi))
        if poller is None or poller[0] != eps:
            p = select.poll()
            for fd in {ep.fileno() for ep in eps}:  # a shared port's once
                p.register(fd, select.POLLIN)
            self._pollers[(lo, hi)] = poller = (eps, p)
        return {fd for fd, _ in poller[1].poll(0)}

    def advance(self, steps: int, cut: set[int] | frozenset[int]) -> None:
        """Fly ``steps`` FDM steps, the endpoints serviced every ``io_divider`` steps and at
        the end; with many aircraft, block after block (:meth:`FlightSim.step_blocks`), each
        block's endpoints serviced at its own steps."""
        self.sim.step_blocks(steps, self.runner.config.io_divider,
                             lambda rows: self.io(cut, rows))  # fmt: skip


@dataclass(frozen=True)
class GroupSpec:
    """Aircraft ``first .. first + n_aircraft - 1`` of a flight, as a child builds them.

    ``runner`` is the whole swarm's configuration (ports of aircraft 0); ``start`` the group's
    own rows of the swarm's start.
    """

    first: int
    n_aircraft: int
    home: tuple[float, float, float]
    aircraft: str
    gains: Gains | None
    runner: RunnerConfig
    start: RingStart


def group_slices(n_aircraft: int, n_groups: int) -> list[tuple[int, int]]:
    """``(first, count)`` of ``n_groups`` contiguous groups of nearly equal size (at most
    ``n_aircraft`` groups, none empty)."""
    k = max(1, min(n_groups, n_aircraft))
    sizes = [n_aircraft // k + (1 if j < n_aircraft % k else 0) for j in range(k)]
    firsts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
    return [(int(f), s) for f, s in zip(firsts, sizes, strict=True)]


def start_rows(start: RingStart, first: int, n: int) -> RingStart:
    """Rows ``first .. first + n - 1`` of ``start``."""
    rows = slice(first, first + n)
    return replace(start, **{f.name: np.array(getattr(start, f.name)[rows])
                             for f in fields(start)})  # fmt: skip


def build_group(spec: GroupSpec) -> AircraftGroup:
    """The group's FlightSim and runner, placed on their start, as ClosedLoop builds the whole
    swarm's: aircraft ``first + j`` has its port, ground-station port and system id."""
    from flight_sim.runner import SwarmRunner
    from flight_sim.sim import FlightSim

    rc = spec.runner
    step = rc.port_step * spec.first
    gcs = None if rc.gcs_base_port is None else rc.gcs_base_port + step
    rc = replace(rc, base_port=rc.base_port + step, gcs_base_port=gcs,
                 first_system_id=rc.first_system_id + spec.first)  # fmt: skip
    sim = FlightSim(spec.n_aircraft, home=spec.home, aircraft=spec.aircraft, gains=spec.gains)
    runner = SwarmRunner(sim, rc)
    try:
        for ep in runner.endpoints + runner.gcs_endpoints:
            with contextlib.suppress(OSError):
                ep.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        runner.start_on_rings(spec.start)
    except BaseException:
        runner.close()
        raise
    return AircraftGroup(sim, runner)


def serve(conn: Connection) -> None:
    """A child's loop: build the group the first message describes, then answer commands
    until "close" or the pipe closes.

    Commands and answers: ``("advance", steps, cut)`` → ``("done", time_s)`` (``cut``: the
    swarm's cut aircraft indices); ``("state",)`` → ``("state", AircraftState)``;
    ``("close",)`` → ``("closed",)``. A failure answers ``("error", traceback)``.
    """
    try:
        spec: GroupSpec = conn.recv()
        group = build_group(spec)
    except EOFError:
        return
    except Exception:
        conn.send(("error", traceback.format_exc()))
        return
    try:
        conn.send(("ready", group.sim.dt_s))
        lo, hi = spec.first, spec.first + spec.n_aircraft
        while True:
            try:
                cmd = conn.recv()
            except EOFError:
                return
            try:
                if cmd[0] == "advance":
                    cut = frozenset(i - lo for i in cmd[2] if lo <= i < hi)
                    group.advance(int(cmd[1]), cut)
                    conn.send(("done", group.sim.time_s))
                elif cmd[0] == "state":
                    conn.send(("state", group.sim.state()))
                elif cmd[0] == "close":
                    break
                else:
                    conn.send(("error", f"unknown command {cmd[0]!r}"))
            except (BrokenPipeError, ConnectionResetError):
                return
            except Exception:
                conn.send(("error", traceback.format_exc()))
    finally:
        group.runner.close()
    conn.send(("closed",))


@dataclass
class _Worker:
    proc: subprocess.Popen[bytes]
    conn: Connection
    exited: int  # a pidfd of the child, readable once it has exited (-1: none)
    first: int
    n_aircraft: int
    pending: int = 0  # commands sent whose answer has not been read

    @property
    def name(self) -> str:
        last = self.first + self.n_aircraft - 1
        return f"the aircraft worker of aircraft {self.first}..{last} (aircraft_processes)"


class AircraftWorkers:
    """The swarm's aircraft in child processes, one :class:`GroupSpec` each, stepped together.

    Raises:
        AircraftProcessError: a child could not build its aircraft (e.g. a port in use: its
            traceback is in the message), died, or did not answer in time.
    """

    def __init__(self, specs: Sequence[GroupSpec]) -> None:
        self._workers: list[_Worker] = []
        self.dt_s = 0.0
        #: A child failed or died: the flight cannot go on (nor release its aircraft).
        self.failed = False
        try:
            for spec in specs:
                self._workers.append(self._spawn(spec))
        except BaseException:
            self.close()
            raise
        #: Sockets served while waiting on the children (:meth:`serve_while_waiting`).
        self._selector: selectors.BaseSelector | None = None
        self._serve: Callable[[list[int]], None] | None = None
        self._advance_t0 = 0.0
        self._last_advance_s = 0.0  # wall time of the last advance, start to finish
        try:
            for w in self._workers:
                self.dt_s = float(self._answer(w, "ready", START_TIMEOUT_S)[1])
        except BaseException:
            self.close()
            raise

    def serve_while_waiting(self, fds: dict[int, int], serve: Callable[[list[int]], None]) -> None:
        """While the parent waits on its children to advance, call ``serve(ks)`` with the
        values ``k`` of the file descriptors in ``fds`` that are readable, every
        :data:`SERVE_PERIOD_S`: the service takes in the telemetry the aircraft send while
        they still step (:meth:`~swarm_guidance.service.service.GuidanceService.prefetch`)
        instead of all of it at its tick, on a core that would otherwise wait."""
        if self._selector is None:
            self._selector = selectors.DefaultSelector()
        for fd, k in fds.items():
            self._selector.register(fd, selectors.EVENT_READ, k)
        self._serve = serve

    def _wait(self, watch: list[Any], timeout_s: float) -> bool:
        """Whether any of ``watch`` became ready within ``timeout_s``
        (``multiprocessing.connection.wait``), serving the watched sockets meanwhile: every
        :data:`SERVE_ROUNDS` times an advance, all readable ones in one call (so a read takes
        many datagrams, not one a wake-up)."""
        sel = self._selector
        if sel is None or self._serve is None:
            return bool(wait(watch, timeout_s))
        deadline = time.monotonic() + timeout_s
        every = max(SERVE_PERIOD_S, self._last_advance_s / SERVE_ROUNDS)
        while True:
            left = deadline - time.monotonic()
            ready = bool(wait(watch, max(0.0, min(left, every))))
            ks = [key.data for key, _ in sel.select(0)]
            if ks:
                self._serve(ks)
            if ready:
                return True
            if time.monotonic() >= deadline:
                return False

    @staticmethod
    def _spawn(spec: GroupSpec) -> _Worker:
        ours, theirs = socket.socketpair()
        fds = [theirs.fileno()]
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "swarm_guidance.service.fly_workers", *map(str, fds)],
                pass_fds=fds, stdin=subprocess.DEVNULL,
            )  # fmt: skip
        except BaseException:
            ours.close()
            raise
        finally:
            theirs.close()
        try:
            exited = os.pidfd_open(proc.pid)  # Linux 5.3 and later
        except (AttributeError, OSError):  # elsewhere, or refused (seccomp): poll the child
            exited = -1
        w = _Worker(proc, Connection(ours.detach()), exited, spec.first, spec.n_aircraft)
        w.conn.send(spec)  # answered by "ready"
        w.pending = 1
        return w

    @staticmethod
    def _send(w: _Worker, *cmd: Any) -> None:
        w.conn.send(cmd)
        w.pending += 1

    def _answer(self, w: _Worker, kind: str, timeout_s: float) -> tuple[Any, ...]:
        """The answer to ``w``'s newest command, which must be ``kind``; answers still owed
        for earlier commands (an advance interrupted in the parent) are read and dropped."""
        try:
            return self._read(w, kind, timeout_s)
        except AircraftProcessError:
            self.failed = True
            raise

    def _read(self, w: _Worker, kind: str, timeout_s: float) -> tuple[Any, ...]:
        deadline = time.monotonic() + timeout_s
        watch: list[Any] = [w.conn] if w.exited < 0 else [w.conn, w.exited]
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AircraftProcessError(f"{w.name} did not answer within {timeout_s:g} s")
            # without a pidfd, look at the child once a second
            if not self._wait(watch, min(left, 1.0)) and w.proc.poll() is None:
                continue
            try:
                if not w.conn.poll():
                    raise EOFError
                msg: tuple[Any, ...] = w.conn.recv()
            except (EOFError, OSError):
                raise AircraftProcessError(
                    f"{w.name} exited with status {w.proc.wait()}"
                ) from None
            w.pending -= 1
            if msg[0] == "error":
                raise AircraftProcessError(f"{w.name} failed:\n{msg[1]}")
            if w.pending <= 0:
                if msg[0] != kind:
                    raise AircraftProcessError(f"{w.name} answered {msg[0]!r}, not {kind!r}")
                return msg

    def advance(self, steps: int, cut: Iterable[int]) -> None:
        """Every child flies ``steps`` FDM steps (``AircraftGroup.advance``) at once; returns
        when all are done. ``cut``: the swarm's aircraft indices whose link is cut."""
        self.start(steps, cut)
        self.finish()

    def start(self, steps: int, cut: Iterable[int]) -> None:
        """:meth:`advance` without waiting: the children fly while the caller goes on, until
        :meth:`finish`."""
        cmd = ("advance", int(steps), frozenset(cut))
        sent = 0
        self._advance_t0 = time.monotonic()
        try:
            for w in self._workers:
                self._send(w, *cmd)
                sent += 1
        except (AircraftProcessError, OSError) as e:
            self._failed(e)
        except BaseException:
            # interrupted (Ctrl-C) with the command sent to some children only: they would
            # fly on from different times, so the flight cannot go on
            if 0 < sent < len(self._workers):
                self.failed = True
            raise

    def finish(self) -> None:
        """Wait until every child is done with the steps :meth:`start` gave it."""
        try:
            for w in self._workers:
                self._answer(w, "done", ADVANCE_TIMEOUT_S)
        except (AircraftProcessError, OSError) as e:
            self._failed(e)
        self._last_advance_s = time.monotonic() - self._advance_t0

    def _failed(self, e: Exception) -> NoReturn:
        self.failed = True
        culprit = self._culprit()
        if culprit is None:
            raise e
        raise culprit from e

    def _culprit(self) -> AircraftProcessError | None:
        """After a failed advance, the child that caused it, if it can be told within a
        second: one that died (its pipe closes a moment before it can be waited for), or one
        that reported an error."""
        deadline = time.monotonic() + 1.0
        while True:
            for w in self._workers:
                if w.proc.poll() is not None:
                    return AircraftProcessError(f"{w.name} exited with status {w.proc.returncode}")
            for w in self._workers:
                with contextlib.suppress(EOFError, OSError):
                    while w.pending > 0 and w.conn.poll():
                        msg = w.conn.recv()
                        w.pending -= 1
                        if msg[0] == "error":
                            return AircraftProcessError(f"{w.name} failed:\n{msg[1]}")
            if time.monotonic() > deadline:
                return None
            time.sleep(0.01)

    def state(self) -> AircraftState:
        """Every aircraft's state, in swarm order."""
        for w in self._workers:
            self._send(w, "state")
        parts = [self._answer(w, "state", ADVANCE_TIMEOUT_S)[1] for w in self._workers]
        first = parts[0]
        joined = {f.name: np.concatenate([getattr(p, f.name) for p in parts])
                  for f in fields(first) if f.name != "time_s"}  # fmt: skip
        state: AircraftState = type(first)(time_s=first.time_s, **joined)
        return state

    @property
    def pids(self) -> list[int]:
        """The children's process ids."""
        return [w.proc.pid for w in self._workers]

    def close(self) -> None:
        """Close every child (its sockets first), killing any that does not end in time."""
        for w in self._workers:
            with contextlib.suppress(OSError, ValueError):
                w.conn.send(("close",))
        deadline = time.monotonic() + CLOSE_TIMEOUT_S
        for w in self._workers:
            try:
                w.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                w.proc.kill()
                w.proc.wait()
            with contextlib.suppress(OSError):
                w.conn.close()
            if w.exited >= 0:
                with contextlib.suppress(OSError):
                    os.close(w.exited)
        self._workers = []
        if self._selector is not None:
            self._selector.close()
            self._selector = None


#: Record fields that hold wall-clock times, not the flight.
WALL_FIELDS = frozenset({"compute_s", "diagnostics_s"})


def differences(a: object, b: object, path: str = "") -> list[str]:
    """Where two records differ, bit for bit (NaN equal to NaN): dataclasses field by field,
    sequences item by item, arrays with ``numpy.array_equal``; fields in :data:`WALL_FIELDS`
    are skipped. Empty when they are the same: how the flights with the aircraft in-process
    and in workers are compared."""
    if is_dataclass(a) and not isinstance(a, type):
        if type(a) is not type(b):
            return [path or "."]
        return [d for f in fields(a) if f.name not in WALL_FIELDS
                for d in differences(getattr(a, f.name), getattr(b, f.name),
                                     f"{path}.{f.name}")]  # fmt: skip
    if isinstance(a, list | tuple) and not (a and isinstance(a[0], int | float | bool)):
        if not isinstance(b, list | tuple) or len(a) != len(b):
            return [path or "."]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True))
                for d in differences(x, y, f"{path}[{i}]")]  # fmt: skip
    if isinstance(a, str) or a is None or b is None:
        return [] if a == b else [path or "."]
    x, y = np.asarray(a), np.asarray(b)
    nan = x.dtype.kind in "fc" and y.dtype.kind in "fc"
    same = x.shape == y.shape and bool(np.array_equal(x, y, equal_nan=nan))
    return [] if same else [path or "."]


def _main(argv: list[str]) -> int:
    # Ctrl-C reaches the whole process group: the parent handles it and closes us.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    conn = Connection(int(argv[0]))
    with contextlib.suppress(BrokenPipeError, ConnectionResetError):
        serve(conn)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
