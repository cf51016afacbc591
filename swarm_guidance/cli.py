"""The `swarm-guidance` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from swarm_guidance.errors import SwarmGuidanceError

DEFAULT_SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios" / "thesis"


def _simulate(args: argparse.Namespace) -> int:
    from swarm_guidance.runner import criteria_table, run, write
    from swarm_guidance.scenario import load_scenario

    sc = load_scenario(args.scenario)
    res = run(sc, progress=not args.quiet, duration=args.duration, engine=args.engine)
    out = Path(args.out)
    write(res, out, figures=not args.no_figures)
    print(f"{sc.name}: {sc.n_agents} agents, {res.trajectory.t[-1]:.1f} s simulated "
          f"in {res.wall_s:.1f} s wall ({res.summary['engine']} engine)")  # fmt: skip
    wt = ", ".join("not reached" if t != t else f"{t:.2f} s" for t in res.trajectory.waypoint_times)
    print(f"waypoints reached at: {wt}")
    print(f"lambda2: {res.summary['lambda2_start']:.3g} at start, "
          f"{res.summary['lambda2_end']:.3g} at end")  # fmt: skip
    print(criteria_table(res.criteria))
    print(f"results: {out / 'trajectory.npz'}, {out / 'criteria.json'}")
    if not args.no_figures:
        print(f"figures: {out / 'figures'}")
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from swarm_guidance.report import THESIS_RUNS, reproduce

    names = tuple(args.only.split(",")) if args.only else THESIS_RUNS
    if args.flown:
        from swarm_guidance.gap import flown_gap
        from swarm_guidance.service.fly import FlyOptions

        opts = FlyOptions(tlog=False, base_port=args.base_port, strategy=args.strategy)
        path = flown_gap(Path(args.scenarios), Path(args.out), names, opts)
        print(f"report: {path}")
        return 0
    path = reproduce(Path(args.scenarios), Path(args.out), names, figures=not args.no_figures,
                     progress=not args.quiet, engine=args.engine)  # fmt: skip
    print(f"report: {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="swarm-guidance",
        description="Decentralised swarm guidance for fixed-wing UAVs.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="run one scenario with the kinematic simulator")
    s.add_argument("scenario", help="scenario TOML file")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--duration", type=float, help="override the scenario's duration [s]")
    s.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--engine", choices=("auto", "kernel", "reference"), default="auto",
                   help="kernel: compiled; reference: the readable numpy law (default auto: "
                        "the kernel unless the scenario needs the reference)")  # fmt: skip
    s.set_defaults(func=_simulate)

    r = sub.add_parser("reproduce", help="run the thesis reference runs and write REPORT.md")
    r.add_argument("--out", required=True, help="output folder")
    r.add_argument("--scenarios", default=str(DEFAULT_SCENARIOS), help="folder of scenario files")
    r.add_argument("--only", help="comma-separated run names (default: all eight)")
    r.add_argument("--no-figures", action="store_true")
    r.add_argument("--quiet", action="store_true")
    r.add_argument("--engine", choices=("auto", "kernel", "reference"), default="reference",
                   help="default reference: the thesis runs on the readable law")  # fmt: skip
    r.add_argument("--flown", action="store_true",
                   help="the gap: each run kinematic, kinematic with the aircraft's limits, and "
                        "flown by JSBSim aircraft through the service; writes GAP.md")
    r.add_argument("--strategy", choices=("tecs", "attitude"), default="tecs",
                   help="with --flown: the service's strategy")
    r.add_argument("--base-port", type=int, default=15760, help="with --flown: UDP port")
    r.set_defaults(func=_reproduce)

    from swarm_guidance import scale, sitl, study, sweep
    from swarm_guidance.service import cli as service_cli
    from swarm_guidance.view import cli as view_cli

    service_cli.register(sub)
    view_cli.register(sub)
    sweep.register(sub)
    study.register(sub)
    sitl.register(sub)
    scale.register(sub)
    try:
        from mission import cli as mission_cli
    except ImportError:  # the mission CLI is optional at import time
        pass
    else:
        if hasattr(mission_cli, "register"):
            mission_cli.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from mission.errors import MissionError

    try:
        return int(args.func(args))
    except MissionError as e:  # a mission file or transfer: exit 1, as the README says
        print(f"swarm-guidance: error: {e}", file=sys.stderr)
        return 1
    except (SwarmGuidanceError, ValueError, OSError) as e:
        print(f"swarm-guidance: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("swarm-guidance: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
