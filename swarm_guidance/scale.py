"""Scaling a scenario to a bigger or faster aircraft: ``swarm-guidance scenario scale``.

The thesis's gains were designed for a 10 m/s agent with a 20 m separation. Flown by an
aircraft that cruises faster and keeps further apart, the same numbers are a trap: the APF's
repulsion coefficient b = a exp((r_sep - r0)² / c) grows exponentially with the separation
(separation 50 with the thesis's c = 50 gives b ≈ 2e20). The rules below keep the law's
forces as the thesis designed them, at the new lengths:

- **Lengths** scale by k = r_sep' / r_sep: the initial rings (radii, centre, altitudes about
  their mean, jitters), inline waypoints (about the same point), the switch radius and the
  extensions' bands. The sensing range is given (it sets who sees whom; the thesis ties it to
  no other length). The wingspan r0 is the aircraft's (``--wingspan``, else kept).
- **APF shape** c' = c ((r_sep' - r0') / (r_sep - r0))²: (r_sep - r0)² / c, hence b / a, is
  the source's. **APF gain** a' = a / k: g(r) = r (a - b exp(-(r - r0)² / c)) at a given
  multiple of r_sep is then the source's force (r grows by k, a falls by k; exactly when r0
  scales too, within 2 % on the attracting side with r0 kept).
- **Target gains** ko1..ko3 divide by the leg-length ratio λ = L' / L (L the mean leg between
  successive waypoints; with a single waypoint, from the swarm's start): the target term ko r asks
  the same acceleration at the same fraction of a leg. Inline waypoints scale by k, so λ = k;
  a mission file is kept as it is (λ = 1) unless ``--mission`` gives the new one.
- **Consensus, damping and APF multipliers** (kc*, kd, kp*) act on speed differences and on
  the APF: kept.
- **Limits** from the cruise speed and the bank: cruise_speed = V'; max_speed keeps the
  source's ratio to cruise (or ``--max-speed``); max_yaw_rate = g tan(bank) / V' (a level turn
  at the bank limit); max_pitch_rate scales as the yaw-rate limit; max_accel is the source's
  (or ``--max-accel``: an aircraft's is its excess thrust, g climb_max / V). Speeds in the
  initial state scale by V' / V.
- **Duration** scales by the whole route's length ratio over V' / V: the route takes that
  much longer to fly.
- **Saturation**: the source's scheme, or ``--saturation``. The thesis's runs have none; an
  aircraft needs the law within its limits (``post``, as ``scenarios/sitl/arduplane-6.toml``).

:func:`apf_check` is what the scenario loader uses to warn on (and refuse) an APF whose b is
out of all proportion, naming this rule.
"""

from __future__ import annotations

import argparse
import copy
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from swarm_guidance.errors import ScenarioError

__all__ = [
    "APF_REFUSE",
    "APF_WARN",
    "ApfWarning",
    "apf_check",
    "apf_exponent",
    "scale_document",
    "to_toml",
]

G = 9.80665  # m/s^2


class ApfWarning(UserWarning):
    """A scenario's APF repulsion is out of proportion (see :func:`apf_check`)."""


#: (r_sep - r0)² / c of the thesis's 2D run 1 (18² / 50): b / a = 652.
THESIS_EXPONENT = 18.0**2 / 50.0
#: Above this exponent the loader warns (b / a > 1.6e5; the thesis's runs are at 6.5-9.3)...
APF_WARN = 12.0
#: ... and above this it refuses (b / a > 2.4e17: the repulsion dwarfs every other term).
APF_REFUSE = 40.0


def apf_exponent(separation_m: float, wingspan_m: float, apf_c: float) -> float:
    """(r_sep - r0)² / c = ln(b / a)."""
    return (separation_m - wingspan_m) ** 2 / apf_c


def apf_check(separation_m: float, wingspan_m: float, apf_c: float) -> tuple[str, str] | None:
    """None if the APF is in proportion; else ("warn" | "refuse", message). The message says
    how c scales with r_sep: c ∝ (r_sep - r0)² keeps b / a."""
    e = apf_exponent(separation_m, wingspan_m, apf_c)
    if e <= APF_WARN:
        return None
    keep = 50.0 * ((separation_m - wingspan_m) / 18.0) ** 2
    msg = (f"b = a exp((r_sep - r0)^2 / c) = a exp({e:.1f}) = {math.exp(e):.3g} a with "
           f"separation {separation_m:g} m and apf_c {apf_c:g}; c scales with (r_sep - r0)^2: "
           f"apf_c = {keep:.0f} keeps the thesis's b = 652 a (and apf_a / k keeps its force; "
           "swarm-guidance scenario scale does both)")  # fmt: skip
    return ("refuse" if e > APF_REFUSE else "warn"), msg


# ---------------------------------------------------------------------- the rules
def _legs(start: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
    """Leg lengths between successive ``waypoints`` (n, 3), m; with one waypoint, the
    horizontal leg from ``start`` (3,) to it (a mission file and a scenario's start need not
    share a frame, waypoints do)."""
    if len(waypoints) >= 2:
        return np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    return np.linalg.norm(waypoints[:, :2] - start[None, :2], axis=1)


def scale_document(
    doc: dict[str, Any],
    source: Path,
    cruise_mps: float,
    separation_m: float,
    sensing_m: float,
    *,
    bank_deg: float = 45.0,
    wingspan_m: float | None = None,
    max_speed_mps: float | None = None,
    max_accel_mps2: float | None = None,
    mission: Path | None = None,
    saturation: str | None = None,
    out: Path | None = None,
) -> tuple[dict[str, Any], list[str]]:
    """The scenario document ``doc`` (parsed TOML of ``source``) scaled by the module's rules;
    returns the new document and one note per rule applied. ``out``: where the result will
    be written (mission file paths are made relative to it)."""
    from swarm_guidance.scenario import load_scenario

    if not (cruise_mps > 0 and separation_m > 0 and sensing_m > separation_m):
        raise ScenarioError("expected --cruise > 0 and --sensing > --separation > 0")
    if not 0 < bank_deg < 90:
        raise ScenarioError(f"--bank-deg must be in (0, 90), got {bank_deg}")
    sc = load_scenario(source)  # validates the source and gives its derived values
    ag, gn = sc.params.agent, sc.params.gains
    d = copy.deepcopy(doc)
    r0 = ag.wingspan if wingspan_m is None else wingspan_m
    if not 0 < r0 < separation_m:
        raise ScenarioError(f"the wingspan ({r0} m) must be below the separation")
    k = separation_m / ag.separation
    sigma = cruise_mps / ag.cruise_speed
    notes = [f"lengths x {k:.4g} (separation {ag.separation:g} -> {separation_m:g} m); speeds "
             f"x {sigma:.4g} (cruise {ag.cruise_speed:g} -> {cruise_mps:g} m/s)"]  # fmt: skip

    z_ref = float(sc.initial.R[:, 2].mean())
    ref = np.array([0.0, 0.0, z_ref])

    def length(p: Any) -> list[float]:
        v = np.asarray(p, dtype=float)
        r = ref[: v.size]
        return [float(x) for x in (r + k * (v - r))]

    # the mission and the leg ratio
    m = d.setdefault("mission", {})
    start = sc.initial.R.mean(axis=0)
    legs_src = _legs(start, sc.waypoints_m)
    leg_src = float(legs_src.mean())
    route = 1.0  # ratio of the whole route's lengths, for the duration
    m["switch_radius"] = sc.switch_radius_m * k
    if mission is not None:
        import mission as mission_pkg

        new = np.asarray(mission_pkg.load_local_waypoints(mission).enu_m, dtype=float)
        m.pop("waypoints", None)
        m.pop("origin", None)
        m["file"] = _relative(mission, out)
        legs = _legs(ref + k * (start - ref), new)
        lam, route = float(legs.mean()) / leg_src, float(legs.sum() / legs_src.sum())
        notes.append(f"mission {m['file']}: mean leg {leg_src:.0f} -> {leg_src * lam:.0f} m")
    elif "waypoints" in m:
        m["waypoints"] = [length(w) for w in m["waypoints"]]
        lam = route = k
        notes.append(f"waypoints x {k:.4g}: mean leg {leg_src:.0f} -> {leg_src * k:.0f} m")
    else:
        m["file"] = _relative(source.parent / m["file"], out)
        lam = 1.0
        notes.append(f"mission file {m['file']} kept: mean leg {leg_src:.0f} m (ratio 1)")
    m["switch_radius"] = round(float(m["switch_radius"]), 3)

    # agent limits
    a = d.setdefault("agent", {})
    ur = G * math.tan(math.radians(bank_deg)) / cruise_mps
    a.update(
        wingspan=r0, separation=separation_m, sensing_range=sensing_m, cruise_speed=cruise_mps,
        max_speed=max_speed_mps or round(cruise_mps * ag.max_speed / ag.cruise_speed, 3),
        max_accel=max_accel_mps2 or ag.max_accel, max_yaw_rate=round(ur, 4),
        max_pitch_rate=round(ag.max_pitch_rate * ur / ag.max_yaw_rate, 4),
    )  # fmt: skip
    notes.append(f"max_yaw_rate = g tan({bank_deg:g}°) / {cruise_mps:g} = {ur:.3f} rad/s; "
                 f"max_pitch_rate x {ur / ag.max_yaw_rate:.3g}")  # fmt: skip

    # gains
    g = d.setdefault("gains", {})
    c_new = gn.apf_c * ((separation_m - r0) / (ag.separation - ag.wingspan)) ** 2
    g["apf_c"] = round(c_new, 3)
    g["apf_a"] = round(gn.apf_a / k, 6)
    for name in ("ko1", "ko2", "ko3"):
        if getattr(gn, name):
            g[name] = round(getattr(gn, name) / lam, 8)
    e_new = apf_exponent(separation_m, r0, c_new)
    e_src = apf_exponent(ag.separation, ag.wingspan, gn.apf_c)
    notes.append(f"apf_c {gn.apf_c:g} -> {g['apf_c']:g} (b/a = exp({e_new:.2f}), the "
                 f"source's exp({e_src:.2f})); apf_a {gn.apf_a:g} -> {g['apf_a']:g}; "
                 f"ko / {lam:.4g}")  # fmt: skip

    # the initial state
    if "initial" in d:
        t = d["initial"]
        for key in ("radii", "radius_jitter", "altitude_jitter"):
            if key in t:
                t[key] = [k * float(x) for x in t[key]] if isinstance(t[key], list) else (
                    k * float(t[key]))  # fmt: skip
        if "altitudes" in t:
            t["altitudes"] = [z_ref + k * (float(z) - z_ref) for z in t["altitudes"]]
        if "centre" in t:
            t["centre"] = [k * float(x) for x in t["centre"]]
        if "speed" in t:
            t["speed"] = sigma * float(t["speed"])
    for ent in d.get("agents", []):
        ent["position"] = length(ent["position"])
        if "speed" in ent:
            ent["speed"] = sigma * float(ent["speed"])
    ext = d.get("extensions", {})
    for key in ("smooth_band_m", "apf_deadband_m"):
        if key in ext:
            ext[key] = k * float(ext[key])
    if "min_speed" in ext:
        ext["min_speed"] = sigma * float(ext["min_speed"])

    if saturation is not None:
        d.setdefault("saturation", {})["scheme"] = saturation
        notes.append(f"saturation scheme {saturation}")
    d["duration"] = round(sc.duration * route / sigma, 1)
    d["name"] = f"{sc.name}-scaled"
    d["description"] = (f"{sc.name} scaled to cruise {cruise_mps:g} m/s, separation "
                        f"{separation_m:g} m, sensing {sensing_m:g} m (swarm-guidance scenario "
                        "scale; rules in docs/scaling.md)")  # fmt: skip
    return d, notes


def _relative(path: Path, out: Path | None) -> str:
    """``path`` as the scaled file will find it (relative to ``out``'s folder if possible)."""
    p = Path(path).resolve()
    base = (out.parent if out is not None else Path.cwd()).resolve()
    try:
        return str(p.relative_to(base))
    except ValueError:
        import os

        return os.path.relpath(p, base)


# ---------------------------------------------------------------------- TOML out
def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "nan" if v != v else ("inf" if v > 0 else "-inf")
        return repr(round(v, 10))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(a)} = {_value(b)}" for a, b in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else _value(k)


def to_toml(doc: dict[str, Any]) -> str:
    """A scenario document as TOML text: scalars first, then tables, then arrays of tables
    (one level of tables, inline tables below that: the scenario format's shape)."""
    lines: list[str] = []
    tables = {k: v for k, v in doc.items() if isinstance(v, dict)}
    arrays = {k: v for k, v in doc.items()
              if isinstance(v, list) and v and all(isinstance(x, dict) for x in v)}  # fmt: skip
    for k, v in doc.items():
        if k not in tables and k not in arrays:
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, t in tables.items():
        lines += ["", f"[{_key(k)}]"] + [f"{_key(a)} = {_value(b)}" for a, b in t.items()]
    for k, arr in arrays.items():
        for t in arr:
            lines += ["", f"[[{_key(k)}]]"] + [f"{_key(a)} = {_value(b)}" for a, b in t.items()]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------- the command line
def _scale(args: argparse.Namespace) -> int:
    from swarm_guidance.scenario import scenario_from_dict

    src = Path(args.source)
    try:
        doc = tomllib.loads(src.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ScenarioError(f"cannot read the scenario: {e}", path=str(src)) from e
    out = Path(args.out) if args.out else None
    new, notes = scale_document(
        doc, src, args.cruise, args.separation, args.sensing, bank_deg=args.bank_deg,
        wingspan_m=args.wingspan, max_speed_mps=args.max_speed, max_accel_mps2=args.max_accel,
        mission=Path(args.mission) if args.mission else None, saturation=args.saturation,
        out=out,
    )  # fmt: skip
    text = to_toml(new)
    where = out if out is not None else Path.cwd() / "scaled.toml"
    scenario_from_dict(tomllib.loads(text), source=where)  # the result is a valid scenario
    header = "".join(f"# {n}\n" for n in notes)
    if out is None:
        print(header + text, end="")
    else:
        out.write_text(header + text, encoding="utf-8")
        print("\n".join(notes))
        print(f"wrote {out}")
    return 0


def register(sub: Any) -> None:
    """Add `scenario scale` to the swarm-guidance sub-commands."""
    p = sub.add_parser("scenario", help="work on scenario files")
    ssub = p.add_subparsers(dest="scenario_command", required=True)
    s = ssub.add_parser("scale", help="scale a scenario to a bigger / faster aircraft by the "
                        "thesis's design rules (docs/scaling.md)")  # fmt: skip
    s.add_argument("source", help="scenario TOML file")
    s.add_argument("--cruise", type=float, required=True, help="the aircraft's cruise, m/s")
    s.add_argument("--separation", type=float, required=True, help="separation r_sep, m")
    s.add_argument("--sensing", type=float, required=True, help="sensing range, m")
    s.add_argument("--bank-deg", type=float, default=45.0,
                   help="bank limit that sets the yaw-rate limit (default 45)")  # fmt: skip
    s.add_argument("--wingspan", type=float, help="r0, m (default: the source's)")
    s.add_argument("--max-speed", type=float, help="m/s (default: the source's ratio to cruise)")
    s.add_argument("--max-accel", type=float, help="m/s^2 (default: the source's)")
    s.add_argument("--mission", help="the new mission file (default: inline waypoints scaled, "
                   "a mission file kept)")  # fmt: skip
    s.add_argument("--saturation", choices=("none", "post", "pre", "progressive"),
                   help="the law's saturation scheme (default: the source's; the thesis's "
                        "runs have none, an aircraft wants its limits: post)")  # fmt: skip
    s.add_argument("--out", help="output TOML (default: standard output)")
    s.set_defaults(func=_scale)
