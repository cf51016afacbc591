"""Geodetic <-> local ENU conversion about a geodetic origin (docs/design/flight.md §1).

The controller's frame is ENU: x east, y north, z up, metres, with its origin at a geodetic
point (latitude, longitude in degrees on WGS84, altitude in metres). Altitudes here are the
mission's AMSL altitudes used as ellipsoidal heights: over a mission area of a few kilometres
the geoid undulation is a constant offset that cancels between origin and waypoints.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TypeVar

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

Origin = tuple[float, float, float] | Sequence[float]
F = TypeVar("F", float, NDArray[np.float64])


def _origin(origin: Origin) -> tuple[float, float, float]:
    lat0, lon0, alt0 = (float(v) for v in origin)
    if not (np.isfinite(lat0) and np.isfinite(lon0) and np.isfinite(alt0)):
        raise ValueError(f"origin: expected three finite numbers, found {tuple(origin)!r}")
    if abs(lat0) > 90.0 or abs(lon0) > 180.0:
        raise ValueError(f"origin: latitude/longitude out of range: {tuple(origin)!r}")
    return lat0, lon0, alt0


def geodetic_to_local(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, origin: Origin
) -> NDArray[np.float64]:
    """ENU coordinates of geodetic points about `origin` (lat deg, lon deg, alt m).

    lat_deg, lon_deg, alt_m: arrays of one shape S (or scalars). Returns (*S, 3), metres.
    """
    lat0, lon0, alt0 = _origin(origin)
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    alt = np.asarray(alt_m, dtype=np.float64)
    e, n, u = pymap3d.geodetic2enu(lat, lon, alt, lat0, lon0, alt0)
    return np.stack(np.broadcast_arrays(e, n, u), axis=-1).astype(np.float64)


def local_to_geodetic(
    enu_m: ArrayLike, origin: Origin
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Geodetic coordinates of ENU points about `origin`.

    enu_m: (*S, 3) metres (x east, y north, z up). Returns (lat_deg, lon_deg, alt_m), each of
    shape S.
    """
    lat0, lon0, alt0 = _origin(origin)
    enu = np.asarray(enu_m, dtype=np.float64)
    if enu.shape[-1:] != (3,):
        raise ValueError(f"enu_m: expected shape (..., 3), found {enu.shape}")
    lat, lon, alt = pymap3d.enu2geodetic(enu[..., 0], enu[..., 1], enu[..., 2], lat0, lon0, alt0)
    return (
        np.asarray(lat, dtype=np.float64),
        np.asarray(lon, dtype=np.float64),
        np.asarray(alt, dtype=np.float64),
    )


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """[w, x, y, z] of the body-to-NED rotation for Z-Y-X Euler angles (rad), as MAVLink's
    attitude quaternions are written."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def quaternion_to_euler(q: list[float]) -> tuple[float, float, float]:
    """Inverse of :func:`euler_to_quaternion`: (roll, pitch, yaw) in radians."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


class LocalFrame:
    """Geodetic to the local ENU frame about ``origin`` (lat, lon deg, alt m), as
    ``pymap3d.geodetic2enu`` computes it on WGS-84: pymap3d's own operations in its order, with
    its (numpy) functions, but with what depends only on the origin worked out once instead of
    at every fix, so the numbers are the same to the last bit. The service converts every
    fix with it, the simulator every aircraft's position about its home."""

    def __init__(self, origin: tuple[float, float, float]):
        from pymap3d.ecef import geodetic2ecef
        from pymap3d.ellipsoid import Ellipsoid

        self.origin = origin
        ell = Ellipsoid.from_name("wgs84")
        self._a, self._b = ell.semimajor_axis, ell.semiminor_axis
        self._a2, self._ba2 = ell.semimajor_axis**2, (ell.semiminor_axis / ell.semimajor_axis) ** 2
        self._o = geodetic2ecef(*origin, ell)
        lat0, lon0 = np.radians(origin[0]), np.radians(origin[1])
        self._sc = (np.sin(lat0), np.cos(lat0), np.sin(lon0), np.cos(lon0))

    def enu(self, lat_deg: F, lon_deg: F, alt_m: F) -> tuple[F, F, F]:
        """East, north, up of a point, or of arrays of points element by element (each the
        same numbers as one at a time)."""
        lat, lon = np.radians(lat_deg), np.radians(lon_deg)
        # pymap3d.ecef.geodetic2ecef
        clat, slat = np.cos(lat), np.sin(lat)
        n = self._a2 / np.hypot(self._a * clat, self._b * slat)
        x = (n + alt_m) * clat * np.cos(lon)
        y = (n + alt_m) * clat * np.sin(lon)
        z = (n * self._ba2 + alt_m) * slat
        # pymap3d.ecef.uvw2enu of the difference to the origin's point
        x0, y0, z0 = self._o
        u, v, w = x - x0, y - y0, z - z0
        slat0, clat0, slon0, clon0 = self._sc
        t = clon0 * u + slon0 * v
        east = -slon0 * u + clon0 * v
        up = clat0 * t + slat0 * w
        north = -slat0 * t + clat0 * w
        return east, north, up
