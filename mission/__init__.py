"""Mission files, geodetic frames, waypoint sequencing and the MAVLink mission protocol.

- Files: `read_mission` / `write_mission` for QGroundControl .plan and WPL 110 files.
- Model: `Mission`, `MissionItem`, `GeoPoint`, `Frame`, `Command`.
- Frames: `geodetic_to_local` / `local_to_geodetic` (ENU about a geodetic origin, pymap3d).
- The swarm's waypoints: `load_local_waypoints` -> `LocalWaypoints` (ENU, metres).
- Sequencing: `advance_waypoint` (docs/design/law.md §8).
- Protocol: `mission.protocol` (upload / download over pymavlink, and a vehicle side); it is
  not imported here, so importing `mission` does not import pymavlink.
"""

from mission.errors import (
    MissionError,
    MissionFileError,
    MissionProtocolError,
    MissionWarning,
    Problem,
)
from mission.frames import geodetic_to_local, local_to_geodetic
from mission.io import parse_mission, read_mission, write_mission
from mission.local import LocalWaypoints, load_local_waypoints, local_waypoints, waypoints_mission
from mission.model import Command, Frame, GeoPoint, Mission, MissionItem, PlanSettings
from mission.sequencing import advance_waypoint

__all__ = [
    "Command",
    "Frame",
    "GeoPoint",
    "LocalWaypoints",
    "Mission",
    "MissionError",
    "MissionFileError",
    "MissionItem",
    "MissionProtocolError",
    "MissionWarning",
    "PlanSettings",
    "Problem",
    "advance_waypoint",
    "geodetic_to_local",
    "load_local_waypoints",
    "local_to_geodetic",
    "local_waypoints",
    "parse_mission",
    "read_mission",
    "waypoints_mission",
    "write_mission",
]
