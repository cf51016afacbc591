"""A scenario's obstacles reach the service: flown by flight_sim aircraft (real UDP loopback,
lock-step), the swarm keeps farther from a balloon and from a crossing aircraft with them
than without them."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.fly import ClosedLoop, FlyOptions

SCENARIO = Path(__file__).resolve().parents[3] / "scenarios" / "future" / "2d-obstacles.toml"


def _closest(sc, measured, port: int, seconds: float) -> list[float]:
    """The closest horizontal approach of any aircraft (true positions) to each obstacle."""
    loop = ClosedLoop(sc, FlyOptions(base_port=port, tlog=False))
    best = [np.inf] * measured.count

    def on_tick(lp, _rec) -> None:
        P, t = lp.sim.pos_enu_m(), lp.sim.time_s
        for k in range(measured.count):
            c = measured.position_m[k] + t * measured.velocity_mps[k]
            best[k] = min(best[k], float(np.linalg.norm(P[:, :2] - c[:2], axis=1).min()))

    try:
        loop.run(seconds, on_tick)
        assert (loop.service.config.obstacles is None) == (sc.obstacles is None)
    finally:
        loop.links.close()
        loop.runner.close()
    return best


def test_the_swarm_keeps_clear_of_the_scenarios_obstacles_only_when_it_knows_them():
    sc = load_scenario(SCENARIO)
    ob = sc.obstacles
    assert ob is not None
    assert ob.count == 2  # a 15 m balloon on the route and an aircraft crossing it
    with_ = _closest(sc, ob, 41760, 40.0)
    without = _closest(replace(sc, obstacles=None), ob, 41960, 40.0)
    # without them an aircraft flies through the balloon's middle and close past the other
    assert without[0] < 2.0, without
    assert without[1] < 12.0, without
    # with them it is pushed off both (the thesis's potential brakes rather than steers, so
    # the balloon's body is not kept clear: docs/future-work.md)
    assert with_[0] > without[0] + 3.0, (with_, without)
    assert with_[1] > without[1] + 5.0, (with_, without)
