"""End to end: MAVProxy (from PyPI, non-interactive) flies a running ``flight-sim``."""

from __future__ import annotations

import itertools
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.integration.flight_sim.mavclient import free_base_port, mavutil

pytestmark = pytest.mark.timeout(180)

#: Position fixes of aircraft 1 the test wants in MAVProxy's log (the checks below need > 50).
_FIXES_WANTED = 80

BIN = Path(sys.executable).parent

#: MAVProxy's lines for the two commands being accepted.
_ANSWERS = ("DO_SET_MODE: ACCEPTED", "COMPONENT_ARM_DISARM: ACCEPTED")


def _mavproxy() -> list[str]:
    exe = BIN / "mavproxy.py"
    if not exe.exists():
        pytest.fail("mavproxy.py is not installed (it is a dev dependency)")
    return [sys.executable, str(exe)]


def _fixes_logged(tlog: Path) -> int:
    """GLOBAL_POSITION_INT of system 1 in MAVProxy's log so far (it may end mid-record)."""
    if not tlog.exists():
        return 0
    n = 0
    try:
        log = mavutil.mavlink_connection(str(tlog))
        while (m := log.recv_match(type="GLOBAL_POSITION_INT")) is not None:
            n += m.get_srcSystem() == 1
    except Exception:  # a record still being written
        pass
    return n


def test_mavproxy_switches_mode_arms_and_reads_a_position_that_moves_as_predicted(
    tmp_path: Path,
) -> None:
    port = free_base_port(2)
    sim = subprocess.Popen(
        [sys.executable, "-m", "flight_sim.cli", "--count", "2", "--speedup", "2",
         "--base-port", str(port), "--disarmed", "--quiet", "--duration", "120"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=Path(__file__).resolve().parents[3],
    )  # fmt: skip
    try:
        assert sim.stdout is not None
        banner = sim.stdout.readline()
        assert "flight-sim: 2 x x8" in banner, banner
        proxy = subprocess.Popen(
            [*_mavproxy(), "--master", f"udpout:127.0.0.1:{port}", "--non-interactive",
             "--cmd", "mode GUIDED; arm throttle"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
            env={**os.environ, "HOME": str(tmp_path), "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        # MAVProxy takes seconds to start, more on a loaded machine: wait for both commands'
        # answers (at most 60 s), then at least 10 s of flight in GUIDED, and on until its log
        # holds enough fixes (at most 60 s more: on a loaded machine flight-sim falls behind
        # its speed-up and MAVProxy behind its log).
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(proxy.stdout or ()), daemon=True)
        reader.start()
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not all(
            any(a in line for line in list(lines)) for a in _ANSWERS
        ):
            time.sleep(0.2)
        time.sleep(10.0)
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and _fixes_logged(tmp_path / "mav.tlog") < _FIXES_WANTED:
            time.sleep(1.0)
        proxy.send_signal(signal.SIGINT)
        try:
            proxy.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proxy.kill()
            proxy.wait()
        reader.join(timeout=5)
        out = "".join(lines)
        assert "DO_SET_MODE: ACCEPTED" in out, out
        # flight-sim started disarmed: only MAVProxy's command armed it.
        assert "COMPONENT_ARM_DISARM: ACCEPTED" in out, out
        assert sim.poll() is None, "flight-sim died"
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=15)
        except subprocess.TimeoutExpired:
            sim.kill()

    # What MAVProxy received, from its own telemetry log.
    log = mavutil.mavlink_connection(str(tmp_path / "mav.tlog"))
    beats, fixes, huds = [], [], []
    while (m := log.recv_match(type=["HEARTBEAT", "GLOBAL_POSITION_INT", "VFR_HUD"])) is not None:
        if m.get_srcSystem() != 1:
            continue
        {"HEARTBEAT": beats, "GLOBAL_POSITION_INT": fixes, "VFR_HUD": huds}[m.get_type()].append(m)
    assert beats
    assert beats[-1].custom_mode == 15
    assert beats[-1].base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert huds[-1].throttle > 0
    assert len(fixes) > 50
    # Each fix moves by the velocity it reports: dead reckoning one fix to the next.
    lat0 = math.radians(fixes[0].lat / 1e7)
    m_per_deg = 111_320.0
    errors = []
    for a, b in itertools.pairwise(fixes):
        dt = (b.time_boot_ms - a.time_boot_ms) / 1000.0
        if not 0 < dt <= 0.5:
            continue
        dn = (b.lat - a.lat) / 1e7 * m_per_deg
        de = (b.lon - a.lon) / 1e7 * m_per_deg * math.cos(lat0)
        vn, ve = (a.vx + b.vx) / 200.0, (a.vy + b.vy) / 200.0
        errors.append(math.hypot(dn - vn * dt, de - ve * dt))
        assert 8.0 <= math.hypot(vn, ve) <= 14.0  # it flies at its cruise speed
    assert len(errors) > 40
    assert max(errors) < 0.5
    # Once armed in GUIDED it holds the guided point's altitude.
    assert abs(fixes[-1].relative_alt / 1000.0 - 100.0) < 8.0
