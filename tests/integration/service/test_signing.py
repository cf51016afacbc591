"""MAVLink 2 signing between the guidance service and its aircraft, over real UDP on loopback.

In process: a GuidanceService on a MavLinks opened with a key, fed by a real socket whose frames
pymavlink signs (with the key, another key, or none), and replays of captured datagrams. Then
`swarm-guidance serve --signing-key FILE` against `flight-sim --signing-key PASSPHRASE`, both
as a user starts them.
"""

from __future__ import annotations

import hashlib
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarm_guidance.params import ControllerParams
from swarm_guidance.service.adapters import make_adapter
from swarm_guidance.service.link import MavLinks
from swarm_guidance.service.service import GuidanceService, ServiceConfig
from tests.integration.flight_sim.mavclient import free_base_port

pytestmark = pytest.mark.timeout(180)

ROOT = Path(__file__).resolve().parents[3]
BIN = Path(sys.executable).parent
PASSPHRASE = "swarm over the hills"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()  # as MAVProxy's `signing setup` derives it
WRONG = hashlib.sha256(b"swarm over the dales").digest()
ORIGIN = (-35.363261, 149.165230, 584.0)
LAT0, LON0 = round(ORIGIN[0] * 1e7), round(ORIGIN[1] * 1e7)
SIGNING_EPOCH = 1420070400  # MAVLink 2 signing timestamps: 10 us units since 2015-01-01
MARKER = 250  # a system id of its own for the marker message
WAIT_S = 5.0


def signer(sysid: int, key: bytes | None, *, link_id: int = 0, ahead_s: float = 0.0) -> Any:
    """A pymavlink encoder for ``sysid`` that signs with ``key`` (None: unsigned), its
    timestamp ``ahead_s`` ahead of the wall clock."""
    m = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.link_id = link_id
        m.signing.timestamp = int((time.time() + ahead_s - SIGNING_EPOCH) * 1e5)
    return m


def telemetry(m: Any, t: float) -> bytes:
    """One round of aircraft ``m``'s telemetry at vehicle time t, level at 100 m, north."""
    boot = round(t * 1000)
    lat = LAT0 + round(15.0 * t / 111_000.0 * 1e7)
    msgs = [
        m.heartbeat_encode(1, 3, 1 | 128, 15, 4),  # ArduPlane GUIDED, armed
        m.global_position_int_encode(
            boot, lat, LON0, round((ORIGIN[2] + 100) * 1e3), 100_000, 1500, 0, 0, 0
        ),
        m.attitude_encode(boot, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        m.vfr_hud_encode(15.0, 15.0, 0, 50, 100.0, 0.0),
    ]
    return b"".join(bytes(x.pack(m)) for x in msgs)


FRAMES = 4  # frames in one round of telemetry


@dataclass
class Rig:
    service: GuidanceService
    links: MavLinks
    sock: socket.socket
    addrs: list[tuple[str, int]]
    marker: Any

    def send(self, data: bytes, link: int = 0) -> None:
        """Send a datagram to link ``link``, then a correctly signed marker, and read until the
        marker has arrived (one socket to one socket on loopback keeps the order)."""
        self.sock.sendto(data, self.addrs[link])
        seen = self.links.counters.received["SYSTEM_TIME"]
        stamp = self.marker.system_time_encode(0, 0)
        self.sock.sendto(bytes(stamp.pack(self.marker)), self.addrs[link])
        deadline = time.monotonic() + WAIT_S
        while self.links.counters.received["SYSTEM_TIME"] == seen:
            assert time.monotonic() < deadline, "the marker never arrived"
            self.service.poll()
            time.sleep(0.0005)

    @property
    def bad_signatures(self) -> int:
        return self.links.counters.dropped["bad signature"]


@contextmanager
def rig(n_links: int = 1) -> Iterator[Rig]:
    links = MavLinks(["udpin:127.0.0.1:0"] * n_links, signing_key=KEY)
    cfg = ServiceConfig(params=ControllerParams(), waypoints_m=np.array([[0.0, 600.0, 100.0]]),
                        origin=ORIGIN, informed=frozenset({1}), vehicles=(1, 2))  # fmt: skip
    service = GuidanceService(cfg, links, make_adapter("ardupilot", "tecs"), time.monotonic)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    addrs = [c.port.getsockname() for c in links.conns]
    try:
        yield Rig(service, links, sock, addrs, signer(MARKER, KEY))
    finally:
        links.close()
        sock.close()


def test_telemetry_signed_with_a_wrong_key_or_unsigned_is_dropped_and_never_reaches_the_tracks():
    with rig() as r:
        forged, unsigned = signer(1, WRONG), signer(2, None)
        for k in range(5):
            for m in (forged, unsigned):
                before = r.bad_signatures
                r.send(telemetry(m, 10.0 + 0.1 * k))
                assert r.bad_signatures == before + FRAMES  # each frame dropped and counted
        assert r.service.tick() is None  # nothing heard
        assert r.service.tracks == {}
        assert set(r.links.route) == {MARKER}
        assert set(r.links.counters.received) == {"SYSTEM_TIME"}
        assert r.links.counters.bad_total == r.bad_signatures == 10 * FRAMES
        # the very same telemetry signed with the key is taken
        good = {1: signer(1, KEY), 2: signer(2, KEY)}
        for sid, m in good.items():
            r.send(telemetry(m, 11.0))
            assert r.service.tracks[sid].fix is not None
        assert r.bad_signatures == 10 * FRAMES


def test_a_replayed_signed_datagram_is_dropped_and_counted():
    with rig() as r:
        m = signer(1, KEY)
        first = telemetry(m, 10.0)
        r.send(first)
        fix = r.service.tracks[1].fix
        assert fix is not None
        received = sum(r.links.counters.received.values())
        r.send(first)  # byte for byte again: its signing timestamps are not new
        assert r.bad_signatures == FRAMES
        assert r.service.tracks[1].fix is fix  # not taken again
        assert sum(r.links.counters.received.values()) == received + 1  # the marker only
        second = telemetry(m, 10.1)
        r.send(second)
        assert r.service.tracks[1].fix.vehicle_time_s == pytest.approx(10.1)
        for old in (first, second):
            r.send(old)
            assert r.service.tracks[1].fix.vehicle_time_s == pytest.approx(10.1)
        assert r.bad_signatures == 3 * FRAMES


def test_a_datagram_replayed_into_another_link_of_the_network_is_dropped():
    """One network, one record of signing streams: a frame taken on one link is no newer on
    another, and a replay there must not move the vehicle's route to the replayer."""
    with rig(n_links=2) as r:
        captured = telemetry(signer(1, KEY), 10.0)
        r.send(captured, link=0)
        assert r.links.route[1] == 0
        r.send(captured, link=1)  # recorded on one radio, played back on the other
        assert r.bad_signatures == FRAMES
        assert r.links.route[1] == 0


def test_a_forged_frame_from_the_future_does_not_lock_the_vehicle_out():
    """A frame with a bad signature must leave its stream's timestamp alone: one claiming to
    be an hour ahead would otherwise make the vehicle's genuine frames look old."""
    with rig() as r:
        genuine = signer(1, KEY)
        r.send(telemetry(genuine, 10.0))
        forger = signer(1, WRONG, ahead_s=3600.0)  # the vehicle's stream, an hour ahead
        r.send(telemetry(forger, 10.05))
        assert r.bad_signatures == FRAMES
        r.send(telemetry(genuine, 10.1))
        assert r.bad_signatures == FRAMES
        assert r.service.tracks[1].fix.vehicle_time_s == pytest.approx(10.1)


# ---------------------------------------------------------------- the two commands, signed


def _reader(proc: subprocess.Popen, lines: list[tuple[float, str]]) -> None:
    assert proc.stdout is not None
    for line in proc.stdout:
        lines.append((time.monotonic(), line))


def _wait_for(cond: Callable[[], bool], timeout_s: float, what: str, lines: list) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            tail = "".join(line for _, line in list(lines)[-10:])
            raise AssertionError(f"timed out waiting for {what}:\n{tail}")
        time.sleep(0.05)


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@contextmanager
def _running(args: list[str]) -> Iterator[tuple[subprocess.Popen, list[tuple[float, str]]]]:
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)  # fmt: skip
    lines: list[tuple[float, str]] = []
    threading.Thread(target=_reader, args=(proc, lines), daemon=True).start()
    try:
        yield proc, lines
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)


def _flight_sim(base: int, *extra: str):
    return _running([
        str(BIN / "flight-sim"), "--count", "2", "--ring-counts", "2", "--ring-radii", "60",
        "--ring-altitudes", "100", "--home=-35.363261,149.165230,584", "--speedup", "1",
        "--base-port", str(base), "--signing-key", PASSPHRASE, "--status-interval", "0.5",
        "--duration", "120", *extra,
    ])  # fmt: skip


def _serve(key_file: Path, out: Path, connects: list[str]):
    return _running([
        str(BIN / "swarm-guidance"), "serve", "--mission", "scenarios/missions/thesis-2d.plan",
        "--scenario", "scenarios/thesis/2d-run1.toml", "--informed", "1", "--vehicles", "1-2",
        "--signing-key", str(key_file), "--out", str(out), "--duration", "90",
        *(a for c in connects for a in ("--connect", c)),
    ])  # fmt: skip


def _stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 0


BOTH_FRESH = re.compile(r"^t=.*\b2/2\b")  # the status table's head: both vehicles fresh


def test_serve_and_flight_sim_with_the_same_passphrase_hear_each_other(tmp_path):
    key_file = tmp_path / "key"
    key_file.write_text(PASSPHRASE + "\n")
    base = free_base_port(2)
    # udpout only: an aircraft answers only a peer whose signed message it accepted, so
    # telemetry arrives only if each side takes the other's signatures
    with _flight_sim(base) as (sim, sim_lines):
        _wait_for(lambda: any("LOITER" in s for _, s in sim_lines), 30, "flight-sim", sim_lines)
        out = tmp_path / "serve"
        connects = [f"udpout:127.0.0.1:{base + 10 * i}" for i in range(2)]
        with _serve(key_file, out, connects) as (serve, serve_lines):
            # the first tick may wait ~10 s for a cold compiled-kernel cache
            _wait_for(lambda: any(BOTH_FRESH.match(s) for _, s in serve_lines), 60,
                      "both aircraft heard", serve_lines)  # fmt: skip
            t_heard = time.monotonic()
            _wait_for(lambda: sum(t > t_heard for t, _ in sim_lines) >= 4, 10,
                      "two more seconds of flight-sim status", sim_lines)  # fmt: skip
            _stop(serve)
        assert sim.poll() is None
    text = "".join(s for _, s in sim_lines)
    assert "bad_signature" not in text, text[-2000:]
    flown = np.load(out / "flown.npz")
    active = flown["active"]
    assert active.shape[1] == 2
    assert active[-10:].all()  # fresh telemetry from both to the end
    z = np.load(out / "trajectory.npz")
    assert np.all(np.isfinite(z["R"][-10:]))
    assert abs(float(np.median(z["R"][-10:, :, 2])) - 100.0) < 15.0  # on the 100 m ring


def test_with_another_passphrase_the_service_hears_nothing(tmp_path):
    key_file = tmp_path / "key"
    key_file.write_text("swarm over the dales\n")
    base = free_base_port(2)
    port = _free_port()
    # the aircraft stream to the service's port whatever they hear (--out)
    with _flight_sim(base, "--out", f"udp:127.0.0.1:{port}") as (_sim, sim_lines):
        _wait_for(lambda: any("LOITER" in s for _, s in sim_lines), 30, "flight-sim", sim_lines)
        out = tmp_path / "serve"
        with _serve(key_file, out, [f"udpin:127.0.0.1:{port}"]) as (serve, serve_lines):
            # the service answers the aircraft's endpoints, which reject its signatures: from
            # the first rejection on, the service has their telemetry; give it three seconds
            def rejected() -> int:
                found = [re.search(r"bad_signature=(\d+)", s) for _, s in sim_lines]
                return max([int(f.group(1)) for f in found if f] or [0])

            _wait_for(lambda: rejected() > 0, 60, "flight-sim rejecting the service", sim_lines)
            t_first = time.monotonic()
            _wait_for(lambda: sum(t > t_first for t, _ in sim_lines) >= 6, 10,
                      "three more seconds of flight-sim status", sim_lines)  # fmt: skip
            assert serve.poll() is None
            _stop(serve)
    text = "".join(s for _, s in serve_lines)
    assert "waiting for vehicles" in text
    assert not any(s.startswith("t=") for _, s in serve_lines), text[-2000:]  # no status table
    assert not (out / "trajectory.npz").exists()  # nothing was ever recorded


def test_an_unsigned_message_of_an_unknown_id_is_dropped_on_a_signed_link():
    """pymavlink returns a frame of an id its dialect does not know before it looks at the
    signature: on a signed link the service judges it all the same."""
    links = MavLinks(["udpin:127.0.0.1:0"], signing_key=bytes(range(32)))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        msg_id = 0x0ABCDE
        frame = bytes((0xFD, 8, 0, 0, 0, 7, 1, msg_id & 0xFF, (msg_id >> 8) & 0xFF,
                       msg_id >> 16)) + bytes(8) + b"\x00\x00"  # fmt: skip
        tx.sendto(frame, links.conns[0].port.getsockname())
        got: list[Any] = []
        deadline = time.monotonic() + 2.0
        while not links.counters.dropped and time.monotonic() < deadline:
            got += links.poll()
            time.sleep(0.01)
        assert got == []
        assert links.counters.dropped["bad signature"] == 1
        assert 7 not in links.route
    finally:
        tx.close()
        links.close()
