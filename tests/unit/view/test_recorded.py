"""Recorded runs as frames: a kinematic run, and a serve run whose flown.npz has a vehicle
that was never heard (the trajectory leaves it out)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from swarm_guidance.runner import run, write
from swarm_guidance.scenario import load_scenario
from swarm_guidance.view.recorded import RecordedRun, RunFolderError

SCENARIO = Path(__file__).resolve().parents[3] / "scenarios" / "thesis" / "2d-run1.toml"


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    write(run(load_scenario(SCENARIO), duration=2.0, engine="reference"), out, figures=False)
    return out


def test_kinematic_run(sim_dir):
    r = RecordedRun.load(sim_dir)
    assert r.kind == "simulate"
    assert r.sensing_range_m == 150.0
    assert r.separation_m == 20.0
    m = r.meta()
    assert m["kind"] == "recorded"
    assert m["ids"] == [1, 2, 3, 4, 5, 6]
    assert m["informed"] == [True, False, False, False, True, False]
    f = r.frame(0)
    assert f["k"] == 0
    assert len(f["x"]) == 6
    assert len(f["edges"]) == 15
    assert r.frame(10**6)["k"] == r.n_samples - 1  # clipped
    ov = r.overview()
    assert len(ov["t"]) == r.n_samples == len(ov["dmin"])
    assert len(ov["trail"]["x"][0]) == 6
    json.dumps(ov, allow_nan=False)
    json.dumps(f, allow_nan=False)


def test_sensing_range_given_or_unknown(sim_dir, tmp_path):
    assert RecordedRun.load(sim_dir, sensing_range_m=1.0).frame(0)["edges"] == []
    crit = json.loads((sim_dir / "criteria.json").read_text())
    for k in ("sensing_range_m", "scenario"):
        crit.pop(k)
    (tmp_path / "criteria.json").write_text(json.dumps(crit))
    (tmp_path / "trajectory.npz").write_bytes((sim_dir / "trajectory.npz").read_bytes())
    r = RecordedRun.load(tmp_path)
    assert r.sensing_range_m is None
    assert r.frame(0)["edges"] == []


def test_serve_run_matches_columns_of_heard_vehicles(sim_dir, tmp_path):
    (tmp_path / "trajectory.npz").write_bytes((sim_dir / "trajectory.npz").read_bytes())
    (tmp_path / "criteria.json").write_text((sim_dir / "criteria.json").read_text())
    K = RecordedRun.load(sim_dir).n_samples
    n = 7  # vehicle 7 was never heard: no column in the trajectory
    vt = np.tile(np.arange(K, dtype=float)[:, None], (1, n))
    vt[:, 6] = np.nan
    active = np.ones((K, n), dtype=bool)
    active[:, 6] = False
    obstacle = np.zeros((K, n), dtype=bool)
    obstacle[:, 2] = True  # vehicle 3 is an obstacle throughout
    control = np.full((K, n), "commanded", dtype="<U16")
    control[:, 2] = "lost"
    why = np.full((K, n), "", dtype="<U32")
    why[:, 2] = "mode changed to RTL"
    mode = np.full((K, n), "GUIDED", dtype="<U8")
    mode[:, 2] = "RTL"
    bank = np.full((K, n), 0.1)
    bank[:, 2] = np.nan
    np.savez_compressed(tmp_path / "flown.npz", active=active, commanded=~obstacle,
                        mode=mode, bank_cmd_rad=bank, airspeed_cmd_mps=np.full((K, n), 12.0),
                        vehicle_time_s=vt, service_time_s=np.arange(K, dtype=float),
                        input_hz=np.full((K, n), 25.0), ids=np.arange(11, 11 + n),
                        control=control, why=why, obstacle=obstacle)  # fmt: skip
    r = RecordedRun.load(tmp_path)
    assert r.kind == "serve"
    assert r.ids == [11, 12, 13, 14, 15, 16]
    f = r.frame(3)
    assert f["obstacle"][2]
    assert not f["member"][2]
    assert f["commanded"][2] is False
    assert f["control"][2] == "lost"
    assert f["why"][2] == "mode changed to RTL"
    assert all(2 not in e for e in f["edges"])
    assert len(f["edges"]) == 10
    assert f["input_hz"] == [25.0] * 6
    assert f["mode"][2] == "RTL"
    assert f["mode"][0] == "GUIDED"
    assert f["bank_deg"][2] is None
    assert f["bank_deg"][0] == 5.7
    assert f["airspeed_cmd_mps"] == [12.0] * 6
    assert r.meta()["bank"] == "commanded"


def test_not_a_run(tmp_path):
    (tmp_path / "flown").mkdir()
    (tmp_path / "flown" / "trajectory.npz").write_bytes(b"")
    with pytest.raises(RunFolderError, match="runs inside it: flown"):
        RecordedRun.load(tmp_path)
