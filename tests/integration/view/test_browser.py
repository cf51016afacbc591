"""The view in a real browser: headless Chromium (Debian's chromium) loads the page of a
6-aircraft `fly --view` and of a recorded run, and the page reports what it drew: every
aircraft, the sensing graph's edges, the waypoints, and updates that keep arriving."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm_guidance.runner import run, write
from swarm_guidance.scenario import load_scenario
from swarm_guidance.view.recorded import RecordedRun
from swarm_guidance.view.server import ViewServer
from tests.integration.view.chromium import Browser, chromium_path

ROOT = Path(__file__).resolve().parents[3]
SCENARIO = ROOT / "scenarios" / "thesis" / "2d-run1.toml"

pytestmark = pytest.mark.skipif(chromium_path() is None,
                                reason="chromium is not installed (make test installs it)")


#: Pixels of the plan view in the informed, follower and (blended) edge colours.
PIXELS = """(() => {
  const c = document.getElementById('plan'), d = c.getContext('2d')
    .getImageData(0, 0, c.width, c.height).data;
  let informed = 0, follower = 0, edge = 0;
  for (let i = 0; i < d.length; i += 4) {
    const r = d[i], g = d[i + 1], b = d[i + 2];
    if (r === 214 && g === 39 && b === 40) informed++;
    else if (r === 31 && g === 119 && b === 180) follower++;
    else if (g > r + 40 && g > b + 40) edge++;
  }
  return {informed, follower, edge};
})()"""


def _updates(d: dict[str, str]) -> int:
    return int(d.get("updates", "0"))


def test_live_page_of_a_six_aircraft_fly(tmp_path):
    cmd = [sys.executable, "-m", "swarm_guidance", "fly", str(SCENARIO), "--out",
           str(tmp_path / "fly"), "--duration", "30", "--real-time", "--quiet", "--no-figures",
           "--base-port", "43760", "--view", "127.0.0.1:0"]  # fmt: skip
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = None
        deadline = time.monotonic() + 60
        for line in p.stdout:  # type: ignore[union-attr]
            if line.startswith("view: "):
                url = line.split()[1]
                break
            assert time.monotonic() < deadline
        assert url is not None, "fly did not say where its view is"
        with Browser() as b:
            b.goto(url)
            first = b.wait_for(lambda d: _updates(d) >= 3, 20)
            assert first["kind"] == "live"
            t0 = time.monotonic()
            later = b.wait_for(lambda d: _updates(d) >= _updates(first) + 10, 10)
            rate = (_updates(later) - _updates(first)) / (time.monotonic() - t0)
            assert later["aircraft"] == "6"
            assert int(later["edges"]) >= 5
            assert later["waypoints"] == "2"
            assert float(later["t"]) > float(first["t"])  # the swarm moves on
            assert rate >= 5.0, rate
            # and on the canvas itself: informed red, follower blue, the graph's green
            px = b.evaluate(PIXELS)
            assert px["informed"] > 20
            assert px["follower"] > 40
            assert px["edge"] > 20
            rows = b.evaluate("document.querySelectorAll('#vehicles tbody tr').length")
            assert rows == 6
            assert "GUIDED" in b.evaluate("document.getElementById('vehicles').textContent")
    finally:
        p.terminate()
        p.wait(timeout=30)


def test_recorded_page_plays(tmp_path):
    write(run(load_scenario(SCENARIO), duration=4.0, engine="reference"), tmp_path,
          figures=False)  # fmt: skip
    view = ViewServer(run=RecordedRun.load(tmp_path))
    try:
        with Browser() as b:
            b.goto(view.url + "?play")
            d = b.wait_for(lambda d: _updates(d) >= 5 and float(d.get("t", "0")) > 0, 15)
            assert d["kind"] == "recorded"
            assert d["playing"] == "1"
            assert d["aircraft"] == "6"
            assert d["edges"] == "15"
            assert not b.evaluate("document.getElementById('player').hidden")
            # the slider shows any sample: the last one
            b.evaluate("(() => { const s = document.getElementById('slider');"
                       " s.value = s.max; s.dispatchEvent(new Event('input')); })()")
            end = b.wait_for(lambda d: d.get("playing") == "0" and float(d["t"]) >= 3.9, 10)
            assert end["aircraft"] == "6"
    finally:
        view.close()
