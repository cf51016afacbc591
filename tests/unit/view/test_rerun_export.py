"""The Rerun export: what it logs, checked on a hand-written fake of the rerun module (the
real rerun-sdk is an optional extra of about 190 MB); with rerun-sdk installed, a real .rrd."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from swarm_guidance.rerun_export import FOLLOWER, FREE, INFORMED, RerunMissing, write_rrd
from swarm_guidance.runner import run, write
from swarm_guidance.scenario import load_scenario
from swarm_guidance.view.recorded import RecordedRun

SCENARIO = Path(__file__).resolve().parents[3] / "scenarios" / "thesis" / "2d-run1.toml"


class FakeRecording:
    def __init__(self, app: str, recording_id: str):
        self.app, self.saved, self.time, self.logs = app, None, None, []

    def save(self, path: str) -> None:
        self.saved = path
        Path(path).write_bytes(b"RRF2 fake")

    def set_time(self, timeline: str, *, duration: float) -> None:
        self.time = (timeline, duration)

    def log(self, entity: str, what: object, static: bool = False) -> None:
        self.logs.append((entity, None if static else self.time, what))

    def flush(self) -> None:
        pass


def _archetype(name: str):
    return lambda *a, **kw: SimpleNamespace(kind=name, args=a, kw=kw)


class FakeRerun:
    def __init__(self):
        self.recordings: list[FakeRecording] = []
        for name in ("Points3D", "Arrows3D", "LineStrips3D", "Scalars", "SeriesLines"):
            setattr(self, name, _archetype(name))
        self.ViewCoordinates = SimpleNamespace(RIGHT_HAND_Z_UP="RIGHT_HAND_Z_UP")

    def RecordingStream(self, app: str, recording_id: str) -> FakeRecording:
        self.recordings.append(FakeRecording(app, recording_id))
        return self.recordings[-1]


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    write(run(load_scenario(SCENARIO), duration=2.0, engine="reference"), out, figures=False)
    return RecordedRun.load(out)


def test_what_is_logged(sim_run, tmp_path):
    rr = FakeRerun()
    path = write_rrd(sim_run, tmp_path / "run.rrd", every=10, rr=rr)
    rec = rr.recordings[0]
    assert rec.saved == str(path)
    by = {}
    for entity, t, what in rec.logs:
        by.setdefault(entity, []).append((t, what))
    n_k = len(range(0, sim_run.n_samples, 10))
    timed_entities = ("world/aircraft", "world/heading", "world/sensing", "world/trails",
                      "world/current_waypoint", "plots/lambda2", "plots/V", "plots/min_distance")
    for e in timed_entities:
        timed = [t for t, _ in by[e] if t is not None]
        assert len(timed) == n_k, e
    assert [t for t, _ in by["world/waypoints"]] == [None]  # static
    first = by["world/aircraft"][0][1]
    assert first.kind == "Points3D"
    np.testing.assert_allclose(first.args[0], sim_run.traj.R[0])
    assert first.kw["labels"] == ["1", "2", "3", "4", "5", "6"]
    assert first.kw["colors"] == [INFORMED, FOLLOWER, FOLLOWER, FOLLOWER, INFORMED, FOLLOWER]
    assert len(by["world/sensing"][0][1].args[0]) == 15  # every pair within 150 m at the start
    times = [t[1] for t, _ in by["world/aircraft"]]
    np.testing.assert_allclose(times, sim_run.traj.t[::10])


def test_vehicles_not_under_command_are_grey(sim_run, tmp_path):
    K = sim_run.n_samples
    commanded = np.ones((K, 6), dtype=bool)
    commanded[:, 3] = False
    sim_run.flown["commanded"] = commanded
    sim_run.flown["active"] = np.ones((K, 6), dtype=bool)
    try:
        rr = FakeRerun()
        write_rrd(sim_run, tmp_path / "run.rrd", every=50, rr=rr)
    finally:
        sim_run.flown.clear()
    pts = next(w for e, _, w in rr.recordings[0].logs if e == "world/aircraft")
    assert pts.kw["colors"][3] == FREE


def test_without_rerun_says_how_to_install(sim_run, tmp_path, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_rerun(name, *a, **kw):
        if name == "rerun":
            raise ImportError("no rerun")
        return real(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_rerun)
    with pytest.raises(RerunMissing, match=r"swarm-guidance\[rerun\]"):
        write_rrd(sim_run, tmp_path / "run.rrd")


def test_a_real_recording(sim_run, tmp_path):
    pytest.importorskip("rerun", reason="rerun-sdk is an optional extra (swarm-guidance[rerun])")
    path = write_rrd(sim_run, tmp_path / "run.rrd", every=5)
    assert path.read_bytes()[:4] == b"RRF2"  # Rerun's file magic
    assert path.stat().st_size > 10_000
