"""Mission files: the project's YAML and QGroundControl ``.plan`` (JSON), read into one plan.

Pure apart from reading the file: :func:`load_mission_file` returns a :class:`MissionPlan` (the
waypoints, what to do after the last, the exclusion zones as obstacles) and every fault found,
each naming where it is (``mission.items[3].frame``) so ``mapof-gcs mission --check`` can list
them all. The mapping of QGC's items, frames and fences is tabled in docs/missions.md.

Every waypoint is also checked with :func:`mapof_service.core.goals.check_goal` against the
plan's own exclusion zones (the drone checks again with its own r_m, obstacles and geofence
when the mission arrives, and refuses by waypoint index).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from mapof_service.core.frames import LocalFrame
from mapof_service.core.goals import check_goal
from mapof_service.validation import InputFileError, read_input_bytes, read_yaml_document
from peers.wire import (
    MAX_OBSTACLES,
    MAX_WAYPOINTS,
    GeoObstacle,
    MissionEnd,
    MissionWaypoint,
)

#: Largest mission file read, bytes (a 256-item QGC plan is ~100 KB).
MAX_PLAN_BYTES = 1 << 20

NAV_WAYPOINT = 16
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_CHANGE_SPEED = 178

#: MAV_FRAME values QGC writes: global (AMSL), relative to home, terrain; the *_INT twins.
FRAME_GLOBAL = frozenset({0, 5})
FRAME_RELATIVE = frozenset({3, 6})
FRAME_TERRAIN = frozenset({10, 11})


@dataclass(frozen=True, slots=True)
class PlanFault:
    """One fault of a mission file: ``where`` (item index and field) and what is wrong."""

    where: str
    message: str

    def __str__(self) -> str:
        return f"{self.where}: {self.message}"


@dataclass(slots=True)
class MissionPlan:
    """A mission read from a file (valid only when ``faults`` is empty)."""

    waypoints: list[MissionWaypoint] = field(default_factory=list)
    mission_end: MissionEnd = MissionEnd.HOLD
    takeoff_alt_rel_m: float | None = None
    """The TAKEOFF item's altitude (QGC), m above home; ``None``: climb to the first waypoint's."""
    obstacles: list[GeoObstacle] = field(default_factory=list)
    """Exclusion fences as static obstacles (circles as they are, polygons: enclosing circle)."""
    faults: list[PlanFault] = field(default_factory=list)

    def fault(self, where: str, message: str) -> None:
        """Record a fault."""
        self.faults.append(PlanFault(where, message))


# --------------------------------------------------------------------------------- YAML format


class _YamlMission(BaseModel):
    """The project's mission YAML (see docs/missions.md)."""

    model_config = ConfigDict(extra="forbid")

    waypoints: list[MissionWaypoint] = Field(
        min_length=1, max_length=MAX_WAYPOINTS, description="Waypoints, flown in order."
    )
    mission_end: MissionEnd = Field(
        default=MissionEnd.HOLD, description="After the last waypoint: hold, land or rtl."
    )
    takeoff_alt_rel_m: float | None = Field(
        default=None, ge=0.5, le=1000.0, allow_inf_nan=False,
        description="Takeoff altitude above home, m (default: the first waypoint's).",
    )
    obstacles: list[GeoObstacle] = Field(
        default_factory=list, max_length=MAX_OBSTACLES,
        description="Exclusion zones, avoided while the mission lasts.",
    )


def _where(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def parse_yaml_mission(document: Any) -> MissionPlan:
    """The project's YAML mission (already loaded) as a plan; faults name ``waypoints[i].field``."""
    plan = MissionPlan()
    try:
        mission = _YamlMission.model_validate(document)
    except ValidationError as exc:
        for error in exc.errors(include_url=False):
            message = error["msg"].removeprefix("Value error, ")
            if error["type"] != "missing":
                shown = repr(error.get("input"))
                message += f" (value: {shown[:60]})"
            plan.fault(_where(tuple(error["loc"])), message)
        return plan
    plan.waypoints = list(mission.waypoints)
    plan.mission_end = mission.mission_end
    plan.takeoff_alt_rel_m = mission.takeoff_alt_rel_m
    plan.obstacles = list(mission.obstacles)
    _check_waypoints(plan, "waypoints")
    return plan


# ---------------------------------------------------------------------------------- QGC format


class _Bad(Exception):
    """A value of the wrong shape (becomes a fault)."""

    def __init__(self, where: str, message: str) -> None:
        super().__init__(message)
        self.where = where
        self.message = message


def _number(value: Any, where: str, *, nan_ok: bool = False) -> float:
    """A JSON number (QGC writes NaN as ``null``)."""
    if value is None and nan_ok:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _Bad(where, f"expected a number, got {value!r:.60}")
    number = float(value)
    if not nan_ok and not math.isfinite(number):
        raise _Bad(where, f"expected a finite number, got {value!r:.60}")
    return number


def _latlon(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) < 2:
        raise _Bad(where, f"expected [lat, lon], got {value!r:.60}")
    lat = _number(value[0], f"{where}[0]")
    lon = _number(value[1], f"{where}[1]")
    if not -90.0 <= lat <= 90.0:
        raise _Bad(f"{where}[0]", f"latitude {lat:g} outside [-90, 90]")
    if not -180.0 <= lon <= 180.0:
        raise _Bad(f"{where}[1]", f"longitude {lon:g} outside [-180, 180]")
    return lat, lon


def _int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _Bad(where, f"expected an integer, got {value!r:.60}")
    return value


def _params(item: dict[str, Any], where: str) -> list[float]:
    """``[p1..p7]``: QGC v2 writes seven params; v1 four params plus ``coordinate``."""
    params = item.get("params")
    if not isinstance(params, list):
        raise _Bad(f"{where}.params", f"expected a list of 7 numbers, got {params!r:.60}")
    if len(params) == 7:
        return [_number(p, f"{where}.params[{i}]", nan_ok=True) for i, p in enumerate(params)]
    if len(params) == 4 and "coordinate" in item:
        coordinate = item["coordinate"]
        if not isinstance(coordinate, list) or len(coordinate) != 3:
            raise _Bad(f"{where}.coordinate", f"expected [lat, lon, alt], got {coordinate!r:.60}")
        values = [*params, *coordinate]
        names = [f"params[{i}]" for i in range(4)] + [f"coordinate[{i}]" for i in range(3)]
        return [_number(p, f"{where}.{n}", nan_ok=True) for p, n in zip(values, names, strict=True)]
    raise _Bad(f"{where}.params", f"expected 7 params (or 4 with coordinate), got {len(params)}")


class _QgcReader:
    """Reads one ``.plan`` document into ``plan``, collecting faults (never raising)."""

    def __init__(self, document: Any) -> None:
        self.plan = MissionPlan()
        self.document = document
        self.home_amsl_m: float | None = None
        self.ended_at: int | None = None
        self._indices: list[int] = []
        """The item index of each waypoint (faults name items, not waypoints)."""

    def read(self) -> MissionPlan:
        doc, plan = self.document, self.plan
        if not isinstance(doc, dict):
            plan.fault("(top level)", "a .plan file is a JSON object")
            return plan
        if doc.get("fileType") != "Plan":
            plan.fault("fileType", f"expected \"Plan\", got {doc.get('fileType')!r:.60}")
        mission = doc.get("mission")
        if not isinstance(mission, dict):
            plan.fault("mission", "missing or not an object")
            return plan
        self._home(mission)
        items = mission.get("items")
        if not isinstance(items, list) or not items:
            plan.fault("mission.items", "missing, not a list, or empty")
        else:
            for index, item in enumerate(items):
                try:
                    self._item(index, item)
                except _Bad as bad:
                    plan.fault(bad.where, bad.message)
            if not plan.waypoints and not any(
                f.where.startswith("mission.items[") for f in plan.faults
            ):
                plan.fault("mission.items", "no waypoint to fly to")
            if len(plan.waypoints) > MAX_WAYPOINTS:
                plan.fault("mission.items", f"{len(plan.waypoints)} waypoints, at most "
                           f"{MAX_WAYPOINTS}")
        self._fence(doc.get("geoFence"))
        self._rally(doc.get("rallyPoints"))
        _check_waypoints(plan, "mission.items", indices=self._indices)
        return plan

    def _home(self, mission: dict[str, Any]) -> None:
        home = mission.get("plannedHomePosition")
        if home is None:
            return
        try:
            if not isinstance(home, list) or len(home) != 3:
                raise _Bad("mission.plannedHomePosition", f"expected [lat, lon, alt_amsl], "
                           f"got {home!r:.60}")
            _latlon(home, "mission.plannedHomePosition")
            self.home_amsl_m = _number(home[2], "mission.plannedHomePosition[2]")
        except _Bad as bad:
            self.plan.fault(bad.where, bad.message)

    def _item(self, index: int, item: Any) -> None:
        where = f"mission.items[{index}]"
        if not isinstance(item, dict):
            raise _Bad(where, "expected an object")
        kind = item.get("type")
        if kind == "ComplexItem":
            name = item.get("complexItemType", "?")
            raise _Bad(f"{where}.complexItemType",
                       f"complex item {name!r:.40} (survey, corridor scan, structure scan) not "
                       "supported: fly it as simple waypoints")
        if kind != "SimpleItem":
            raise _Bad(f"{where}.type", f"expected \"SimpleItem\", got {kind!r:.40}")
        command = _int(item.get("command"), f"{where}.command")
        if self.ended_at is not None:
            raise _Bad(f"{where}.command",
                       f"item after the mission's end (LAND/RTL at item {self.ended_at})")
        if command == DO_CHANGE_SPEED:
            raise _Bad(f"{where}.command", "DO_CHANGE_SPEED (178) not supported: the service's "
                       "speed bound (control.max_speed_m_s) sets the speed")
        if command not in (NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH):
            raise _Bad(f"{where}.command", f"command {command} not supported (16 waypoint, "
                       "22 takeoff, 21 land, 20 rtl are)")
        params = _params(item, where)
        if command == NAV_RETURN_TO_LAUNCH:
            self.plan.mission_end = MissionEnd.RTL
            self.ended_at = index
            return
        frame = _int(item.get("frame"), f"{where}.frame")
        lat, lon, alt = params[4], params[5], params[6]
        has_position = math.isfinite(lat) and math.isfinite(lon) and (lat, lon) != (0.0, 0.0)
        if command == NAV_LAND:
            self.ended_at = index
            self.plan.mission_end = MissionEnd.LAND
            if not has_position:
                return  # land where the last waypoint is
        if command == NAV_LAND:  # fly to it at the altitude flown so far, then land
            previous = self.plan.waypoints[-1].alt_rel_m if self.plan.waypoints else None
            alt_rel = previous if previous is not None else self.plan.takeoff_alt_rel_m or 0.0
        else:
            alt_rel = self._altitude(alt, frame, where, item)
        if command == NAV_TAKEOFF:
            if self.plan.waypoints:
                raise _Bad(f"{where}.command", "TAKEOFF after a waypoint")
            if alt_rel < 0.5:
                raise _Bad(f"{where}.params[6]", f"takeoff altitude {alt_rel:g} m < 0.5 m")
            self.plan.takeoff_alt_rel_m = alt_rel
            return  # a copter climbs vertically: the takeoff's position is not a waypoint
        if not has_position:
            raise _Bad(f"{where}.params[4]", "waypoint without a position (lat/lon NaN or 0)")
        _latlon([lat, lon], f"{where}.params[4:6]")
        hold_s = 0.0 if math.isnan(params[0]) else params[0]
        if command == NAV_LAND:
            hold_s = 0.0
        try:
            waypoint = MissionWaypoint(lat_deg=lat, lon_deg=lon, alt_rel_m=alt_rel, hold_s=hold_s)
        except ValidationError as exc:
            error = exc.errors(include_url=False)[0]
            name = {"alt_rel_m": "params[6]", "hold_s": "params[0]"}.get(
                str(error["loc"][0]) if error["loc"] else "", "params"
            )
            raise _Bad(f"{where}.{name}", error["msg"]) from None
        self.plan.waypoints.append(waypoint)
        self._indices.append(index)

    def _altitude(self, alt: float, frame: int, where: str, item: dict[str, Any]) -> float:
        if not math.isfinite(alt):
            raise _Bad(f"{where}.params[6]", "altitude is NaN")
        if frame in FRAME_RELATIVE:
            return alt
        if frame in FRAME_GLOBAL:
            # Also QGC's "above terrain" mode: frame 0, params[6] = AMSLAltAboveTerrain (the
            # terrain was resolved by QGC when planning).
            if self.home_amsl_m is None:
                raise _Bad(f"{where}.frame", "AMSL altitude (frame 0) needs "
                           "mission.plannedHomePosition to convert it to above home")
            return alt - self.home_amsl_m
        if frame in FRAME_TERRAIN:
            raise _Bad(f"{where}.frame", f"terrain frame ({frame}) refused: the service has no "
                       "terrain data (use relative or AMSL altitudes)")
        raise _Bad(f"{where}.frame", f"frame {frame} not supported (3 relative, 0 AMSL are)")

    def _fence(self, fence: Any) -> None:
        plan = self.plan
        if fence is None:
            return
        if not isinstance(fence, dict):
            plan.fault("geoFence", "expected an object")
            return
        version = fence.get("version")
        if version == 1:
            polygon = fence.get("polygon", [])
            if polygon:
                plan.fault("geoFence.polygon", "an inclusion fence (v1 polygon) is refused: the "
                           "service's geofence is failsafe.geofence_max_distance_m around its "
                           "origin; set it there")
            return
        if version != 2:
            plan.fault("geoFence.version", f"expected 1 or 2, got {version!r:.40}")
            return
        for key in ("circles", "polygons"):
            entries = fence.get(key, [])
            if not isinstance(entries, list):
                plan.fault(f"geoFence.{key}", "expected a list")
                continue
            for index, entry in enumerate(entries):
                where = f"geoFence.{key}[{index}]"
                try:
                    self._fence_entry(key, entry, where)
                except _Bad as bad:
                    plan.fault(bad.where, bad.message)
        if len(plan.obstacles) > MAX_OBSTACLES:
            plan.fault("geoFence", f"{len(plan.obstacles)} exclusion zones, at most "
                       f"{MAX_OBSTACLES}")

    def _fence_entry(self, key: str, entry: Any, where: str) -> None:
        if not isinstance(entry, dict):
            raise _Bad(where, "expected an object")
        inclusion = entry.get("inclusion")
        if not isinstance(inclusion, bool):
            raise _Bad(f"{where}.inclusion", f"expected true or false, got {inclusion!r:.40}")
        if inclusion:
            raise _Bad(f"{where}.inclusion", "inclusion fences are refused: the service's "
                       "geofence is failsafe.geofence_max_distance_m around its origin; set it "
                       "there")
        if key == "circles":
            circle = entry.get("circle")
            if not isinstance(circle, dict):
                raise _Bad(f"{where}.circle", "expected {center, radius}")
            lat, lon = _latlon(circle.get("center"), f"{where}.circle.center")
            radius = _number(circle.get("radius"), f"{where}.circle.radius")
        else:
            vertices = entry.get("polygon")
            if not isinstance(vertices, list) or len(vertices) < 3:
                raise _Bad(f"{where}.polygon", "expected at least 3 [lat, lon] vertices")
            points = [_latlon(v, f"{where}.polygon[{i}]") for i, v in enumerate(vertices)]
            lat, lon, radius = enclosing_circle(points)
        if not 0.0 < radius <= 10_000.0:
            raise _Bad(f"{where}", f"radius {radius:g} m outside (0, 10000]")
        self.plan.obstacles.append(GeoObstacle(lat_deg=lat, lon_deg=lon, radius_m=radius))

    def _rally(self, rally: Any) -> None:
        if isinstance(rally, dict) and rally.get("points"):
            self.plan.fault("rallyPoints.points", "rally points are not supported (RTL goes to "
                            "home); remove them")


def enclosing_circle(points: list[tuple[float, float]]) -> tuple[float, float, float]:
    """A circle holding every vertex: centred on the vertices' mean, radius to the farthest.

    Not the smallest enclosing circle, but never smaller than the polygon (an exclusion zone
    may only grow). Computed in a local frame at the first vertex: (lat_deg, lon_deg, radius_m).
    """
    frame = LocalFrame(points[0][0], points[0][1], 0.0)
    local = [frame.to_local(lat, lon) for lat, lon in points]
    cx = sum(p.x for p in local) / len(local)
    cy = sum(p.y for p in local) / len(local)
    radius = max(math.hypot(p.x - cx, p.y - cy) for p in local)
    lat, lon = frame.to_geodetic(cx, cy)
    return lat, lon, radius


def parse_qgc_plan(document: Any) -> MissionPlan:
    """A QGroundControl ``.plan`` document (already JSON-decoded) as a plan, with its faults."""
    return _QgcReader(document).read()


def _check_waypoints(plan: MissionPlan, prefix: str, indices: list[int] | None = None) -> None:
    """Every waypoint through check_goal against the plan's own exclusion zones."""
    if not plan.waypoints or not plan.obstacles:
        return
    first = plan.waypoints[0]
    frame = (
        LocalFrame(first.lat_deg, first.lon_deg, 0.0)
        if first.lat_deg is not None and first.lon_deg is not None
        else None
    )
    if frame is None:
        frame = LocalFrame(plan.obstacles[0].lat_deg, plan.obstacles[0].lon_deg, 0.0)
    zones = [(*frame.to_local(o.lat_deg, o.lon_deg), o.radius_m) for o in plan.obstacles]
    for number, waypoint in enumerate(plan.waypoints):
        if waypoint.lat_deg is None or waypoint.lon_deg is None:
            continue  # local waypoints are in the drone's frame: the drone checks them
        verdict = check_goal(frame.to_local(waypoint.lat_deg, waypoint.lon_deg), zones, 0.0)
        if not verdict.valid:
            index = indices[number] if indices is not None else number
            plan.fault(f"{prefix}[{index}]", f"inside an exclusion zone: {verdict.reason}")


def load_mission_file(path: Path) -> MissionPlan:
    """Read ``path`` (``.plan``: QGC JSON; anything else: the project's YAML) into a plan.

    Raises :class:`InputFileError` only when the file cannot be read or decoded at all; every
    other problem is a fault of the returned plan.
    """
    if path.suffix.lower() == ".plan":
        raw = read_input_bytes(path, max_bytes=MAX_PLAN_BYTES, what="a .plan file")
        try:
            document = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            raise InputFileError(f"{path}: not JSON: {exc}") from exc
        return parse_qgc_plan(document)
    return parse_yaml_mission(read_yaml_document(path))


__all__ = [
    "MissionPlan",
    "PlanFault",
    "enclosing_circle",
    "load_mission_file",
    "parse_qgc_plan",
    "parse_yaml_mission",
]
