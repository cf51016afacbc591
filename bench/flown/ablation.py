"""Why a flown 45-aircraft swarm splits: one change at a time, each over a few variations.

``python -m bench.flown.ablation`` flies ``scenarios/thesis/3d-run2.toml`` (45 X8 aircraft,
``fly``) once per variant and variation, and writes ``ablation.json`` and ``ABLATION.md`` to
``--out`` (default ``runs/flown-ablation``). docs/flown-gap.md reads the results.

A variant is the default flight with one thing changed (a :class:`FlyOptions` field, the
aircraft's controller gains, or the scenario's start); ``matched`` and its siblings are the
kinematic simulator with the aircraft's limits (:func:`swarm_guidance.gap.matched`). A single
flight may be chaotic, so every variant flies ``--variations`` starts: variation 0 is the
scenario's own, variation k >= 1 moves every initial position by a seeded normal draw of
``PERTURB_M`` per axis (``numpy`` generator seed k).

Connectivity, degrees and distances are those of the aircraft's true positions
(``loop.sim.state()`` after every tick), not of the service's telemetry; λ2 is sampled every
``LAMBDA2_EVERY_S``. Options: ``--quick`` (one variation, the first-order variants only),
``--only NAME[,NAME]``, ``--variations N``, ``--duration S``, ``--jobs N`` (flights at once),
``--base-port P`` (run i uses P + 1000 (i mod 4), above Linux's ephemeral ports, so that no
client socket of a concurrent flight sits on an aircraft's port), ``--tracks`` (also save each
run's per-tick tracks as ``NAME-vK.npz`` for ``bench.flown.tracks``), ``--resume`` (skip runs
already in the JSON, which is rewritten after every run), ``--report`` (only rewrite the
markdown from the JSON).
"""

from __future__ import annotations

import argparse
import errno
import json
import math
import multiprocessing as mp
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_guidance import graph
from swarm_guidance.gap import column, matched
from swarm_guidance.scenario import Scenario, load_scenario
from swarm_guidance.service.fly import ClosedLoop, FlyOptions, fly
from swarm_guidance.service.rejoin import RejoinConfig
from swarm_guidance.service.service import TickRecord
from swarm_guidance.service.setpoints import VehicleLimits

Array = NDArray[np.float64]

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "thesis" / "3d-run2.toml"
PERTURB_M = 0.05  # standard deviation of a variation's start offset, per axis, m
LAMBDA2_EVERY_S = 0.5
WINDOW_S = (5.0, 60.0)  # λ2's minimum is taken over this window
DEGREE_AT_S = 30.0  # followers without a neighbour are counted here
SPEED_AT_S = 15.0  # the sets' airspeeds and climbs are read here
SET_SIZE = 15  # 3d-run2: agents 1-15, 16-30, 31-45 start at 1200, 1320, 1440 m
INNER_RING = 5  # ... and in each set the first five fly the inner ring


# ----------------------------------------------------------------------------- variants
def _bands(spacing_m: float) -> Callable[[Scenario], Scenario]:
    """The sets' mean altitudes ``spacing_m`` apart about the middle set's (the scenario's
    are 120 m); each set keeps its own ±6 m irregularity."""

    def change(sc: Scenario) -> Scenario:
        R = sc.initial.R.copy()
        middle = R[SET_SIZE : 2 * SET_SIZE, 2].mean()
        for k, s in enumerate(range(0, sc.n_agents, SET_SIZE)):
            band = slice(s, s + SET_SIZE)
            R[band, 2] += middle + (k - 1) * spacing_m - R[band, 2].mean()
        return replace(sc, initial=replace(sc.initial, R=R))

    return change


_one_band = _bands(0.0)


def _no_pitch_terms(sc: Scenario) -> Scenario:
    """The 3D law without its pitch channel: kc3 = kp3 = ko3 = 0, so q = 0."""
    g = replace(sc.params.gains, kc3=0.0, kp3=0.0, ko3=0.0)
    return replace(sc, params=replace(sc.params, gains=g))


def _gains(**scale: float) -> Callable[[], Any]:
    """X8 controller gains with the named fields multiplied by the given factors."""

    def make() -> Any:
        from flight_sim.control import X8_GAINS

        return replace(X8_GAINS, **{k: getattr(X8_GAINS, k) * f for k, f in scale.items()})

    return make


ROLL = ("kp_roll", "ki_roll", "kd_roll")
PITCH = ("kp_pitch", "ki_pitch", "kd_pitch")


@dataclass(frozen=True)
class Variant:
    """One flight configuration: FlyOptions fields, gains made in the worker (flight_sim is
    imported there), and a change of the scenario."""

    name: str
    what: str
    options: dict[str, Any] = field(default_factory=dict)
    gains: Callable[[], Any] | None = None
    scenario: Callable[[Scenario], Scenario] | None = None
    kinematic: bool = False  # the matched kinematic run, not a flight
    quick: bool = True  # part of --quick


def _limits(**kw: float) -> VehicleLimits:
    return replace(FlyOptions().limits, **kw)


VARIANTS: tuple[Variant, ...] = (
    Variant("matched", "kinematic simulator, the aircraft's limits (gap.matched)", kinematic=True),
    Variant("matched-no-pitch", "kinematic, matched, without the pitch channel (q = 0)",
            scenario=_no_pitch_terms, kinematic=True),
    Variant("matched-one-band", "kinematic, matched, all three sets start at 1320 m",
            scenario=_one_band, kinematic=True),
    Variant("baseline", "fly defaults: tecs, 20 Hz control, 25 Hz telemetry, rejoin on"),
    Variant("start-tangent", "(1) aircraft wait flying straight along their tangent",
            {"start": "tangent"}),
    Variant("stream-5hz", "(2) telemetry at 5 Hz", {"stream_rate_hz": 5.0}, quick=False),
    Variant("rate-10hz", "(2) control at 10 Hz", {"rate_hz": 10.0}, quick=False),
    Variant("rate-50hz", "(2) control at 50 Hz, telemetry at 50 Hz",
            {"rate_hz": 50.0, "stream_rate_hz": 50.0}, quick=False),
    Variant("no-dead-reckoning", "(3) neighbours used as last heard",
            {"dead_reckoning": False}, quick=False),
    Variant("lead-0.5s", "(3) neighbours dead-reckoned 0.5 s past the tick",
            {"command_lead_s": 0.5}, quick=False),
    Variant("roll-slow", "(4) roll gains x 0.5", gains=_gains(**dict.fromkeys(ROLL, 0.5)),
            quick=False),
    Variant("roll-fast", "(4) roll gains x 1.5", gains=_gains(**dict.fromkeys(ROLL, 1.5)),
            quick=False),
    Variant("pitch-slow", "(4) pitch-attitude gains x 0.5",
            gains=_gains(**dict.fromkeys(PITCH, 0.5)), quick=False),
    Variant("attitude", "(5) strategy attitude (service sets pitch and throttle)",
            {"strategy": "attitude"}),
    Variant("no-pitch-channel", "(6) 3D law without q: each aircraft holds its altitude",
            {"pitch_channel": False}),
    Variant("one-band", "(7) all three sets start at 1320 m", scenario=_one_band),
    Variant("bands-60m", "(7) the sets start 60 m apart (1260 / 1320 / 1380 m)",
            scenario=_bands(60.0), quick=False),
    Variant("bands-90m", "(7) the sets start 90 m apart (1230 / 1320 / 1410 m)",
            scenario=_bands(90.0), quick=False),
    Variant("airframe-limits", "(8) law's Ua, Ur, Uq from the airframe, post saturation",
            {"airframe_limits": True}, quick=False),
    Variant("no-rejoin", "(9) rejoin off", {"rejoin": RejoinConfig(enabled=False)},
            quick=False),
    Variant("rejoin-0.5s", "(9) rejoin after 0.5 s alone (default 3 s)",
            {"rejoin": RejoinConfig(after_s=0.5)}, quick=False),
    Variant("climb-1", "remedy: climb and sink limits 1 m/s",
            {"limits": _limits(max_climb_mps=1.0, max_sink_mps=1.0)}),
    Variant("climb-1.5", "remedy: climb and sink limits 1.5 m/s",
            {"limits": _limits(max_climb_mps=1.5, max_sink_mps=1.5)}, quick=False),
    Variant("climb-1-no-rejoin", "remedy: climb and sink limits 1 m/s, rejoin off",
            {"limits": _limits(max_climb_mps=1.0, max_sink_mps=1.0),
             "rejoin": RejoinConfig(enabled=False)}, quick=False),
    Variant("hold-0.8", "remedy: hold on, a follower whose nearest is past 0.8 r_sen turns "
            "towards its neighbours", {"rejoin": RejoinConfig(hold_at=0.8)}),
    Variant("hold-0.7", "remedy: hold on at 0.7 r_sen", {"rejoin": RejoinConfig(hold_at=0.7)},
            quick=False),
    Variant("hold-0.9", "remedy: hold on at 0.9 r_sen", {"rejoin": RejoinConfig(hold_at=0.9)},
            quick=False),
)  # fmt: skip
BY_NAME = {v.name: v for v in VARIANTS}


# ----------------------------------------------------------------------------- one run
def perturbed(sc: Scenario, k: int) -> Scenario:
    """Variation ``k`` of the start: 0 the scenario's own, k >= 1 every initial position
    moved by a seeded normal draw of PERTURB_M per axis."""
    if k == 0:
        return sc
    rng = np.random.default_rng(k)
    R = sc.initial.R + rng.normal(0.0, PERTURB_M, sc.initial.R.shape)
    return replace(sc, initial=replace(sc.initial, R=R))


@dataclass
class Tracks:
    """Per-tick samples of the truth and of what was commanded: t (K,); pos, vel (K, n, 3);
    air, roll, throttle, bank_cmd, air_cmd, a, r, q (K, n); rejoining (K, n) bool."""

    t: list[float] = field(default_factory=list)
    pos: list[Array] = field(default_factory=list)
    vel: list[Array] = field(default_factory=list)
    air: list[Array] = field(default_factory=list)
    roll: list[Array] = field(default_factory=list)
    throttle: list[Array] = field(default_factory=list)
    bank_cmd: list[Array] = field(default_factory=list)
    air_cmd: list[Array] = field(default_factory=list)
    a: list[Array] = field(default_factory=list)
    r: list[Array] = field(default_factory=list)
    q: list[Array] = field(default_factory=list)
    rejoining: list[NDArray[np.bool_]] = field(default_factory=list)
    taken_s: float = math.nan  # when every aircraft was first commanded
    crashed: int = 0

    def __call__(self, loop: ClosedLoop, rec: TickRecord | None) -> None:
        if rec is None:
            return
        st = loop.sim.state()
        self.t.append(loop.sim.time_s)
        self.pos.append(st.pos_enu_m.copy())
        self.vel.append(st.vel_enu_mps.copy())
        self.air.append(st.airspeed_mps.copy())
        self.roll.append(st.roll_rad.copy())
        self.throttle.append(st.throttle.copy())
        self.bank_cmd.append(rec.bank_rad.copy())
        self.air_cmd.append(rec.airspeed_cmd_mps.copy())
        self.a.append(rec.a.copy())
        self.r.append(rec.r.copy())
        self.q.append(rec.q.copy())
        n = rec.a.shape[0]
        if math.isnan(self.taken_s) and rec.commanded.all():
            self.taken_s = loop.sim.time_s
        self.crashed = int(loop.sim.crashed.sum())
        self.rejoining.append(rec.rejoining.copy() if rec.rejoining is not None
                              else np.zeros(n, dtype=bool))  # fmt: skip

    def arrays(self) -> dict[str, NDArray[Any]]:
        return {k: np.asarray(v) for k, v in self.__dict__.items() if isinstance(v, list)}


def _lambda2_series(t: Array, pos: Array, r_sen: float) -> tuple[Array, Array]:
    """λ2 of the true positions every LAMBDA2_EVERY_S: (times, values)."""
    idx, last = [], -math.inf
    for k, tk in enumerate(t):
        if tk - last >= LAMBDA2_EVERY_S - 1e-9:
            idx.append(k)
            last = tk
    n = pos.shape[1]
    lam = np.array([graph.lambda2(n, graph.neighbour_pairs(pos[k], r_sen)) for k in idx])
    return t[idx], lam


def _degree(p: Array, r_sen: float) -> Array:
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    return ((d <= r_sen).sum(axis=1) - 1).astype(float)


def _min_pair(pos: Array) -> float:
    n = pos.shape[1]
    i, j = np.triu_indices(n, k=1)
    return float(min(np.linalg.norm(p[i] - p[j], axis=1).min() for p in pos))


def lambda2_figures(tl: Array, lam: Array) -> dict[str, float]:
    """λ2's figures from its samples ``lam`` at times ``tl``: the minimum over WINDOW_S and
    from its start to the end, when it first is 0 (after 1 s), for how long it is 0 within
    WINDOW_S, and from when it is > 0 to the end after a split (NaN: never split, or split
    at the end)."""
    win = (tl >= WINDOW_S[0]) & (tl <= WINDOW_S[1])
    late = tl >= WINDOW_S[0]
    zero = np.flatnonzero((lam <= 1e-9) & (tl >= 1.0))
    back = float(tl[zero[-1] + 1]) if zero.size and zero[-1] + 1 < tl.size else math.nan
    return {
        "lambda2_min": float(lam[win].min()) if win.any() else math.nan,
        "lambda2_min_to_end": float(lam[late].min()) if late.any() else math.nan,
        "t_split_s": float(tl[zero[0]]) if zero.size else math.nan,
        "lambda2_zero_s": float(np.sum((lam <= 1e-9) & win) * LAMBDA2_EVERY_S),
        "t_rejoined_s": back,
    }


def truth_metrics(t: Array, pos: Array, vel: Array, air: Array, informed: NDArray[np.bool_],
                  r_sen: float) -> dict[str, Any]:  # fmt: skip
    """Figures of the true tracks: t (K,), pos, vel (K, n, 3), air (K, n)."""
    tl, lam = _lambda2_series(t, pos, r_sen)
    k30 = int(np.argmin(np.abs(t - DEGREE_AT_S)))
    deg30 = _degree(pos[k30], r_sen)
    k15 = int(np.argmin(np.abs(t - SPEED_AT_S)))
    n = pos.shape[1]
    sets = np.arange(n) // SET_SIZE
    set_air = [float(air[k15, sets == s].mean()) for s in range(sets.max() + 1)]
    set_climb = [float(vel[k15, sets == s, 2].mean()) for s in range(sets.max() + 1)]
    # the first follower left without any neighbour, and how it got there
    first: dict[str, Any] | None = None
    for k in range(len(t)):
        if t[k] < 1.0:
            continue
        alone = np.flatnonzero((_degree(pos[k], r_sen) == 0) & ~informed)
        if alone.size:
            i = int(alone[0])
            first = {"agent": i + 1, "t_s": float(t[k]), "set": int(i // SET_SIZE),
                     "ring": "inner" if i % SET_SIZE < INNER_RING else "outer"}  # fmt: skip
            break
    return {
        **lambda2_figures(tl, lam),
        "alone_at_30s": int(np.sum((deg30 == 0) & ~informed)),
        "min_distance_m": _min_pair(pos),
        "set_airspeed_mps": set_air,
        "set_climb_mps": set_climb,
        "first_alone": first,
        "lambda2_t": tl.tolist(),
        "lambda2": lam.tolist(),
    }


def run_one(task: tuple[str, int, float, int, str | None, str]) -> dict[str, Any]:
    """Fly (or simulate) one variant's variation; returns its figures."""
    name, k, duration, port, tracks_dir, scenario = task
    v = BY_NAME[name]
    sc = perturbed(load_scenario(scenario), k)
    if v.scenario is not None:
        sc = v.scenario(sc)
    informed = sc.informed
    r_sen = sc.params.agent.sensing_range
    w0 = time.perf_counter()
    if v.kinematic:
        from flight_sim.sim import FlightSim
        from swarm_guidance.runner import run

        opts = FlyOptions()
        msc = matched(sc, opts.limits, FlightSim(0, aircraft=opts.aircraft).gains.cruise_mps)
        res = run(msc, duration=duration)
        tr = res.trajectory
        col = column(tr, msc.params, res.wall_s)
        vel = tr.T * tr.u[:, :, None]
        out = truth_metrics(tr.t, tr.R, vel, tr.u, informed, r_sen)
    else:
        opts = replace(FlyOptions(tlog=False, base_port=port, duration_s=duration), **v.options)
        if v.gains is not None:
            opts = replace(opts, sim_gains=v.gains())
        for attempt in range(3):
            rec = Tracks()
            try:
                fr = fly(sc, opts, on_tick=rec)
                break
            except OSError as e:  # a port taken by another program: the next half block
                if e.errno != errno.EADDRINUSE or attempt == 2:
                    raise
                opts = replace(opts, base_port=opts.base_port + 500)
        col = column(fr.trajectory, fr.service.params, fr.wall_s)
        arr = rec.arrays()
        out = truth_metrics(arr["t"], arr["pos"], arr["vel"], arr["air"], informed, r_sen)
        out.update(ticks=fr.ticks, taken_s=rec.taken_s, crashed=rec.crashed)
        if tracks_dir is not None:
            arr["informed"] = informed
            np.savez_compressed(Path(tracks_dir) / f"{name}-v{k}.npz", **arr)  # type: ignore[arg-type]
    out.update(
        variant=name, variation=k, wall_s=time.perf_counter() - w0,
        waypoint_s=col.waypoint_times[0] if col.waypoint_times else math.nan,
        cohesion_stats=col.cohesion_stats, heading_end=col.heading_end,
    )  # fmt: skip
    return out


# ----------------------------------------------------------------------------- report
def _f(x: float, nd: int = 2) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def _spread(xs: list[float], nd: int) -> str:
    """Median and range of the finite values, and how many were not (never)."""
    ok = [x for x in xs if x is not None and math.isfinite(x)]
    never = len(xs) - len(ok)
    if not ok:
        return "never" if never else "—"
    s = _f(float(np.median(ok)), nd)
    if len(ok) > 1:
        s += f" ({_f(min(ok), nd)}–{_f(max(ok), nd)})"
    return s + (f", {never}× never" if never else "")


COLUMNS = [
    ("λ2 > 0 on [5, 60] s", None),
    ("λ2 min [5, 60] s", ("lambda2_min", 2)),
    ("λ2 = 0 first at", ("t_split_s", 1)),
    ("λ2 = 0 for (s of [5, 60])", ("lambda2_zero_s", 1)),
    ("λ2 > 0 again from (s)", ("t_rejoined_s", 1)),
    ("followers alone at 30 s", ("alone_at_30s", 0)),
    ("min distance (m)", ("min_distance_m", 1)),
    ("cohesion (max r end / start)", ("cohesion_stats", 2)),
    ("first waypoint (s)", ("waypoint_s", 1)),
    ("heading max \\|T_j·N_i\\| end", ("heading_end", 2)),
    ("set airspeeds at 15 s (m/s)", None),
    ("set climbs at 15 s (m/s)", None),
]


def table(results: list[dict[str, Any]], names: list[str], duration_s: float) -> list[str]:
    cols = list(COLUMNS)
    if duration_s > WINDOW_S[1]:
        cols.insert(2, (f"λ2 min [5, {duration_s:g}] s", ("lambda2_min_to_end", 2)))
    head = ["variant", "what changes", "runs"] + [c for c, _ in cols]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in names:
        rs = [r for r in results if r["variant"] == name]
        if not rs:
            continue
        cells = [f"`{name}`", BY_NAME[name].what, str(len(rs))]
        for label, key in cols:
            if key is not None:
                split = [r for r in rs if math.isfinite(r["t_split_s"])]
                of = split if key[0] == "t_rejoined_s" else rs  # only runs that split rejoin
                cells.append(_spread([float(r[key[0]]) for r in of], key[1]) if of else "—")
            elif label.startswith("λ2 > 0"):
                cells.append(f"{sum(r['lambda2_min'] > 1e-9 for r in rs)}/{len(rs)}")
            else:
                field_ = "set_airspeed_mps" if "airspeed" in label else "set_climb_mps"
                med = np.median(np.array([r[field_] for r in rs]), axis=0)
                cells.append(" / ".join(f"{x:.1f}" for x in med))
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def first_alone_lines(results: list[dict[str, Any]], names: list[str]) -> list[str]:
    lines = ["| variant | variation | first follower alone | at | set | ring |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for name in names:
        for r in (r for r in results if r["variant"] == name):
            f = r["first_alone"]
            if f is None:
                lines.append(f"| `{name}` | {r['variation']} | none | | | |")
            else:
                lines.append(f"| `{name}` | {r['variation']} | {f['agent']} | "
                             f"{f['t_s']:.1f} s | {f['set']} | {f['ring']} |")  # fmt: skip
    return lines


def _said(r: dict[str, Any]) -> None:
    print(f"{r['variant']} v{r['variation']}: λ2 min {r['lambda2_min']:.2f}, split at "
          f"{r['t_split_s']:.1f} s, {r['wall_s']:.0f} s wall", flush=True)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.flown.ablation",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--quick", action="store_true", help="one variation, first-order variants")
    ap.add_argument("--only", default=None, help="NAME[,NAME]: these variants only")
    ap.add_argument("--variations", type=int, default=None, help="starts per variant (3)")
    ap.add_argument("--duration", type=float, default=60.0, help="flight length, s")
    ap.add_argument("--jobs", type=int, default=1, help="flights at once (1)")
    ap.add_argument("--base-port", type=int, default=61000)
    ap.add_argument("--scenario", default=str(SCENARIO))
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "flown-ablation")
    ap.add_argument("--tracks", action="store_true", help="save per-tick tracks (npz)")
    ap.add_argument("--resume", action="store_true", help="skip runs already in the JSON")
    ap.add_argument("--report", action="store_true", help="only rewrite ABLATION.md from the JSON")
    a = ap.parse_args(argv)
    names = [v.name for v in VARIANTS if v.quick or not a.quick]
    if a.only:
        names = [s.strip() for s in a.only.split(",")]
        unknown = [s for s in names if s not in BY_NAME]
        if unknown:
            ap.error(f"unknown variant(s) {unknown}; known: {', '.join(BY_NAME)}")
    n_var = a.variations if a.variations is not None else (1 if a.quick else 3)
    a.out.mkdir(parents=True, exist_ok=True)
    tracks = str(a.out) if a.tracks else None
    pairs = [(nm, k) for nm in names for k in range(n_var)]
    results: list[dict[str, Any]] = []
    path_json = a.out / "ablation.json"
    if a.report:
        earlier = json.loads(path_json.read_text())
        a.duration, results = earlier["duration_s"], earlier["runs"]
        for r in results:  # figures added since the JSON was written
            r.update(lambda2_figures(np.array(r["lambda2_t"]), np.array(r["lambda2"])))
        pairs = []
    elif path_json.exists() and (a.only or a.resume):  # add to (or replace in) an earlier set
        earlier = json.loads(path_json.read_text())
        if earlier["duration_s"] == a.duration:
            redo = set(pairs) if not a.resume else set()
            results = [r for r in earlier["runs"] if (r["variant"], r["variation"]) not in redo]
    done = {(r["variant"], r["variation"]) for r in results}
    tasks = [(nm, k, a.duration, a.base_port + 1000 * (i % 4), tracks, a.scenario)
             for i, (nm, k) in enumerate(p for p in pairs if p not in done)]  # fmt: skip
    t0 = time.perf_counter()

    def save(r: dict[str, Any]) -> None:
        _said(r)
        results.append(r)
        path_json.write_text(json.dumps({"duration_s": a.duration, "perturb_m": PERTURB_M,
                                         "runs": results}, indent=1) + "\n")  # fmt: skip

    if a.jobs > 1:
        with mp.get_context("spawn").Pool(a.jobs) as pool:
            for r in pool.imap_unordered(run_one, tasks):
                save(r)
    else:
        for task in tasks:
            save(run_one(task))
    total = time.perf_counter() - t0
    order = [v.name for v in VARIANTS if any(r["variant"] == v.name for r in results)]
    results.sort(key=lambda r: (order.index(r["variant"]), r["variation"]))
    cmd = "python -m bench.flown.ablation " + " ".join(argv if argv is not None else sys.argv[1:])
    made = "Rewritten from ablation.json by" if a.report else "Made by"
    md = ["# Flown 3d-run2: ablations", "",
          f"{made} `{cmd.strip()}` ({sum(r['wall_s'] for r in results):.0f} s wall, summed over "
          f"the runs). {a.duration:g} s "
          f"flights; variation 0 is the scenario's start, k >= 1 moves every start by "
          f"N(0, {PERTURB_M * 100:g} cm) per axis (seed k). Median (range) over variations; "
          "λ2, degrees and distances from the aircraft's true positions. Sets 0 / 1 / 2 start "
          "at 1200 / 1320 / 1440 m.", ""]  # fmt: skip
    md += [*table(results, order, a.duration), "", "## The first follower left alone", ""]
    md += first_alone_lines(results, order)
    (a.out / "ABLATION.md").write_text("\n".join(md) + "\n")
    print(f"wrote {a.out / 'ABLATION.md'} ({total:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
