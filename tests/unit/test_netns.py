"""tests/netns.py: a worker's loopback is its own."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests import netns

ROOT = Path(__file__).parents[2]

pytestmark = [
    pytest.mark.timeout(30),
    pytest.mark.skipif(not netns.available(), reason="no right to make a network namespace here"),
]

# In the new namespace: bind the port that is held outside, and send to it; print what came.
_INSIDE = """
import socket, sys
from tests import netns
port = int(sys.argv[1])
netns.isolate()
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", port))
s.settimeout(2.0)
socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b"inside", ("127.0.0.1", port))
print(s.recv(64).decode())
"""


def test_a_port_held_outside_is_free_inside_and_nothing_crosses() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as outside:
        outside.bind(("127.0.0.1", 0))
        port = outside.getsockname()[1]
        got = subprocess.run(
            [sys.executable, "-c", _INSIDE, str(port)], cwd=ROOT, capture_output=True,
            text=True, timeout=20, check=False,
        )
        assert got.returncode == 0, got.stderr
        assert got.stdout.strip() == "inside"  # its own socket on the same port heard it
        outside.settimeout(0.3)
        with pytest.raises(TimeoutError):
            outside.recv(64)  # and the socket outside did not

