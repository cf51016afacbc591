"""`swarm-guidance study --quick` through a real Dask LocalCluster on 127.0.0.1."""

import json

import pytest

from swarm_guidance.cli import main
from swarm_guidance.study import REMEDIES

pytestmark = pytest.mark.timeout(120)


def test_study_quick_on_a_local_cluster(tmp_path, capsys):
    out = tmp_path / "study"
    rc = main(["study", "--out", str(out), "--quick", "--duration", "0.3", "--only",
               "2d-run1,3d-run1", "--workers", "2", "--quiet"])  # fmt: skip
    assert rc == 0
    assert "STUDY.md" in capsys.readouterr().out
    data = json.loads((out / "study.json").read_text())
    rows = data["rows"]
    assert [(r["scenario"], r["remedy"]) for r in rows] == [
        (s, m) for s in ("2d-run1", "3d-run1") for m in REMEDIES
    ]
    assert {r["status"] for r in rows} == {"ok", "n/a"}  # altitude is n/a in 2D
    assert all(r["duration"] == pytest.approx(0.3) for r in rows if r["status"] == "ok")
    text = (out / "STUDY.md").read_text()
    assert "## Effect of each remedy against the thesis's law" in text
    assert "| 3d-run1 | altitude |" in text
    assert (out / "figures" / "jumps.png").exists()
    assert (out / "figures" / "separation.png").exists()
