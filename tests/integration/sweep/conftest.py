"""A 2-worker local Dask cluster on 127.0.0.1 shared by the sweep tests of this folder, and
their helpers: sweep documents, rows compared without their volatile fields, a worker killed."""

from __future__ import annotations

import math
import os
import signal
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"


@pytest.fixture(scope="module")
def client() -> Iterator[Any]:
    from distributed import Client, LocalCluster

    cluster = LocalCluster(host="127.0.0.1", n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0")  # fmt: skip
    c = Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


def short_sweep(grid: dict[str, list[Any]], n_draws: int = 0, **top: Any) -> dict[str, Any]:
    """A sweep document over 2D run 1 cut to one second (about half a second per run)."""
    doc: dict[str, Any] = {
        "name": "t", "base": str(THESIS / "2d-run1.toml"), "engine": "reference",
        "duration": 1.0, "grid": grid, **top,
    }  # fmt: skip
    if n_draws:
        doc["random"] = {"n": n_draws, "seed": 11, "perturb.seed": {"integers": [0, 10**6]}}
        doc["perturb"] = {"position_m": 1.5, "heading_deg": 4.0, "speed_mps": 0.3}
    return doc


VOLATILE = {"wall_s", "host", "pid", "started_at"}


def stable(row: dict[str, Any]) -> dict[str, Any]:
    """A row without what differs from one run of it to the next (where and when it ran)."""
    return {k: v for k, v in row.items() if k not in VOLATILE}


def same(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Equal rows; NaN equals NaN (a waypoint never reached)."""
    if a.keys() != b.keys():
        return False
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
            continue
        if x != y:
            return False
    return True


def busy_worker(c: Any) -> str | None:
    """The address of a worker running a task now (None: none is)."""
    busy = [w for w, keys in c.processing().items() if keys]
    return busy[0] if busy else None


def worker_killer(
    choose: Callable[[Any], str | None] = busy_worker,
) -> tuple[Callable[[dict[str, Any], Any], None], list[int]]:
    """An ``on_row`` for run_sweep that SIGKILLs the process of the worker ``choose(client)``
    names, once, as the first row it can act on comes back; and the list it appends the
    killed pid to."""
    killed: list[int] = []

    def on_row(row: dict[str, Any], c: Any) -> None:
        if killed:
            return
        w = choose(c)
        if w is None:
            return
        pid = c.run(os.getpid, workers=[w])[w]
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    return on_row, killed
