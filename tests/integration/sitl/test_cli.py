"""`swarm-guidance sitl` without SITL: its errors, and its processes with a stand-in binary.

The stand-in (``fake_sitl.py``) takes SITL's command line and sends heartbeats on its links;
it never takes off, so these tests check the launcher's setup, output and clean-up only.
"""

from __future__ import annotations

import json
import os
import random
import socket
import sys
import time
from pathlib import Path

import pytest

from swarm_guidance.cli import main
from swarm_guidance.sitl import (
    SitlConfig,
    SitlRunError,
    SitlSetupError,
    SitlSwarm,
    TakeoffTimeout,
    port_layout,
    ports_in_use,
)

FAKE = Path(__file__).with_name("fake_sitl.py")
HOME = "--home=-35.363261,149.165230,584"


@pytest.fixture
def fake_binary(tmp_path: Path) -> Path:
    """An executable that runs the stand-in with this interpreter, and its defaults file."""
    binary = tmp_path / "tree" / "build" / "sitl" / "bin" / "arduplane"
    binary.parent.mkdir(parents=True)
    binary.write_text(f'#!/bin/sh\nexec "{sys.executable}" "{FAKE}" "$@"\n')
    binary.chmod(0o755)
    parm = tmp_path / "tree" / "Tools" / "autotest" / "models" / "plane.parm"
    parm.parent.mkdir(parents=True)
    parm.write_text("AIRSPEED_CRUISE 22\n")
    return binary


def _free_base(count: int) -> int:
    """A base port whose whole layout is free here (the service and GCS ports too)."""
    for _ in range(50):
        base = random.randrange(20000, 60000 - 10 * count, 10)
        ports = port_layout(count, base)
        if ports_in_use(ports):
            continue
        free = True
        for p in ports:
            for port in (p.service, p.gcs):
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    try:
                        s.bind(("127.0.0.1", port))
                    except OSError:
                        free = False
        if free:
            return base
    raise RuntimeError("no free base port")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


# -- errors: exit 2, nothing started


def test_missing_binary_exits_2(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("ARDUPLANE_SITL", raising=False)
    assert main(["sitl", "--count", "2", HOME, "--workdir", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err
    assert "swarm-guidance: error: no SITL binary: give --binary PATH or set ARDUPLANE_SITL" in err
    missing = tmp_path / "nowhere" / "arduplane"
    assert main(["sitl", "--count", "2", HOME, "--binary", str(missing)]) == 2
    assert f"{missing}: no such SITL binary" in capsys.readouterr().err
    monkeypatch.setenv("ARDUPLANE_SITL", str(missing))
    assert main(["sitl", "--count", "2", HOME]) == 2
    assert "no such SITL binary" in capsys.readouterr().err
    assert not (tmp_path / "w").exists()


def test_missing_defaults_file_exits_2(tmp_path, capsys):
    binary = tmp_path / "arduplane"
    binary.write_text("#!/bin/sh\n")
    binary.chmod(0o755)
    assert main(["sitl", "--count", "1", HOME, "--binary", str(binary)]) == 2
    assert "no Tools/autotest/models/plane.parm in any folder above" in capsys.readouterr().err
    assert main(["sitl", "--count", "1", HOME, "--binary", str(binary),
                 "--defaults", str(tmp_path / "x.parm")]) == 2  # fmt: skip
    assert "x.parm: no such defaults file" in capsys.readouterr().err


def test_bad_home_and_altitudes_exit_2(fake_binary, capsys):
    assert main(["sitl", "--count", "1", "--home", "1,2", "--binary", str(fake_binary)]) == 2
    assert "--home: expected LAT,LON,ALT" in capsys.readouterr().err
    assert main(["sitl", "--count", "1", HOME, "--binary", str(fake_binary),
                 "--altitudes", "high"]) == 2  # fmt: skip
    assert "--altitudes: expected BASE:STEP" in capsys.readouterr().err


def test_port_in_use_exits_2_and_starts_nothing(fake_binary, tmp_path, capsys):
    base = _free_base(2)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", base + 12))  # vehicle 2's launcher port
        code = main(["sitl", "--count", "2", HOME, "--binary", str(fake_binary),
                     "--base-port", str(base), "--workdir", str(tmp_path / "w")])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert f"port(s) in use: UDP {base + 12} (launcher, vehicle 2)" in err
    assert not (tmp_path / "w" / "vehicle-1" / "argv.json").exists()


# -- the stand-in binary: processes, output, clean-up


def test_no_takeoff_prints_the_layout_and_serve_command_then_stops_everything(
    fake_binary, tmp_path, capsys
):
    base = _free_base(2)
    work = tmp_path / "w"
    code = main(["sitl", "--count", "2", HOME, "--binary", str(fake_binary), "--base-port",
                 str(base), "--workdir", str(work), "--no-takeoff", "--duration", "0.5",
                 "--layout", "ring", "--spacing", "80"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0, out
    serve = (f"swarm-guidance serve --connect udpin:127.0.0.1:{base} --connect "
             f"udpin:127.0.0.1:{base + 10} --vehicles 1-2 --autopilot ardupilot "
             "--take-control --stop-unused-streams --mission MISSION_FILE "
             "--informed INFORMED_IDS")  # fmt: skip
    assert f"\n  {serve}\n" in out
    assert f"ground station: listen on UDP {base + 1}, {base + 11}" in out
    assert "stopped every SITL instance" in out
    for sysid in (1, 2):
        d = work / f"vehicle-{sysid}"
        argv = json.loads((d / "argv.json").read_text())
        assert argv[argv.index("-I") + 1] == str(sysid - 1)
        assert argv[argv.index("--serial2") + 1] == f"udpclient:127.0.0.1:{base + 10 * sysid - 8}"
        assert (d / "identity.parm").read_text().startswith(f"MAV_SYSID {sysid}\n")
        assert f"fake SITL, instance {sysid - 1}" in (d / "stdout.log").read_text()
        assert (d / "command.txt").read_text().startswith(str(fake_binary))
    log = (work / "launcher.log").read_text()
    pids = [int(line.rsplit(" ", 1)[1]) for line in log.splitlines() if "started, pid" in line]
    assert len(pids) == 2
    assert not any(_alive(pid) for pid in pids)


def test_api_times_out_naming_the_vehicles_that_are_not_airborne(fake_binary, tmp_path):
    cfg = SitlConfig(count=2, home=(-35.363261, 149.165230, 584.0), binary=fake_binary,
                     base_port=_free_base(2), workdir=tmp_path / "w")  # fmt: skip
    with SitlSwarm(cfg) as swarm:
        assert [p.control for p in swarm.ports] == [cfg.base_port + 2, cfg.base_port + 12]
        swarm.wait_ready(20.0)
        assert swarm.telemetry(2).system_id == 2
        t0 = time.monotonic()
        with pytest.raises(TakeoffTimeout) as e:
            swarm.wait_airborne(1.0)
        assert time.monotonic() - t0 < 5.0
        assert e.value.system_ids == (1, 2)
        assert str(e.value) == ("not airborne after 1 s: vehicle 1 (1 waiting for GPS); "
                                "vehicle 2 (2 waiting for GPS)")  # fmt: skip
        procs = [i.proc for i in swarm.instances]
    assert all(p is None for p in (i.proc for i in swarm.instances))
    assert procs
    assert all(p is not None and p.returncode is not None for p in procs)


def test_an_instance_that_exits_is_named_with_its_output(fake_binary, tmp_path, monkeypatch,
                                                         capsys):  # fmt: skip
    monkeypatch.setenv("FAKE_SITL_EXIT", "3")
    work = tmp_path / "w"
    code = main(["sitl", "--count", "1", HOME, "--binary", str(fake_binary), "--base-port",
                 str(_free_base(1)), "--workdir", str(work), "--ready-timeout", "20"])  # fmt: skip
    assert code == 1
    err = capsys.readouterr().err
    assert (f"swarm-guidance sitl: error: vehicle 1: SITL exited with status 3; see "
            f"{work.absolute() / 'vehicle-1' / 'stderr.log'}") in err  # fmt: skip
    assert "exiting as asked" in (work / "vehicle-1" / "stderr.log").read_text()


def test_errors_are_the_projects_and_the_builtins():
    assert issubclass(SitlSetupError, OSError)
    assert issubclass(SitlRunError, RuntimeError)
    assert issubclass(TakeoffTimeout, TimeoutError)
    assert issubclass(TakeoffTimeout, SitlRunError)


def test_sigterm_while_holding_stops_every_instance_and_exits_0(fake_binary, tmp_path):
    import signal
    import subprocess

    work = tmp_path / "w"
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm_guidance.cli", "sitl", "--count", "2", HOME, "--binary",
         str(fake_binary), "--base-port", str(_free_base(2)), "--workdir", str(work),
         "--no-takeoff"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("holding the swarm until Ctrl-C or SIGTERM"):
            break
    log = (work / "launcher.log").read_text()
    pids = [int(line.rsplit(" ", 1)[1]) for line in log.splitlines() if "started, pid" in line]
    assert len(pids) == 2
    assert all(_alive(pid) for pid in pids)
    proc.send_signal(signal.SIGTERM)
    rest, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, "".join(lines) + rest
    assert "stopped every SITL instance" in rest
    assert not any(_alive(pid) for pid in pids)
