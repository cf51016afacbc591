"""The study's pieces without a cluster: remedies per run, the plan, the report."""

import json
from pathlib import Path

import pytest

from swarm_guidance.params import Extensions
from swarm_guidance.scenario import load_scenario
from swarm_guidance.study import (
    REMEDIES,
    remedy_extensions,
    study_plan,
    study_point,
    study_report,
    write_report,
)

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"


def test_every_remedy_is_off_by_default_except_its_own_fields():
    sc = load_scenario(THESIS / "2d-run3.toml")
    assert remedy_extensions("thesis", sc) == Extensions()
    assert remedy_extensions("smooth", sc) == Extensions(smooth_band_m=8.0)  # 10 % of 80 m
    assert remedy_extensions("shrink", sc) == Extensions(shrink_to_m=60.0, shrink_time_s=20.0)
    assert remedy_extensions("knn", sc) == Extensions(knn=6.0)
    assert remedy_extensions("altitude", sc) is None  # 2D
    sc3 = load_scenario(THESIS / "3d-run1.toml")
    alt = remedy_extensions("altitude", sc3)
    assert alt is not None
    assert alt.altitude_gain == pytest.approx(sc3.params.gains.kc3 / 100.0)
    for name in REMEDIES:
        ext = remedy_extensions(name, sc3)
        assert ext is not None
        assert (ext == Extensions()) == (name == "thesis")
    with pytest.raises(ValueError, match="unknown remedy"):
        remedy_extensions("magic", sc)


def test_the_plan_is_every_scenario_with_every_remedy():
    plan = study_plan(THESIS, ("2d-run1", "3d-run1"))
    assert [(Path(p).stem, r) for p, r in plan][:2] == [("2d-run1", "thesis"), ("2d-run1", "blend")]
    assert len(plan) == 2 * len(REMEDIES)
    with pytest.raises(ValueError, match="no scenario"):
        study_plan(THESIS, ("2d-run9",))


def test_a_point_measures_its_run():
    row = study_point(str(THESIS / "2d-run1.toml"), "blend", 0.05)
    assert row["status"] == "ok"
    assert row["extensions"] == {"blend_rate": 5.0, "blend_steps": 5.0, "blend_time_s": 1.0}
    assert row["duration"] == pytest.approx(0.05)
    for k in ("jump_a", "jump_r", "separation_error", "lambda2_min", "lambda2_end"):
        assert row[k] >= 0.0
    assert set(row["criteria"]) == {str(k) for k in range(1, 11)}
    assert study_point(str(THESIS / "2d-run1.toml"), "altitude", 0.05)["status"] == "n/a"


def _row(remedy, jump_a, sep, crit6, lam=1.0):
    return {"scenario": "s", "remedy": remedy, "status": "ok", "jump_a": jump_a,
            "jump_r": jump_a / 2, "jump_a_any": jump_a, "neighbourhood_changes": 3,
            "separation_error": sep, "min_distance": 10.0, "lambda2_min": lam,
            "lambda2_end": lam, "criteria": {"1": True, "6": crit6, "10": None}}  # fmt: skip


def test_the_report_compares_each_remedy_with_the_thesis(tmp_path):
    rows = [_row("thesis", 0.8, 5.0, False), _row("blend", 0.008, 6.0, False),
            _row("smooth", 0.4, 1.0, True, lam=0.5)]  # fmt: skip
    text = study_report(rows, {"duration": 2.0, "wall_s": 1.0}, [], tmp_path)
    assert "| blend | 1 | 0.01 | 0.01 | 0 / 1 | 1 | 0 / 0 |" in text
    assert "| smooth | 1 | 0.5 | 0.5 | 1 / 0 | 0.5 | 1 / 0 |" in text
    assert "| s | thesis | 0.8 | 0.4 | 3 | 0.8 | 5 | 10 | 1 | 1 | 1/2 (sep) |" in text
    (tmp_path / "study.json").write_text(json.dumps({"meta": {"duration": 2.0}, "rows": rows}))
    path = write_report(tmp_path)
    assert path.read_text().startswith("# Study")
    assert (tmp_path / "figures" / "jumps.png").exists()
