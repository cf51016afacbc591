"""The thesis reference missions (docs/design/law.md §8) as .plan files.

Waypoints are ENU metres about the home position. Home is the Canberra Model Aircraft Club
field (CMAC), -35.363261 deg, 149.165230 deg, 584 m AMSL: a real model-aircraft field and the
default home of ArduPilot's SITL, so the files fly unchanged there.
The 2D runs give no altitude; their waypoints lie in the plane z = 0 (home altitude), the
plane the planar model flies in: `advance_waypoint` measures 3D distances, so any other height
would keep a 2D swarm from ever reaching a waypoint. The 2D plan is for the planar model; the
3D plans are the ones to fly with aircraft.

Each waypoint is stored as latitude, longitude and altitude above home (frame
GLOBAL_RELATIVE_ALT), computed so that `load_local_waypoints` returns the reference runs' ENU
coordinates to well under 1 mm. The ENU z of a point at constant height drops with distance
by the Earth's curvature, so the stored altitudes are a few centimetres above the nominal ones.

Regenerate with `python -m mission.thesis scenarios/missions`.
"""

from __future__ import annotations

import sys
from pathlib import Path

from mission.io import write_mission
from mission.local import waypoints_mission
from mission.model import GeoPoint, Mission

HOME = GeoPoint(-35.363261, 149.165230, 584.0)
ALTITUDE_2D_M = 0.0

#: file name -> waypoints (x east, y north, z up), metres about HOME.
WAYPOINTS_ENU_M: dict[str, tuple[tuple[float, float, float], ...]] = {
    "thesis-2d.plan": ((400.0, 400.0, ALTITUDE_2D_M), (800.0, 600.0, ALTITUDE_2D_M)),
    "thesis-3d-run1.plan": ((500.0, 500.0, 1400.0), (1000.0, 750.0, 1540.0)),
    "thesis-3d-run2.plan": ((500.0, 500.0, 1400.0), (1000.0, 750.0, 1120.0)),
}


def thesis_mission(name: str) -> Mission:
    """The mission of one thesis file (a key of WAYPOINTS_ENU_M)."""
    return waypoints_mission(WAYPOINTS_ENU_M[name], HOME)


def write_thesis_missions(directory: str | Path) -> list[Path]:
    """Write every thesis mission into `directory`; return the paths written."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in WAYPOINTS_ENU_M:
        path = out / name
        write_mission(thesis_mission(name), path)
        paths.append(path)
    return paths


if __name__ == "__main__":
    for written in write_thesis_missions(sys.argv[1] if len(sys.argv) > 1 else "."):
        print(written)
