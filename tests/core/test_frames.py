"""The local frame's cached conversion against pymap3d's geodetic2enu (the reference)."""

from __future__ import annotations

import math

import pymap3d
from hypothesis import given, settings
from hypothesis import strategies as st

from mapof_service.core.frames import LocalFrame


@settings(max_examples=200, deadline=None)
@given(
    lat0=st.floats(-85.0, 85.0),
    lon0=st.floats(-180.0, 180.0),
    alt0=st.floats(-400.0, 5000.0),
    dlat=st.floats(-0.05, 0.05),
    dlon=st.floats(-0.05, 0.05),
)
def test_to_local_is_pymap3d_geodetic2enu(
    lat0: float, lon0: float, alt0: float, dlat: float, dlon: float
) -> None:
    """to_local equals pymap3d.geodetic2enu at the origin's altitude to within 1 µm (±5 km)."""
    frame = LocalFrame(lat0, lon0, alt0)
    lat, lon = lat0 + dlat, lon0 + dlon
    east, north, _ = pymap3d.geodetic2enu(lat, lon, alt0, lat0, lon0, alt0)
    local = frame.to_local(lat, lon)
    assert math.isclose(local.x, float(east), abs_tol=1e-6)
    assert math.isclose(local.y, float(north), abs_tol=1e-6)


def test_origin_is_zero_and_axes_point_east_north() -> None:
    """The origin maps to (0, 0); a point north has y > 0, a point east x > 0."""
    frame = LocalFrame(47.397742, 8.545594, 488.0)
    assert frame.to_local(47.397742, 8.545594) == (0.0, 0.0)
    assert frame.to_local(47.398742, 8.545594).y > 100.0
    assert frame.to_local(47.397742, 8.546594).x > 70.0
