"""The swarm's waypoints in local ENU: frames, origin, refusals, and the thesis files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from mission import (
    LocalWaypoints,
    Mission,
    MissionFileError,
    MissionItem,
    MissionWarning,
    geodetic_to_local,
    load_local_waypoints,
    local_waypoints,
    waypoints_mission,
)
from mission.model import Frame, GeoPoint
from mission.thesis import HOME, WAYPOINTS_ENU_M, write_thesis_missions

pytestmark = pytest.mark.timeout(30)

DATA = Path(__file__).parent / "data"
MISSIONS = Path(__file__).parents[3] / "scenarios" / "missions"
CMAC = (-35.363261, 149.16523, 584.0)


@pytest.mark.parametrize("name", ["sample.plan", "sample.waypoints"])
def test_samples_give_their_two_waypoints(name: str) -> None:
    wps = load_local_waypoints(DATA / name)
    assert isinstance(wps, LocalWaypoints)
    assert wps.source == DATA / name
    assert wps.origin == CMAC
    assert wps.enu_m.shape == (2, 3)
    assert wps.enu_m.dtype == np.float64
    assert not wps.enu_m.flags.writeable
    # Item 2 is relative to home (100 m), item 5 is AMSL (690 m = home + 106 m).
    first = geodetic_to_local(-35.359656, 149.169631, 584.0 + 100.0, CMAC)
    second = geodetic_to_local(-35.357853, 149.174031, 690.0, CMAC)
    np.testing.assert_allclose(wps.enu_m, [first, second], atol=1e-9)
    # Hand-worked magnitudes: about 400 m east, 400 m north; 100 m and 106 m up less the
    # Earth's curvature over that distance (d^2 / 2R, a few centimetres).
    assert wps.enu_m[0] == pytest.approx([400.0, 400.0, 100.0], abs=1.0)
    assert wps.enu_m[1] == pytest.approx([800.0, 600.0, 106.0], abs=1.0)
    assert 0.0 < 106.0 - wps.enu_m[1, 2] < 0.1


def test_both_formats_give_the_same_waypoints() -> None:
    a = load_local_waypoints(DATA / "sample.plan").enu_m
    b = load_local_waypoints(DATA / "sample.waypoints").enu_m
    np.testing.assert_array_equal(a, b)


def test_origin_override_shifts_the_frame() -> None:
    home = load_local_waypoints(DATA / "sample.plan")
    raised = load_local_waypoints(DATA / "sample.plan", origin=(CMAC[0], CMAC[1], CMAC[2] + 100))
    np.testing.assert_allclose(raised.enu_m, home.enu_m - [0.0, 0.0, 100.0], atol=1e-6)
    assert raised.origin == (CMAC[0], CMAC[1], CMAC[2] + 100)


def test_relative_and_amsl_frames_agree() -> None:
    home = GeoPoint(*CMAC)
    rel = Mission(items=(MissionItem.waypoint(-35.36, 149.17, 100.0,
                                              frame=Frame.GLOBAL_RELATIVE_ALT_INT),), home=home)
    amsl = Mission(items=(MissionItem.waypoint(-35.36, 149.17, 684.0, frame=Frame.GLOBAL_INT),),
                   home=home)
    np.testing.assert_array_equal(local_waypoints(rel)[0], local_waypoints(amsl)[0])


def test_terrain_frame_is_refused_with_a_clear_error(tmp_path: Path) -> None:
    text = (DATA / "sample.waypoints").read_text().replace("2\t0\t3\t16", "2\t0\t10\t16")
    path = tmp_path / "terrain.waypoints"
    path.write_text(text)
    with pytest.raises(MissionFileError) as info:
        load_local_waypoints(path)
    assert [str(p) for p in info.value.problems] == [
        f"{path}: line 4: frame: terrain-relative altitude (frame 10, GLOBAL_TERRAIN_ALT) is "
        "not supported: expected frame 0/5 (AMSL) or 3/6 (relative to home)"]


def test_mission_without_waypoints_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "loiter.waypoints"
    path.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.16523\t584\t1\n"
                    "1\t0\t3\t17\t0\t0\t60\t0\t-35.36\t149.17\t100\t1\n")
    with pytest.raises(MissionFileError, match="expected at least one NAV_WAYPOINT") as info:
        load_local_waypoints(path)
    assert "found none (items: NAV_LOITER_UNLIM)" in str(info.value)


def test_unknown_command_warns_but_waypoints_load(tmp_path: Path) -> None:
    path = tmp_path / "odd.waypoints"
    text = (DATA / "sample.waypoints").read_text()
    path.write_text(text.replace("3\t0\t2\t178", "3\t0\t2\t4242"))
    with pytest.warns(MissionWarning, match="line 5: command .* unknown command 4242"):
        wps = load_local_waypoints(path)
    assert wps.enu_m.shape == (2, 3)
    assert wps.item_indices == (1, 3)


def test_missing_home_and_bad_origin() -> None:
    no_home = Mission(items=(MissionItem.waypoint(-35.36, 149.17, 100.0),))
    with pytest.raises(MissionFileError, match="expected an origin or a home position"):
        local_waypoints(no_home)
    with pytest.raises(MissionFileError, match="expected a home position for an altitude"):
        local_waypoints(no_home, origin=CMAC)
    with pytest.raises(MissionFileError, match=r"origin: expected \[latitude deg"):
        local_waypoints(no_home, origin=(math.nan, 0.0, 0.0))


def test_waypoints_mission_inverts_local_waypoints() -> None:
    enu = np.array([[120.0, -340.0, 80.0], [-2000.0, 5000.0, 300.0]])
    for frame in (Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL):
        mission = waypoints_mission(enu, CMAC, frame=frame)
        assert all(item.frame == frame for item in mission.items)
        np.testing.assert_allclose(local_waypoints(mission)[0], enu, atol=1e-6)


@pytest.mark.parametrize("name", sorted(WAYPOINTS_ENU_M))
def test_thesis_missions_match_the_spec(name: str) -> None:
    wps = load_local_waypoints(MISSIONS / name)
    assert wps.origin == tuple(HOME)
    np.testing.assert_allclose(wps.enu_m, WAYPOINTS_ENU_M[name], atol=1e-3)


def test_thesis_spec_values_are_those_of_controller_spec_section_8() -> None:
    assert WAYPOINTS_ENU_M["thesis-2d.plan"][0][:2] == (400.0, 400.0)
    assert WAYPOINTS_ENU_M["thesis-2d.plan"][1][:2] == (800.0, 600.0)
    assert WAYPOINTS_ENU_M["thesis-3d-run1.plan"] == ((500, 500, 1400), (1000, 750, 1540))
    assert WAYPOINTS_ENU_M["thesis-3d-run2.plan"] == ((500, 500, 1400), (1000, 750, 1120))


def _leaves(node: object, where: str = "") -> list[tuple[str, object]]:
    """Every leaf of a parsed JSON document with its path, in document order."""
    if isinstance(node, dict):
        return [leaf for k, v in node.items() for leaf in _leaves(v, f"{where}/{k}")]
    if isinstance(node, list):
        return [leaf for i, v in enumerate(node) for leaf in _leaves(v, f"{where}/{i}")]
    return [(where, node)]


def test_thesis_files_are_up_to_date(tmp_path: Path) -> None:
    # The same document: every key, string, integer and the order of everything exactly;
    # the coordinates to within 2 units in the last place, since they come out of libm and
    # numpy's trigonometry, whose last bit differs between releases and between the code
    # paths numpy picks for a CPU (a longitude of thesis-2d.plan moved by one unit on a
    # fresh install on an AVX2 machine).
    for path in write_thesis_missions(tmp_path):
        written = _leaves(json.loads(path.read_text()))
        committed = _leaves(json.loads((MISSIONS / path.name).read_text()))
        assert [w for w, _ in written] == [w for w, _ in committed], path.name
        for (where, a), (_, b) in zip(written, committed, strict=True):
            assert type(a) is type(b), f"{path.name}{where}"
            if isinstance(a, float):
                assert isinstance(b, float)
                np.testing.assert_array_max_ulp(a, b, maxulp=2)
            else:
                assert a == b, f"{path.name}{where}"
