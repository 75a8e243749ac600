"""Fleet scenarios for the demo: a geodetic origin, drones (start, goal, altitude), obstacles.

A fleet scenario is a YAML file (``configs/fleet/demo.yaml`` is the default)::

    name: demo
    fleet: demo                                   # Zenoh fleet name
    origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
    altitude_m: 5.0                               # default flight altitude, m above home
    max_speed_m_s: 0.85                           # the service's own speed bound
    mapof: {k_eta, k_g, k_zeta, r_m, r_d, temp_target_distance_m}
    control_law: mapof_plus                       # or mapof (the paper's law); default mapof_plus
    mapof_plus: {...}                             # optional MapofPlusParams overrides
    obstacles: [{x_m: -8.0, y_m: -0.5, radius_m: 0.0}, ...]
    drones: [{uav_id: uav1, start: [-20, 0], goal: [20, -1], altitude_m: 5.0}, ...]

Positions are local metres, x east and y north of the origin. :func:`opposing_lanes` builds the
documented ``--drones N`` layout in code.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from mapof_service.config import ControlLaw, GeoOrigin
from mapof_service.core.geometry import Obstacle
from mapof_service.core.law import MapofParams
from mapof_service.core.law_plus import MapofPlusParams
from mapof_service.validation import InputFileError, describe_validation_error, read_yaml_mapping

#: The fewest and most drones ``--drones`` accepts (the machine runs one service per drone).
MIN_DRONES = 2
MAX_DRONES = 16

Point = Annotated[
    tuple[float, float], Field(description="A point [x_m, y_m]: east and north of the origin, m.")
]


class _Model(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class DroneSpec(_Model):
    """One drone of the fleet: its id, where it stands, where it flies, how high."""

    uav_id: str = Field(
        min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$", description="Drone id."
    )
    start: Point = Field(description="Take-off point [x_m, y_m], local metres.")
    goal: Point = Field(description="Goal [x_m, y_m], local metres.")
    altitude_m: float | None = Field(
        default=None,
        gt=0.5,
        le=50.0,
        description="Flight altitude above home, m (default: the scenario's altitude_m).",
    )


class ObstacleSpec(_Model):
    """A static obstacle: a point in local metres and its own radius."""

    x_m: float = Field(description="East of the origin, m.")
    y_m: float = Field(description="North of the origin, m.")
    radius_m: float = Field(default=0.0, ge=0.0, le=100.0, description="Own radius, m.")


class FleetScenario(_Model):
    """A whole demo flight: where, who flies from where to where, and the law's parameters."""

    name: str = Field(min_length=1, description="Scenario name, free text.")
    description: str = Field(default="", description="What the scenario shows.")
    fleet: str = Field(
        default="demo",
        min_length=1,
        max_length=32,
        pattern=r"^[A-Za-z0-9_-]+$",
        description="Zenoh fleet name.",
    )
    origin: GeoOrigin = Field(description="Geodetic origin of the local frame (and the ground).")
    altitude_m: float = Field(
        default=5.0, gt=0.5, le=50.0, description="Default flight altitude above home, m."
    )
    max_speed_m_s: float = Field(
        default=0.85, gt=0.0, le=5.0, description="The services' horizontal speed bound, m/s."
    )
    mapof: MapofParams = Field(description="MAPOF law parameters shared by every drone.")
    control_law: ControlLaw = Field(
        default="mapof_plus", description="The law every drone flies (mapof_plus or mapof)."
    )
    mapof_plus: MapofPlusParams | None = Field(
        default=None, description="mapof_plus parameter overrides (None: the service defaults)."
    )
    obstacles: list[ObstacleSpec] = Field(default_factory=list, description="Static obstacles.")
    drones: list[DroneSpec] = Field(
        min_length=1, max_length=MAX_DRONES, description="The drones, 1 to 16."
    )
    time_limit_s: float = Field(
        default=90.0, gt=0.0, le=600.0, description="Time allowed from start to all arrived, s."
    )

    @model_validator(mode="after")
    def _check_drones(self) -> Self:
        ids = [drone.uav_id for drone in self.drones]
        duplicates = sorted({uav_id for uav_id in ids if ids.count(uav_id) > 1})
        if duplicates:
            raise ValueError(f"drones: uav_id must be unique, repeated: {duplicates}")
        for index, drone in enumerate(self.drones):
            for other in self.drones[index + 1 :]:
                gap_m = math.dist(drone.start, other.start)
                if gap_m < self.mapof.r_m:
                    raise ValueError(
                        f"drones: {drone.uav_id} and {other.uav_id} start {gap_m:.2f} m apart, "
                        f"closer than r_m = {self.mapof.r_m:g} m"
                    )
            for obstacle in self.obstacles:
                for name, point in (("start", drone.start), ("goal", drone.goal)):
                    gap_m = math.dist(point, (obstacle.x_m, obstacle.y_m)) - obstacle.radius_m
                    if gap_m < self.mapof.r_m:
                        raise ValueError(
                            f"drones: {drone.uav_id}.{name} {list(point)} is {gap_m:.2f} m from "
                            f"the obstacle at ({obstacle.x_m:g}, {obstacle.y_m:g}), inside "
                            f"r_m = {self.mapof.r_m:g} m"
                        )
        return self

    def altitude_of(self, drone: DroneSpec) -> float:
        """The flight altitude of ``drone``, m above home."""
        return drone.altitude_m if drone.altitude_m is not None else self.altitude_m

    def static_obstacles(self) -> list[Obstacle]:
        """The static obstacles as core values."""
        return [Obstacle(o.x_m, o.y_m, o.radius_m) for o in self.obstacles]


class FleetScenarioError(ValueError):
    """A fleet scenario file cannot be read or is invalid; the message names the key and value."""


def load_fleet_scenario(path: Path) -> FleetScenario:
    """Read and validate a fleet scenario YAML file (``FleetScenarioError`` when it is bad)."""
    try:
        data = read_yaml_mapping(path)
    except InputFileError as error:
        raise FleetScenarioError(str(error)) from error
    try:
        return FleetScenario.model_validate(data)
    except ValidationError as error:
        raise FleetScenarioError(describe_validation_error(error, str(path))) from error


#: The default scenario as a file in a checkout (``default_scenario()`` is the same, built in,
#: so an installed package needs no data files; a test pins that the two agree).
DEFAULT_SCENARIO_PATH = Path(__file__).resolve().parents[2] / "configs" / "fleet" / "demo.yaml"


def default_scenario() -> FleetScenario:
    """Issue 10's demo fleet: a head-on pair and a crossing pair between two obstacles."""
    return FleetScenario.model_validate(
        {
            "name": "demo",
            "description": "four drones between two static obstacles - a head-on pair and a "
            "crossing pair.",
            "fleet": "demo",
            "origin": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0},
            "altitude_m": 5.0,
            "max_speed_m_s": 0.85,
            "mapof": {
                "k_eta": 1.0,
                "k_g": 2.0,
                "k_zeta": 2.0,
                "r_m": 3.0,
                "r_d": 6.0,
                "temp_target_distance_m": 8.0,
            },
            "control_law": "mapof_plus",
            "time_limit_s": 150.0,
            "obstacles": [{"x_m": -8.0, "y_m": -0.5}, {"x_m": 8.0, "y_m": -1.5}],
            "drones": [
                {"uav_id": "uav1", "start": [-20.0, 0.0], "goal": [20.0, 0.0]},
                {"uav_id": "uav2", "start": [20.0, 0.0], "goal": [-20.0, 0.0]},
                {"uav_id": "uav3", "start": [-12.0, -16.0], "goal": [12.0, 16.0]},
                {"uav_id": "uav4", "start": [12.0, -16.0], "goal": [-12.0, 16.0]},
            ],
        }
    )


#: Opposing lanes: lane spacing (north), half length (east), goal skew (north) and the shift of
#: the eastbound starts, metres. The skew and shift break the mirror symmetry of head-on pairs.
LANE_SPACING_M = 4.0
LANE_HALF_LENGTH_M = 20.0
LANE_GOAL_SKEW_M = 1.0
LANE_START_SHIFT_M = 0.6


def opposing_lanes(count: int, base: FleetScenario) -> FleetScenario:
    """The documented ``--drones N`` layout: N drones on parallel east-west lanes, alternating.

    Lane ``i`` (0-based) lies ``LANE_SPACING_M`` apart in north, centred on the origin. Even
    drones fly east from x = -20 m, odd drones fly west from x = +20 m, each to the *mirrored* lane
    (lane N-1-i) on the far side, skewed north by ``LANE_GOAL_SKEW_M`` (eastbound) or south
    (westbound); eastbound starts are shifted north by ``LANE_START_SHIFT_M``. So every drone
    crosses every other near the middle; the static obstacles, altitude, speed and law are
    those of ``base``.
    """
    if not MIN_DRONES <= count <= MAX_DRONES:
        raise FleetScenarioError(
            f"--drones must be between {MIN_DRONES} and {MAX_DRONES}, got {count}"
        )
    lanes = [(index - (count - 1) / 2.0) * LANE_SPACING_M for index in range(count)]
    drones = []
    for index in range(count):
        eastbound = index % 2 == 0
        direction = 1.0 if eastbound else -1.0
        start_y = lanes[index] + (LANE_START_SHIFT_M if eastbound else 0.0)
        goal_y = lanes[count - 1 - index] + direction * LANE_GOAL_SKEW_M
        drones.append(
            DroneSpec(
                uav_id=f"uav{index + 1}",
                start=(-direction * LANE_HALF_LENGTH_M, start_y),
                goal=(direction * LANE_HALF_LENGTH_M, goal_y),
            )
        )
    obstacles = _obstacles_clear_of(base, drones)
    try:
        return FleetScenario.model_validate(
            {
                **base.model_dump(),
                "name": f"opposing-lanes-{count}",
                "description": f"{count} drones on opposing lanes (generated, docs/demo.md).",
                "drones": [d.model_dump() for d in drones],
                "obstacles": [o.model_dump() for o in obstacles],
                "time_limit_s": min(600.0, base.time_limit_s + 10.0 * (count - 2)),
            }
        )
    except ValidationError as error:
        raise FleetScenarioError(describe_validation_error(error, f"--drones {count}")) from error


def _obstacles_clear_of(base: FleetScenario, drones: list[DroneSpec]) -> list[ObstacleSpec]:
    # Keep only the base obstacles no start or goal of the layout falls inside.
    kept = []
    for obstacle in base.obstacles:
        centre = (obstacle.x_m, obstacle.y_m)
        clear = all(
            math.dist(point, centre) - obstacle.radius_m >= base.mapof.r_m
            for drone in drones
            for point in (drone.start, drone.goal)
        )
        if clear:
            kept.append(obstacle)
    return kept
