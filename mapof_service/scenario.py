"""Simulation scenario files (YAML): the paper's set-ups and your own.

Schema (all distances in metres in the local east/north frame, x = east, y = north)::

    name: paper-fig3                 # free text
    description: ...                 # optional free text
    law: {k_eta, k_g, k_zeta, r_m, r_d, temp_target_distance_m[, side_hysteresis_m]}
    control_law: mapof               # optional: mapof (default) or mapof_plus
    mapof_plus: {...}                # optional MapofPlusParams overrides (speed: the dynamics')
    dynamics: {mass_kg, k_d, dt_s, t_max_s, arrival_tolerance_m[, max_speed_m_s]}
    goal: [x, y]
    obstacles: [[x, y], [x, y, radius_m], ...]        # static obstacles
    starts: [[x, y], ...]                             # one run per start
    moving_obstacles: [{start: [x, y], goal: [x, y], radius_m: 0.0}, ...]
    drones: [{start: [x, y], goal: [x, y]}, ...]      # or: one run of a whole fleet

Every moving obstacle flies from its start to its goal under F1 alone with the same dynamics; it
restarts with every run. With ``drones``, every drone flies the scenario's law and sees the
others as moving obstacles (``goal`` and ``starts`` are then optional). Goals inside a static
obstacle's security circle are refused (``core.goals.check_goal``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from mapof_service.core.dynamics import SecondOrderParams
from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.core.goals import check_goal
from mapof_service.core.law import MapofParams
from mapof_service.core.law_plus import MapofPlusParams
from mapof_service.validation import InputFileError, describe_validation_error, read_yaml_mapping

Point = Annotated[
    tuple[float, float], Field(description="A point [x, y] in the local frame, metres.")
]
ObstacleEntry = Annotated[
    tuple[float, float] | tuple[float, float, Annotated[float, Field(ge=0)]],
    Field(description="A static obstacle [x, y] or [x, y, radius_m], metres."),
]


class MovingObstacleSpec(BaseModel):
    """An obstacle that flies from ``start`` to ``goal`` under F1 alone (e.g. another UAV)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    start: Point
    goal: Point
    radius_m: float = Field(default=0.0, ge=0, description="The obstacle's own radius, metres.")


class DroneSpec(BaseModel):
    """One drone of a fleet scenario: it flies the scenario's law from ``start`` to ``goal``."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    start: Point
    goal: Point
    uav_id: str = Field(
        default="", max_length=32, pattern=r"^[A-Za-z0-9_-]*$",
        description="Id (ties of mapof_plus's reciprocal rule); default uav<n>.",
    )
    radius_m: float = Field(default=0.0, ge=0, description="The drone's own radius, metres.")


class Scenario(BaseModel):
    """A simulation scenario: law, dynamics, goal, obstacles and the starts to fly from."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    name: str = Field(description="Scenario name, free text.")
    description: str = Field(default="", description="What the scenario reproduces.")
    law: MapofParams
    control_law: Literal["mapof", "mapof_plus"] = Field(
        default="mapof", description="The law flown (simulate --law overrides it)."
    )
    mapof_plus: MapofPlusParams | None = Field(
        default=None, description="mapof_plus parameter overrides (None: matched to dynamics)."
    )
    dynamics: SecondOrderParams
    goal: Point | None = Field(default=None, description="Goal of the starts' runs.")
    obstacles: list[ObstacleEntry] = Field(default_factory=list)
    starts: list[Point] = Field(default_factory=list, description="One run per start point.")
    moving_obstacles: list[MovingObstacleSpec] = Field(default_factory=list)
    drones: list[DroneSpec] = Field(
        default_factory=list, max_length=64, description="A fleet flying the law together."
    )

    @model_validator(mode="after")
    def _check_runs(self) -> Self:
        if not self.drones and (self.goal is None or not self.starts):
            raise ValueError("give goal and starts (one run per start), or drones (a fleet)")
        if self.starts and self.goal is None:
            raise ValueError("starts need a goal")
        goals = [("goal", self.goal)] if self.goal is not None else []
        goals += [(f"drones[{i}].goal", d.goal) for i, d in enumerate(self.drones)]
        for name, goal in goals:
            assert goal is not None
            verdict = check_goal(goal, self.static_obstacles(), self.law.r_m)
            if not verdict.valid:
                raise ValueError(f"{name}: {verdict.reason}")
        return self

    def static_obstacles(self) -> list[Obstacle]:
        """The static obstacles as core ``Obstacle`` values."""
        return [Obstacle(*entry) for entry in self.obstacles]

    def goal_point(self) -> Vec2:
        """The goal of the starts' runs as a ``Vec2`` (a fleet-only scenario has none)."""
        if self.goal is None:
            raise ValueError(f"scenario {self.name!r} has no goal (it is a fleet of drones)")
        return Vec2(*self.goal)


class ScenarioError(ValueError):
    """A scenario file cannot be read or is invalid; the message names the key and the value."""


def load_scenario(path: Path) -> Scenario:
    """Read and validate a scenario YAML file; raises ``ScenarioError`` with a readable message."""
    try:
        data = read_yaml_mapping(path)
    except InputFileError as error:
        raise ScenarioError(str(error)) from error
    try:
        return Scenario.model_validate(data)
    except ValidationError as error:
        raise ScenarioError(describe_validation_error(error, str(path))) from error
