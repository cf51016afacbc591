"""The Rerun export, with the real rerun-sdk (the `rerun` extra, which `make test` installs):
a 2 s kinematic run is written as a .rrd, read back with rerun's own reader, and what it holds
is compared with the run (positions are stored as float32, hence the tolerances)."""

from __future__ import annotations

import subprocess
import sys
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from swarm_guidance.rerun_export import (
    EDGE,
    FOLLOWER,
    FREE,
    HEADING_ARROW_S,
    INFORMED,
    WAYPOINT,
    write_rrd,
)
from swarm_guidance.runner import run, write
from swarm_guidance.scenario import load_scenario
from swarm_guidance.view.recorded import RecordedRun

SCENARIO = Path(__file__).resolve().parents[3] / "scenarios" / "thesis" / "2d-run1.toml"
EVERY = 10
POS_M = 1e-3  # float32 of ENU metres in the hundreds

Rows = list[dict[str, Any]]


def read_rrd(path: Path) -> tuple[dict[str, dict[str, Any]], dict[str, Rows]]:
    """A recording's static data (entity -> component -> value) and its timed rows (entity ->
    rows in time order, each component -> value and "time" -> run time, s)."""
    static: dict[str, dict[str, Any]] = {}
    timed: dict[str, Rows] = {}
    for chunk in rr.chunk.RrdReader(path).store().stream():  # store(): needs the footer
        batch = chunk.to_record_batch()
        cols = {n: batch.column(n).to_pylist() for n in batch.schema.names if ":" in n}
        if chunk.is_static:
            static.setdefault(chunk.entity_path, {}).update({n: v[-1] for n, v in cols.items()})
            continue
        # ours, and the wall clock at logging, which rerun adds by itself
        assert set(chunk.timeline_names) == {"time", "log_time"}, chunk.entity_path
        t_s = batch.column("time").cast(pa.int64()).to_numpy() * 1e-9
        rows = timed.setdefault(chunk.entity_path, [])
        rows += [{"time": t_s[r], **{n: v[r] for n, v in cols.items()}}
                 for r in range(batch.num_rows)]  # fmt: skip
    for rows in timed.values():
        rows.sort(key=lambda row: row["time"])
    return static, timed


def rgb(colors: list[int]) -> list[tuple[int, int, int]]:
    """Rerun's packed 0xRRGGBBAA colours as (r, g, b); all opaque."""
    assert all(c & 0xFF == 0xFF for c in colors)
    return [(c >> 24, (c >> 16) & 0xFF, (c >> 8) & 0xFF) for c in colors]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    write(run(load_scenario(SCENARIO), duration=2.0, engine="reference"), out, figures=False)
    return out


@pytest.fixture(scope="module")
def sim_run(run_dir) -> RecordedRun:
    return RecordedRun.load(run_dir)


@pytest.fixture(scope="module")
def recording(sim_run, tmp_path_factory):
    path = write_rrd(sim_run, tmp_path_factory.mktemp("rrd") / "run.rrd", every=EVERY)
    return read_rrd(path)


@pytest.fixture(scope="module")
def ks(sim_run) -> np.ndarray:
    return np.arange(0, sim_run.n_samples, EVERY)


def test_entities_and_time_line(recording, sim_run, ks):
    static, timed = recording
    assert set(timed) == {"/world/aircraft", "/world/heading", "/world/trails", "/world/sensing",
                          "/world/current_waypoint", "/plots/lambda2", "/plots/V",
                          "/plots/min_distance"}  # fmt: skip
    assert {"/world", "/world/waypoints", "/plots/lambda2", "/plots/V",
            "/plots/min_distance"} <= set(static)  # fmt: skip
    # ENU: x east is Right, y north Forward, z Up
    rfu = rr.ViewCoordinates.RFU.as_arrow_array().to_pylist()
    assert static["/world"]["ViewCoordinates:xyz"] == rfu == [[3, 5, 1]]
    for entity, rows in timed.items():
        np.testing.assert_allclose([r["time"] for r in rows], sim_run.traj.t[ks], atol=1e-9,
                                   err_msg=entity)  # fmt: skip


def test_aircraft_positions_labels_and_colours_by_role(recording, sim_run, ks):
    _, timed = recording
    tr = sim_run.traj
    role = [INFORMED if inf else FOLLOWER for inf in tr.informed]
    assert role == [INFORMED, FOLLOWER, FOLLOWER, FOLLOWER, INFORMED, FOLLOWER]
    for k, pts, arrows in zip(ks, timed["/world/aircraft"], timed["/world/heading"], strict=True):
        np.testing.assert_allclose(pts["Points3D:positions"], tr.R[k], atol=POS_M)
        assert pts["Points3D:labels"] == ["1", "2", "3", "4", "5", "6"]
        assert rgb(pts["Points3D:colors"]) == role
        np.testing.assert_allclose(arrows["Arrows3D:origins"], tr.R[k], atol=POS_M)
        np.testing.assert_allclose(arrows["Arrows3D:vectors"],
                                   tr.T[k] * tr.u[k][:, None] * HEADING_ARROW_S, atol=POS_M)
        assert rgb(arrows["Arrows3D:colors"]) == role


def test_sensing_graph_edges(recording, sim_run, ks):
    _, timed = recording
    R, rng = sim_run.traj.R, sim_run.sensing_range_m
    for k, row in zip(ks, timed["/world/sensing"], strict=True):
        want = {(i, j) for i, j in combinations(range(R.shape[1]), 2)
                if np.linalg.norm(R[k, i] - R[k, j]) <= rng}  # fmt: skip
        got = set()
        for a, b in np.asarray(row["LineStrips3D:strips"]):  # each edge a 2-point strip
            i, j = (int(np.argmin(np.linalg.norm(R[k] - p, axis=1))) for p in (a, b))
            np.testing.assert_allclose([a, b], R[k, [i, j]], atol=POS_M)
            got.add((min(i, j), max(i, j)))
        assert got == want, k
        assert rgb(row["LineStrips3D:colors"]) == [EDGE] * len(want)
    assert len(timed["/world/sensing"][0]["LineStrips3D:strips"]) == 15  # all within 150 m


def test_trails_end_at_the_aircraft(recording, sim_run, ks):
    _, timed = recording
    R = sim_run.traj.R
    assert timed["/world/trails"][0]["LineStrips3D:strips"] == []  # one sample: no trail yet
    for k, row in zip(ks[1:], timed["/world/trails"][1:], strict=True):
        strips = row["LineStrips3D:strips"]
        assert len(strips) == R.shape[1]
        for i, strip in enumerate(strips):
            np.testing.assert_allclose(strip[0], R[0, i], atol=POS_M)  # the run is < 30 s
            np.testing.assert_allclose(strip[-1], R[k, i], atol=POS_M)


def test_waypoints(recording, sim_run, ks):
    static, timed = recording
    wps = sim_run.traj.waypoints_m
    w = static["/world/waypoints"]
    np.testing.assert_allclose(w["Points3D:positions"], wps)
    assert w["Points3D:labels"] == ["WP1", "WP2"]
    assert rgb(w["Points3D:colors"]) == [WAYPOINT, WAYPOINT]
    for k, row in zip(ks, timed["/world/current_waypoint"], strict=True):
        np.testing.assert_allclose(row["Points3D:positions"],
                                   wps[[sim_run.traj.waypoint_index[k]]])  # fmt: skip


def test_lambda2_V_and_min_distance_plots(recording, sim_run, ks):
    static, timed = recording
    tr = sim_run.traj
    dmin = [min(np.linalg.norm(a - b) for a, b in combinations(tr.R[k], 2)) for k in ks]
    for name, want, atol in (("lambda2", tr.lambda2[ks], 5e-5), ("V", tr.V[ks], 5e-4),
                             ("min_distance", dmin, 5e-3)):  # the view's rounding
        got = [row["Scalars:scalars"] for row in timed[f"/plots/{name}"]]
        np.testing.assert_allclose(np.ravel(got), want, atol=atol, err_msg=name)
        assert static[f"/plots/{name}"]["SeriesLines:names"] == [name]


def test_vehicles_not_under_command_are_grey(run_dir, tmp_path):
    flown = RecordedRun.load(run_dir)  # its own copy: the module's run stays kinematic
    K = flown.n_samples
    flown.flown["active"] = np.ones((K, 6), dtype=bool)
    flown.flown["commanded"] = np.ones((K, 6), dtype=bool)
    flown.flown["commanded"][:, 3] = False
    _, timed = read_rrd(write_rrd(flown, tmp_path / "run.rrd", every=50))
    for row in timed["/world/aircraft"]:
        assert rgb(row["Points3D:colors"]) == [INFORMED, FOLLOWER, FOLLOWER, FREE, INFORMED,
                                               FOLLOWER]  # fmt: skip


def test_without_rerun_the_command_says_how_to_install(run_dir, tmp_path):
    # A real import failure in a child process: sys.modules["rerun"] = None makes
    # `import rerun` raise ImportError, as when the package is absent.
    out = tmp_path / "run.rrd"
    code = ("import sys; sys.modules['rerun'] = None; from swarm_guidance.cli import main; "
            f"sys.exit(main(['rerun', {str(run_dir)!r}, '--output', {str(out)!r}]))")  # fmt: skip
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert "pip install 'swarm-guidance[rerun]'" in p.stderr
    assert not out.exists()
