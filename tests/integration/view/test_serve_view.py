"""`serve --view` against a running `flight-sim`: the page's stream shows the vehicles taken
into GUIDED and commanded, at >= 5 frames a second, and the page cannot take anything."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
BIN = Path(sys.executable).parent
BASE_PORT = 44760


def _reader(proc, lines):
    for line in proc.stdout:
        lines.append(line)


def _wait_line(lines, text, timeout_s, proc):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for line in list(lines):
            if text in line:
                return line
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    raise AssertionError(f"no {text!r} in:\n{''.join(lines[-10:])}")


def test_serve_view_streams_the_commanded_swarm(tmp_path):
    n = 3
    sim = subprocess.Popen(
        [str(BIN / "flight-sim"), "--count", str(n), "--base-port", str(BASE_PORT),
         "--speedup", "1", "--ring-counts", str(n), "--ring-radii", "60", "--ring-altitudes",
         "100", "--home=-35.363261,149.165230,584", "--duration", "90"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    serve = None
    try:
        connects = [a for i in range(n)
                    for a in ("--connect", f"udpout:127.0.0.1:{BASE_PORT + 10 * i}")]  # fmt: skip
        serve = subprocess.Popen(
            [str(BIN / "swarm-guidance"), "serve", "--mission",
             "scenarios/missions/thesis-2d.plan", "--scenario", "scenarios/thesis/2d-run1.toml",
             "--informed", "1", "--vehicles", "1-3", "--take-control", "--quiet",
             "--view", "127.0.0.1:0", "--duration", "60", *connects],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        lines: list[str] = []
        threading.Thread(target=_reader, args=(serve, lines), daemon=True).start()
        url = _wait_line(lines, "view: http", 90, serve).split()[1]
        frames: list[tuple[float, dict]] = []
        with urllib.request.urlopen(url + "events", timeout=10) as r:
            deadline = time.monotonic() + 40
            for raw in r:
                if raw.startswith(b"data: "):
                    frames.append((time.monotonic(), json.loads(raw[6:])))
                    f = frames[-1][1]
                    done = f["commanded"] == [True] * n and len(frames) >= 30
                    if done or time.monotonic() > deadline:
                        break
        f = frames[-1][1]
        assert f["ids"] == [1, 2, 3]
        assert f["commanded"] == [True] * n, f
        assert f["mode"] == ["GUIDED"] * n
        assert f["control"] == ["commanded"] * n
        assert len(f["edges"]) == 3  # 60 m ring, 150 m sensing range
        assert any("taken" in e for e in f["events"])
        rate = (len(frames) - 11) / (frames[-1][0] - frames[10][0])
        assert rate >= 5.0
        # read-only: no method but GET / HEAD
        req = urllib.request.Request(url + "events", data=b"take all", method="POST")
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(req, timeout=5)
        assert e.value.code == 501
        serve.send_signal(signal.SIGINT)
        assert serve.wait(timeout=30) == 0
        assert any("released" in line for line in lines)
    finally:
        for p in (serve, sim):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
