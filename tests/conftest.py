"""Parallel test workers, each on a loopback of its own (tests/netns.py)."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

from tests import netns

# `make test` (and so CI) draws the same examples every run: each property test's from a hash
# of the test itself, so a change of code or test, not chance, is what turns it red. Plain
# `pytest` draws new ones each run, to go on finding cases.
settings.register_profile("make-test", derandomize=True)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """`-n auto`: a worker per core this process may run on, where each can have a network
    of its own; one worker where it cannot, so no two tests share a loopback at once."""
    cores = len(os.sched_getaffinity(0))
    return cores if cores > 1 and netns.available() else 1


def pytest_configure(config: pytest.Config) -> None:
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if workers > 1 and "PYTEST_XDIST_WORKER" in os.environ:
        # Before any test binds a port: every socket and process of this worker's tests is
        # in its namespace. A worker that cannot isolate itself stops here rather than race
        # the others for ports (`-n auto` gives one worker where isolation is not allowed).
        try:
            netns.isolate()
        except OSError as e:
            raise pytest.UsageError(
                f"-n {workers}: each test worker needs a network namespace of its own, and "
                f"this one could not make it ({e}); run with -n auto (one worker here) or "
                f"without -n"
            ) from e
