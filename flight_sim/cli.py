"""``flight-sim``: N simulated aircraft, each behind its own MAVLink endpoint on UDP.

    flight-sim --count 6 --home 47.397,8.545,488 --speedup 1
    mavproxy.py --master udpout:127.0.0.1:5760          # aircraft 1 (system id 1)

Aircraft i (system id i + 1) listens on 127.0.0.1:(BASE + 10 i); it answers the address it last
heard from and also streams to every ``--out udp:HOST:PORT``. With ``--gcs PORT`` it also has a
ground-station link on 127.0.0.1:(PORT + 10 i), as ArduPlane SITL has a second serial port: the
same autopilot, its own stream rates. They start airborne on rings about home (the thesis's
initial configuration), each circling its ring in LOITER, or from a scenario file's initial
state.

    flight-sim --count 6 --gcs 5762          # second links on 5762 + 10 i, SITL's SERIAL1 ports
    mavproxy.py --master udpout:127.0.0.1:5762          # a pilot on aircraft 1's second link
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from collections.abc import Sequence
from types import FrameType

import numpy as np

from flight_sim.errors import ConfigError, FlightSimError
from flight_sim.fdm import available_aircraft
from flight_sim.mavlink_endpoint import signing_key
from flight_sim.rings import RingStart, circling_start, default_rings, ring_start
from flight_sim.runner import RunnerConfig, SwarmRunner, wind_from
from flight_sim.sim import FlightSim


def _floats(text: str, name: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise ConfigError(f"--{name}: expected comma-separated numbers, got {text!r}") from exc


def _home(text: str) -> tuple[float, float, float]:
    v = _floats(text, "home")
    if len(v) != 3 or not (-90 <= v[0] <= 90 and -180 <= v[1] <= 180):
        raise ConfigError(f"--home: expected LAT,LON,ALT (deg, deg, m AMSL), got {text!r}")
    return v[0], v[1], v[2]


def _out(text: str) -> tuple[str, int]:
    body = text[4:] if text.startswith(("udp:", "udpout:")) else text
    body = text.split(":", 1)[1] if text.startswith("udpout:") else body
    host, _, port = body.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--out: expected udp:HOST:PORT, got {text!r}")
    return host, int(port)


def _speedup(text: str) -> float:
    if text.lower() == "max":
        return math.inf
    try:
        v = float(text)
    except ValueError as exc:
        raise ConfigError(f"--speedup: expected a number or 'max', got {text!r}") from exc
    if not v > 0:
        raise ConfigError(f"--speedup must be > 0, got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser."""
    ap = argparse.ArgumentParser(
        prog="flight-sim",
        description="N simulated aircraft (JSBSim), each behind its own MAVLink endpoint on UDP.",
    )
    ap.add_argument("--count", type=int, default=None, help="number of aircraft (default 6)")
    ap.add_argument("--home", default="47.397742,8.545594,488.0", help="LAT,LON,ALT of home")
    ap.add_argument("--aircraft", default="x8", help="JSBSim model (x8, c172x, ...)")
    ap.add_argument("--list-aircraft", action="store_true", help="list flyable models and exit")
    ap.add_argument("--speedup", default="1", help="1 = real time, larger faster, 'max'")
    ap.add_argument("--rate", type=float, default=120.0, help="FDM and controller rate, Hz")
    ap.add_argument("--base-port", type=int, default=5760, help="UDP port of aircraft 1")
    ap.add_argument("--out", action="append", default=[], help="udp:HOST:PORT, repeatable")
    ap.add_argument(
        "--shared-port",
        action="store_true",
        help="every aircraft on the one port --base-port, as behind a MAVLink router (a client "
        "reaches each by its system id; ground-station links keep a port each)",
    )
    ap.add_argument(
        "--gcs",
        type=int,
        metavar="PORT",
        help="ground-station links: aircraft i's ground-station link is PORT + 10 i",
    )
    ap.add_argument(
        "--stream-rate",
        type=float,
        default=None,
        help="stream every telemetry message at this rate (Hz) until a client asks otherwise "
        "(default: ArduPlane's defaults, 1 Hz each)",
    )
    ap.add_argument("--ring-counts", help="aircraft per ring, e.g. 5,10")
    ap.add_argument("--ring-radii", help="ring radii, m, e.g. 60,100")
    ap.add_argument("--ring-altitudes", help="ring altitudes above home, m, e.g. 100,110")
    ap.add_argument("--ring-phases", help="angle of each ring's first aircraft, deg from east")
    ap.add_argument("--scenario", help="scenario file (TOML): start from its initial state")
    ap.add_argument("--speed", type=float, default=None, help="start airspeed, m/s")
    ap.add_argument("--wind-speed", type=float, default=0.0, help="steady wind, m/s")
    ap.add_argument("--wind-from", type=float, default=0.0, help="wind direction, deg true")
    ap.add_argument("--turbulence", type=int, default=0, help="MIL-F-8785C severity 0..7")
    ap.add_argument("--signing-key", help="MAVLink 2 signing: passphrase or 64 hex digits")
    ap.add_argument("--disarmed", action="store_true", help="start disarmed (motor off)")
    ap.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="the autopilot imitated: ArduPlane (default) or PX4 (custom modes, OFFBOARD with "
        "its 2 Hz pre-stream and COM_OF_LOSS_T failsafe, a mode request answered twice)",
    )
    ap.add_argument(
        "--launch",
        type=float,
        metavar="HEIGHT",
        help="runway-free launch: start HEIGHT m above home at cruise speed, climb to the ring",
    )
    ap.add_argument("--duration", type=float, default=math.inf, help="stop after this, sim s")
    ap.add_argument("--status-interval", type=float, default=1.0, help="status line period, s")
    ap.add_argument("--quiet", action="store_true", help="no status lines")
    return ap


def _start(args: argparse.Namespace, cruise: float) -> tuple[RingStart, tuple | None]:
    speed = cruise if args.speed is None else args.speed
    if args.scenario:
        from swarm_guidance.scenario import load_scenario  # the guidance project's format

        sc = load_scenario(args.scenario)
        n = sc.initial.R.shape[0]
        if args.count is not None and args.count != n:
            raise ConfigError(f"--count {args.count} but {args.scenario} has {n} agents")
        return circling_start(sc.initial.R, sc.initial.T, np.full(n, speed)), sc.origin
    ring_opts = (args.ring_counts, args.ring_radii, args.ring_altitudes, args.ring_phases)
    if args.ring_counts:
        counts = [int(c) for c in _floats(args.ring_counts, "ring-counts")]
        n = sum(counts)
        if args.count is not None and args.count != n:
            raise ConfigError(f"--count {args.count} but --ring-counts sum to {n}")
    else:
        n = 6 if args.count is None else args.count
        counts = default_rings(n)[0]
        if any(ring_opts[1:]):
            raise ConfigError("--ring-radii/altitudes/phases need --ring-counts")
    if n < 1 or n > 255:
        raise ConfigError(f"--count must be 1..255 (one MAVLink network), got {n}")
    k = len(counts)
    _, d_radii, d_alts = default_rings(n) if not args.ring_counts else ([], None, None)
    radii = _floats(args.ring_radii, "ring-radii") if args.ring_radii else d_radii
    alts = _floats(args.ring_altitudes, "ring-altitudes") if args.ring_altitudes else d_alts
    phases = _floats(args.ring_phases, "ring-phases") if args.ring_phases else [0.0] * k
    try:
        from swarm_guidance.initial import rings  # same layout as the guidance simulator

        state = rings(
            counts,
            radii or [60.0 + 40.0 * j for j in range(k)],
            phases,
            alts or [100.0 + 10.0 * j for j in range(k)],
            speed,
        )
        return circling_start(state.R, state.T, np.full(n, speed)), None
    except ImportError:
        return ring_start(n, speed, counts, radii, alts, phases), None
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def main(argv: Sequence[str] | None = None) -> int:
    """Run the simulator until interrupted (or ``--duration``)."""
    args = build_parser().parse_args(argv)
    if args.list_aircraft:
        print("\n".join(available_aircraft()))
        return 0
    try:
        home = _home(args.home)
        outs = tuple(_out(o) for o in args.out)
        speedup = _speedup(args.speedup)
        if args.stream_rate is not None and not 0 < args.stream_rate <= 500:
            raise ConfigError(f"--stream-rate must be in (0, 500] Hz, got {args.stream_rate}")
        if not 0 <= args.turbulence <= 7:
            raise ConfigError(f"--turbulence must be 0..7, got {args.turbulence}")
        probe = FlightSim(0, aircraft=args.aircraft)
        start, origin = _start(args, probe.gains.cruise_mps)
        if origin is not None and "--home" not in (argv if argv is not None else sys.argv):
            home = (float(origin[0]), float(origin[1]), float(origin[2]))
        sim = FlightSim(
            start.pos_enu_m.shape[0],
            home=home,
            aircraft=args.aircraft,
            dt_s=1.0 / args.rate,
            wind=wind_from(args.wind_speed, args.wind_from, args.turbulence),
        )
        config = RunnerConfig(
            base_port=args.base_port,
            outs=outs,
            key=signing_key(args.signing_key) if args.signing_key else None,
            stream_rate_hz=args.stream_rate,
            speedup=speedup,
            io_divider=max(1, round(args.rate / 60.0)),
            armed=not args.disarmed,
            gcs_base_port=args.gcs,
            autopilot=args.autopilot,
            shared_port=args.shared_port,
        )
        runner = SwarmRunner(sim, config)
    except (FlightSimError, OSError) as exc:
        print(f"flight-sim: {exc}", file=sys.stderr)
        return 2
    try:
        runner.start_on_rings(start, launch_height_m=args.launch)
        n = sim.n_aircraft
        gcs = ""
        if args.gcs is not None:
            gcs = f", ground-station links on {args.gcs}..{args.gcs + 10 * (n - 1)}"
        ports = f"{args.base_port}..{args.base_port + 10 * (n - 1)} (step 10)"
        if args.shared_port:
            ports = f"{args.base_port} (shared, system ids 1..{n})"
        print(
            f"flight-sim: {n} x {args.aircraft} about {home[0]:.6f},{home[1]:.6f},{home[2]:.1f}; "
            f"aircraft 1..{n} on udp 127.0.0.1:{ports}{gcs}; speedup {args.speedup}",
            flush=True,
        )

        def on_signal(signum: int, frame: FrameType | None) -> None:
            runner.stop()

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)

        def status(r: SwarmRunner, rtf: float) -> None:
            print(r.status_line(rtf), flush=True)

        runner.run(
            args.duration,
            status=None if args.quiet else status,
            status_interval_s=args.status_interval,
        )
    finally:
        runner.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
