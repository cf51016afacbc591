"""Scenario files (TOML): parameters, mission and initial state of one run.

A scenario is data, never code. :func:`load_scenario` validates a file into a frozen
:class:`Scenario`; every problem raises :class:`ScenarioError` naming the file, the field and
what was expected. Unknown keys are rejected, so a misspelt gain never goes unnoticed.
"""

from __future__ import annotations

import math
import tomllib
import warnings
from dataclasses import dataclass, fields
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_guidance.errors import ParameterError, ScenarioError
from swarm_guidance.initial import rings
from swarm_guidance.params import (
    TERMS,
    AgentParams,
    ControllerParams,
    Extensions,
    Gains,
    Saturation,
)
from swarm_guidance.simulate import Event, Obstacles, Problem, Sensing
from swarm_guidance.state import SwarmState, frame_from_heading

TOP_KEYS = {
    "name", "description", "model", "dt", "duration", "log_every", "neighbour_method",
    "agent", "gains", "saturation", "mission", "initial", "agents", "extensions",
    "obstacles", "sensing", "events",
}  # fmt: skip


@dataclass(frozen=True)
class Scenario:
    """One run: static parameters, mission and initial state.

    informed: (n_agents,) bool.  waypoints_m: (n_waypoints, 3) ENU m about the origin.
    origin: geodetic (lat_deg, lon_deg, alt_m) of the ENU origin when the mission came from a
    mission file, else None.
    obstacles, sensing, events, present: the options of law.md §10.5 (``[[obstacles]]``,
    ``[sensing]``, ``[[events]]``; see :mod:`swarm_guidance.simulate`). With events, the
    agents that only join in flight are slots after the initial ones: ``initial`` holds
    their state at their first join and ``present`` (n_agents,) says who flies at t = 0.
    """

    name: str
    model: str
    dt: float
    duration: float
    log_every: int
    params: ControllerParams
    initial: SwarmState
    informed: NDArray[np.bool_]
    waypoints_m: NDArray[np.float64]
    switch_radius_m: float
    neighbour_method: str = "auto"
    description: str = ""
    origin: tuple[float, float, float] | None = None
    source: Path | None = None
    obstacles: Obstacles | None = None
    sensing: Sensing = dc_field(default_factory=Sensing)
    events: tuple[Event, ...] = ()
    present: NDArray[np.bool_] | None = None

    @property
    def agent(self) -> AgentParams:
        return self.params.agent

    @property
    def n_agents(self) -> int:
        return self.initial.n_agents

    @property
    def waypoints(self) -> NDArray[np.float64]:
        return self.waypoints_m

    def problem(self) -> Problem:
        return Problem(
            params=self.params,
            informed=self.informed,
            waypoints_m=self.waypoints_m,
            switch_radius_m=self.switch_radius_m,
            neighbour_method=self.neighbour_method,
            obstacles=self.obstacles,
            sensing=self.sensing,
            events=self.events,
            present=self.present,
        )


class _Ctx:
    """Carries the file name into every error."""

    def __init__(self, path: str | None):
        self.path = path

    def err(self, field: str, msg: str) -> ScenarioError:
        return ScenarioError(msg, path=self.path, field=field)

    def table(self, data: dict[str, Any], key: str) -> dict[str, Any]:
        v = data.get(key, {})
        if not isinstance(v, dict):
            raise self.err(key, f"expected a table, got {type(v).__name__}")
        return v

    def number(self, value: Any, field: str, *, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.err(field, f"expected a number, got {value!r}")
        x = float(value)
        if not math.isfinite(x):
            raise self.err(field, f"expected a finite number, got {value!r}")
        if positive and x <= 0:
            raise self.err(field, f"expected a number > 0, got {value!r}")
        return x

    def numbers(self, value: Any, field: str, length: int | None = None) -> list[float]:
        if not isinstance(value, list):
            raise self.err(field, f"expected an array of numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise self.err(field, f"expected {length} numbers, got {len(value)}")
        return [self.number(v, f"{field}[{k}]") for k, v in enumerate(value)]

    def integer(self, value: Any, field: str, minimum: int = 0) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.err(field, f"expected an integer, got {value!r}")
        if value < minimum:
            raise self.err(field, f"expected an integer >= {minimum}, got {value}")
        return value

    def unknown(self, data: dict[str, Any], allowed: set[str], where: str) -> None:
        extra = sorted(set(data) - allowed)
        if extra:
            prefix = f"{where}." if where else ""
            raise self.err(prefix + extra[0], f"unknown key; expected one of {sorted(allowed)}")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"cannot read file: {e.strerror}", path=str(p)) from e
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"not valid TOML: {e}", path=str(p)) from e
    return scenario_from_dict(data, source=p)


def scenario_from_dict(data: dict[str, Any], source: Path | None = None) -> Scenario:
    """Validate a scenario given as a parsed TOML document (see :func:`load_scenario`)."""
    ctx = _Ctx(str(source) if source else None)
    ctx.unknown(data, TOP_KEYS, "")

    name = data.get("name", source.stem if source else "scenario")
    if not isinstance(name, str):
        raise ctx.err("name", f"expected a string, got {name!r}")
    model = data.get("model", "2d")
    if model not in ("2d", "3d"):
        raise ctx.err("model", f"expected '2d' or '3d', got {model!r}")
    dt = ctx.number(data.get("dt", 0.001), "dt", positive=True)
    duration = ctx.number(data.get("duration", 80.0), "duration", positive=True)
    if duration < dt:
        raise ctx.err("duration", f"expected at least one step of dt = {dt}, got {duration}")
    log_every = ctx.integer(data.get("log_every", 10), "log_every", minimum=1)
    method = data.get("neighbour_method", "auto")
    if method not in ("auto", "direct", "tree", "dense"):
        raise ctx.err(
            "neighbour_method", f"expected 'auto', 'direct', 'tree' or 'dense', got {method!r}"
        )

    agent = _dataclass_table(ctx, data, "agent", AgentParams)
    gains_t = ctx.table(data, "gains")
    if "apf_b" in gains_t or "b" in gains_t:
        raise ctx.err("gains.apf_b", "b is derived from g(r_sep) = 0 and must not be given")
    gains = _dataclass_table(ctx, data, "gains", Gains)
    saturation = _saturation(ctx, ctx.table(data, "saturation"))
    extensions = _dataclass_table(ctx, data, "extensions", Extensions)
    try:
        params = ControllerParams(agent=agent, gains=gains, saturation=saturation, model=model,
                                  extensions=extensions)  # fmt: skip
    except ParameterError as e:
        raise ctx.err("extensions" if "extensions" in str(e) else "model", str(e)) from e
    _check_apf(ctx, agent, gains)

    has_initial = "initial" in data
    has_agents = "agents" in data
    if has_initial == has_agents:
        raise ctx.err("initial", "expected exactly one of an [initial] table or [[agents]] entries")
    if has_initial:
        initial, informed = _initial_generator(ctx, ctx.table(data, "initial"), agent)
    else:
        initial, informed = _explicit_agents(ctx, data["agents"], agent, model)
    if model == "2d" and not np.allclose(initial.R[:, 2], initial.R[0, 2]):
        raise ctx.err("initial", "a 2d scenario needs every agent at the same altitude")
    if not informed.any():
        raise ctx.err("informed", "expected at least one informed agent")

    waypoints, switch_radius, origin = _mission(ctx, ctx.table(data, "mission"), model, source)
    if model == "2d":
        # The 2D model moves in the plane of its agents: waypoints lie in that plane.
        waypoints = waypoints.copy()
        waypoints[:, 2] = initial.R[0, 2]

    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise ctx.err("description", f"expected a string, got {desc!r}")
    plane_z = float(initial.R[0, 2]) if model == "2d" else None
    obstacles = _obstacles(ctx, data["obstacles"], model, plane_z) if "obstacles" in data else None
    sensing = _sensing(ctx, ctx.table(data, "sensing"), dt) if "sensing" in data else Sensing()
    events: tuple[Event, ...] = ()
    present = None
    if "events" in data:
        events, initial, informed, present = _events(
            ctx, data["events"], initial, informed, agent, model, plane_z, duration
        )
    return Scenario(
        name=name, model=model, dt=dt, duration=duration, log_every=log_every, params=params,
        initial=initial, informed=informed, waypoints_m=waypoints, switch_radius_m=switch_radius,
        neighbour_method=method, description=desc, origin=origin, source=source,
        obstacles=obstacles, sensing=sensing, events=events, present=present,
    )  # fmt: skip


def _point(ctx: _Ctx, value: Any, field: str, model: str, plane_z: float | None) -> list[float]:
    """[x, y] (2D: at the agents' altitude) or [x, y, z] (3D), ENU m."""
    if model == "2d":
        if isinstance(value, list) and len(value) == 3:
            xyz = ctx.numbers(value, field, 3)
            if plane_z is not None and xyz[2] != plane_z:
                raise ctx.err(field, f"a 2d scenario has everything at z = {plane_z}, got "
                                     f"{xyz[2]}")  # fmt: skip
            return xyz
        xy = ctx.numbers(value, field, 2)
        return [*xy, plane_z or 0.0]
    return ctx.numbers(value, field, 3)


def _obstacles(ctx: _Ctx, raw: Any, model: str, plane_z: float | None) -> Obstacles:
    """[[obstacles]]: position, optional velocity (m/s, default still), radius (m, default 0:
    a point, as an aircraft), gain (default 1)."""
    if not isinstance(raw, list):
        raise ctx.err("obstacles", "expected one or more [[obstacles]] tables")
    pos, vel, rad, gain = [], [], [], []
    for k, o in enumerate(raw):
        f = f"obstacles[{k}]"
        if not isinstance(o, dict):
            raise ctx.err(f, f"expected a table, got {o!r}")
        ctx.unknown(o, {"position", "velocity", "radius", "gain"}, f)
        if "position" not in o:
            raise ctx.err(f"{f}.position", "required")
        pos.append(_point(ctx, o["position"], f"{f}.position", model, plane_z))
        v = _point(ctx, o.get("velocity", [0.0] * (2 if model == "2d" else 3)), f"{f}.velocity",
                   model, 0.0)  # fmt: skip
        vel.append(v)
        r = ctx.number(o.get("radius", 0.0), f"{f}.radius")
        if r < 0:
            raise ctx.err(f"{f}.radius", f"expected a number >= 0, got {r}")
        g = ctx.number(o.get("gain", 1.0), f"{f}.gain")
        if g < 0:
            raise ctx.err(f"{f}.gain", f"expected a number >= 0, got {g}")
        rad.append(r)
        gain.append(g)
    if not pos:
        return Obstacles(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    return Obstacles(np.asarray(pos, float), np.asarray(vel, float), np.asarray(rad, float),
                     np.asarray(gain, float))  # fmt: skip


def _sensing(ctx: _Ctx, t: dict[str, Any], dt: float) -> Sensing:
    """[sensing]: position_noise_m, velocity_noise_mps, delay_s (a multiple of dt), seed."""
    ctx.unknown(t, {"position_noise_m", "velocity_noise_mps", "delay_s", "seed"}, "sensing")
    kw: dict[str, Any] = {}
    for key in ("position_noise_m", "velocity_noise_mps", "delay_s"):
        if key in t:
            v = ctx.number(t[key], f"sensing.{key}")
            if v < 0:
                raise ctx.err(f"sensing.{key}", f"expected a number >= 0, got {v}")
            kw[key] = v
    if "seed" in t:
        kw["seed"] = ctx.integer(t["seed"], "sensing.seed")
    sensing = Sensing(**kw)
    try:
        sensing.delay_steps(dt)
    except ValueError:
        raise ctx.err("sensing.delay_s", f"expected a multiple of dt = {dt} s, got "
                                         f"{sensing.delay_s}") from None  # fmt: skip
    return sensing


def _events(
    ctx: _Ctx, raw: Any, initial: SwarmState, informed: NDArray[np.bool_], agent: AgentParams,
    model: str, plane_z: float | None, duration: float,
) -> tuple[tuple[Event, ...], SwarmState, NDArray[np.bool_], NDArray[np.bool_]]:  # fmt: skip
    """[[events]]: time (s), kind ("join" | "leave"), agent (1-based); a join also gives
    position, heading_deg, pitch_deg, speed and, for an agent new to the run, informed.
    Agents new to the run take the numbers after the initial ones, in order."""
    if not isinstance(raw, list):
        raise ctx.err("events", "expected one or more [[events]] tables")
    n0 = initial.n_agents
    parsed = []
    for k, e in enumerate(raw):
        f = f"events[{k}]"
        if not isinstance(e, dict):
            raise ctx.err(f, f"expected a table, got {e!r}")
        allowed = {"time", "kind", "agent", "position", "heading_deg", "pitch_deg", "speed",
                   "informed"}  # fmt: skip
        ctx.unknown(e, allowed, f)
        for key in ("time", "kind", "agent"):
            if key not in e:
                raise ctx.err(f"{f}.{key}", "required")
        t = ctx.number(e["time"], f"{f}.time")
        if not 0.0 <= t <= duration:
            raise ctx.err(f"{f}.time", f"expected a time in [0, {duration}] s, got {t}")
        kind = e["kind"]
        if kind not in ("join", "leave"):
            raise ctx.err(f"{f}.kind", f"expected 'join' or 'leave', got {kind!r}")
        a = ctx.integer(e["agent"], f"{f}.agent", minimum=1)
        if kind == "leave":
            extra = sorted(set(e) - {"time", "kind", "agent"})
            if extra:
                raise ctx.err(f"{f}.{extra[0]}", "a leave event takes only time, kind, agent")
        parsed.append((t, k, kind, a, e, f))
    parsed.sort(key=lambda x: (x[0], x[1]))
    here = [True] * n0
    rows: list[SwarmState] = []
    new_informed: list[bool] = []
    events = []
    for t, _k, kind, a, e, f in parsed:
        slot = a - 1
        if slot > len(here):
            raise ctx.err(f"{f}.agent", f"agent {a} does not exist: new agents take the "
                                        f"numbers after {len(here)}, in order")  # fmt: skip
        if kind == "leave":
            if slot == len(here) or not here[slot]:
                raise ctx.err(f"{f}.agent", f"agent {a} is not in the air at t = {t} s")
            here[slot] = False
            events.append(Event(t, "leave", slot))
            continue
        if slot < len(here) and here[slot]:
            raise ctx.err(f"{f}.agent", f"agent {a} is already in the air at t = {t} s")
        if "position" not in e:
            raise ctx.err(f"{f}.position", "required for a join")
        pos = _point(ctx, e["position"], f"{f}.position", model, plane_z)
        hdg = ctx.number(e.get("heading_deg", 0.0), f"{f}.heading_deg")
        pit = ctx.number(e.get("pitch_deg", 0.0), f"{f}.pitch_deg")
        if not -90.0 < pit < 90.0 or (model == "2d" and pit != 0.0):
            raise ctx.err(f"{f}.pitch_deg", "expected a value in (-90, 90), 0 in 2d")
        spd = ctx.number(e.get("speed", agent.cruise_speed), f"{f}.speed", positive=True)
        T, N, B = frame_from_heading(np.deg2rad([hdg]), np.deg2rad([pit]))
        st = SwarmState(np.asarray([pos], float), T, N, B, np.asarray([spd]))
        inf = e.get("informed", None)
        if slot == len(here):  # a new agent
            if inf is not None and not isinstance(inf, bool):
                raise ctx.err(f"{f}.informed", f"expected true or false, got {inf!r}")
            here.append(True)
            rows.append(st)
            new_informed.append(bool(inf))
        else:
            if inf is not None:
                raise ctx.err(f"{f}.informed", "only an agent new to the run says whether it "
                                               "is informed")  # fmt: skip
            here[slot] = True
        events.append(Event(t, "join", slot, st))
    if rows:
        x = np.concatenate([initial.stacked()] + [r.stacked() for r in rows])
        initial = SwarmState.from_stacked(x.copy())
        informed = np.concatenate([informed, np.asarray(new_informed, dtype=bool)])
    present = np.zeros(initial.n_agents, dtype=bool)
    present[:n0] = True
    return tuple(events), initial, informed, present


def _check_apf(ctx: _Ctx, agent: AgentParams, gains: Gains) -> None:
    """Warn on an APF whose b = a exp((r_sep - r0)^2 / c) is out of proportion, refuse one
    that dwarfs every other term (:func:`swarm_guidance.scale.apf_check`)."""
    from swarm_guidance.scale import ApfWarning, apf_check

    found = apf_check(agent.separation, agent.wingspan, gains.apf_c)
    if found is None:
        return
    level, msg = found
    if level == "refuse":
        raise ctx.err("gains.apf_c", msg)
    where = ": ".join(p for p in (ctx.path, "gains.apf_c") if p)
    warnings.warn(ApfWarning(f"{where}: {msg}"), stacklevel=4)


def _dataclass_table(ctx: _Ctx, data: dict[str, Any], key: str, cls: type) -> Any:
    t = ctx.table(data, key)
    names = {f.name for f in fields(cls)}
    ctx.unknown(t, names, key)
    kw = {k: ctx.number(v, f"{key}.{k}") for k, v in t.items()}
    try:
        return cls(**kw)
    except ParameterError as e:
        raise ctx.err(key, str(e)) from e


def _saturation(ctx: _Ctx, t: dict[str, Any]) -> Saturation:
    ctx.unknown(t, {"scheme", "shares", "order", "priority"}, "saturation")
    kw: dict[str, Any] = {}
    if "scheme" in t:
        kw["scheme"] = t["scheme"]
    if "shares" in t:
        sh = t["shares"]
        if not isinstance(sh, dict):
            raise ctx.err("saturation.shares", f"expected a table of {TERMS}, got {sh!r}")
        ctx.unknown(sh, set(TERMS), "saturation.shares")
        missing = [k for k in TERMS if k not in sh]
        if missing:
            raise ctx.err("saturation.shares", f"missing share for {missing}")
        kw["shares"] = tuple(ctx.number(sh[k], f"saturation.shares.{k}") for k in TERMS)
    for key in ("order", "priority"):
        if key in t:
            seq = t[key]
            if not isinstance(seq, list) or not all(isinstance(s, str) for s in seq):
                raise ctx.err(f"saturation.{key}", f"expected a list of term names, got {seq!r}")
            kw[key] = tuple(seq)
    try:
        return Saturation(**kw)
    except ParameterError as e:
        raise ctx.err("saturation", str(e)) from e


def _informed_mask(ctx: _Ctx, value: Any, n: int, field: str) -> NDArray[np.bool_]:
    if not isinstance(value, list):
        raise ctx.err(field, f"expected a list of 1-based agent numbers, got {value!r}")
    mask = np.zeros(n, dtype=bool)
    for k, v in enumerate(value):
        idx = ctx.integer(v, f"{field}[{k}]", minimum=1)
        if idx > n:
            raise ctx.err(f"{field}[{k}]", f"agent {idx} does not exist (there are {n})")
        mask[idx - 1] = True
    return mask


def _initial_generator(
    ctx: _Ctx, t: dict[str, Any], agent: AgentParams
) -> tuple[SwarmState, NDArray[np.bool_]]:
    allowed = {
        "kind", "counts", "radii", "phases_deg", "altitudes", "informed", "speed",
        "radius_jitter", "altitude_jitter", "phase_jitter_deg", "centre",
    }  # fmt: skip
    ctx.unknown(t, allowed, "initial")
    kind = t.get("kind", "rings")
    if kind != "rings":
        raise ctx.err("initial.kind", f"expected 'rings', got {kind!r}")
    for key in ("counts", "radii", "informed"):
        if key not in t:
            raise ctx.err(f"initial.{key}", "required")
    counts_raw = t["counts"]
    if not isinstance(counts_raw, list) or not counts_raw:
        raise ctx.err(
            "initial.counts", f"expected a non-empty list of integers, got {counts_raw!r}"
        )
    counts = [ctx.integer(c, f"initial.counts[{k}]", 1) for k, c in enumerate(counts_raw)]
    m = len(counts)
    radii = ctx.numbers(t["radii"], "initial.radii", m)
    phases = ctx.numbers(t.get("phases_deg", [0.0] * m), "initial.phases_deg", m)
    alts = ctx.numbers(t.get("altitudes", [0.0] * m), "initial.altitudes", m)
    centre = ctx.numbers(t.get("centre", [0.0, 0.0]), "initial.centre", 2)
    speed = ctx.number(t.get("speed", agent.cruise_speed), "initial.speed", positive=True)
    jit = {
        k: ctx.number(t.get(k, 0.0), f"initial.{k}")
        for k in ("radius_jitter", "altitude_jitter", "phase_jitter_deg")
    }
    state = rings(counts, radii, phases, alts, speed, centre=centre, **jit)
    return state, _informed_mask(ctx, t["informed"], state.n_agents, "initial.informed")


def _explicit_agents(
    ctx: _Ctx, agents: Any, agent: AgentParams, model: str
) -> tuple[SwarmState, NDArray[np.bool_]]:
    if not isinstance(agents, list) or not agents:
        raise ctx.err("agents", "expected one or more [[agents]] tables")
    pos, hdg, pit, spd, inf = [], [], [], [], []
    for k, a in enumerate(agents):
        f = f"agents[{k}]"
        if not isinstance(a, dict):
            raise ctx.err(f, f"expected a table, got {a!r}")
        ctx.unknown(a, {"position", "heading_deg", "pitch_deg", "speed", "informed"}, f)
        if "position" not in a:
            raise ctx.err(f"{f}.position", "required")
        pos.append(ctx.numbers(a["position"], f"{f}.position", 3))
        hdg.append(ctx.number(a.get("heading_deg", 0.0), f"{f}.heading_deg"))
        p = ctx.number(a.get("pitch_deg", 0.0), f"{f}.pitch_deg")
        if not -90.0 < p < 90.0:
            raise ctx.err(f"{f}.pitch_deg", f"expected a value in (-90, 90), got {p}")
        if model == "2d" and p != 0.0:
            raise ctx.err(f"{f}.pitch_deg", "a 2d scenario needs pitch_deg = 0")
        pit.append(p)
        spd.append(ctx.number(a.get("speed", agent.cruise_speed), f"{f}.speed", positive=True))
        informed = a.get("informed", False)
        if not isinstance(informed, bool):
            raise ctx.err(f"{f}.informed", f"expected true or false, got {informed!r}")
        inf.append(informed)
    T, N, B = frame_from_heading(np.deg2rad(hdg), np.deg2rad(pit))
    state = SwarmState(R=np.asarray(pos, dtype=float), T=T, N=N, B=B, u=np.asarray(spd))
    return state, np.asarray(inf, dtype=bool)


def _mission(
    ctx: _Ctx, t: dict[str, Any], model: str, source: Path | None
) -> tuple[NDArray[np.float64], float, tuple[float, float, float] | None]:
    ctx.unknown(t, {"waypoints", "switch_radius", "file", "origin"}, "mission")
    switch = ctx.number(t.get("switch_radius", 20.0), "mission.switch_radius", positive=True)
    if ("waypoints" in t) == ("file" in t):
        raise ctx.err("mission", "expected exactly one of 'waypoints' or 'file'")
    if "file" in t:
        wps_file, origin = _mission_file(ctx, t, source)
        return wps_file, switch, origin
    raw = t["waypoints"]
    dim = 2 if model == "2d" else 3
    if not isinstance(raw, list) or not raw:
        raise ctx.err("mission.waypoints", "expected a non-empty array of waypoints")
    wps = []
    for k, w in enumerate(raw):
        xyz = ctx.numbers(w, f"mission.waypoints[{k}]", dim)
        wps.append(xyz + [0.0] * (3 - dim))
    return np.asarray(wps, dtype=float), switch, None


def _mission_file(
    ctx: _Ctx, t: dict[str, Any], source: Path | None
) -> tuple[NDArray[np.float64], tuple[float, float, float]]:
    import mission  # the mission package reads .plan / WPL files

    f = t["file"]
    if not isinstance(f, str):
        raise ctx.err("mission.file", f"expected a path string, got {f!r}")
    path = (source.parent / f) if source is not None else Path(f)
    origin = None
    if "origin" in t:
        o = ctx.numbers(t["origin"], "mission.origin", 3)
        origin = (o[0], o[1], o[2])
    try:
        local = mission.load_local_waypoints(path, origin)
    except (ValueError, OSError) as e:
        raise ctx.err("mission.file", str(e)) from e
    return np.asarray(local.enu_m, dtype=float), tuple(local.origin)  # type: ignore[return-value]
