"""The view's server on loopback: a live feed of 45 vehicles pushed at >= 5 frames a second
from a real GuidanceService, GET only (read-only), a recorded run by sample, the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from swarm_guidance.runner import run, write
from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.adapters import make_adapter
from swarm_guidance.service.link import MavLinks
from swarm_guidance.service.replay import TelemetryReplay
from swarm_guidance.service.service import GuidanceService, ServiceConfig
from swarm_guidance.state import SwarmState
from swarm_guidance.view.recorded import RecordedRun
from swarm_guidance.view.server import LiveFeed, ViewServer, live_meta

ROOT = Path(__file__).resolve().parents[3]
ORIGIN = (-35.363261, 149.165230, 584.0)


def _get(url: str) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def _read_events(url: str, out: list[dict], stop: threading.Event) -> None:
    with urllib.request.urlopen(url, timeout=10) as r:
        for line in r:
            if stop.is_set():
                return
            if line.startswith(b"data: "):
                out.append({"at": time.monotonic(), **json.loads(line[6:])})


@pytest.fixture
def live45():
    """A service guiding the thesis's 45 vehicles (replayed telemetry, straight flight) on a
    simulated clock, ticked at 20 Hz of wall time by a thread, with its view."""
    sc = load_scenario(ROOT / "scenarios" / "thesis" / "3d-run2.toml")
    ids = list(range(1, sc.n_agents + 1))
    config = ServiceConfig(params=sc.params, waypoints_m=sc.waypoints_m, origin=ORIGIN,
                           vehicles=tuple(ids), engine="reference",
                           informed=frozenset(int(k) + 1 for k in np.flatnonzero(sc.informed)))
    links = MavLinks(["udpin:127.0.0.1:0"])
    clock = [0.0]
    service = GuidanceService(config, links, make_adapter("ardupilot", "tecs"), lambda: clock[0])
    feed = LiveFeed(live_meta(config, "test"), config.informed, sc.params.agent.sensing_range)
    view = ViewServer(feed=feed)
    replay = TelemetryReplay(ids, ORIGIN)
    s0 = sc.initial
    stop = threading.Event()

    def fly() -> None:
        k = 0
        while not stop.is_set():
            t = k * 0.05
            st = SwarmState(s0.R + s0.T * s0.u[:, None] * t, s0.T, s0.N, s0.B, s0.u)
            clock[0] = t
            for m in replay.messages(st, t):
                service.handle(m, t)
            rec = service.tick()
            if rec is not None:
                view.publish(rec)
            k += 1
            time.sleep(0.05)

    th = threading.Thread(target=fly, daemon=True)
    th.start()
    yield view, sc
    stop.set()
    th.join(timeout=5)
    view.close()
    links.close()


def test_live_frames_of_45_vehicles_arrive_at_5_per_second_or_more(live45):
    view, sc = live45
    frames: list[dict] = []
    stop = threading.Event()
    reader = threading.Thread(target=_read_events, args=(view.url + "events", frames, stop),
                              daemon=True)  # fmt: skip
    reader.start()
    time.sleep(3.0)
    stop.set()
    assert len(frames) >= 10
    span = frames[-1]["at"] - frames[1]["at"]
    rate = (len(frames) - 2) / span
    assert rate >= 5.0, rate
    f = frames[-1]
    assert len(f["ids"]) == 45
    assert f["fresh"] == [True] * 45
    assert len(f["edges"]) > 45
    assert sum(f["informed"]) == int(sc.informed.sum())
    assert [g["seq"] for g in frames] == sorted(g["seq"] for g in frames)
    status, body = _get(view.url + "history")
    h = json.loads(body)
    assert status == 200
    assert len(h["t"]) >= len(frames) - 1
    assert len(h["trail"]["x"][-1]) == 45


def test_read_only_and_static(live45):
    view, _ = live45
    for path in ("", "static/view.js", "static/view.css", "meta"):
        status, body = _get(view.url + path)
        assert status == 200, path
        assert body, path
    assert json.loads(_get(view.url + "meta")[1])["kind"] == "live"
    assert _get(view.url + "nothing")[0] == 404
    assert _get(view.url + "frame?k=1")[0] == 404  # a live view has no samples
    for method in ("POST", "PUT", "DELETE", "PATCH"):
        for path in ("", "events", "meta", "take"):
            req = urllib.request.Request(view.url + path, data=b"take all", method=method)
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(req, timeout=5)
            assert e.value.code == 501, (method, path)  # the server has no such method


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    sc = load_scenario(ROOT / "scenarios" / "thesis" / "2d-run1.toml")
    write(run(sc, duration=3.0, engine="reference"), out, figures=False)
    return out


def test_recorded_run_by_sample(sim_dir):
    view = ViewServer(run=RecordedRun.load(sim_dir))
    try:
        meta = json.loads(_get(view.url + "meta")[1])
        assert meta["kind"] == "recorded"
        assert meta["run"] == "simulate"
        ov = json.loads(_get(view.url + "run")[1])
        assert len(ov["t"]) == meta["samples"]
        f = json.loads(_get(view.url + "frame?k=7")[1])
        assert f["k"] == 7
        assert f["t"] == ov["t"][7]
        assert len(f["edges"]) == 15
        assert _get(view.url + "frame?k=x")[0] == 400
        assert _get(view.url + "events")[0] == 404
    finally:
        view.close()


def test_view_command_serves_a_recorded_run(sim_dir):
    p = subprocess.Popen([sys.executable, "-m", "swarm_guidance", "view", str(sim_dir),
                          "--address", "127.0.0.1:0", "--duration", "20"],
                         stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        url = None
        for line in p.stdout:  # type: ignore[union-attr]
            if line.startswith("view: "):
                url = line.split()[1]
                break
        assert url is not None
        meta = json.loads(_get(url + "meta")[1])
        assert meta["ids"] == [1, 2, 3, 4, 5, 6]
        assert meta["sensing_range_m"] == 150.0
    finally:
        p.terminate()
        assert p.wait(timeout=10) == 0


def test_a_fly_folder_holds_what_the_table_shows(tmp_path):
    out = tmp_path / "fly"
    subprocess.run([sys.executable, "-m", "swarm_guidance", "fly",
                    str(ROOT / "scenarios" / "thesis" / "2d-run1.toml"), "--out", str(out),
                    "--duration", "5", "--quiet", "--no-figures", "--base-port", "46760"],
                   check=True, stdout=subprocess.DEVNULL, timeout=120)  # fmt: skip
    r = RecordedRun.load(out)
    assert r.kind == "fly"
    assert r.meta()["bank"] == "commanded"
    f = r.frame(r.n_samples - 1)
    assert f["mode"] == ["GUIDED"] * 6
    assert f["commanded"] == [True] * 6
    assert f["control"] == ["commanded"] * 6
    assert all(v is not None and 10.0 <= v <= 22.0 for v in f["airspeed_cmd_mps"])
    assert all(v is not None and abs(v) <= 35.0 for v in f["bank_deg"])
    assert len(f["edges"]) == 15


def test_what_the_tick_pays_for_the_view_is_a_publish_of_microseconds():
    feed = LiveFeed({"name": "t"}, frozenset(), None)
    try:
        times = []
        for k in range(2000):
            rec = SimpleNamespace(k=k)  # not a TickRecord: the feed counts it and goes on
            t0 = time.perf_counter()
            feed.publish(rec)
            times.append(time.perf_counter() - t0)
        assert float(np.median(times)) < 50e-6
        deadline = time.monotonic() + 5
        while feed.errors == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert feed.errors >= 1
        assert "AttributeError" in feed.last_error
        assert feed._thread.is_alive()
    finally:
        feed.close()
