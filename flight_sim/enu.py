"""Geodetic positions to local ENU about a fixed home, as ``pymap3d.geodetic2enu`` computes
them, with what depends only on the home computed once.

``pymap3d.geodetic2enu(lat, lon, h, *home)`` converts the home to ECEF, and takes the sines
and cosines of its latitude and longitude, at every call; the simulator converts every
aircraft's position about the one home at every navigation step. :class:`EnuFrame` keeps
those terms and carries out pymap3d's own operations (WGS-84, numpy), in its order, on the
aircraft's arrays, so the results are the same doubles.
"""

from __future__ import annotations

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


class EnuFrame:
    """Local ENU about ``home`` = ``(lat_deg, lon_deg, alt_m)`` (alt above the ellipsoid)."""

    def __init__(self, home: tuple[float, float, float]) -> None:
        self.home = home
        lat0, lon0, h0 = home
        ell = pymap3d.Ellipsoid.from_name("wgs84")
        self._a = ell.semimajor_axis
        self._b = ell.semiminor_axis
        self._a2 = ell.semimajor_axis**2
        self._ba2 = (ell.semiminor_axis / ell.semimajor_axis) ** 2
        self._x0, self._y0, self._z0 = pymap3d.geodetic2ecef(lat0, lon0, h0)
        lat0_rad, lon0_rad = np.radians(lat0), np.radians(lon0)
        self._cos_lat0, self._sin_lat0 = np.cos(lat0_rad), np.sin(lat0_rad)
        self._cos_lon0, self._sin_lon0 = np.cos(lon0_rad), np.sin(lon0_rad)

    def enu(
        self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """East, north, up (m) of the points ``(lat_deg, lon_deg, alt_m)``, each ``(n,)``."""
        lat, lon = np.radians(lat_deg), np.radians(lon_deg)
        alt = np.asarray(alt_m)
        # pymap3d.geodetic2ecef
        cos_lat, sin_lat = np.cos(lat), np.sin(lat)
        n_m = self._a2 / np.hypot(self._a * cos_lat, self._b * sin_lat)
        x = (n_m + alt) * cos_lat * np.cos(lon)
        y = (n_m + alt) * cos_lat * np.sin(lon)
        z = (n_m * self._ba2 + alt) * sin_lat
        # pymap3d.uvw2enu of the offset from the home
        u, v, w = x - self._x0, y - self._y0, z - self._z0
        t = self._cos_lon0 * u + self._sin_lon0 * v
        east = -self._sin_lon0 * u + self._cos_lon0 * v
        up = self._cos_lat0 * t + self._sin_lat0 * w
        north = -self._sin_lat0 * t + self._cos_lat0 * w
        return east, north, up
