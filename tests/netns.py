"""A network of its own for a test process: a new network namespace with only loopback, up.

`make test` runs the tests in parallel worker processes (pytest-xdist). Many tests bind fixed
UDP ports on 127.0.0.1 (the aircraft of a flown run, a ground-station link, a Dask scheduler),
and two workers flying at once would take each other's ports. Each worker therefore moves into
a network namespace of its own before it runs a test (`isolate`): its 127.0.0.1 is a loopback
nobody else sees, and so are the ports of every process it starts. Making one needs the right
to (root, or CAP_SYS_ADMIN); where it is missing the tests run in one worker, as before
(`available`).
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import socket
import struct

CLONE_NEWNET = 0x40000000
SIOCGIFFLAGS = 0x8913
SIOCSIFFLAGS = 0x8914
IFF_UP = 0x1
_IFREQ = "16sH22x"  # struct ifreq: the name, then ifr_flags at the head of the union


def _unshare_net() -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.unshare(CLONE_NEWNET) != 0:
        code = ctypes.get_errno()
        raise OSError(code, f"unshare(CLONE_NEWNET): {os.strerror(code)}")


def _loopback_up() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        got = fcntl.ioctl(s, SIOCGIFFLAGS, struct.pack(_IFREQ, b"lo", 0))
        flags = struct.unpack(_IFREQ, got)[1]
        fcntl.ioctl(s, SIOCSIFFLAGS, struct.pack(_IFREQ, b"lo", flags | IFF_UP))


def _loopback_works() -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as b:
        a.bind(("127.0.0.1", 0))
        b.settimeout(1.0)
        b.sendto(b"ping", a.getsockname())
        a.settimeout(1.0)
        return a.recv(16) == b"ping"


def isolate() -> None:
    """Move this process (its calling thread and all it starts later) into a new network
    namespace with loopback up; raises OSError where that is not allowed or does not work."""
    _unshare_net()
    _loopback_up()
    if not _loopback_works():
        raise OSError(errno.ENETDOWN, "loopback of the new network namespace does not carry")


def available() -> bool:
    """Whether `isolate` works here, tried in a forked child so this process keeps its
    network."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            isolate()
        except BaseException:
            os._exit(1)
        os._exit(0)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status) == 0
