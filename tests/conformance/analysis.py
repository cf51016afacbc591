"""Response figures of one play of the conformance script, from what the aircraft sent back.

One module for both sides: :func:`load_fixture` reads the ArduPlane SITL recording
(``tests/fixtures/arduplane/``: two tlogs and ``script.json``), the conformance test builds a
:class:`Recording` of flight_sim in memory, and :func:`figures` turns either into the same
:class:`Figures`.

Definitions (every time on the recording's clock, s after the script began; a step begins
when its first message goes out):

- **roll step** (ATTITUDE.roll): from ``start``, the mean roll over the 0.5 s before the step,
  to the commanded bank; ``t_s`` until the roll first covers 63 % of the way; ``overshoot``
  the largest excursion past the command during the step, as a fraction of the step;
  ``error`` the mean roll over the step's last 2 s minus the command.
- **airspeed step** (VFR_HUD.airspeed): the same with 90 % (``t_s``), start the mean over
  the 1 s before; ``t_stay_s`` is when it got there for good (ArduPlane's speed may reach
  90 % and fall back).
- **altitude step** (GLOBAL_POSITION_INT.alt, AMSL): the same with 90 %, ``t10_s`` to 10 %,
  ``climb_mps`` the mean rate from 10 % to 90 % of the way, ``overshoot_m`` in metres, and
  ``speed_excursion``, how far the airspeed (VFR_HUD) strayed meanwhile.
- **expiry delay**: from the last SET_ATTITUDE_TARGET of ``expiry_hold`` until the roll first
  departs by more than :data:`EXPIRY_DEPARTURE_DEG` from its mean over that step's last 1 s.
- **mode**: each command's COMMAND_ACK result (None if none came), on its own link within
  :data:`ACK_WINDOW_S`, and whether it also came on the other link; the modes HEARTBEAT
  reported on the companion link from 1 s after GUIDED was asked until the ground station's
  change, and after it; how long the change took to show in the companion's HEARTBEAT; the
  share of ATTITUDE samples within :data:`HONOURED_DEG` of the streamed roll in the 2 s..end
  of the steps before and after the ground station's change.
- **stream rates**: per message, ``(n - 1) / (t_last - t_first)`` over a window (the
  ``defaults`` step from 2 s on; the ``rates`` step from 3 s on), on each link.
"""

from __future__ import annotations

import json
import math
import os
import struct
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.conformance.script import COMPANION, GCS, RTL

EXPIRY_DEPARTURE_DEG = 5.0
HONOURED_DEG = 5.0
ACK_WINDOW_S = 2.0
FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "arduplane"

Timed = tuple[float, Any]


@dataclass
class Recording:
    """What one play of the script left: per link the messages received, each with its
    arrival time, and the player's log (see :func:`tests.conformance.script.play`), all on
    one clock whose zero is the start of the script."""

    links: dict[str, list[Timed]]
    log: list[dict[str, Any]]
    meta: dict[str, Any] = field(default_factory=dict)

    def of(self, link: str, kind: str, t0: float = -math.inf, t1: float = math.inf) -> list[Timed]:
        """Messages of type ``kind`` on ``link`` that arrived in ``[t0, t1)``."""
        return [(t, m) for t, m in self.links[link] if m.get_type() == kind and t0 <= t < t1]

    def step_times(self) -> dict[str, tuple[float, float]]:
        """Each step's (start, end)."""
        starts = [(e["name"], e["t"]) for e in self.log if e["kind"] == "step"]
        end = next(e["t"] for e in self.log if e["kind"] == "end")
        out = {}
        for k, (name, t) in enumerate(starts):
            out[name] = (t, starts[k + 1][1] if k + 1 < len(starts) else end)
        return out

    def setpoints(self, step: str) -> dict[str, Any]:
        """The ``setpoints`` entry of ``step``."""
        return next(e for e in self.log if e["kind"] == "setpoints" and e["step"] == step)

    def commands(self) -> list[dict[str, Any]]:
        """Every command sent, in order."""
        return [e for e in self.log if e["kind"] == "command"]


# --------------------------------------------------------------------------------- reading
def read_tlog(path: str | Path) -> list[Timed]:
    """Messages of a tlog (big-endian uint64 µs, then the raw frame) with their times, s."""
    data = Path(path).read_bytes()
    parser = mav.MAVLink(None)
    out: list[Timed] = []
    i = 0
    while i + 8 < len(data):
        (us,) = struct.unpack_from(">Q", data, i)
        i += 8
        magic = data[i]
        if magic == mav.PROTOCOL_MARKER_V2:
            n = 12 + data[i + 1] + (13 if data[i + 2] & mav.MAVLINK_IFLAG_SIGNED else 0)
        elif magic == mav.PROTOCOL_MARKER_V1:
            n = 8 + data[i + 1]
        else:
            raise ValueError(f"{path}: no MAVLink frame at byte {i}")
        out.append((us / 1e6, parser.decode(bytearray(data[i : i + n]))))
        i += n
    return out


def load_fixture(folder: str | Path = FIXTURE) -> Recording:
    """The ArduPlane SITL recording in ``folder`` (``script.json`` and its tlogs), on the
    script's clock."""
    folder = Path(folder)
    doc = json.loads((folder / "script.json").read_text())
    t0 = float(doc["t0"])
    links = {
        link: [(t - t0, m) for t, m in read_tlog(folder / name)]
        for link, name in doc["links"].items()
    }
    log = [_shift(e, t0) for e in doc["log"]]
    return Recording(links, log, {k: v for k, v in doc.items() if k not in ("log",)})


def _shift(entry: dict[str, Any], t0: float) -> dict[str, Any]:
    out = dict(entry)
    for k in ("t", "first_t", "last_t"):
        if k in out and out[k] is not None:
            out[k] = float(out[k]) - t0
    return out


# --------------------------------------------------------------------------------- figures
@dataclass(frozen=True)
class StepResponse:
    """One step: ``start`` and ``target`` (deg, m/s or m AMSL), ``t_s`` to 63 % (roll) or
    90 % (speed, altitude) the first time, ``t_stay_s`` the time after which it stays there,
    ``overshoot`` as a fraction of the step, ``error`` the mean over
    the step's last 2 s minus the target, ``t10_s`` to 10 % the first time, ``climb_mps``
    the mean rate from 10 to 90 % (signed), ``overshoot_m`` the overshoot in the series'
    units; altitude steps also ``speed_excursion``, the largest airspeed departure during the
    step from the mean of the 2 s before, as a fraction of that."""

    step: str
    start: float
    target: float
    t_s: float
    t_stay_s: float
    overshoot: float
    error: float
    t10_s: float = math.nan
    climb_mps: float = math.nan
    overshoot_m: float = math.nan
    speed_excursion: float = math.nan


@dataclass(frozen=True)
class ModeBehaviour:
    """See the module docstring, **mode**."""

    acks: list[dict[str, Any]]
    modes_in_guided: list[int]
    modes_after_gcs: list[int]
    gcs_mode_seen_after_s: float
    honoured_before: float
    honoured_after: float


@dataclass(frozen=True)
class Figures:
    """Every figure of one play of the script."""

    roll: list[StepResponse]
    airspeed: list[StepResponse]
    altitude: list[StepResponse]
    expiry_delay_s: float
    mode: ModeBehaviour
    default_rates_hz: dict[str, dict[str, float]]
    requested_rates_hz: dict[str, float]

    def as_dict(self) -> dict[str, Any]:
        """Plain data (for JSON and for printing)."""
        return asdict(self)


def _series(rec: Recording, kind: str, attr: str, scale: float = 1.0,
            link: str = COMPANION) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    msgs = rec.of(link, kind)
    t = np.array([x for x, _ in msgs], dtype=float)
    y = np.array([float(getattr(m, attr)) * scale for _, m in msgs], dtype=float)
    return t, y


def _crossing(t: np.ndarray, y: np.ndarray, t0: float, t1: float, level: float,
              rising: bool) -> float:  # fmt: skip
    """First time in ``[t0, t1]`` at which ``y`` reaches ``level`` (interpolated), minus
    ``t0``; NaN if it never does."""
    sel = (t >= t0) & (t <= t1)
    ts, ys = t[sel], y[sel]
    hit = ys >= level if rising else ys <= level
    if not hit.any():
        return math.nan
    k = int(np.argmax(hit))
    if k == 0:
        return float(ts[0] - t0)
    ya, yb = ys[k - 1], ys[k]
    frac = (level - ya) / (yb - ya) if yb != ya else 1.0
    return float(ts[k - 1] + frac * (ts[k] - ts[k - 1]) - t0)


def _last_crossing(t: np.ndarray, y: np.ndarray, t0: float, t1: float, level: float,
                   rising: bool) -> float:  # fmt: skip
    """The time in ``[t0, t1]`` after which ``y`` stays past ``level`` (interpolated), minus
    ``t0``; NaN if it is not past it at ``t1``."""
    sel = (t >= t0) & (t <= t1)
    ts, ys = t[sel], y[sel]
    short = ys < level if rising else ys > level
    if not short.size or short[-1]:
        return math.nan
    if not short.any():
        return 0.0
    k = int(np.flatnonzero(short)[-1]) + 1
    ya, yb = ys[k - 1], ys[k]
    frac = (level - ya) / (yb - ya) if yb != ya else 1.0
    return float(ts[k - 1] + frac * (ts[k] - ts[k - 1]) - t0)


def step_response(
    t: np.ndarray, y: np.ndarray, t0: float, t1: float, target: float, fraction: float,
    before_s: float, name: str = "",
) -> StepResponse:  # fmt: skip
    """Response of series ``(t, y)`` to a step to ``target`` at ``t0``, lasting until ``t1``
    (see the module docstring)."""
    pre = (t >= t0 - before_s) & (t < t0)
    start = float(np.mean(y[pre])) if pre.any() else float(np.interp(t0, t, y))
    step = target - start
    rising = step > 0
    t_f = _crossing(t, y, t0, t1, start + fraction * step, rising)
    t_stay = _last_crossing(t, y, t0, t1, start + fraction * step, rising)
    sel = (t >= t0) & (t <= t1)
    past = (y[sel] - target) * (1.0 if rising else -1.0)
    over_m = max(0.0, float(past.max())) if past.size else math.nan
    tail = (t >= t1 - 2.0) & (t <= t1)
    error = float(np.mean(y[tail]) - target) if tail.any() else math.nan
    t10 = _crossing(t, y, t0, t1, start + 0.1 * step, rising)
    t90 = _crossing(t, y, t0, t1, start + 0.9 * step, rising)
    rate = 0.8 * step / (t90 - t10) if t90 > t10 else math.nan
    return StepResponse(
        name, start, target, t_f, t_stay, over_m / abs(step), error, t10, rate, over_m
    )


def roll_steps(rec: Recording, names: Sequence[str]) -> list[StepResponse]:
    """Roll responses of the named steps (each to its ``roll_deg``)."""
    t, y = _series(rec, "ATTITUDE", "roll", math.degrees(1.0))
    times = rec.step_times()
    return [
        step_response(t, y, *times[n], rec.setpoints(n)["roll_deg"], 0.63, 0.5, n) for n in names
    ]


def airspeed_steps(rec: Recording, names: Sequence[str]) -> list[StepResponse]:
    """Airspeed responses of the named steps (each to its GUIDED_CHANGE_SPEED)."""
    t, y = _series(rec, "VFR_HUD", "airspeed")
    times = rec.step_times()
    out = []
    for n in names:
        cmd = next(c for c in rec.commands() if c["step"] == n and "airspeed_mps" in c)
        out.append(step_response(t, y, *times[n], cmd["airspeed_mps"], 0.9, 1.0, n))
    return out


def altitude_steps(rec: Recording, names: Sequence[str]) -> list[StepResponse]:
    """Altitude responses of the named steps (each to its position target)."""
    t, y = _series(rec, "GLOBAL_POSITION_INT", "alt", 1e-3)
    tv, v = _series(rec, "VFR_HUD", "airspeed")
    times = rec.step_times()
    out = []
    for n in names:
        t0, t1 = times[n]
        r = step_response(t, y, t0, t1, rec.setpoints(n)["alt_amsl_m"], 0.9, 1.0, n)
        before = float(np.mean(v[(tv >= t0 - 2.0) & (tv < t0)]))
        during = v[(tv >= t0) & (tv <= t1)]
        out.append(replace(r, speed_excursion=float(np.max(np.abs(during - before))) / before))
    return out


def expiry_delay(rec: Recording, hold: str = "expiry_hold", after: str = "expiry") -> float:
    """Seconds from the last forced-roll message of ``hold`` until the roll departs."""
    t, y = _series(rec, "ATTITUDE", "roll", math.degrees(1.0))
    last = rec.setpoints(hold)["last_t"]
    held = float(np.mean(y[(t >= last - 1.0) & (t <= last)]))
    end = rec.step_times()[after][1]
    sel = (t > last) & (t <= end) & (np.abs(y - held) > EXPIRY_DEPARTURE_DEG)
    return float(t[sel][0] - last) if sel.any() else math.nan


def _acks(rec: Recording) -> list[dict[str, Any]]:
    out = []
    for c in rec.commands():
        other = GCS if c["link"] == COMPANION else COMPANION

        def ack(link: str, c: dict[str, Any] = c) -> int | None:
            for _, m in rec.of(link, "COMMAND_ACK", c["t"], c["t"] + ACK_WINDOW_S):
                if m.command == c["command"]:
                    return int(m.result)
            return None

        out.append({"step": c["step"], "link": c["link"], "command": c["command"],
                    "result": ack(c["link"]),
                    "also_on_other_link": ack(other) is not None})  # fmt: skip
    return out


def _honoured(rec: Recording, step: str) -> float:
    t, y = _series(rec, "ATTITUDE", "roll", math.degrees(1.0))
    t0, t1 = rec.step_times()[step]
    sel = (t >= t0 + 2.0) & (t < t1)
    want = rec.setpoints(step)["roll_deg"]
    return float(np.mean(np.abs(y[sel] - want) < HONOURED_DEG)) if sel.any() else math.nan


def mode_behaviour(rec: Recording, guided_step: str = "guided", before: str = "gcs_before",
                   after: str = "gcs_rtl") -> ModeBehaviour:  # fmt: skip
    """Mode figures (see the module docstring)."""
    times = rec.step_times()
    t_guided = times[guided_step][0]
    t_gcs, t_end = times[after]

    def modes(t0: float, t1: float) -> list[int]:
        return sorted({int(m.custom_mode) for _, m in rec.of(COMPANION, "HEARTBEAT", t0, t1)
                       if m.get_srcComponent() == 1})  # fmt: skip

    seen = [t for t, m in rec.of(COMPANION, "HEARTBEAT", t_gcs, t_end) if m.custom_mode == RTL]
    return ModeBehaviour(
        acks=_acks(rec),
        modes_in_guided=modes(t_guided + 1.0, t_gcs),
        modes_after_gcs=modes(seen[0] if seen else t_gcs, t_end),
        gcs_mode_seen_after_s=(seen[0] - t_gcs) if seen else math.nan,
        honoured_before=_honoured(rec, before),
        honoured_after=_honoured(rec, after),
    )


def stream_rates(rec: Recording, t0: float, t1: float, link: str = COMPANION,
                 kinds: Iterable[str] | None = None) -> dict[str, float]:  # fmt: skip
    """Rate of each message type (Hz) that arrived on ``link`` in ``[t0, t1)``."""
    times: dict[str, list[float]] = {}
    for t, m in rec.links[link]:
        if t0 <= t < t1 and m.get_srcComponent() == 1:
            times.setdefault(m.get_type(), []).append(t)
    wanted = set(times) if kinds is None else set(kinds)
    out = {}
    for k in sorted(wanted):
        ts = times.get(k, [])
        if len(ts) >= 3:
            out[k] = (len(ts) - 1) / (ts[-1] - ts[0])
        else:
            out[k] = len(ts) / (t1 - t0)
    return out


def figures(rec: Recording) -> Figures:
    """Every figure of ``rec`` (the script of :mod:`tests.conformance.script`)."""
    times = rec.step_times()
    d0, d1 = times["defaults"]
    r0, r1 = times["rates"]
    requested = [c["message"] for c in rec.commands() if "message" in c]
    return Figures(
        roll=roll_steps(rec, ["bank_+30", "bank_-30", "bank_0_end"]),
        airspeed=airspeed_steps(rec, ["speed_26", "speed_20", "speed_22_end"]),
        altitude=altitude_steps(rec, ["alt_+30", "alt_-30"]),
        expiry_delay_s=expiry_delay(rec),
        mode=mode_behaviour(rec),
        default_rates_hz={link: stream_rates(rec, d0 + 2.0, d1, link) for link in rec.links},
        requested_rates_hz=stream_rates(rec, r0 + 3.0, r1, COMPANION, requested),
    )


def table(arduplane: Figures, flight_sim: Figures) -> str:
    """The two sets of figures side by side, as a Markdown table."""
    rows = [("figure", "ArduPlane SITL", "flight_sim X8")]

    def steps(kind: str, a: list[StepResponse], f: list[StepResponse], pct: str) -> None:
        for ra, rf in zip(a, f, strict=True):
            rows.append((f"{kind} {ra.step}: {pct} (first / for good)",
                         f"{ra.t_s:.2f} / {ra.t_stay_s:.2f} s",
                         f"{rf.t_s:.2f} / {rf.t_stay_s:.2f} s"))  # fmt: skip
            rows.append((f"{kind} {ra.step}: overshoot", f"{ra.overshoot:.1%}",
                         f"{rf.overshoot:.1%}"))  # fmt: skip

    steps("roll", arduplane.roll, flight_sim.roll, "63 %")
    steps("airspeed", arduplane.airspeed, flight_sim.airspeed, "90 %")
    steps("altitude", arduplane.altitude, flight_sim.altitude, "90 %")
    for ra, rf in zip(arduplane.altitude, flight_sim.altitude, strict=True):
        rows.append((f"altitude {ra.step}: 10 %, climb rate 10-90 %",
                     f"{ra.t10_s:.2f} s, {ra.climb_mps:+.2f} m/s",
                     f"{rf.t10_s:.2f} s, {rf.climb_mps:+.2f} m/s"))  # fmt: skip
        rows.append((f"altitude {ra.step}: airspeed strayed", f"{ra.speed_excursion:.1%}",
                     f"{rf.speed_excursion:.1%}"))  # fmt: skip
    rows.append(("expiry: last setpoint to roll departing", f"{arduplane.expiry_delay_s:.2f} s",
                 f"{flight_sim.expiry_delay_s:.2f} s"))  # fmt: skip
    ma, mf = arduplane.mode, flight_sim.mode
    rows.append(("COMMAND_ACK results", str([a["result"] for a in ma.acks]),
                 str([a["result"] for a in mf.acks])))  # fmt: skip
    rows.append(("modes in GUIDED / after the pilot's change",
                 f"{ma.modes_in_guided} / {ma.modes_after_gcs}",
                 f"{mf.modes_in_guided} / {mf.modes_after_gcs}"))  # fmt: skip
    rows.append(("pilot's change seen in the companion's HEARTBEAT after",
                 f"{ma.gcs_mode_seen_after_s:.3f} s",
                 f"{mf.gcs_mode_seen_after_s:.3f} s"))  # fmt: skip
    rows.append(("roll setpoints honoured before / after it",
                 f"{ma.honoured_before:.0%} / {ma.honoured_after:.0%}",
                 f"{mf.honoured_before:.0%} / {mf.honoured_after:.0%}"))  # fmt: skip
    for link in arduplane.default_rates_hz:
        a, f = arduplane.default_rates_hz[link], flight_sim.default_rates_hz.get(link, {})
        for kind in sorted(set(a) | set(f)):
            rows.append((f"default rate, {link} link: {kind}",
                         f"{a[kind]:.2f} Hz" if kind in a else "-",
                         f"{f[kind]:.2f} Hz" if kind in f else "-"))  # fmt: skip
    for kind, hz in arduplane.requested_rates_hz.items():
        rows.append((f"requested rate: {kind}", f"{hz:.2f} Hz",
                     f"{flight_sim.requested_rates_hz.get(kind, math.nan):.2f} Hz"))  # fmt: skip
    out = [f"| {a} | {b} | {c} |" for a, b, c in rows]
    out.insert(1, "|---|---|---|")
    return "\n".join(out)


if __name__ == "__main__":
    from tests.conformance.harness import play_flight_sim

    print(table(figures(load_fixture()), figures(play_flight_sim())))
