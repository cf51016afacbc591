"""The launcher's pure parts, without SITL: homes, ports, command lines, the serve command."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from swarm_guidance.sitl import (
    DEFAULTS_IN_TREE,
    InstancePorts,
    SitlConfig,
    SitlSetupError,
    find_defaults,
    home_offsets_enu,
    identity_parm,
    instance_command,
    instance_homes,
    port_layout,
    ring_radius_m,
    serve_command,
    takeoff_altitudes,
)

HOME = (-35.363261, 149.165230, 584.0)


# -- homes: hand-worked ENU offsets


def test_line_facing_north_stands_west_to_east():
    pos, hdg = home_offsets_enu(3, "line", 60.0, 0.0)
    # facing north, the line runs east-west; vehicle 0 on the left (west)
    np.testing.assert_allclose(pos, [[-60.0, 0.0, 0.0], [0.0, 0.0, 0.0], [60.0, 0.0, 0.0]],
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(hdg, [0.0, 0.0, 0.0])


def test_line_facing_east_stands_north_to_south():
    pos, hdg = home_offsets_enu(2, "line", 60.0, 90.0)
    # facing east, the left is north: vehicle 0 30 m north, vehicle 1 30 m south
    np.testing.assert_allclose(pos[:, :2], [[0.0, 30.0], [0.0, -30.0]], atol=1e-12)
    np.testing.assert_allclose(hdg, [90.0, 90.0])


def test_ring_of_four_faces_counter_clockwise():
    pos, hdg = home_offsets_enu(4, "ring", 60.0, 0.0)
    r = 60.0 / (2.0 * math.sin(math.pi / 4))  # 42.426 m: the square's side is the spacing
    assert ring_radius_m(4, 60.0) == pytest.approx(42.42640687)
    # vehicle 0 east of the centre facing north (the given heading), then south facing east...
    np.testing.assert_allclose(pos[:, :2], [[r, 0.0], [0.0, -r], [-r, 0.0], [0.0, r]],
                               atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(hdg, [0.0, 90.0, 180.0, 270.0], atol=1e-9)


def test_ring_of_six_is_a_hexagon_of_the_spacing():
    pos, _ = home_offsets_enu(6, "ring", 60.0, 30.0)
    np.testing.assert_allclose(np.linalg.norm(pos, axis=1), 60.0)  # hexagon: radius = side


@pytest.mark.parametrize("layout", ["line", "ring"])
@pytest.mark.parametrize("count", [2, 3, 7])
def test_neighbours_are_the_spacing_apart(layout, count):
    pos, _ = home_offsets_enu(count, layout, 45.0, 17.0)
    gaps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    np.testing.assert_allclose(gaps, 45.0)
    np.testing.assert_allclose(pos.mean(axis=0), 0.0, atol=1e-9)  # centred on --home


def test_one_vehicle_sits_on_home():
    for layout in ("line", "ring"):
        pos, hdg = home_offsets_enu(1, layout, 60.0, 250.0)
        np.testing.assert_allclose(pos, 0.0, atol=1e-12)
        assert hdg[0] == pytest.approx(250.0)


def test_unknown_layout_is_refused():
    with pytest.raises(SitlSetupError, match="line or ring"):
        home_offsets_enu(2, "grid")


def test_geodetic_homes_match_the_local_metres():
    homes = instance_homes(HOME, 3, "line", 60.0, 0.0)
    assert homes.shape == (3, 4)
    # 1 degree of longitude at latitude phi and height h is (pi / 180) (N + h) cos(phi), N the
    # WGS-84 prime vertical radius: 90 883 m at -35.36 deg on the ellipsoid, 90 891 m at 584 m
    # (a part in 1e4), so 60 m east is 0.000660 deg
    a, e2 = 6378137.0, 6.69437999014e-3
    phi = math.radians(HOME[0])
    n_m = a / math.sqrt(1.0 - e2 * math.sin(phi) ** 2)
    deg_lon_m = math.pi / 180.0 * (n_m + HOME[2]) * math.cos(phi)
    assert deg_lon_m == pytest.approx(90891.2, abs=0.1)
    np.testing.assert_allclose(homes[:, 1] - HOME[1], np.array([-60.0, 0.0, 60.0]) / deg_lon_m,
                               atol=1e-8)  # fmt: skip
    np.testing.assert_allclose(homes[:, 0], HOME[0], atol=1e-8)
    np.testing.assert_allclose(homes[:, 2], HOME[2])  # every home at the centre's altitude
    e, n, _ = pymap3d.geodetic2enu(homes[:, 0], homes[:, 1], HOME[2], *HOME)
    np.testing.assert_allclose(np.column_stack([e, n]), [[-60, 0], [0, 0], [60, 0]], atol=1e-3)


def test_takeoff_altitudes_are_staggered():
    np.testing.assert_allclose(takeoff_altitudes(4, 80.0, 10.0), [80.0, 90.0, 100.0, 110.0])
    np.testing.assert_allclose(takeoff_altitudes(3, 100.0, -20.0), [100.0, 80.0, 60.0])
    with pytest.raises(SitlSetupError, match="above 0 m"):
        takeoff_altitudes(3, 30.0, -20.0)


# -- ports


def test_port_layout_is_base_plus_ten_per_vehicle():
    ports = port_layout(3, 14550)
    assert ports[0] == InstancePorts(0, 1, 14550, 14551, 14552, 5501)
    assert ports[1] == InstancePorts(1, 2, 14560, 14561, 14562, 5511)
    assert ports[2] == InstancePorts(2, 3, 14570, 14571, 14572, 5521)


def test_port_layout_is_refused_outside_the_port_range_or_on_sitl_ports():
    with pytest.raises(SitlSetupError, match="65535"):
        port_layout(2, 65530)
    with pytest.raises(SitlSetupError, match="1024"):
        port_layout(1, 80)
    with pytest.raises(SitlSetupError, match=r"\[5501\]"):  # vehicle 2's service port
        port_layout(2, 5491)
    with pytest.raises(SitlSetupError, match="--count"):
        port_layout(0)
    with pytest.raises(SitlSetupError, match="--count"):
        port_layout(250)  # 250 is the launcher's own system id


# -- command lines


def test_instance_command_of_vehicle_two():
    ports = port_layout(2, 14550)[1]
    cmd = instance_command("/opt/ap/arduplane", "/opt/ap/plane.parm", "/w/vehicle-2/identity.parm",
                           ports, (-35.5, 149.25, 584.0, 90.0), speedup=2.0)  # fmt: skip
    assert cmd == [
        "/opt/ap/arduplane", "-I", "1", "-w", "--model", "plane", "--speedup", "2",
        "--defaults", "/opt/ap/plane.parm,/w/vehicle-2/identity.parm",
        "--home", "-35.50000000,149.25000000,584.00,90.0",
        "--serial0", "udpclient:127.0.0.1:14560",
        "--serial1", "udpclient:127.0.0.1:14561",
        "--serial2", "udpclient:127.0.0.1:14562",
    ]  # fmt: skip


def test_identity_file_names_the_system_id_both_ways():
    assert identity_parm(7).splitlines() == ["MAV_SYSID 7", "SYSID_THISMAV 7"]


def test_serve_command_listens_on_every_serial0():
    cmd = serve_command(port_layout(3, 14550))
    assert " ".join(cmd) == (
        "swarm-guidance serve --connect udpin:127.0.0.1:14550 --connect udpin:127.0.0.1:14560 "
        "--connect udpin:127.0.0.1:14570 --vehicles 1-3 --autopilot ardupilot --take-control "
        "--stop-unused-streams --mission MISSION_FILE --informed INFORMED_IDS"
    )
    one = serve_command(port_layout(1, 20000), mission="field.plan", informed="1")
    assert one[one.index("--vehicles") + 1] == "1"
    assert one[-4:] == ["--mission", "field.plan", "--informed", "1"]


# -- configuration


def _tree(tmp_path: Path) -> Path:
    binary = tmp_path / "ardupilot" / "build" / "sitl" / "bin" / "arduplane"
    binary.parent.mkdir(parents=True)
    binary.write_text("#!/bin/sh\nexit 0\n")
    binary.chmod(0o755)
    return binary


def test_defaults_file_is_found_in_the_binarys_tree(tmp_path):
    binary = _tree(tmp_path)
    assert find_defaults(binary) is None
    parm = tmp_path / "ardupilot" / DEFAULTS_IN_TREE
    parm.parent.mkdir(parents=True)
    parm.write_text("AIRSPEED_CRUISE 22\n")
    assert find_defaults(binary) == parm.resolve()
    cfg = SitlConfig(count=2, home=HOME, binary=binary).resolved({})
    assert cfg.defaults == parm.resolve()


def test_binary_comes_from_the_environment(tmp_path):
    binary = _tree(tmp_path)
    parm = tmp_path / "plane.parm"
    parm.write_text("")
    cfg = SitlConfig(count=1, home=HOME, defaults=parm).resolved({"ARDUPLANE_SITL": str(binary)})
    assert cfg.binary == binary
    with pytest.raises(SitlSetupError, match="ARDUPLANE_SITL"):
        SitlConfig(count=1, home=HOME, defaults=parm).resolved({})


def test_bad_options_are_refused_before_anything_starts(tmp_path):
    binary = _tree(tmp_path)
    parm = tmp_path / "plane.parm"
    parm.write_text("")
    ok = SitlConfig(count=2, home=HOME, binary=binary, defaults=parm)
    ok.resolved({})
    for change, match in (({"speedup": 0.0}, "--speedup"), ({"spacing_m": -5.0}, "--spacing"),
                          ({"home": (95.0, 0.0, 0.0)}, "--home"),
                          ({"altitude_base_m": -10.0}, "--altitudes"),
                          ({"defaults": tmp_path / "no.parm"}, "no such defaults"),
                          ({"workdir": tmp_path / "a,b"}, "comma")):  # fmt: skip
        with pytest.raises(SitlSetupError, match=match):
            SitlConfig(**{**ok.__dict__, **change}).resolved({})
