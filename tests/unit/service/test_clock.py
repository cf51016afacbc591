"""The service clock that follows the vehicles' own time (SITL with --speedup)."""

from __future__ import annotations

import itertools

import pytest

from swarm_guidance.service.clock import FollowingClock


class Wall:
    """A wall clock the test moves by hand."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.mark.parametrize("speedup", [1.0, 4.0, 0.5])
def test_the_clock_runs_at_the_pace_of_the_vehicles(speedup):
    wall = Wall()
    clock = FollowingClock(wall=wall, window_s=4.0, min_span_s=1.0)
    boot = {1: 50.0, 2: 300.0}
    for _ in range(60):  # 3 s of wall time, 20 fixes a second from each vehicle
        wall.t += 0.05
        for sid in boot:
            boot[sid] += 0.05 * speedup
            clock.observe(sid, boot[sid])
    assert clock.pace == pytest.approx(speedup, rel=1e-9)
    t0 = clock()
    wall.t += 2.0
    assert clock() - t0 == pytest.approx(2.0 * speedup)


def test_a_vehicle_that_reboots_does_not_stop_the_clock():
    wall = Wall()
    clock = FollowingClock(wall=wall)
    v = 500.0
    for k in range(60):
        wall.t += 0.05
        v = v + 0.2 if k != 30 else 0.0  # 4x, then its clock restarts at 0
        clock.observe(1, v)
    assert clock.pace == pytest.approx(4.0)


def test_time_never_runs_backwards_when_the_pace_changes():
    wall = Wall()
    clock = FollowingClock(wall=wall)
    seen = [clock()]
    v = 0.0
    for k in range(200):
        wall.t += 0.05
        v += 0.05 * (8.0 if k < 100 else 1.0)
        clock.observe(1, v)
        seen.append(clock())
    assert all(b >= a for a, b in itertools.pairwise(seen))
    assert clock.pace == pytest.approx(1.0)
