"""The ``flight-sim`` command: ring start, one endpoint per aircraft, --out, status lines."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.integration.flight_sim.mavclient import free_base_port, mav

pytestmark = pytest.mark.timeout(120)


def test_cli_streams_every_aircraft_to_out_and_prints_status_lines() -> None:
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out.bind(("127.0.0.1", 0))
    out.settimeout(0.2)
    out.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    port = free_base_port(3)
    proc = subprocess.Popen(
        [sys.executable, "-m", "flight_sim.cli", "--count", "3", "--ring-counts", "1,2",
         "--ring-radii", "70,120", "--ring-altitudes", "90,110", "--speedup", "4",
         "--base-port", str(port), "--out", f"udp:127.0.0.1:{out.getsockname()[1]}",
         "--status-interval", "0.5", "--duration", "12", "--wind-speed", "2",
         "--wind-from", "270", "--turbulence", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=Path(__file__).resolve().parents[3],
    )  # fmt: skip
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    seen: dict[int, set[str]] = {}
    rel_alt: dict[int, float] = {}
    deadline = time.monotonic() + 30.0
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            try:
                data, _ = out.recvfrom(65535)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or []:
                seen.setdefault(m.get_srcSystem(), set()).add(m.get_type())
                if m.get_type() == "GLOBAL_POSITION_INT":
                    rel_alt[m.get_srcSystem()] = m.relative_alt / 1000.0
        stdout, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
        out.close()
    assert proc.returncode == 0, stdout
    assert set(seen) == {1, 2, 3}
    for types in seen.values():
        assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD"} <= types
    # Ring altitudes: aircraft 1 on the inner ring at 90 m, 2 and 3 on the outer at 110 m.
    assert rel_alt[1] == pytest.approx(90.0, abs=4.0)
    assert rel_alt[3] == pytest.approx(110.0, abs=4.0)
    status = [ln for ln in stdout.splitlines() if ln.startswith("t=")]
    assert len(status) >= 3
    assert "rtf=" in status[-1]
    assert all(f"{k}:LOITER" in status[-1] for k in (1, 2, 3))


def test_stream_rate_defaults_to_arduplanes_and_must_be_positive(capsys) -> None:
    from flight_sim import cli

    assert cli.build_parser().parse_args([]).stream_rate is None  # ArduPlane's 1 Hz each
    assert cli.build_parser().parse_args(["--stream-rate", "10"]).stream_rate == 10.0
    assert cli.main(["--stream-rate", "0"]) == 2
    assert "--stream-rate" in capsys.readouterr().err
