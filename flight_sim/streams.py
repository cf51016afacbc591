"""When each telemetry stream of one MAVLink link is next due.

A link streams each message at its own interval (s; ``math.inf``: off). At every I/O step a
stream whose due time has come is sent and its due time moves on by one interval, so the
mean rate holds though I/O steps fall between due times; a stream that fell more than an
interval behind restarts one interval from now. :class:`StreamSchedule` keeps, besides,
the earliest due time of all streams, so a step at which nothing is due costs one
comparison instead of a pass over every stream (most I/O steps of a link at 60 Hz send
nothing: its fastest stream the guidance service asks for is 25 Hz).
"""

from __future__ import annotations

import math


class StreamSchedule:
    """Due times of the streams of ``interval_s`` (message id -> s, ``math.inf`` off), all
    due at time 0.

    ``interval_s`` and ``due_s`` are the live tables (read them freely); change them only
    through :meth:`set_interval`, which keeps the earliest due time right.
    """

    __slots__ = ("_next_s", "due_s", "interval_s")

    def __init__(self, interval_s: dict[int, float]) -> None:
        self.interval_s: dict[int, float] = dict(interval_s)
        self.due_s: dict[int, float] = dict.fromkeys(self.interval_s, 0.0)
        self._next_s = -math.inf  # no later than the earliest due time of a stream that is on

    def set_interval(self, msg_id: int, interval_s: float, now_s: float) -> None:
        """Stream ``msg_id`` every ``interval_s`` from ``now_s`` on (due at once)."""
        self.interval_s[msg_id] = interval_s
        self.due_s[msg_id] = now_s
        self._next_s = -math.inf

    def due(self, now_s: float) -> list[int]:
        """The streams due at ``now_s``, in the order of ``interval_s``, each moved on to its
        next due time."""
        if now_s < self._next_s:
            return []
        out: list[int] = []
        due_s = self.due_s
        nxt = math.inf
        for msg_id, interval in self.interval_s.items():
            if interval == math.inf:
                continue
            d = due_s[msg_id]
            if now_s < d:
                if d < nxt:
                    nxt = d
                continue
            d += interval
            if not d > now_s - interval:  # far behind: skip rather than send a burst
                d = now_s + interval
            due_s[msg_id] = d
            if d < nxt:
                nxt = d
            out.append(msg_id)
        self._next_s = nxt
        return out
