"""StreamSchedule sends at every step exactly what a pass over every stream sends."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from flight_sim.streams import StreamSchedule


class EveryStream:
    """The check the endpoint made at every step: every stream of every link, each time."""

    def __init__(self, interval_s: dict[int, float]) -> None:
        self.interval_s = dict(interval_s)
        self.due_s = dict.fromkeys(self.interval_s, 0.0)

    def set_interval(self, msg_id: int, interval_s: float, now_s: float) -> None:
        self.interval_s[msg_id] = interval_s
        self.due_s[msg_id] = now_s

    def due(self, now_s: float) -> list[int]:
        out = []
        for msg_id, interval in self.interval_s.items():
            if interval == math.inf or now_s < self.due_s[msg_id]:
                continue
            due = self.due_s[msg_id] + interval
            self.due_s[msg_id] = due if due > now_s - interval else now_s + interval
            out.append(msg_id)
        return out


IDS = (1, 24, 30, 33, 74, 83, 0)
intervals = st.one_of(
    st.just(math.inf),
    st.floats(0.005, 2.0),
    st.sampled_from([0.02, 0.04, 0.1, 1.0 / 3.0, 1.0]),
)
# a run: steps forward in time (as the I/O steps: often 1/60 s, sometimes longer), with
# rate changes (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM) between some of them
steps = st.lists(
    st.tuples(
        st.one_of(st.just(1.0 / 60.0), st.just(0.0), st.floats(0.0, 3.0)),
        st.lists(st.tuples(st.sampled_from(IDS), intervals), max_size=3),
    ),
    max_size=200,
)


@settings(max_examples=300, deadline=None)
@given(st.lists(intervals, min_size=len(IDS), max_size=len(IDS)), steps)
def test_the_schedule_sends_what_a_pass_over_every_stream_sends(start, run):
    table = dict(zip(IDS, start, strict=True))
    ours, ref = StreamSchedule(table), EveryStream(table)
    now = 0.0
    for dt, changes in run:
        assert ours.due(now) == ref.due(now)
        assert ours.due_s == ref.due_s
        for msg_id, interval in changes:
            ours.set_interval(msg_id, interval, now)
            ref.set_interval(msg_id, interval, now)
        now += dt
    assert ours.due(now) == ref.due(now)
    assert ours.interval_s == ref.interval_s


def test_a_step_before_the_earliest_due_time_sends_nothing_and_a_change_is_due_at_once():
    s = StreamSchedule({1: 0.1, 2: math.inf})
    assert s.due(0.0) == [1]
    assert s.due(0.05) == []
    s.set_interval(2, 1.0, 0.05)
    assert s.due(0.05) == [2]
    assert s.due(0.1) == [1]
    s.set_interval(1, math.inf, 0.1)
    assert s.due(5.0) == [2]
