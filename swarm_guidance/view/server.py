"""The operator's view: a read-only web page on a live service or a recorded run.

One :class:`ViewServer` serves the page (``/``, ``/static/...``, shipped in the package: it
needs nothing from the network) and its data:

- ``/meta``: what does not change (the vehicles' ids, who is informed, the waypoints, the
  sensing range and separation, live or recorded);
- live: ``/events``, a stream of frames (:mod:`swarm_guidance.view.frames`) as server-sent
  events, and ``/history``, the charts' series and the trails so far for a page that opens
  late;
- recorded: ``/run``, the whole run's series and trails, and ``/frame?k=K``, sample K.

It answers GET (and HEAD) only, so nothing on the page can change anything: there is no
route that reaches the service. It is the standard library's threading HTTP server in a
daemon thread of its own; a page is one server-sent-events stream.

Off the control tick's path: the tick calls :meth:`LiveFeed.publish`, which stores a
reference to the tick's record in a one-slot box and sets an event (about a microsecond).
The feed's own thread turns the latest record into a frame after the tick, at most
``rate_hz`` times a second, encodes it once and wakes the streams; a slow page only ever
misses frames, never holds anything up.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import parse_qs, urlparse

from swarm_guidance.errors import SwarmGuidanceError
from swarm_guidance.view.frames import frame_from_record

#: Frames a second pushed to the page at most.
DEFAULT_RATE_HZ = 10.0
#: How much of the run the live history keeps: trail seconds, chart points.
TRAIL_S = 60.0
HISTORY_POINTS = 36_000
#: How often a stream with nothing new says it is alive, s.
KEEPALIVE_S = 5.0

STATIC = {"index.html": "text/html; charset=utf-8", "view.js": "text/javascript; charset=utf-8",
          "view.css": "text/css; charset=utf-8"}  # fmt: skip


class ViewError(SwarmGuidanceError, ValueError):
    """A bad --view address."""


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` as (host, port); the host defaults to 127.0.0.1, port 0 picks a free
    one."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host = "127.0.0.1"
    try:
        p = int(port)
    except ValueError as e:
        raise ViewError(f"--view: expected [HOST:]PORT, got {text!r}") from e
    if not 0 <= p <= 65535:
        raise ViewError(f"--view: port must be in 0..65535, got {p}")
    return host.strip("[]") or "127.0.0.1", p


def static_file(name: str) -> bytes:
    return resources.files("swarm_guidance.view").joinpath("static", name).read_bytes()


def _dumps(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


class LiveFeed:
    """Frames of a live service, made in the feed's own thread from the latest tick record.

    meta: the page's static description (:func:`live_meta`); informed_ids, sensing_range_m:
    for the frames; events: the service's event list (read, never changed), its lines shown
    with times from ``started_s``.
    """

    def __init__(self, meta: dict[str, Any], informed_ids: frozenset[int],
                 sensing_range_m: float | None, *, rate_hz: float = DEFAULT_RATE_HZ,
                 events: Sequence[Any] | None = None, started_s: float = 0.0):  # fmt: skip
        if not rate_hz > 0:
            raise ValueError("rate_hz must be > 0")
        self.meta = {**meta, "kind": "live", "rate_hz": rate_hz}
        self.informed_ids = informed_ids
        self.sensing_range_m = sensing_range_m
        self.period_s = 1.0 / rate_hz
        self.events = events
        self.started_s = started_s
        self._latest: Any = None
        self._wake = threading.Event()
        self._cond = threading.Condition()
        self._closed = False
        self.seq = 0  # frames made
        self.errors = 0  # records that could not be made into a frame
        self.last_error = ""
        self.data = b""  # the latest frame, encoded
        self.build_s: deque[float] = deque(maxlen=1000)  # time to make each frame, s
        self.series: deque[tuple[float, float | None, float | None, float | None]] = deque(
            maxlen=HISTORY_POINTS)  # fmt: skip
        self.trail: deque[tuple[float, list[Any], list[Any]]] = deque(
            maxlen=max(2, int(TRAIL_S * rate_hz)))  # fmt: skip
        self._thread = threading.Thread(target=self._run, name="view-feed", daemon=True)
        self._thread.start()

    def publish(self, rec: Any) -> None:
        """From the control tick: the latest record (kept by reference, not copied)."""
        self._latest = rec
        self._wake.set()

    def _run(self) -> None:
        sent = None
        while not self._closed:
            self._wake.wait(timeout=0.5)
            self._wake.clear()
            rec = self._latest
            if rec is None or rec is sent:
                continue
            t0 = time.perf_counter()
            lines: list[str] = []
            if self.events is not None:
                lines = [f"{ev.t - self.started_s:7.1f} s  {ev.system_id}: {ev.text}"
                         for ev in list(self.events[-8:])]  # fmt: skip
            sent = rec
            try:
                f = frame_from_record(rec, self.sensing_range_m, self.informed_ids, lines)
                f["seq"] = self.seq + 1
                data = _dumps(f)
            except (AttributeError, TypeError, ValueError, IndexError) as e:
                # a record the view cannot draw costs that frame, never the feed (or the tick)
                self.errors += 1
                self.last_error = f"{type(e).__name__}: {e}"
                continue
            with self._cond:
                self.series.append((f["t"], f["lambda2"], f["V"], f["dmin"]))
                self.trail.append((f["t"], f["x"], f["y"]))
                self.data = data
                self.seq += 1
                self._cond.notify_all()
            self.build_s.append(time.perf_counter() - t0)
            # at most rate_hz frames a second: the rest of the period is the tick's
            time.sleep(max(0.0, self.period_s - (time.perf_counter() - t0)))

    def wait_next(self, seq: int, timeout: float) -> tuple[int, bytes | None]:
        """The newest frame after ``seq``, or (seq, None) on timeout or close."""
        with self._cond:
            self._cond.wait_for(lambda: self.seq != seq or self._closed, timeout)
            if self.seq == seq or self._closed:
                return seq, None
            return self.seq, self.data

    def latest(self) -> tuple[int, bytes]:
        """The number of the newest frame and the frame (0, b"" before the first)."""
        with self._cond:
            return self.seq, self.data

    def history(self) -> dict[str, Any]:
        """The charts' series so far and the trails' last TRAIL_S seconds."""
        with self._cond:
            s = list(self.series)
            tr = list(self.trail)
        return {"t": [p[0] for p in s], "lambda2": [p[1] for p in s], "V": [p[2] for p in s],
                "dmin": [p[3] for p in s],
                "trail": {"t": [p[0] for p in tr], "x": [p[1] for p in tr],
                          "y": [p[2] for p in tr]}}  # fmt: skip

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        self._closed = True
        self._wake.set()
        with self._cond:
            self._cond.notify_all()
        self._thread.join(timeout=2.0)


def live_meta(config: Any, name: str = "serve") -> dict[str, Any]:
    """The page's static description of a service (a ServiceConfig)."""
    agent = config.params.agent
    ids = list(config.vehicles) if config.vehicles else []
    return {
        "name": name, "run": name, "ids": ids,
        "informed": [s in config.informed for s in ids],
        "informed_ids": sorted(config.informed),
        "waypoints": [[round(float(v), 2) for v in w] for w in config.waypoints_m],
        "switch_radius_m": float(config.switch_radius_m),
        "sensing_range_m": float(agent.sensing_range), "separation_m": float(agent.separation),
        "bank": "commanded",
    }  # fmt: skip


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    server_version = "swarm-guidance-view"

    def log_message(self, format: str, *args: Any) -> None:  # quiet: the operator's terminal
        pass

    def _send(self, body: bytes, ctype: str, status: int = 200, head: bool = False) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        if not head:
            self.wfile.write(body)

    def do_HEAD(self) -> None:
        self._get(head=True)

    def do_GET(self) -> None:
        self._get(head=False)

    def _get(self, head: bool) -> None:
        url = urlparse(self.path)
        view = self.server.view
        route = url.path.rstrip("/") or "/"
        try:
            if route in ("/", "/index.html"):
                self._send(static_file("index.html"), STATIC["index.html"], head=head)
            elif route.startswith("/static/") and route[8:] in STATIC:
                self._send(static_file(route[8:]), STATIC[route[8:]], head=head)
            elif route == "/meta":
                self._send(_dumps(view.meta()), "application/json", head=head)
            elif route == "/events" and view.feed is not None and not head:
                self._stream(view.feed)
            elif route == "/history" and view.feed is not None:
                self._send(_dumps(view.feed.history()), "application/json", head=head)
            elif route == "/run" and view.run is not None:
                self._send(view.overview(), "application/json", head=head)
            elif route == "/frame" and view.run is not None:
                k = int(parse_qs(url.query).get("k", ["0"])[0])
                self._send(_dumps(view.run.frame(k)), "application/json", head=head)
            else:
                self._send(b"not found\n", "text/plain", 404, head=head)
        except (BrokenPipeError, ConnectionResetError):
            pass
        except ValueError:
            self._send(b"bad request\n", "text/plain", 400, head=head)

    def _stream(self, feed: LiveFeed) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.close_connection = True
        seq = -1
        with contextlib.suppress(BrokenPipeError, ConnectionResetError, OSError):
            seq, first = feed.latest()
            if seq:  # the latest frame at once
                self.wfile.write(b"data: " + first + b"\n\n")
                self.wfile.flush()
            while not feed.closed and not self.server.stopping:
                nxt, data = feed.wait_next(seq, KEEPALIVE_S)
                if data is None:
                    self.wfile.write(b": alive\n\n")
                else:
                    seq = nxt
                    self.wfile.write(b"data: " + data + b"\n\n")
                self.wfile.flush()


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    view: ViewServer
    stopping = False


class ViewServer:
    """The page and its data on ``host:port`` (port 0: a free one), in a thread of its own.

    Give ``feed`` (a live service) or ``run`` (a :class:`RecordedRun`).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, feed: LiveFeed | None = None,
                 run: Any = None):  # fmt: skip
        if (feed is None) == (run is None):
            raise ValueError("give exactly one of feed or run")
        self.feed, self.run = feed, run
        self._overview: bytes | None = None
        self._httpd = _Server((host, port), _Handler)
        self._httpd.view = self
        addr = self._httpd.server_address
        self.host, self.port = str(addr[0]), int(addr[1])
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="view-http",
                                        kwargs={"poll_interval": 0.2}, daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def meta(self) -> dict[str, Any]:
        return self.feed.meta if self.feed is not None else self.run.meta()

    def overview(self) -> bytes:
        if self._overview is None:
            self._overview = _dumps(self.run.overview())
        return self._overview

    def publish(self, rec: Any) -> None:
        if self.feed is not None:
            self.feed.publish(rec)

    def close(self) -> None:
        self._httpd.stopping = True
        if self.feed is not None:
            self.feed.close()
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=2.0)


def start_live(address: str, config: Any, *, name: str, events: Sequence[Any] | None = None,
               started_s: float = 0.0, rate_hz: float = DEFAULT_RATE_HZ,
               say: Callable[[str], None] = print) -> ViewServer:  # fmt: skip
    """A live view of a service with ``config`` on ``[HOST:]PORT``; says where it is."""
    host, port = parse_address(address)
    feed = LiveFeed(live_meta(config, name), config.informed, config.params.agent.sensing_range,
                    rate_hz=rate_hz, events=events, started_s=started_s)  # fmt: skip
    try:
        view = ViewServer(host, port, feed=feed)
    except OSError as e:
        feed.close()
        raise ViewError(f"--view {address}: {e}") from e
    say(f"view: {view.url} (read-only)")
    return view
