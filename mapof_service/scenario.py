"""Simulation scenario files (YAML): the paper's set-ups and your own.

Schema (all distances in metres in the local east/north frame, x = east, y = north)::

    name: paper-fig3                 # free text
    description: ...                 # optional free text
    law: {k_eta, k_g, k_zeta, r_m, r_d, temp_target_distance_m[, side_hysteresis_m]}
    dynamics: {mass_kg, k_d, dt_s, t_max_s, arrival_tolerance_m[, max_speed_m_s]}
    goal: [x, y]
    obstacles: [[x, y], [x, y, radius_m], ...]        # static obstacles
    starts: [[x, y], ...]                             # one run per start
    moving_obstacles: [{start: [x, y], goal: [x, y], radius_m: 0.0}, ...]

Every moving obstacle flies from its start to its goal under F1 alone with the same dynamics; it
restarts with every run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from mapof_service.core.dynamics import SecondOrderParams
from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.core.law import MapofParams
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


class Scenario(BaseModel):
    """A simulation scenario: law, dynamics, goal, obstacles and the starts to fly from."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    name: str = Field(description="Scenario name, free text.")
    description: str = Field(default="", description="What the scenario reproduces.")
    law: MapofParams
    dynamics: SecondOrderParams
    goal: Point
    obstacles: list[ObstacleEntry] = Field(default_factory=list)
    starts: list[Point] = Field(min_length=1, description="One run per start point.")
    moving_obstacles: list[MovingObstacleSpec] = Field(default_factory=list)

    def static_obstacles(self) -> list[Obstacle]:
        """The static obstacles as core ``Obstacle`` values."""
        return [Obstacle(*entry) for entry in self.obstacles]

    def goal_point(self) -> Vec2:
        """The goal as a ``Vec2``."""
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
