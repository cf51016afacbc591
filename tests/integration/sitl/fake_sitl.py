"""A stand-in for the ArduPlane SITL binary, for tests that run without one.

It takes SITL's command line, writes it to ``argv.json`` in its working directory, and sends
a fixed-wing HEARTBEAT (mode MANUAL, disarmed) from the system id of its identity file on each
``--serialN udpclient:HOST:PORT`` link, ten times a second, until it is signalled or its parent
exits (as SITL does). With ``FAKE_SITL_EXIT=N`` in its environment it exits at once with
status N. It never arms or takes off: the take-off sequence is tested on plain telemetry.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path


def main(argv: list[str]) -> int:
    Path("argv.json").write_text(json.dumps(argv))
    print(f"fake SITL, instance {argv[argv.index('-I') + 1]}", flush=True)
    if os.environ.get("FAKE_SITL_EXIT"):
        print("fake SITL: exiting as asked", file=sys.stderr, flush=True)
        return int(os.environ["FAKE_SITL_EXIT"])
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    identity = argv[argv.index("--defaults") + 1].split(",")[-1]
    sysid = int(Path(identity).read_text().split()[1])
    links = []
    for k, arg in enumerate(argv):
        if arg.startswith("--serial") and argv[k + 1].startswith("udpclient:"):
            host, port = argv[k + 1].split(":")[1:]
            links.append(mavutil.mavlink_connection(f"udpout:{host}:{port}",
                                                    source_system=sysid, source_component=1))
    parent = os.getppid()
    while os.getppid() == parent:
        for link in links:
            link.mav.heartbeat_send(1, 3, 81, 0, 3)  # fixed wing, ArduPilot, MANUAL
            while link.recv_msg() is not None:
                pass
        time.sleep(0.1)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
