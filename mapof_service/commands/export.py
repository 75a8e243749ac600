"""``mapof-service export LOG.jsonl --geojson OUT``: a flight log as RFC 7946 GeoJSON.

One ``FeatureCollection`` (WGS-84, positions ``[lon, lat]`` as RFC 7946 orders them) that QGIS
and geojson.io open as they are:

- ``track``: a ``LineString`` of the flown path (the ticks' local positions through the log's
  ``LocalFrame``, the same conversion the service flies with);
- ``obstacle``: a ``Point`` per static obstacle (and mission exclusion zone) with its radius,
  and a ``Polygon`` of its security circle (``r_m`` + radius + own radius, 64 vertices);
- ``region_switch``: a ``Point`` where the law's region changed (``from_sigma``/``to_sigma``);
- ``waypoint_reached``: a ``Point`` where the mission progress advanced (``reached``/``count``);
- ``goal``: the mission header's goal.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from mapof_service.core.frames import LocalFrame

HELP = "Export a flight log as GeoJSON: track, obstacles, region switch points (QGIS, geojson.io)."

#: Vertices of an obstacle's security-circle polygon.
CIRCLE_VERTICES = 64


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the command's arguments."""
    parser.add_argument("log", type=Path, help="flight recorder JSONL file")
    parser.add_argument("--geojson", type=Path, required=True, metavar="OUT",
                        help="GeoJSON file to write (RFC 7946 FeatureCollection)")


def _position(frame: LocalFrame, x_m: float, y_m: float) -> list[float]:
    lat, lon = frame.to_geodetic(x_m, y_m)
    return [round(lon, 8), round(lat, 8)]  # RFC 7946: longitude first


def _feature(geometry: dict[str, Any], **properties: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def to_geojson(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The log's records as a GeoJSON ``FeatureCollection`` (ValueError without a header)."""
    header = next((r for r in records if r.get("type") == "mission"), None)
    if header is None or not isinstance(header.get("origin"), dict):
        raise ValueError("the log has no mission header with an origin")
    origin = header["origin"]
    frame = LocalFrame(float(origin["lat_deg"]), float(origin["lon_deg"]),
                       float(origin.get("alt_amsl_m", 0.0)))
    uav_id = header.get("uav_id")
    features: list[dict[str, Any]] = []
    ticks = [r for r in records if r.get("type") == "tick" and r.get("x_m") is not None]
    if len(ticks) >= 2:
        features.append(_feature(
            {"type": "LineString",
             "coordinates": [_position(frame, t["x_m"], t["y_m"]) for t in ticks]},
            kind="track", uav_id=uav_id, ticks=len(ticks),
        ))
    r_m = float(header.get("r_m", 0.0))
    own = float(header.get("vehicle_radius_m", 0.0))
    for index, (ox, oy, radius) in enumerate(header.get("obstacles") or []):
        features.append(_feature({"type": "Point", "coordinates": _position(frame, ox, oy)},
                                 kind="obstacle", index=index, radius_m=radius))
        security = r_m + radius + own
        ring = [
            _position(frame, ox + security * math.cos(a), oy + security * math.sin(a))
            for a in (2 * math.pi * k / CIRCLE_VERTICES for k in range(CIRCLE_VERTICES))
        ]
        ring.append(ring[0])  # closed; counter-clockwise (RFC 7946's exterior ring)
        features.append(_feature({"type": "Polygon", "coordinates": [ring]},
                                 kind="security_circle", index=index, radius_m=security))
    previous_sigma = previous_progress = None
    for tick in ticks:
        sigma, progress = tick.get("sigma"), tick.get("mission")
        point = {"type": "Point", "coordinates": _position(frame, tick["x_m"], tick["y_m"])}
        if sigma is not None and previous_sigma is not None and sigma != previous_sigma:
            features.append(_feature(point, kind="region_switch", from_sigma=previous_sigma,
                                     to_sigma=sigma, t_s=tick.get("t_s")))
        if sigma is not None:
            previous_sigma = sigma
        if progress is not None and previous_progress is not None and progress != previous_progress:
            features.append(_feature(point, kind="waypoint_reached", reached=progress[0],
                                     count=progress[1], t_s=tick.get("t_s")))
        previous_progress = progress
    goal = header.get("goal")
    if goal:
        features.append(_feature({"type": "Point", "coordinates": _position(frame, *goal[:2])},
                                 kind="goal"))
    return {"type": "FeatureCollection", "features": features}


def run(args: argparse.Namespace) -> int:
    """Exit 0 after writing the GeoJSON, 2 for an unreadable log or one without a header."""
    from mapof_service.mission.recorder import read_records

    try:
        collection = to_geojson(read_records(args.log))
        args.geojson.parent.mkdir(parents=True, exist_ok=True)
        args.geojson.write_text(json.dumps(collection, allow_nan=False) + "\n", encoding="utf-8")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"error: {args.log}: {exc}", file=sys.stderr)
        return 2
    kinds: dict[str, int] = {}
    for feature in collection["features"]:
        kinds[feature["properties"]["kind"]] = kinds.get(feature["properties"]["kind"], 0) + 1
    summary = ", ".join(f"{count} {kind}" for kind, count in kinds.items()) or "no features"
    print(f"wrote {args.geojson} ({summary})")
    return 0
