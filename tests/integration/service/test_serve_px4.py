"""`serve --autopilot px4` (default strategy, an airframe file) against `flight-sim --autopilot
px4`, both started as a user starts them; and a bad airframe file refused by name."""

from __future__ import annotations

import subprocess
import threading
import time

from tests.integration.service.test_serve_cli import BIN, ROOT, _reader, _wait_for


def test_serve_with_px4s_default_strategy_takes_px4_aircraft_into_offboard_and_back(tmp_path):
    base = 27760
    sim = subprocess.Popen(
        [str(BIN / "flight-sim"), "--autopilot", "px4", "--count", "2", "--base-port", str(base),
         "--speedup", "1", "--ring-counts", "2", "--ring-radii", "60", "--ring-altitudes", "100",
         "--home=-35.363261,149.165230,584", "--status-interval", "0.5", "--duration", "120"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    sim_lines: list = []
    threading.Thread(target=_reader, args=(sim, sim_lines), daemon=True).start()
    serve = None
    try:
        _wait_for(lambda: any("AUTO.LOITER" in line for _, line in sim_lines), 30,
                  "flight-sim in AUTO.LOITER", sim_lines)  # fmt: skip
        serve = subprocess.Popen(
            [str(BIN / "swarm-guidance"), "serve", "--autopilot", "px4", "--airframe", "x8",
             "--mission", "scenarios/missions/thesis-2d.plan", "--scenario",
             "scenarios/thesis/2d-run1.toml", "--informed", "1", "--vehicles", "1-2",
             "--take-control", "--duration", "25", "--out", str(tmp_path / "serve"),
             "--connect", f"udpout:127.0.0.1:{base}", "--connect",
             f"udpout:127.0.0.1:{base + 10}"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        serve_lines: list = []
        threading.Thread(target=_reader, args=(serve, serve_lines), daemon=True).start()
        _wait_for(lambda: any("serving" in line for _, line in serve_lines), 90, "serving",
                  serve_lines)  # fmt: skip
        t0 = time.monotonic()
        _wait_for(lambda: any(line.count("OFFBOARD") == 2 for t, line in sim_lines if t > t0),
                  20, "both aircraft in OFFBOARD", sim_lines)  # fmt: skip
        assert serve.wait(timeout=60) == 0
        out = "".join(line for _, line in serve_lines)
        assert "(px4, attitude)" in out  # the default strategy follows the autopilot
        assert "released (confirmed): [1, 2]" in out
        t1 = time.monotonic()
        _wait_for(
            lambda: any(line.count("AUTO.LOITER") == 2 for t, line in sim_lines if t > t1 - 1.0),
            10,
            "both back in AUTO.LOITER",
            sim_lines,
        )
        flown = [line for _, line in sim_lines if "OFFBOARD" in line]
        alts = [float(p.split()[-1].rstrip("m")) for line in flown for p in line.split(" | ")[1:]
                if "OFFBOARD" in p]  # fmt: skip
        assert min(alts) > 90.0  # each held its altitude (100 m) under the energy controller
        assert max(alts) < 110.0
    finally:
        for p in (serve, sim):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)


def test_a_bad_airframe_file_exits_2_naming_the_file_and_the_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[attitude]\ntrim_throttle = "half"\n')
    r = subprocess.run(
        [str(BIN / "swarm-guidance"), "serve", "--autopilot", "px4", "--airframe", str(bad),
         "--mission", "scenarios/missions/thesis-2d.plan", "--informed", "1", "--connect",
         "udpout:127.0.0.1:27990"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2
    assert f"{bad}: attitude.trim_throttle: expected a finite number" in r.stderr
