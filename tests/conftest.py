"""Parallel test workers, each on a loopback of its own (tests/netns.py)."""

from __future__ import annotations

import os

import pytest

from tests import netns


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
        netns.isolate()
