"""Wire contract (schema version 1): every message that crosses the fleet bus.

All messages are pydantic v2 models, JSON on the wire (UTF-8), validated straight from the received
bytes with ``Model.model_validate_json(payload)``. Unknown fields are rejected (``extra="forbid"``)
and every message carries ``schema_version`` so a receiver can refuse a message from a newer
sender with a clear error. Units are part of the field names. The key expressions the messages
travel on are in :mod:`peers.keys`; the byte-exact signing rules are in :mod:`peers.signing`
and ``docs/wire-protocol.md``.
"""

from __future__ import annotations

import enum
import json
import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

#: Current wire schema version; bump on any incompatible change.
SCHEMA_VERSION: Literal[1] = 1

#: Pattern for fleet, UAV and GCS identifiers (also a single Zenoh key chunk; see peers.keys).
ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$"

Identifier = Annotated[str, Field(pattern=ID_PATTERN)]
Latitude = Annotated[float, Field(ge=-90.0, le=90.0, allow_inf_nan=False)]
Longitude = Annotated[float, Field(ge=-180.0, le=180.0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class _WireModel(BaseModel):
    """Common settings of every wire message: frozen, strict about unknown fields."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class MissionState(enum.StrEnum):
    """The mission service's state, as published by every drone (the service's one state enum)."""

    CONNECTING = "connecting"
    READY = "ready"
    TAKEOFF = "takeoff"
    AVOIDING = "avoiding"
    ARRIVED = "arrived"
    HOLDING = "holding"
    LANDING = "landing"
    LANDED = "landed"
    RETURNING = "returning"
    STOOD_DOWN = "stood_down"
    FAILSAFE = "failsafe"
    STOPPED = "stopped"


class UavState(_WireModel):
    """One drone's state, published on ``mapof/<fleet>/uav/<id>/state`` at the control rate."""

    schema_version: Literal[1] = Field(default=1, description="Wire schema version.")
    fleet: Identifier = Field(description="Fleet namespace the sender belongs to.")
    uav_id: Identifier = Field(description="Sender's drone id (must match its key expression).")
    seq: int = Field(ge=0, description="Per-boot sequence number, +1 per message.")
    stamp_s: FiniteFloat = Field(
        description="Sender's monotonic clock, s: orders messages, never compared across hosts."
    )
    boot_id: str = Field(
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9_-]+$",
        description="Random per sender process start, so a restart (seq reset) is recognised.",
    )
    lat_deg: Latitude = Field(description="WGS-84 latitude, degrees.")
    lon_deg: Longitude = Field(description="WGS-84 longitude, degrees.")
    alt_amsl_m: FiniteFloat = Field(description="Altitude above mean sea level, m.")
    alt_rel_m: FiniteFloat = Field(description="Altitude relative to home, m.")
    velocity_north_m_s: FiniteFloat = Field(description="Velocity, NED north, m/s.")
    velocity_east_m_s: FiniteFloat = Field(description="Velocity, NED east, m/s.")
    velocity_down_m_s: FiniteFloat = Field(description="Velocity, NED down, m/s.")
    heading_deg: FiniteFloat = Field(
        ge=-360.0, le=360.0, description="Heading, degrees clockwise from north."
    )
    state: MissionState = Field(description="The mission service's state.")
    armed: bool = Field(description="Whether the vehicle is armed.")
    battery_percent: float | None = Field(
        default=None, ge=0.0, le=100.0, description="Remaining battery, %, or null if unknown."
    )
    radius_m: FiniteFloat = Field(
        gt=0.0, le=100.0, description="The vehicle's own safety radius, m."
    )
    max_speed_m_s: FiniteFloat = Field(
        ge=0.0, le=100.0, description="The vehicle's configured maximum speed, m/s."
    )
    tick_rate_hz: FiniteFloat = Field(ge=0.0, description="Measured control-loop rate, Hz.")
    period_error_p99_ms: FiniteFloat = Field(
        ge=0.0, description="99th percentile of the control-loop period error, ms."
    )


class UavStateEncoder:
    """Encodes a drone's own :class:`UavState` to JSON bytes without a model per tick.

    The fields that never change in a process (fleet, uav id, boot id, radius, maximum speed) are
    validated once, by building a ``UavState`` with them; ``encode`` checks each changing field
    against the model's own constraints (finite floats, latitude, longitude and heading ranges,
    battery 0-100 or null, seq >= 0, non-negative loop statistics, a real bool and state) and
    formats the document with ``repr`` of the floats, which round-trips exactly. Anything
    outside those checks (an int or a NaN where a float goes, a value out of range) takes the
    full path, ``UavState(...).model_dump_json()``, which raises pydantic's ``ValidationError``
    exactly as before. tests/peers/test_state_encoder.py pins that both paths agree on every
    input (same model after ``model_validate_json``, same refusals).

    Why: at 20 Hz every call runs cold; the model build plus ``model_dump_json`` cost ~65 µs of
    the tick on the test VM, this ~15 µs.
    """

    def __init__(
        self, *, fleet: str, uav_id: str, boot_id: str, radius_m: float, max_speed_m_s: float
    ) -> None:
        template = UavState(
            fleet=fleet, uav_id=uav_id, seq=0, stamp_s=0.0, boot_id=boot_id, lat_deg=0.0,
            lon_deg=0.0, alt_amsl_m=0.0, alt_rel_m=0.0, velocity_north_m_s=0.0,
            velocity_east_m_s=0.0, velocity_down_m_s=0.0, heading_deg=0.0,
            state=MissionState.CONNECTING, armed=False, radius_m=radius_m,
            max_speed_m_s=max_speed_m_s, tick_rate_hz=0.0, period_error_p99_ms=0.0,
        )
        self.fleet, self.uav_id, self.boot_id = template.fleet, template.uav_id, template.boot_id
        self._template = template
        head = (
            f'{{"schema_version":{SCHEMA_VERSION},"fleet":{json.dumps(template.fleet)},'
            f'"uav_id":{json.dumps(template.uav_id)},"seq":'
        )
        radius, max_speed = float(template.radius_m), float(template.max_speed_m_s)
        tail = f',"radius_m":{radius!r},"max_speed_m_s":{max_speed!r},"tick_rate_hz":'
        self._format = (
            head.replace("%", "%%") + '%d,"stamp_s":%r,"boot_id":'
            + json.dumps(template.boot_id).replace("%", "%%")
            + ',"lat_deg":%r,"lon_deg":%r,"alt_amsl_m":%r,"alt_rel_m":%r,'
            '"velocity_north_m_s":%r,"velocity_east_m_s":%r,"velocity_down_m_s":%r,'
            '"heading_deg":%r,"state":"%s","armed":%s,"battery_percent":%s'
            + tail.replace("%", "%%") + '%r,"period_error_p99_ms":%r}'
        )

    def encode(
        self,
        *,
        seq: int,
        stamp_s: float,
        lat_deg: float,
        lon_deg: float,
        alt_amsl_m: float,
        alt_rel_m: float,
        velocity_north_m_s: float,
        velocity_east_m_s: float,
        velocity_down_m_s: float,
        heading_deg: float,
        state: MissionState,
        armed: bool,
        battery_percent: float | None,
        tick_rate_hz: float,
        period_error_p99_ms: float,
    ) -> bytes:
        """The state's JSON (UTF-8); raises ``ValidationError`` where ``UavState`` would."""
        floats = (stamp_s, lat_deg, lon_deg, alt_amsl_m, alt_rel_m, velocity_north_m_s,
                  velocity_east_m_s, velocity_down_m_s, heading_deg, tick_rate_hz,
                  period_error_p99_ms)
        isfinite = math.isfinite
        checked = (
            seq.__class__ is int and seq >= 0
            and all(v.__class__ is float and isfinite(v) for v in floats)
            and -90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0
            and -360.0 <= heading_deg <= 360.0
            and tick_rate_hz >= 0.0 and period_error_p99_ms >= 0.0
            and armed.__class__ is bool and state.__class__ is MissionState
            and (battery_percent is None or (
                battery_percent.__class__ is float and 0.0 <= battery_percent <= 100.0))
        )
        if not checked:
            template = self._template
            return UavState(
                fleet=template.fleet, uav_id=template.uav_id, boot_id=template.boot_id,
                radius_m=template.radius_m, max_speed_m_s=template.max_speed_m_s, seq=seq,
                stamp_s=stamp_s, lat_deg=lat_deg, lon_deg=lon_deg,
                alt_amsl_m=alt_amsl_m, alt_rel_m=alt_rel_m,
                velocity_north_m_s=velocity_north_m_s, velocity_east_m_s=velocity_east_m_s,
                velocity_down_m_s=velocity_down_m_s, heading_deg=heading_deg, state=state,
                armed=armed, battery_percent=battery_percent, tick_rate_hz=tick_rate_hz,
                period_error_p99_ms=period_error_p99_ms,
            ).model_dump_json().encode()
        return (self._format % (
            seq, stamp_s, lat_deg, lon_deg, alt_amsl_m, alt_rel_m, velocity_north_m_s,
            velocity_east_m_s, velocity_down_m_s, heading_deg, state.value,
            "true" if armed else "false",
            "null" if battery_percent is None else repr(battery_percent),
            tick_rate_hz, period_error_p99_ms,
        )).encode()


class CommandVerb(enum.StrEnum):
    """What a :class:`MissionCommand` asks the drones to do."""

    START = "start"
    ABORT = "abort"
    HOLD = "hold"
    RESUME = "resume"
    LAND = "land"
    RTL = "rtl"
    SET_GOAL = "set_goal"
    SET_OBSTACLES = "set_obstacles"
    FORGET_PEER = "forget_peer"
    MISSION = "mission"


class GeoObstacle(_WireModel):
    """A static obstacle: a vertical cylinder around a GPS point."""

    lat_deg: Latitude = Field(description="WGS-84 latitude of the centre, degrees.")
    lon_deg: Longitude = Field(description="WGS-84 longitude of the centre, degrees.")
    radius_m: FiniteFloat = Field(gt=0.0, le=10_000.0, description="Obstacle radius, m.")


#: Most static obstacles one command may carry (bounds the work a receiver does per command).
MAX_OBSTACLES = 256


#: Most waypoints one mission may carry (with the obstacles: ~50 KB, under the 64 KiB bus bound).
MAX_WAYPOINTS = 256


class MissionWaypoint(_WireModel):
    """One waypoint of a ``mission``: GPS (``lat_deg``/``lon_deg``) or local (``x_m``/``y_m``)."""

    lat_deg: Latitude | None = Field(default=None, description="WGS-84 latitude, degrees.")
    lon_deg: Longitude | None = Field(default=None, description="WGS-84 longitude, degrees.")
    x_m: FiniteFloat | None = Field(
        default=None, ge=-100_000.0, le=100_000.0,
        description="East of the receiving drone's mission origin, m (instead of lat/lon).",
    )
    y_m: FiniteFloat | None = Field(
        default=None, ge=-100_000.0, le=100_000.0,
        description="North of the receiving drone's mission origin, m (instead of lat/lon).",
    )
    alt_rel_m: FiniteFloat = Field(
        ge=0.5, le=1000.0, description="Flight altitude to this waypoint, relative to home, m."
    )
    hold_s: FiniteFloat = Field(
        default=0.0, ge=0.0, le=3600.0, description="Time to hover at the waypoint, s."
    )

    @model_validator(mode="after")
    def _check_point(self) -> MissionWaypoint:
        gps = (self.lat_deg is not None, self.lon_deg is not None)
        local = (self.x_m is not None, self.y_m is not None)
        if gps not in ((True, True), (False, False)) or local not in ((True, True), (False, False)):
            raise ValueError("lat_deg/lon_deg and x_m/y_m each go together")
        if all(gps) == all(local):
            raise ValueError("a waypoint has either lat_deg/lon_deg or x_m/y_m")
        return self


class MissionEnd(enum.StrEnum):
    """What a drone does after the last waypoint of a ``mission``."""

    HOLD = "hold"
    LAND = "land"
    RTL = "rtl"


class MissionCommand(_WireModel):
    """A GCS command, sent as the payload of a query on ``mapof/<fleet>/uav/<id>/cmd``.

    ``signature`` is base64 Ed25519 over the canonical bytes described in :mod:`peers.signing`.
    """

    schema_version: Literal[1] = Field(default=1, description="Wire schema version.")
    command_id: str = Field(
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9_.:-]+$",
        description="Unique id of this command (e.g. a UUID4 hex).",
    )
    fleet: Identifier | None = Field(
        default=None,
        description="Fleet the command is for; when set, a drone of another fleet refuses it.",
    )
    issued_at_s: FiniteFloat = Field(
        ge=0.0, description="Issuer's wall clock (UNIX time), s, checked with a skew tolerance."
    )
    issuer: Identifier = Field(description="GCS id of the issuer.")
    counter: int = Field(
        ge=0, lt=2**63, description="Per-GCS-key strictly increasing counter (replay protection)."
    )
    targets: Literal["all"] | list[Identifier] = Field(
        description='"all", or the list of drone ids the command is for.'
    )
    verb: CommandVerb = Field(description="What to do.")
    goal_lat_deg: Latitude | None = Field(
        default=None, description="Goal latitude, degrees (set_goal; optional for start)."
    )
    goal_lon_deg: Longitude | None = Field(
        default=None, description="Goal longitude, degrees (set_goal; optional for start)."
    )
    goal_alt_rel_m: FiniteFloat | None = Field(
        default=None, ge=0.0, le=1000.0, description="Goal altitude relative to home, m."
    )
    obstacles: list[GeoObstacle] | None = Field(
        default=None,
        max_length=MAX_OBSTACLES,
        description="Static obstacles (set_obstacles: replaces the previous set; mission: the "
        "plan's exclusion fences, avoided besides the static obstacles while the mission lasts).",
    )
    waypoints: list[MissionWaypoint] | None = Field(
        default=None,
        min_length=1,
        max_length=MAX_WAYPOINTS,
        description="The mission's waypoints, flown in order (mission only).",
    )
    mission_end: MissionEnd | None = Field(
        default=None, description="After the last waypoint: hold, land or rtl (mission only)."
    )
    takeoff_alt_rel_m: FiniteFloat | None = Field(
        default=None, ge=0.5, le=1000.0,
        description="Takeoff altitude above home, m (mission only; default: the first "
        "waypoint's).",
    )
    peer_id: Identifier | None = Field(
        default=None,
        description="The drone to stop avoiding (forget_peer only): an orphan known to be down.",
    )
    signature: str | None = Field(
        default=None,
        max_length=128,
        description="Base64 Ed25519 signature of the canonical bytes (null only when insecure).",
    )

    @model_validator(mode="after")
    def _check_arguments(self) -> MissionCommand:
        goal = (self.goal_lat_deg, self.goal_lon_deg, self.goal_alt_rel_m)
        has_goal = [value is not None for value in goal]
        if any(has_goal) and not all(has_goal):
            raise ValueError("goal_lat_deg, goal_lon_deg and goal_alt_rel_m go together")
        if self.verb is CommandVerb.SET_GOAL and not all(has_goal):
            raise ValueError("verb set_goal needs goal_lat_deg, goal_lon_deg and goal_alt_rel_m")
        if all(has_goal) and self.verb not in (CommandVerb.SET_GOAL, CommandVerb.START):
            raise ValueError(f"verb {self.verb.value} takes no goal")
        if self.verb is CommandVerb.SET_OBSTACLES and self.obstacles is None:
            raise ValueError("verb set_obstacles needs obstacles (an empty list clears them)")
        if self.obstacles is not None and self.verb not in (
            CommandVerb.SET_OBSTACLES, CommandVerb.MISSION
        ):
            raise ValueError(f"verb {self.verb.value} takes no obstacles")
        mission = self.verb is CommandVerb.MISSION
        if mission and (self.waypoints is None or self.mission_end is None):
            raise ValueError("verb mission needs waypoints and mission_end")
        if self.verb is not CommandVerb.MISSION and (
            self.waypoints is not None or self.mission_end is not None
            or self.takeoff_alt_rel_m is not None
        ):
            raise ValueError(
                f"verb {self.verb.value} takes no waypoints, mission_end or takeoff_alt_rel_m"
            )
        if self.verb is CommandVerb.FORGET_PEER and self.peer_id is None:
            raise ValueError("verb forget_peer needs peer_id")
        if self.peer_id is not None and self.verb is not CommandVerb.FORGET_PEER:
            raise ValueError(f"verb {self.verb.value} takes no peer_id")
        if isinstance(self.targets, list) and not self.targets:
            raise ValueError('targets must be "all" or a non-empty list of drone ids')
        return self

    def is_for(self, uav_id: str) -> bool:
        """Whether ``uav_id`` is one of this command's targets."""
        return self.targets == "all" or uav_id in self.targets


class CommandAck(_WireModel):
    """A drone's reply to a :class:`MissionCommand` (the query's reply payload)."""

    schema_version: Literal[1] = Field(default=1, description="Wire schema version.")
    command_id: str = Field(
        max_length=64, description='Id of the command answered ("" if it could not be parsed).'
    )
    uav_id: Identifier = Field(description="The answering drone.")
    accepted: bool = Field(description="Whether the command was accepted and will be carried out.")
    reason: str = Field(
        default="", max_length=500, description="Why it was refused (a counted reason code first)."
    )
    state: MissionState = Field(description="The drone's mission state after handling the command.")


class ObstacleMap(_WireModel):
    """The fleet-wide static obstacle map, published by the GCS on ``mapof/<fleet>/obstacles``.

    Informational (for displays and third-party tools): drones act only on the signed
    ``set_obstacles`` command carrying the same list.
    """

    schema_version: Literal[1] = Field(default=1, description="Wire schema version.")
    fleet: Identifier = Field(description="Fleet namespace.")
    issuer: Identifier = Field(description="GCS id that published the map.")
    command_id: str = Field(max_length=64, description="The set_obstacles command that set it.")
    obstacles: list[GeoObstacle] = Field(
        max_length=MAX_OBSTACLES, description="The static obstacles."
    )


#: Most counters one status message may carry (bounds a receiver's work).
MAX_STATUS_COUNTERS = 256


class LocalPoint(_WireModel):
    """A point in the sender's local mission frame (x east, y north of its origin), m."""

    x_m: FiniteFloat = Field(description="East of the sender's origin, m.")
    y_m: FiniteFloat = Field(description="North of the sender's origin, m.")


class UavStatus(_WireModel):
    """Display-only data of one drone, on ``mapof/<fleet>/uav/<id>/status`` at most 2 Hz.

    Nothing here is used for avoidance (that is :class:`UavState`, unchanged); a receiver that
    cannot parse a status only loses a display.
    """

    schema_version: Literal[1] = Field(default=1, description="Status schema version.")
    fleet: Identifier = Field(description="Fleet namespace the sender belongs to.")
    uav_id: Identifier = Field(description="Sender's drone id (must match its key expression).")
    boot_id: str = Field(
        min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_-]+$",
        description="The sender's boot id (the same as in its UavState).",
    )
    seq: int = Field(ge=0, description="Per-boot status sequence number.")
    state: MissionState = Field(description="The mission service's state.")
    region: int | None = Field(
        default=None, ge=0, le=16, description="The MAPOF region the law is in (null: none)."
    )
    temporary_target: LocalPoint | None = Field(
        default=None, description="The temporary target the law steers to, if any."
    )
    waypoint_index: int | None = Field(
        default=None, ge=0, description="Index of the route waypoint being flown to."
    )
    waypoint_count: int | None = Field(default=None, ge=0, description="Waypoints in the route.")
    mission_reached: int | None = Field(
        default=None, ge=0, le=256,
        description="Mission progress k of k/n: waypoints reached (null: no mission).",
    )
    mission_count: int | None = Field(
        default=None, ge=1, le=256, description="Mission progress n of k/n: waypoints in it.",
    )
    mission_waypoints: list[LocalPoint] = Field(
        default_factory=list, max_length=MAX_WAYPOINTS,
        description="All the mission's waypoints in order, sender's local frame, m (display; "
        "the first mission_reached are reached, the rest remain; empty: no mission).",
    )
    goal_distance_m: FiniteFloat | None = Field(
        default=None, ge=0.0, description="Horizontal distance to the goal, m."
    )
    orphans: list[Identifier] = Field(
        default_factory=list, max_length=64,
        description="Peers this drone keeps as airborne orphans (their service went silent).",
    )
    alerts: list[Annotated[str, Field(max_length=200)]] = Field(
        default_factory=list, max_length=16, description="Current alerts, human-readable."
    )
    counters: dict[Identifier, Annotated[int, Field(ge=0)]] = Field(
        default_factory=dict, max_length=MAX_STATUS_COUNTERS,
        description="Bus counters: received, accepted and each refusal (see wire-protocol.md).",
    )
    origin_lat_deg: Latitude | None = Field(
        default=None, description="The sender's mission origin (its local frame), latitude, deg."
    )
    origin_lon_deg: Longitude | None = Field(
        default=None, description="The sender's mission origin, longitude, degrees."
    )
    origin_alt_amsl_m: FiniteFloat | None = Field(
        default=None, description="The sender's mission origin, altitude AMSL, m."
    )
    r_m_m: FiniteFloat | None = Field(
        default=None, ge=0.0, description="The law's security radius r_m, m (display)."
    )
    r_d_m: FiniteFloat | None = Field(
        default=None, ge=0.0, description="The law's acting radius r_d, m (display)."
    )
    goal: LocalPoint | None = Field(
        default=None, description="The goal being flown to, in the sender's local frame."
    )
    route: list[LocalPoint] = Field(
        default_factory=list, max_length=64,
        description="The route being flown (mapof_plus), sender's local frame (display).",
    )
    peer_ages_s: dict[Identifier, Annotated[float, Field(ge=0.0, allow_inf_nan=False)]] = Field(
        default_factory=dict, max_length=64,
        description="Age of each peer's last state as this drone sees it, s.",
    )
