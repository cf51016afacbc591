"""Scaling a scenario by the design rules (swarm_guidance.scale), and the loader's APF check."""

from __future__ import annotations

import math
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from swarm_guidance.errors import ScenarioError
from swarm_guidance.params import apf_b
from swarm_guidance.potentials import g
from swarm_guidance.scale import ApfWarning, apf_check, scale_document, to_toml
from swarm_guidance.scenario import load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[3]
THESIS = ROOT / "scenarios" / "thesis"


def scaled(name: str, tmp_path: Path, **kw):
    src = THESIS / name
    doc = tomllib.loads(src.read_text())
    out = tmp_path / "scaled.toml"
    new, notes = scale_document(doc, src, out=out, **kw)
    out.write_text(to_toml(new))
    return load_scenario(src), load_scenario(out), notes


def test_2d_run1_to_a_22_mps_plane_with_80_m_separation(tmp_path):
    src, sc, notes = scaled("2d-run1.toml", tmp_path, cruise_mps=22.0, separation_m=80.0,
                            sensing_m=450.0)  # fmt: skip
    a, gs, ag = sc.params.agent, sc.params.gains, src.params.agent
    k = 4.0
    assert (a.separation, a.sensing_range, a.cruise_speed) == (80.0, 450.0, 22.0)
    # c by (r_sep - r0)^2: b / a is the thesis's
    assert gs.apf_c == pytest.approx(50.0 * (78.0 / 18.0) ** 2, abs=1e-3)
    assert sc.params.apf_b / gs.apf_a == pytest.approx(src.params.apf_b / 2.0, rel=1e-5)
    assert gs.apf_a == pytest.approx(2.0 / k)
    # the APF force at a given multiple of r_sep is the source's: with the wingspan kept, on
    # the attracting side (the repelling one is r0's, which did not grow)
    for m in (1.3, 1.5, 2.5, 5.0):
        f_src = g(m * ag.separation, 2.0, src.params.apf_b, 50.0, ag.wingspan)
        f_new = g(m * a.separation, gs.apf_a, sc.params.apf_b, gs.apf_c, a.wingspan)
        assert f_new == pytest.approx(f_src, rel=0.02)
    # ... and everywhere with the wingspan scaled too
    _, big, _ = scaled("2d-run1.toml", tmp_path, cruise_mps=22.0, separation_m=80.0,
                       sensing_m=450.0, wingspan_m=8.0)  # fmt: skip
    bg = big.params.gains
    assert bg.apf_c == pytest.approx(16 * 50.0)
    for m in (0.3, 0.5, 0.8, 1.0, 1.5, 2.5):
        f_src = g(m * ag.separation, 2.0, src.params.apf_b, 50.0, ag.wingspan)
        f_new = g(m * 80.0, bg.apf_a, big.params.apf_b, bg.apf_c, 8.0)
        assert f_new == pytest.approx(f_src, rel=1e-5, abs=1e-9)
    # inline waypoints and rings scale by k, so the target gains divide by k
    assert np.allclose(sc.waypoints_m[:, :2], k * src.waypoints_m[:, :2])
    assert np.allclose(np.linalg.norm(sc.initial.R[:, :2], axis=1),
                       k * np.linalg.norm(src.initial.R[:, :2], axis=1))  # fmt: skip
    assert gs.ko1 == pytest.approx(0.008 / k)
    assert gs.ko2 == pytest.approx(0.003 / k)
    assert (gs.kc1, gs.kd, gs.kp1) == (5.0, 10.0, 0.1)  # kept
    # limits from cruise and bank
    assert a.max_yaw_rate == pytest.approx(9.80665 * math.tan(math.radians(45.0)) / 22.0, abs=1e-4)
    assert a.max_speed == pytest.approx(22.0 * 25.0 / 10.0)
    assert sc.switch_radius_m == pytest.approx(80.0)
    assert sc.duration == pytest.approx(80.0 * k / 2.2, abs=0.1)
    assert np.allclose(sc.initial.u, 22.0)
    assert any("apf_c" in n for n in notes)


def test_3d_run1_with_a_mission_file_scales_altitudes_and_takes_the_legs_from_the_file(tmp_path):
    from mission import load_local_waypoints

    plan = ROOT / "scenarios" / "missions" / "sitl-3leg.plan"
    src, sc, _ = scaled("3d-run1.toml", tmp_path, cruise_mps=20.0, separation_m=40.0,
                        sensing_m=300.0, bank_deg=30.0, max_accel_mps2=2.0,
                        mission=plan)  # fmt: skip
    new = np.asarray(load_local_waypoints(plan).enu_m)
    lam = np.linalg.norm(np.diff(new, axis=0), axis=1).mean() / np.linalg.norm(
        np.diff(src.waypoints_m, axis=0), axis=1).mean()  # fmt: skip
    assert sc.params.gains.ko3 == pytest.approx(0.001 / lam, rel=1e-4)
    assert sc.params.agent.max_accel == 2.0
    # altitudes scale about their mean: the spread doubles
    z0, z1 = src.initial.R[:, 2], sc.initial.R[:, 2]
    assert z1.mean() == pytest.approx(z0.mean())
    assert np.ptp(z1) == pytest.approx(2.0 * np.ptp(z0))
    assert np.allclose(sc.waypoints_m, new)


def test_scaling_refuses_a_separation_beyond_the_sensing_range(tmp_path):
    with pytest.raises(ScenarioError, match="sensing"):
        scaled("2d-run1.toml", tmp_path, cruise_mps=22.0, separation_m=80.0, sensing_m=60.0)


def test_the_loader_warns_on_an_enormous_b_and_says_how_c_scales(tmp_path):
    doc = tomllib.loads((THESIS / "2d-run1.toml").read_text())
    doc["agent"]["separation"] = 50.0  # with apf_c = 50: b = a e^46 = 2e20
    assert apf_b(2.0, 50.0, 2.0, 50.0) == pytest.approx(2.06e20, rel=0.01)
    with pytest.raises(ScenarioError, match="apf_c = 356 keeps") as e:
        scenario_from_dict(doc, source=tmp_path / "s.toml")
    assert "gains.apf_c" in str(e.value)
    doc["agent"]["separation"] = 30.0  # e^15.7: in use but warned
    with pytest.warns(ApfWarning, match=r"c scales with \(r_sep - r0\)\^2: apf_c = 121"):
        scenario_from_dict(doc, source=tmp_path / "s.toml")
    doc["gains"]["apf_c"] = 121.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scenario_from_dict(doc, source=tmp_path / "s.toml")  # scaled as the rule says: quiet


def test_every_shipped_scenario_passes_the_apf_check():
    for p in sorted((ROOT / "scenarios").rglob("*.toml")):
        doc = tomllib.loads(p.read_text())
        if "agent" not in doc and "gains" not in doc:
            continue  # a sweep file
        a, gn = doc.get("agent", {}), doc.get("gains", {})
        assert apf_check(a.get("separation", 20.0), a.get("wingspan", 2.0),
                         gn.get("apf_c", 50.0)) is None, p  # fmt: skip


def test_the_command_line_writes_a_valid_scenario_with_its_rules(tmp_path):
    from swarm_guidance.cli import main

    out = tmp_path / "big.toml"
    assert main(["scenario", "scale", str(THESIS / "2d-run1.toml"), "--cruise", "22",
                 "--separation", "80", "--sensing", "450", "--out", str(out)]) == 0  # fmt: skip
    text = out.read_text()
    assert text.startswith("# lengths x 4")
    assert load_scenario(out).params.gains.apf_c == pytest.approx(938.889, abs=1e-3)
