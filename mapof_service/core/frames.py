"""Geodetic ↔ local ENU conversion around the mission origin (pymap3d, WGS-84)."""

from __future__ import annotations

import math

import pymap3d

from mapof_service.core.geometry import Vec2


class LocalFrame:
    """The local horizontal frame: x east, y north, metres, tangent at the origin.

    ``to_local`` is pymap3d's ``geodetic2enu``. ``to_geodetic`` inverts it by Newton steps on
    ``geodetic2enu`` from a first guess scaled by the frame's Jacobian at the origin (also from
    pymap3d): pymap3d's own ``enu2geodetic`` goes through an iterative ECEF→geodetic solve that
    costs ~10x more, too much for every tick on a Pi.
    """

    #: Newton stops when the local residual is below this, metres.
    _TOLERANCE_M = 1e-4

    def __init__(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> None:
        # Built once: pymap3d otherwise looks the ellipsoid up by name on every call (~25 %).
        self._ellipsoid = pymap3d.Ellipsoid.from_name("wgs84")
        self.lat_deg = lat_deg
        self.lon_deg = lon_deg
        self.alt_amsl_m = alt_amsl_m
        step_deg = 1e-4
        north = self.to_local(lat_deg + step_deg, lon_deg)
        east = self.to_local(lat_deg, lon_deg + step_deg)
        self._deg_per_m_north = step_deg / north.y
        self._deg_per_m_east = step_deg / east.x

    def to_local(self, lat_deg: float, lon_deg: float) -> Vec2:
        """Project a geodetic point (at the origin's altitude) into the local frame, metres."""
        east, north, _ = pymap3d.geodetic2enu(
            lat_deg,
            lon_deg,
            self.alt_amsl_m,
            self.lat_deg,
            self.lon_deg,
            self.alt_amsl_m,
            ell=self._ellipsoid,
        )
        return Vec2(float(east), float(north))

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
