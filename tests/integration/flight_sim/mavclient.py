"""A real pymavlink client and a lock-step harness around a SwarmRunner, for the tests."""

from __future__ import annotations

import os
import random
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from flight_sim.rings import ring_start
from flight_sim.runner import RunnerConfig, SwarmRunner
from flight_sim.sim import FlightSim

mavutil.set_dialect("ardupilotmega")
mav = mavutil.mavlink


@contextmanager
def swarm(n: int = 1, key: bytes | None = None, **config: Any) -> Iterator[SwarmRunner]:
    """A runner of ``n`` x8 on ring start, on free ports of 127.0.0.1, streaming at 10 Hz
    (``--stream-rate 10``) unless ``stream_rate_hz`` says otherwise (None: ArduPlane's 1 Hz
    defaults)."""
    config.setdefault("stream_rate_hz", 10.0)
    sim = FlightSim(n, home=(47.397742, 8.545594, 488.0))
    runner = None
    for _ in range(20):
        base = random.randrange(20000, 60000, 10)
        try:
            config.setdefault("speedup", float("inf"))
            runner = SwarmRunner(sim, RunnerConfig(base_port=base, key=key, **config))
            break
        except OSError:
            continue
    assert runner is not None
    runner.start_on_rings(ring_start(n, sim.gains.cruise_mps))
    speedup = runner.config.speedup
    runner.config = replace(runner.config, speedup=float("inf"))
    runner.run(2.0)
    runner.config = replace(runner.config, speedup=speedup)
    try:
        yield runner
    finally:
        runner.close()


class Client:
    """A ground station on ``udpout:127.0.0.1:PORT`` that lets the runner advance in lock-step."""

    def __init__(
        self, runner: SwarmRunner, index: int = 0, key: bytes | None = None, gcs: bool = False
    ) -> None:
        self.runner = runner
        # the aircraft's first link, or with ``gcs`` its ground-station link
        port = (runner.gcs_endpoints if gcs else runner.endpoints)[index].address[1]
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190
        )
        # The harness drains the socket only between steps: give it room.
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.target = index + 1
        self.inbox: list[Any] = []
        self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.advance(0.1)

    def close(self) -> None:
        self.conn.close()

    def advance(self, seconds: float) -> list[Any]:
        """Let the simulation run ``seconds`` (sim time), collecting what arrives."""
        got: list[Any] = []
        left = seconds
        while left > 1e-9:
            chunk = min(left, 0.25)
            self.runner.run(chunk)
            left -= chunk
            got.extend(self._drain(0.0))
        got.extend(self._drain(0.05))
        self.inbox.extend(got)
        return got

    def _drain(self, linger_s: float) -> list[Any]:
        got = []
        deadline = time.monotonic() + linger_s
        while True:
            m = self.conn.recv_match(blocking=False)
            if m is None:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.002)
                continue
            if m.get_type() != "BAD_DATA":
                got.append(m)
        return got

    def of(self, kind: str, msgs: list[Any] | None = None) -> list[Any]:
        return [m for m in (self.inbox if msgs is None else msgs) if m.get_type() == kind]

    def command_long(self, command: int, *params: float, target: int | None = None) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(target or self.target, 1, command, 0, *p)
        return self._ack(command)

    def command_int(
        self, command: int, *params: float, frame: int = 6, x: int = 0, y: int = 0,
        z: float = 0.0,
    ) -> Any:  # fmt: skip
        p = list(params) + [0.0] * (4 - len(params))
        self.conn.mav.command_int_send(self.target, 1, frame, command, 0, 0, *p, x, y, z)
        return self._ack(command)

    def _ack(self, command: int) -> Any:
        got = self.advance(0.05)
        acks = [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == command]
        return acks[-1] if acks else None

    def set_mode(self, mode: int) -> Any:
        return self.command_long(
            mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode
        )

    def last(self, kind: str) -> Any:
        msgs = self.of(kind)
        assert msgs, f"no {kind} received"
        return msgs[-1]


def free_base_port(n: int, step: int = 10) -> int:
    """A base port whose ``n`` UDP ports ``base + step i`` on 127.0.0.1 are free right now."""
    for _ in range(50):
        base = random.randrange(30000, 60000, step)
        socks = []
        try:
            for i in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + step * i))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free UDP ports on 127.0.0.1")
