"""Real-time factor of N aircraft (JSBSim + low-level controller) at the FDM rate.

``python -m flight_sim.tools.bench --counts 6 45 200 --seconds 20`` flies each swarm (ring start,
every aircraft circling) for ``--seconds`` of simulated time on one core and prints the
real-time factor: simulated seconds per wall-clock second. ``--mavlink`` adds one MAVLink
endpoint per aircraft (as ``flight-sim`` runs them), every one streaming its telemetry at
10 Hz to a UDP sink on 127.0.0.1.
"""

from __future__ import annotations

import argparse
import math
import socket
import time

from flight_sim.rings import ring_start
from flight_sim.runner import RunnerConfig, SwarmRunner
from flight_sim.sim import FlightSim


def real_time_factor(n_aircraft: int, seconds: float, rate_hz: float = 120.0) -> float:
    """Simulated over wall-clock time for ``n_aircraft`` flown ``seconds`` at ``rate_hz``."""
    sim = FlightSim(n_aircraft, dt_s=1.0 / rate_hz)
    start = ring_start(n_aircraft, cruise_mps=sim.gains.cruise_mps)
    sim.place(
        start.pos_enu_m, start.course_rad, start.airspeed_mps, start.center_en_m, start.direction
    )
    n_steps = round(seconds * rate_hz)
    t0 = time.perf_counter()
    sim.step(n_steps)
    return seconds / (time.perf_counter() - t0)


def real_time_factor_mavlink(
    n_aircraft: int, seconds: float, rate_hz: float = 120.0, base_port: int = 47000
) -> float:
    """As :func:`real_time_factor`, with every aircraft behind its endpoint and streaming its
    8 messages at 10 Hz (``--stream-rate 10``, what the README's figures were measured with)."""
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sim = FlightSim(n_aircraft, dt_s=1.0 / rate_hz)
    runner = SwarmRunner(
        sim,
        RunnerConfig(
            base_port=base_port,
            outs=(sink.getsockname(),),
            stream_rate_hz=10.0,
            speedup=math.inf,
        ),
    )
    try:
        runner.start_on_rings(ring_start(n_aircraft, cruise_mps=sim.gains.cruise_mps))
        t0 = time.perf_counter()
        runner.run(seconds)
        return seconds / (time.perf_counter() - t0)
    finally:
        runner.close()
        sink.close()


def main(argv: list[str] | None = None) -> int:
    """Print the real-time factor for each ``--counts``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", type=int, nargs="+", default=[6, 45, 200])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=120.0, help="FDM rate, Hz")
    ap.add_argument("--mavlink", action="store_true", help="with MAVLink endpoints streaming")
    args = ap.parse_args(argv)
    print("| aircraft | FDM rate | real-time factor |\n|---|---|---|")
    for n in args.counts:
        if args.mavlink:
            rtf = real_time_factor_mavlink(n, args.seconds, args.rate)
        else:
            rtf = real_time_factor(n, args.seconds, args.rate)
        print(f"| {n} | {args.rate:.0f} Hz | {rtf:.1f}x |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
