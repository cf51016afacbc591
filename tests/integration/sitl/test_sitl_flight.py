"""Two real ArduPlane SITL instances launched, taken off and left in LOITER.

Skipped unless ``ARDUPLANE_SITL`` names the binary (CI has none; docs/sitl.md says how to
build one). SITL binds UDP 5501 + 10 i on every interface, so the test flies only inside a
network namespace of its own: when this process already sees no interface but ``lo`` (the
caller ran ``unshare -n``) it flies here; otherwise it runs itself again under
``unshare -n`` (``unshare -rn`` when not root) with ``lo`` brought up, and skips if the
machine allows no namespace.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from swarm_guidance.sitl import (
    BINARY_ENV,
    MODE_LOITER,
    SitlConfig,
    SitlSwarm,
    only_loopback,
)

HOME = (-35.363261, 149.165230, 584.0)
CHILD_ENV = "SWARM_GUIDANCE_SITL_NETNS"  # set in the re-run inside the namespace

SKIP_REASON = (f"{BINARY_ENV} is not set: it names an ArduPlane SITL binary, which CI does "
               "not build (see docs/sitl.md)")
pytestmark = [pytest.mark.slow, pytest.mark.skipif(not os.environ.get(BINARY_ENV),
                                                   reason=SKIP_REASON)]


def _unshare() -> list[str]:
    return ["unshare", "-n"] if os.geteuid() == 0 else ["unshare", "-r", "-n"]


def _in_own_namespace(test_id: str) -> None:
    """Run ``test_id`` again inside a new network namespace; fail if it fails there."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.skip("needs a network namespace: run inside `unshare -n` (no unshare / ip here)")
    probe = subprocess.run([*_unshare(), "true"], capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"needs a network namespace; {' '.join(_unshare())} failed: "
                    f"{probe.stderr.strip()}")  # fmt: skip
    cmd = [*_unshare(), "sh", "-c", 'ip link set lo up && exec "$0" "$@"', sys.executable,
           "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", test_id]  # fmt: skip
    env = {**os.environ, CHILD_ENV: "1"}
    run = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=570,
                         cwd=Path(__file__).resolve().parents[3])  # fmt: skip
    print(run.stdout[-4000:])
    assert run.returncode == 0, f"inside the namespace:\n{run.stdout[-4000:]}\n{run.stderr}"


@pytest.mark.timeout(600)
def test_two_planes_take_off_and_loiter_heard_on_serial0(tmp_path, request):
    if not only_loopback():
        if os.environ.get(CHILD_ENV):
            pytest.fail("inside the new namespace, yet more interfaces than lo are visible")
        _in_own_namespace(f"{Path(__file__)}::{request.node.name}")
        return
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    cfg = SitlConfig(count=2, home=HOME, binary=Path(os.environ[BINARY_ENV]), speedup=2.0,
                     workdir=tmp_path / "sitl")  # fmt: skip
    swarm = SitlSwarm(cfg)
    # the service's ends of the serial0 links, opened first, as a user starts `serve`
    service = [mavutil.mavlink_connection(f"udpin:127.0.0.1:{p.service}", source_system=255,
                                          source_component=191) for p in swarm.ports]  # fmt: skip
    try:
        t0 = time.monotonic()
        with swarm:
            swarm.wait_ready(60.0)
            ready_s = time.monotonic() - t0
            airborne = swarm.wait_airborne(240.0, on_status=print, status_period_s=5.0)
            takeoff_s = time.monotonic() - t0
            for conn in service:  # drop what queued up during the take-off
                while conn.recv_msg() is not None:
                    pass
            counts: list[Counter[str]] = [Counter() for _ in service]
            loiter = [False] * len(service)
            window_s = 6.0
            t1 = time.monotonic()
            while time.monotonic() - t1 < window_s:
                for k, conn in enumerate(service):
                    while (m := conn.recv_msg()) is not None:
                        if m.get_srcSystem() != k + 1 or m.get_srcComponent() != 1:
                            continue
                        counts[k][m.get_type()] += 1
                        if (m.get_type() == "HEARTBEAT" and m.custom_mode == MODE_LOITER
                                and m.base_mode & 128):  # fmt: skip
                            loiter[k] = True
                time.sleep(0.01)
            swarm.poll()
            alts = [swarm.telemetry(p.system_id).rel_alt_m for p in swarm.ports]
            modes = [swarm.telemetry(p.system_id).mode for p in swarm.ports]
            pids = [i.proc.pid for i in swarm.instances if i.proc is not None]
        print(f"ready after {ready_s:.1f} s; airborne (s since start): {airborne}; "
              f"take-off done {takeoff_s:.1f} s after start at speedup 2")  # fmt: skip
        for k, c in enumerate(counts):
            rates = {t: round(n / window_s, 2) for t, n in sorted(c.items())
                     if t in ("HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD",
                              "SYS_STATUS", "GPS_RAW_INT")}  # fmt: skip
            print(f"serial0 of vehicle {k + 1}, default rates (Hz, wall clock, speedup 2): "
                  f"{rates}")  # fmt: skip
        print(f"altitudes above home: {alts}; modes {modes}")
        assert loiter == [True, True], counts
        assert modes == [MODE_LOITER, MODE_LOITER]
        for alt, target in zip(alts, swarm.altitudes_m, strict=True):
            assert target - 10.0 < alt < target + 10.0
        for pid in pids:  # stopped with the swarm
            with pytest.raises(ProcessLookupError):
                os.kill(pid, 0)
    finally:
        for conn in service:
            conn.close()
