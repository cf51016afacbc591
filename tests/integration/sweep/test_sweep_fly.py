"""Sweeps with flown runs as the evaluator: each point flown by JSBSim aircraft through the
guidance service, on the shared local Dask cluster, on ports that do not collide."""

from __future__ import annotations

import math

from swarm_guidance.sweep import run_point, run_sweep, sweep_from_dict
from tests.integration.sweep.conftest import short_sweep


def test_flown_points_on_two_workers_at_once(client, tmp_path):
    doc = short_sweep({"gains.kc2": [3.0, 6.0]}, engine="fly", duration=6.0)
    sweep = sweep_from_dict(doc)
    res = run_sweep(sweep, tmp_path / "out", client=client, progress=False, figures=False)
    rows = sorted(res.rows, key=lambda r: r["index"])
    assert [r["status"] for r in rows] == ["ok", "ok"], [r.get("error") for r in rows]
    assert all(r["engine"] == "fly" for r in rows)
    assert all(r["duration"] > 5.0 for r in rows)
    # flown, not kinematic: the same point in the kinematic simulator gives other figures
    kin = run_point(sweep_from_dict({**doc, "engine": "kernel"}).runs[0])
    assert kin["status"] == "ok"
    assert abs(kin["min_distance"] - rows[0]["min_distance"]) > 0.1
    assert abs(kin["c3_speed_consensus_value"] - rows[0]["c3_speed_consensus_value"]) > 1e-3
    assert all(math.isfinite(r["lambda2_min"]) for r in rows)
    assert len({r["host"] for r in rows}) == 1
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## Best set" in report  # the gain search names its best set and margin
    assert "criteria passed" in report
    assert "margin" in report
