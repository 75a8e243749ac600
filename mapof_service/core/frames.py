"""Geodetic ↔ local ENU conversion around the mission origin (WGS-84, pymap3d's formulas)."""

from __future__ import annotations

import math

import pymap3d

from mapof_service.core.geometry import Vec2


class LocalFrame:
    """The local horizontal frame: x east, y north, metres, tangent at the origin.

    ``to_local`` is pymap3d's ``geodetic2enu`` (geodetic → ECEF, minus the origin's ECEF,
    rotated into the origin's ENU), written out with ``math`` and with the origin's ECEF point
    and its sines and cosines computed once: the same formulas to within rounding (< 1 µm,
    pinned against pymap3d by tests/core/test_frames.py), but ~1.5 µs instead of ~9 µs (pymap3d
    does the scalar maths through numpy ufuncs and redoes the origin on every call) and, run
    cold once per 50 ms tick, ~60 µs less of the tick on this VM. ``to_geodetic`` inverts it by
    Newton steps on ``to_local`` from a first guess scaled by the frame's Jacobian at the
    origin: pymap3d's own ``enu2geodetic`` goes through an iterative ECEF→geodetic solve that
    costs ~10x more, too much for every tick on a Pi.
    """

    #: Newton stops when the local residual is below this, metres.
    _TOLERANCE_M = 1e-4

    def __init__(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> None:
        ellipsoid = pymap3d.Ellipsoid.from_name("wgs84")
        self._a_m = float(ellipsoid.semimajor_axis)
        self._b_m = float(ellipsoid.semiminor_axis)
        self._b2_over_a2 = (self._b_m / self._a_m) ** 2
        self.lat_deg = lat_deg
        self.lon_deg = lon_deg
        self.alt_amsl_m = alt_amsl_m
        lat0, lon0 = math.radians(lat_deg), math.radians(lon_deg)
        self._sin_lat0, self._cos_lat0 = math.sin(lat0), math.cos(lat0)
        self._sin_lon0, self._cos_lon0 = math.sin(lon0), math.cos(lon0)
        self._x0_m, self._y0_m, self._z0_m = self._ecef(lat_deg, lon_deg)
        step_deg = 1e-4
        north = self.to_local(lat_deg + step_deg, lon_deg)
        east = self.to_local(lat_deg, lon_deg + step_deg)
        self._deg_per_m_north = step_deg / north.y
        self._deg_per_m_east = step_deg / east.x

    def _ecef(self, lat_deg: float, lon_deg: float) -> tuple[float, float, float]:
        """ECEF of a point at the origin's altitude (pymap3d's ``geodetic2ecef``), metres."""
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        a, alt = self._a_m, self.alt_amsl_m
        prime_vertical = a * a / math.hypot(a * cos_lat, self._b_m * sin_lat)
        horizontal = (prime_vertical + alt) * cos_lat
        return (
            horizontal * math.cos(lon),
            horizontal * math.sin(lon),
            (prime_vertical * self._b2_over_a2 + alt) * sin_lat,
        )

    def to_local(self, lat_deg: float, lon_deg: float) -> Vec2:
        """Project a geodetic point (at the origin's altitude) into the local frame, metres."""
        x, y, z = self._ecef(lat_deg, lon_deg)
        u, v, w = x - self._x0_m, y - self._y0_m, z - self._z0_m
        # pymap3d's uvw2enu with the origin's sines and cosines
        t = self._cos_lon0 * u + self._sin_lon0 * v
        east = -self._sin_lon0 * u + self._cos_lon0 * v
        north = -self._sin_lat0 * t + self._cos_lat0 * w
        return Vec2(east, north)

    def to_geodetic(self, x_m: float, y_m: float) -> tuple[float, float]:
        """(lat_deg, lon_deg) of a local point (the inverse of ``to_local``, to 0.1 mm)."""
        lat = self.lat_deg + y_m * self._deg_per_m_north
        lon = self.lon_deg + x_m * self._deg_per_m_east
        for _ in range(4):
            here = self.to_local(lat, lon)
            dx, dy = x_m - here.x, y_m - here.y
            if abs(dx) < self._TOLERANCE_M and abs(dy) < self._TOLERANCE_M:
                break
            lat += dy * self._deg_per_m_north
            lon += dx * self._deg_per_m_east
        return (lat, lon)


def is_valid_fix(lat_deg: float, lon_deg: float) -> bool:
    """Whether a reported position is a real fix (finite and not ArduPilot's (0, 0) placeholder)."""
    if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)):
        return False
    return not (lat_deg == 0.0 and lon_deg == 0.0)
