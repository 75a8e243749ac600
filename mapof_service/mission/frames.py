"""Geodetic ↔ local ENU conversion around the mission origin (pymap3d, WGS-84)."""

from __future__ import annotations

import math

import pymap3d

from mapof_service.core.geometry import Vec2


class LocalFrame:
    """The local horizontal frame: x east, y north, metres, tangent at the origin."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> None:
        self.lat_deg = lat_deg
        self.lon_deg = lon_deg
        self.alt_amsl_m = alt_amsl_m

    def to_local(self, lat_deg: float, lon_deg: float) -> Vec2:
        """Project a geodetic point (at the origin's altitude) into the local frame, metres."""
        east, north, _ = pymap3d.geodetic2enu(
            lat_deg, lon_deg, self.alt_amsl_m, self.lat_deg, self.lon_deg, self.alt_amsl_m
        )
        return Vec2(float(east), float(north))

    def to_geodetic(self, x_m: float, y_m: float) -> tuple[float, float]:
        """(lat_deg, lon_deg) of a local point, at the origin's altitude."""
        lat, lon, _ = pymap3d.enu2geodetic(
            x_m, y_m, 0.0, self.lat_deg, self.lon_deg, self.alt_amsl_m
        )
        return (float(lat), float(lon))


def is_valid_fix(lat_deg: float, lon_deg: float) -> bool:
    """Whether a reported position is a real fix (finite and not ArduPilot's (0, 0) placeholder)."""
    if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)):
        return False
    return not (lat_deg == 0.0 and lon_deg == 0.0)
