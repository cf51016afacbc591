"""A service clock that follows the vehicles' own time.

SITL run with ``--speedup k`` lives k times faster than the wall clock: a service on the wall
clock would then see every link go stale k times too early, measure telemetry rates k times too
high and dead-reckon over the wrong interval. :class:`FollowingClock` runs at the vehicles'
pace instead: wall time scaled by the rate at which the vehicles' ``time_boot`` advances
against the wall clock, estimated from their position fixes (the median over vehicles, each over
a sliding window), so that every time in the service is the vehicles' time.
"""

from __future__ import annotations

import statistics
import time
from collections import deque
from collections.abc import Callable

#: Bounds of the pace the clock accepts (SITL runs from a fraction to some tens of real time).
MIN_PACE, MAX_PACE = 0.1, 100.0


class FollowingClock:
    """Service time at the vehicles' pace. Call it for the time; feed it each position fix's
    vehicle time with :meth:`observe`.

    wall: the wall clock (injected for tests); window_s: wall seconds of fixes per estimate;
    min_span_s: the shortest wall span an estimate may rest on.
    """

    def __init__(
        self,
        wall: Callable[[], float] = time.monotonic,
        window_s: float = 4.0,
        min_span_s: float = 1.0,
    ):
        self.wall = wall
        self.window_s = window_s
        self.min_span_s = min_span_s
        self.pace = 1.0
        self._t = 0.0
        self._last_wall = wall()
        self._fixes: dict[int, deque[tuple[float, float]]] = {}

    def __call__(self) -> float:
        now = self.wall()
        self._t += self.pace * (now - self._last_wall)
        self._last_wall = now
        return self._t

    def sleep(self, seconds: float) -> None:
        """Sleep ``seconds`` of service time (that many over the pace of wall time)."""
        if seconds > 0:
            time.sleep(seconds / self.pace)

    def observe(self, system_id: int, vehicle_time_s: float) -> None:
        """A position fix of ``system_id`` stamped ``vehicle_time_s`` (its time_boot) arrived."""
        w = self.wall()
        q = self._fixes.setdefault(system_id, deque())
        if q and vehicle_time_s < q[-1][1]:
            q.clear()  # its clock restarted (a reboot)
        q.append((w, vehicle_time_s))
        while q and q[0][0] < w - self.window_s:
            q.popleft()
        rates = []
        for fixes in self._fixes.values():
            (w0, v0), (w1, v1) = fixes[0], fixes[-1]
            if w1 - w0 >= self.min_span_s and w - w1 < self.window_s:
                rates.append((v1 - v0) / (w1 - w0))
        if rates:
            self()  # the time so far at the old pace
            self.pace = min(max(statistics.median(rates), MIN_PACE), MAX_PACE)
