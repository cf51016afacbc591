"""`swarm-guidance view RUN_DIR`: the operator's page on a recorded run; `swarm-guidance
rerun RUN_DIR`: the run as a Rerun recording."""

from __future__ import annotations

import argparse
import signal
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any


def _view(args: argparse.Namespace) -> int:
    from swarm_guidance.view.recorded import RecordedRun
    from swarm_guidance.view.server import ViewServer, parse_address

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    run = RecordedRun.load(Path(args.run), sensing_range_m=args.sensing_range)
    host, port = parse_address(args.address)
    view = ViewServer(host, port, run=run)
    edges = ("no sensing range known: no edges (give --sensing-range M)"
             if run.sensing_range_m is None else f"sensing range {run.sensing_range_m:g} m")
    print(f"{run.kind} run {run.path}: {len(run.ids)} vehicles, {run.n_samples} samples over "
          f"{float(run.traj.t[-1]):.1f} s; {edges}", flush=True)  # fmt: skip
    print(f"view: {view.url} (read-only; Ctrl-C to stop)", flush=True)
    if args.open:
        import webbrowser

        webbrowser.open(view.url)
    t_end = None if args.duration is None else time.monotonic() + args.duration
    try:
        while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
            stop.wait(0.2)
    finally:
        view.close()
    return 0


def _rerun(args: argparse.Namespace) -> int:
    from swarm_guidance.rerun_export import write_rrd
    from swarm_guidance.view.recorded import RecordedRun

    run = RecordedRun.load(Path(args.run), sensing_range_m=args.sensing_range)
    path = write_rrd(run, args.output or run.path / "run.rrd", every=args.every)
    print(f"wrote {path} (open it with: rerun {path})")
    return 0


def register(sub: Any) -> None:
    v = sub.add_parser("view", help="the operator's page (plan view, charts, vehicle table) "
                                    "on a recorded run, with a time slider")  # fmt: skip
    v.add_argument("run", help="a folder written by simulate, fly or serve (trajectory.npz)")
    v.add_argument("--address", "--view", dest="address", default="127.0.0.1:8765",
                   metavar="[HOST:]PORT",
                   help="where to serve the page (default 127.0.0.1:8765; port 0: any free)")
    v.add_argument("--sensing-range", type=float, metavar="M",
                   help="sensing range for the graph's edges (default: the run's criteria.json "
                        "or its reference scenario)")  # fmt: skip
    v.add_argument("--open", action="store_true", help="open the page in a browser")
    v.add_argument("--duration", type=float, help=argparse.SUPPRESS)  # tests: stop after S
    v.set_defaults(func=_view)

    r = sub.add_parser("rerun", help="export a recorded run as a Rerun recording (.rrd) for "
                                     "its 3D viewer (needs the rerun extra)")  # fmt: skip
    r.add_argument("run", help="a folder written by simulate, fly or serve")
    r.add_argument("--output", help="output file (default RUN/run.rrd)")
    r.add_argument("--every", type=int, default=1, help="write every k-th sample")
    r.add_argument("--sensing-range", type=float, metavar="M",
                   help="sensing range for the graph's edges (default: the run's)")
    r.set_defaults(func=_rerun)
