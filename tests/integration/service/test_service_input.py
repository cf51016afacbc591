"""Hostile telemetry through the service's message handling, over real UDP on loopback.

Two aircraft (a real socket speaking for system ids 1 and 2, messages packed by pymavlink) fly
level towards a waypoint and feed a GuidanceService through its udpin MavLinks; a second socket
sends garbage. Implausible values, non-finite floats, garbage bytes and broken frames are sent
between good telemetry: each must be dropped and counted where it belongs, the service must
never raise, and every datagram it sends back (captured on both sockets and parsed by
pymavlink) must carry finite floats only.
"""

from __future__ import annotations

import math
import os
import socket
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.adapters import make_adapter
from swarm_guidance.service.link import MavLinks
from swarm_guidance.service.service import GuidanceService, ServiceConfig

pytestmark = pytest.mark.timeout(120)

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"
ORIGIN = (-35.363261, 149.165230, 584.0)
LAT0, LON0 = round(ORIGIN[0] * 1e7), round(ORIGIN[1] * 1e7)
DEG_N = 1.0 / 111_000.0  # degrees of latitude per metre north, near enough for placing aircraft
IDS = (1, 2)
#: (MAV_AUTOPILOT, custom mode) of an aircraft in the mode the adapter commands
IN_CONTROL = {"ardupilot": (3, 15), "px4": (12, 6 << 16)}  # ArduPlane GUIDED, PX4 OFFBOARD
STEP_S = 0.05  # the service clock per round of telemetry
WAIT_S = 5.0  # the longest a datagram on loopback may take to be read


@dataclass
class Flight:
    """Where aircraft ``sid`` is at service time t: level at 100 m, north at 15 m/s."""

    sid: int
    east_m: float

    def position(self, t: float) -> tuple[int, int, int]:
        north = -200.0 + 15.0 * t
        lat = LAT0 + round(north * DEG_N * 1e7)
        lon = LON0 + round(self.east_m * DEG_N / math.cos(math.radians(ORIGIN[0])) * 1e7)
        return lat, lon, round((ORIGIN[2] + 100.0) * 1e3)


@dataclass
class Sky:
    """The aircraft's side of the link: one socket for the telemetry, one for garbage."""

    service_addr: tuple[str, int]
    flights: dict[int, Flight]
    autopilot_mode: tuple[int, int]
    mav: dict[int, Any] = field(default_factory=dict)
    socks: list[socket.socket] = field(default_factory=list)
    sent_floats: int = 0  # float fields of the service's messages checked so far
    sent_types: Counter[str] = field(default_factory=Counter)

    def __post_init__(self) -> None:
        for _ in range(2):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            self.socks.append(s)
        self.mav = {sid: mavlink2.MAVLink(None, srcSystem=sid, srcComponent=1) for sid in IDS}
        self.mav[77] = mavlink2.MAVLink(None, srcSystem=77, srcComponent=1)  # not of the swarm

    def pack(self, sid: int, msg: Any) -> bytes:
        return bytes(msg.pack(self.mav[sid]))

    def send(self, data: bytes, garbage: bool = False) -> None:
        self.socks[1 if garbage else 0].sendto(data, self.service_addr)

    def telemetry(self, t: float) -> None:
        """One datagram per aircraft: HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD."""
        for sid, f in self.flights.items():
            m = self.mav[sid]
            lat, lon, alt = f.position(t)
            boot = round(t * 1000)
            self.send(b"".join(self.pack(sid, x) for x in (
                m.heartbeat_encode(1, self.autopilot_mode[0], 1 | 128,
                                   self.autopilot_mode[1], 4),
                m.global_position_int_encode(boot, lat, lon, alt, 100_000, 1500, 0, 0, 0),
                m.attitude_encode(boot, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                m.vfr_hud_encode(15.0, 15.0, 0, 50, 100.0, 0.0),
            )))  # fmt: skip

    def check_what_came_back(self) -> None:
        """Parse every datagram the service sent; every float field must be finite."""
        for s in self.socks:
            while True:
                try:
                    data = s.recv(65535)
                except BlockingIOError:
                    break
                parser = mavlink2.MAVLink(None)
                parser.robust_parsing = True
                msgs = parser.parse_buffer(data) or []
                assert msgs, data.hex()
                assert parser.buf_len() == 0, data.hex()  # whole frames only
                for m in msgs:
                    assert m.get_type() != "BAD_DATA", (m.reason, data.hex())
                    self.sent_types[m.get_type()] += 1
                    for name, kind in zip(m.get_fieldnames(), m.fieldtypes, strict=True):
                        if kind not in ("float", "double"):
                            continue
                        v = getattr(m, name)
                        for x in v if isinstance(v, list) else [v]:
                            assert math.isfinite(x), (m.get_type(), name, v)
                            self.sent_floats += 1

    def close(self) -> None:
        for s in self.socks:
            s.close()


@dataclass
class Rig:
    service: GuidanceService
    links: MavLinks
    sky: Sky
    clock: list[float]

    def counts(self) -> dict[str, int]:
        """Every count of dropped or rejected input, flat."""
        out = {f"link.{k}": v for k, v in self.links.counters.dropped.items()}
        out.update({f"service.{k}": v for k, v in asdict(self.service.counters).items()
                    if k in ("unknown_system", "not_a_vehicle")})  # fmt: skip
        for sid, tr in self.service.tracks.items():
            out.update({f"{sid}.{k}": v for k, v in asdict(tr.counters).items()})
        return {k: v for k, v in out.items() if v}

    def deliver(self, hostile: bytes | None = None, garbage: bool = False) -> None:
        """Send a round of telemetry, then ``hostile``, then a marker (SYSTEM_TIME); read until
        the marker has arrived (one socket to one socket on loopback keeps the order)."""
        self.clock[0] += STEP_S
        self.sky.telemetry(self.clock[0])
        if hostile is not None:
            self.sky.send(hostile, garbage)
        marker = self.sky.mav[1].system_time_encode(0, round(self.clock[0] * 1000))
        seen = self.links.counters.received["SYSTEM_TIME"]
        self.sky.send(self.sky.pack(1, marker), garbage)
        deadline = time.monotonic() + WAIT_S
        while self.links.counters.received["SYSTEM_TIME"] == seen:
            assert time.monotonic() < deadline, "the marker never arrived"
            self.service.poll()
            time.sleep(0.0005)

    def tick(self) -> None:
        rec = self.service.tick()
        assert rec is not None
        assert rec.active.all()
        st = rec.state
        for x in (rec.a, rec.r, rec.q, st.R, st.T, st.N, st.B, st.u):
            assert np.all(np.isfinite(x))
        self.sky.check_what_came_back()


@contextmanager
def rig(autopilot: str = "ardupilot", strategy: str = "tecs") -> Iterator[Rig]:
    sc = load_scenario(THESIS / "3d-run1.toml")  # a 3D law: a, r and q all in play
    cfg = ServiceConfig(
        params=sc.params, waypoints_m=np.array([[0.0, 600.0, 120.0]]), origin=ORIGIN,
        informed=frozenset({1}), vehicles=IDS,
    )  # fmt: skip
    links = MavLinks(["udpin:127.0.0.1:0"])
    clock = [100.0]
    service = GuidanceService(cfg, links, make_adapter(autopilot, strategy), lambda: clock[0])
    sky = Sky(links.conns[0].port.getsockname(), {1: Flight(1, -20.0), 2: Flight(2, 20.0)},
              IN_CONTROL[autopilot])  # fmt: skip
    r = Rig(service, links, sky, clock)
    try:
        for _ in range(5):  # heard, fresh and flying the law before anything hostile
            r.deliver()
            r.tick()
        yield r
    finally:
        links.close()
        sky.close()


def _gpi(r: Rig, sid: int = 1, *, lat=None, lon=None, alt=None, vx=1500, vy=0, vz=0, dt=0.001):
    """A GLOBAL_POSITION_INT of ``sid`` stamped ``dt`` after the good fix of the round it is
    sent with (so it would replace that fix if taken), the given fields replaced."""
    t = r.clock[0] + STEP_S
    lat0, lon0, alt0 = r.sky.flights[sid if sid in r.sky.flights else 1].position(t)
    m = r.sky.mav[sid].global_position_int_encode(
        round((t + dt) * 1000), lat0 if lat is None else lat, lon0 if lon is None else lon,
        alt0 if alt is None else alt, 100_000, vx, vy, vz, 0)  # fmt: skip
    return r.sky.pack(sid, m)


def _attitude(r: Rig, roll=0.0, pitch=0.0, yaw=0.0) -> bytes:
    boot = round((r.clock[0] + STEP_S) * 1000) + 1
    m = r.sky.mav[1].attitude_encode(boot, roll, pitch, yaw, 0.0, 0.0, 0.0)
    return r.sky.pack(1, m)


def _vfr(r: Rig, airspeed: float) -> bytes:
    return r.sky.pack(1, r.sky.mav[1].vfr_hud_encode(airspeed, 15.0, 0, 50, 100.0, 0.0))


NAN, INF = math.nan, math.inf
# (name, datagram maker, the one count it must raise by one)
CASES = [
    ("latitude 95 deg", lambda r: _gpi(r, lat=950_000_000), "1.rejected_position"),
    ("longitude 200 deg", lambda r: _gpi(r, lon=2_000_000_000), "1.rejected_position"),
    ("altitude 50 000 m", lambda r: _gpi(r, alt=50_000_000), "1.rejected_position"),
    ("1 100 km from home", lambda r: _gpi(r, lat=LAT0 + 100_000_000), "1.rejected_position"),
    ("vx 300 m/s", lambda r: _gpi(r, vx=30_000), "1.rejected_position"),
    ("vz -327.68 m/s", lambda r: _gpi(r, vz=-32_768), "1.rejected_position"),
    ("all of vx, vy, vz 100 m/s", lambda r: _gpi(r, vx=10_000, vy=10_000, vz=10_000),
     "1.rejected_position"),
    ("a fix 0.5 s older than the last", lambda r: _gpi(r, dt=-0.5), "1.out_of_order"),
    ("airspeed NaN", lambda r: _vfr(r, NAN), "1.rejected_airspeed"),
    ("airspeed +inf", lambda r: _vfr(r, INF), "1.rejected_airspeed"),
    ("airspeed -inf", lambda r: _vfr(r, -INF), "1.rejected_airspeed"),
    ("airspeed -5 m/s", lambda r: _vfr(r, -5.0), "1.rejected_airspeed"),
    ("airspeed 1e30 m/s", lambda r: _vfr(r, 1e30), "1.rejected_airspeed"),
    ("roll NaN", lambda r: _attitude(r, roll=NAN), "1.rejected_attitude"),
    ("pitch +inf", lambda r: _attitude(r, pitch=INF), "1.rejected_attitude"),
    ("yaw -inf", lambda r: _attitude(r, yaw=-INF), "1.rejected_attitude"),
    ("roll 1e30 rad", lambda r: _attitude(r, roll=1e30), "1.rejected_attitude"),
    ("every angle NaN", lambda r: _attitude(r, NAN, NAN, NAN), "1.rejected_attitude"),
    ("a position of a system outside the swarm", lambda r: _gpi(r, 77), "service.unknown_system"),
    ("a quadrotor's HEARTBEAT",
     lambda r: r.sky.pack(2, r.sky.mav[2].heartbeat_encode(2, r.sky.autopilot_mode[0], 129,
                                                           r.sky.autopilot_mode[1], 4)),
     "service.not_a_vehicle"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("autopilot", "strategy"),
    [("ardupilot", "tecs"), ("ardupilot", "attitude"), ("px4", "attitude")],
)
def test_implausible_and_non_finite_telemetry_is_dropped_counted_and_never_sent_on(
    autopilot, strategy
):
    with rig(autopilot, strategy) as r:
        for name, make, counter in CASES:
            tr = r.service.tracks[1]
            before, fix, air, att = r.counts(), tr.fix, tr.airspeed_mps, tr.roll_rad
            r.deliver(make(r))
            after = r.counts()
            diff = {k: after.get(k, 0) - before.get(k, 0) for k in after | before}
            assert {k: v for k, v in diff.items() if v} == {counter: 1}, name
            # the last good values stand
            good_fix = r.service.tracks[1].fix
            assert good_fix is not None
            assert good_fix is not fix  # the good round before it was taken ...
            assert good_fix.vehicle_time_s == pytest.approx(r.clock[0], abs=1e-9)  # ... and kept
            assert r.service.tracks[1].airspeed_mps == air == 15.0
            assert r.service.tracks[1].roll_rad == att == 0.0
            r.tick()
        assert r.sky.sent_floats > 100  # the service did speak, and was checked
        assert r.sky.sent_types["SET_ATTITUDE_TARGET"] >= len(CASES)


def _garbage(seed: int) -> bytes:
    """Random bytes with no MAVLink start byte (0xFD, 0xFE) anywhere."""
    b = np.random.default_rng(seed).integers(0, 0xFD, 80, dtype=np.uint8)
    return bytes(b)


def _bad_crc(r: Rig) -> bytes:
    frame = bytearray(_gpi(r))
    frame[-1] ^= 0xFF
    return bytes(frame)


def test_garbage_datagrams_are_dropped_and_counted():
    with rig() as r:
        for name, data in [
            ("random bytes", _garbage(1)),
            ("more random bytes", _garbage(2)),
            ("zeros", bytes(64)),
            ("a frame with a bad checksum", _bad_crc(r)),
            ("text", b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"),
        ]:
            before = r.counts()
            r.deliver(data, garbage=True)
            after = r.counts()
            diff = {k: after.get(k, 0) - before.get(k, 0) for k in after | before}
            assert {k: v for k, v in diff.items() if v} == {"link.bad data": 1}, name
            r.tick()


def _broken_frames(r: Rig) -> list[tuple[str, bytes]]:
    good = _gpi(r)
    longer = bytearray(good)
    longer[1] += 20  # the length byte claims 20 bytes more than the datagram holds
    return [
        ("a frame cut after 20 bytes", good[:20]),
        ("a frame cut inside its header", good[:6]),
        ("a length byte beyond the datagram", bytes(longer)),
        ("the MAVLink 2 start byte then garbage", b"\xfd" + _garbage(3)[:60]),
    ]


def test_broken_frames_are_dropped_counted_and_never_swallow_the_next_datagram():
    with rig() as r:
        for name, data in _broken_frames(r):
            before = r.counts()
            r.deliver(data, garbage=True)  # the marker right after it must be read
            after = r.counts()
            diff = {k: after.get(k, 0) - before.get(k, 0) for k in after | before}
            assert {k: v for k, v in diff.items() if v} == {"link.truncated frame": 1}, name
            r.tick()
            # and the aircraft's next round is taken whole
            fix = r.service.tracks[1].fix
            assert fix is not None
            assert fix.vehicle_time_s == pytest.approx(r.clock[0], abs=1e-9), name


def test_a_fix_stamped_far_ahead_does_not_lock_the_vehicle_out():
    """A plausible fix whose time_boot_ms is 11.6 days ahead (a forged or corrupted stamp)
    must not make every later fix of that vehicle look out of order for ever."""
    with rig() as r:
        r.deliver(_gpi(r, dt=1e6))
        r.tick()
        for _ in range(3):
            r.deliver()
            r.tick()
        fix = r.service.tracks[1].fix
        assert fix is not None
        assert fix.vehicle_time_s == pytest.approx(r.clock[0], abs=1e-9)
        rec = r.service.last_record
        assert rec is not None
        assert rec.link_age_s[0] == pytest.approx(0.0, abs=1e-9)


def test_lambda2_and_v_are_computed_after_the_setpoints_are_out():
    """λ2 and V are only recorded: the tick sends every vehicle's setpoints first. When the
    service computes them, the aircraft's socket already holds this tick's setpoints; the
    record carries the values computed then, and their time is part of compute_s."""
    with rig() as r:
        fns = r.service._fns
        seen: dict[str, list[Counter[str]]] = {"lambda2": [], "energy": []}

        def waiting() -> Counter[str]:
            kinds: Counter[str] = Counter()
            while True:
                try:
                    data = r.sky.socks[0].recv(65535)
                except BlockingIOError:
                    return kinds
                parser = mavlink2.MAVLink(None)
                kinds.update(m.get_type() for m in parser.parse_buffer(data) or [])

        values: dict[str, float] = {}

        def lambda2(*args: Any, **kw: Any) -> float:
            seen["lambda2"].append(waiting())
            values["lambda2"] = fns.lambda2(*args, **kw)
            return values["lambda2"]

        def energy(*args: Any, **kw: Any) -> Any:
            seen["energy"].append(waiting())
            e = fns.energy(*args, **kw)
            values["V"] = e.V
            return e

        r.service._fns = replace(fns, lambda2=lambda2, energy=energy)
        r.deliver()
        rec = r.service.tick()
        assert rec is not None
        assert len(seen["lambda2"]) == 1
        assert len(seen["energy"]) == 1
        setpoints = seen["lambda2"][0]
        assert setpoints["SET_POSITION_TARGET_GLOBAL_INT"] + setpoints["SET_ATTITUDE_TARGET"] > 0
        assert rec.lambda2 == values["lambda2"]
        assert values["V"] == rec.V
        assert rec.diagnostics_s > 0.0  # their time, part of the tick's computation
