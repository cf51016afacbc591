"""`swarm-guidance serve` against a running `flight-sim`, both as a user starts them."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
BIN = Path(sys.executable).parent


def _reader(proc, lines):
    for line in proc.stdout:
        lines.append((time.monotonic(), line))


def _wait_for(cond, timeout_s: float, what: str, lines) -> None:
    """Poll ``cond()`` until it holds; fail after ``timeout_s`` showing the last lines."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            tail = "".join(line for _, line in list(lines)[-8:])
            raise AssertionError(f"timed out waiting for {what}:\n{tail}")
        time.sleep(0.05)


def _flight_sim(base: int, count: int, speedup: str, status_s: str, duration_s: str):
    """flight-sim with ``count`` aircraft circling one ring, its output lines collected; the
    ``--connect`` options of a service for them."""
    sim = subprocess.Popen(
        [str(BIN / "flight-sim"), "--count", str(count), "--base-port", str(base), "--speedup",
         speedup, "--ring-counts", str(count), "--ring-radii", "60", "--ring-altitudes", "100",
         "--home=-35.363261,149.165230,584", "--status-interval", status_s, "--duration",
         duration_s],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    lines: list = []
    threading.Thread(target=_reader, args=(sim, lines), daemon=True).start()
    connects = [a for i in range(count)
                for a in ("--connect", f"udpout:127.0.0.1:{base + 10 * i}")]  # fmt: skip
    return sim, lines, connects


def test_serve_takes_control_flies_and_hands_back_on_ctrl_c(tmp_path):
    sim, sim_lines, connects = _flight_sim(26760, 3, "1", "0.5", "120")
    out = tmp_path / "serve"
    serve = None
    try:
        _wait_for(lambda: any("LOITER" in line for _, line in sim_lines), 30, "flight-sim",
                  sim_lines)  # fmt: skip
        serve = subprocess.Popen(
            [str(BIN / "swarm-guidance"), "serve", "--mission",
             "scenarios/missions/thesis-2d.plan", "--scenario", "scenarios/thesis/2d-run1.toml",
             "--informed", "1", "--vehicles", "1-3", "--take-control", "--out", str(out),
             *connects],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        serve_lines: list = []
        threading.Thread(target=_reader, args=(serve, serve_lines), daemon=True).start()
        # the law is compiled before any vehicle is taken, however cold the cache
        _wait_for(lambda: any("serving" in line for _, line in serve_lines), 90, "serving",
                  serve_lines)  # fmt: skip
        t_serving = time.monotonic()
        _wait_for(lambda: any(line.count("GUIDED") == 3 for t, line in sim_lines
                              if t > t_serving), 20, "three aircraft in GUIDED", sim_lines)
        _wait_for(lambda: any("commanded 3" in line for _, line in serve_lines), 20,
                  "three vehicles commanded", serve_lines)  # fmt: skip
        t_guided = time.monotonic()
        _wait_for(lambda: time.monotonic() > t_guided + 3.0 or serve.poll() is not None, 10,
                  "a few seconds of guidance", serve_lines)  # fmt: skip
        status = "".join(line for _, line in serve_lines)
        assert "waypoint 1" in status  # the live status table ...
        assert " yes" in status  # ... shows the vehicles commanded
        assert "taken" in status  # ... and the events
        t_stop = time.monotonic()
        serve.send_signal(signal.SIGINT)
        assert serve.wait(timeout=30) == 0
        text = "".join(line for _, line in serve_lines)
        assert "released (confirmed): [1, 2, 3]" in text, text[-2000:]
        assert "run summary:" in text
        _wait_for(lambda: any(line.count("LOITER") == 3 for t, line in sim_lines
                              if t > t_stop), 10, "three aircraft back in LOITER", sim_lines)
        crit = json.loads((out / "criteria.json").read_text())
        assert crit["criteria"][0]["passed"]  # no collision
        assert crit["release"]["released"] == [1, 2, 3]
        z = np.load(out / "trajectory.npz")
        assert z["R"].shape[1] == 3
        assert z["t"][-1] > 2.0
        assert (out / "service.tlog").stat().st_size > 10_000
        fl = np.load(out / "flown.npz")
        assert (fl["control"][-1] == "commanded").all()  # per vehicle, and why
        assert fl["why"].shape == fl["control"].shape
        kinds = [json.loads(x)["kind"] for x in (out / "events.jsonl").read_text().splitlines()]
        assert kinds.count("taken") == 3
        assert kinds.count("released") == 3
    finally:
        for p in (serve, sim):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=10)


def test_a_bad_mission_file_exits_1_naming_the_file(tmp_path):
    bad = tmp_path / "bad.plan"
    bad.write_text('{"fileType": "Plan", "mission": {"items": [}}')
    done = subprocess.run(
        [str(BIN / "swarm-guidance"), "serve", "--mission", str(bad), "--informed", "1",
         "--connect", "udpout:127.0.0.1:9"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 1, done.stderr
    assert "bad.plan" in done.stderr


def test_serve_follows_the_vehicles_time_when_they_run_four_times_faster(tmp_path):
    sim, sim_lines, connects = _flight_sim(27760, 2, "4", "2", "400")
    out = tmp_path / "serve"
    serve = None
    try:
        _wait_for(lambda: any("LOITER" in line for _, line in sim_lines), 30, "flight-sim",
                  sim_lines)  # fmt: skip
        serve = subprocess.Popen(
            [str(BIN / "swarm-guidance"), "serve", "--mission",
             "scenarios/missions/thesis-2d.plan", "--scenario", "scenarios/thesis/2d-run1.toml",
             "--informed", "1", "--vehicles", "1-2", "--take-control", "--clock", "vehicles",
             "--duration", "40", "--out", str(out), *connects],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        serve_lines: list = []
        threading.Thread(target=_reader, args=(serve, serve_lines), daemon=True).start()
        assert serve.wait(timeout=120) == 0
        text = "".join(line for _, line in serve_lines)
        assert "following the vehicles' time at 4.0" in text, text[-1500:]
        z = np.load(out / "flown.npz")
        hz = z["input_hz"][len(z["input_hz"]) // 2 :]
        # 25 Hz asked, in the vehicles' seconds (on the wall clock it would read 100 Hz)
        assert 15.0 < float(np.median(hz)) < 35.0, np.median(hz)
        assert z["commanded"][-20:].all()
        st = z["service_time_s"]
        assert st[-1] - st[0] > 30.0  # 40 s of the vehicles' time, about 10 s of wall time
    finally:
        for p in (serve, sim):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=10)


def _udp_port_free(port: int) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def test_the_law_is_compiled_before_any_link_is_opened(monkeypatch, capsys):
    """A cold cache costs 10-20 s of compiling: were a listening link open by then, an
    autopilot streaming to it would leave the first tick a backlog of stale telemetry. While
    the law compiles, the port of serve's listening link is still free; once it runs, serve
    holds it (the probe binds without SO_REUSEADDR, so it cannot share the link's port)."""
    from swarm_guidance.cli import main
    from swarm_guidance.service import cli as service_cli
    from swarm_guidance.service.service import GuidanceService

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    free_while_compiling: list[bool] = []
    held_while_serving: list[bool] = []
    real_warm_up = service_cli.warm_up
    real_tick = GuidanceService.tick

    def warm_up(config):
        free_while_compiling.append(_udp_port_free(port))
        return real_warm_up(config)

    def tick(self):
        if not held_while_serving:
            held_while_serving.append(not _udp_port_free(port))
        return real_tick(self)

    monkeypatch.setattr(service_cli, "warm_up", warm_up)
    monkeypatch.setattr(GuidanceService, "tick", tick)
    monkeypatch.setattr(signal, "signal", lambda *a: None)  # serve's handlers stay out of pytest
    rc = main(["serve", "--mission", str(ROOT / "scenarios/missions/thesis-2d.plan"),
               "--scenario", str(ROOT / "scenarios/thesis/2d-run1.toml"),
               "--informed", "1", "--connect", f"udpin:127.0.0.1:{port}", "--duration", "0.3",
               "--quiet"])
    assert rc == 0
    assert free_while_compiling == [True]
    assert held_while_serving == [True]
    out = capsys.readouterr().out
    assert "compiling the control law before any link is opened" in out
    # nobody was ever heard: the heartbeats had nowhere to go, which is not bad input
    assert "dropped input: 0 bad" in out
    assert "no peer yet" in out.split("messages not sent:")[1]


def test_a_mission_from_a_vehicle_replaces_the_stand_in_waypoint_of_the_warm_up(monkeypatch):
    """With --mission-from-vehicle the law is compiled on a stand-in waypoint before the link
    opens; the service must then fly the downloaded mission, in its frame, not the stand-in.
    The download itself (tested in test_mission_from_vehicle.py) is replaced by a known
    mission; the link is real (udpin on loopback)."""
    from swarm_guidance.cli import main
    from swarm_guidance.service import cli as service_cli
    from swarm_guidance.service.service import GuidanceService

    mission = np.array([[400.0, -250.0, 120.0], [900.0, 300.0, 150.0]])
    origin = (-35.363261, 149.165230, 584.0)
    seen: dict = {}

    def download(links, sysid):
        seen["download_after_warm_up"] = "warm_up" in seen
        return mission.copy(), origin

    real_warm_up, real_init = service_cli.warm_up, GuidanceService.__init__

    def warm_up(config):
        seen["warm_up"] = np.array(config.waypoints_m)
        return real_warm_up(config)

    def init(self, config, *a, **k):
        seen["config"] = config
        real_init(self, config, *a, **k)

    monkeypatch.setattr(service_cli, "_mission_from_vehicle", download)
    monkeypatch.setattr(service_cli, "warm_up", warm_up)
    monkeypatch.setattr(GuidanceService, "__init__", init)
    monkeypatch.setattr(signal, "signal", lambda *a: None)
    rc = main(["serve", "--mission-from-vehicle", "1", "--informed", "1",
               "--scenario", str(ROOT / "scenarios/thesis/2d-run1.toml"),
               "--connect", "udpin:127.0.0.1:0", "--duration", "0.3", "--quiet"])  # fmt: skip
    assert rc == 0
    assert seen["download_after_warm_up"]
    assert not np.array_equal(seen["warm_up"], mission)  # the stand-in
    assert np.array_equal(seen["config"].waypoints_m, mission)
    assert tuple(seen["config"].origin) == origin
