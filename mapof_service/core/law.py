"""The MAPOF law (seed paper eqs. 1-8): space partition, switching function and forces.

Readings of the printed equations (see ``docs/mapof-law.md`` and the project's seed-reading notes):

- ``mu = atan2(eta - zeta)`` (quadrant-aware), ``theta = atan(R_m / |eta - zeta|)``.
- ``p1 = zeta + R_m n`` and ``p2 = zeta - R_m n`` with ``n`` the unit *left* normal of the
  obstacle-to-goal direction; the cone at the goal through ``zeta`` and ``p_i`` is the half of the
  obstacle's shadow (where the straight line to the goal is blocked) on ``p_i``'s side.
- Region 3 is the shadow half on ``p1``'s side and pulls to ``g2* = zeta + D n`` (its own side);
  region 2 is ``p2``'s half and pulls to ``g1* = zeta - D n``. ``D`` is the configured temporary
  target distance (plus the obstacle's own radius).
- Regions 2/3 apply while ``R_m <= |xi - zeta| < R_d`` (the printed ``|eta - zeta|`` is a misprint).
- Only the obstacle with the smallest clearance inside its detection radius is used.

Everything is computed with dot and cross products on plain floats; trigonometry is used only for
the reported angles ``mu`` and ``theta``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import NamedTuple, Self

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from mapof_service.core.geometry import NonFiniteInputError, Obstacle, ObstacleArray, Vec2

REGION_ATTRACT = 1
"""Region 1: attraction to the goal (no obstacle in the way)."""
REGION_AVOID_P2 = 2
"""Region 2: in the obstacle's shadow on ``p2``'s side, pulled to ``g1*``."""
REGION_AVOID_P1 = 3
"""Region 3: in the obstacle's shadow on ``p1``'s side, pulled to ``g2*``."""
REGION_REPEL = 4
"""Region 4: inside the security circle, pushed straight away from the obstacle."""


class PaperConditionWarning(UserWarning):
    """The temporary targets lie inside the detection area (paper's ``d > 1 + r_d / r_m`` fails)."""


class MapofParams(BaseModel):
    """Parameters of the MAPOF law; forces are in newtons when positions are in metres."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    k_eta: float = Field(gt=0, description="Attraction gain towards the goal, N/m.")
    k_g: float = Field(gt=0, description="Attraction gain towards a temporary target, N/m.")
    k_zeta: float = Field(gt=0, description="Repulsion gain inside the security circle, N/m.")
    r_m: float = Field(gt=0, description="Security radius around an obstacle, metres.")
    r_d: float = Field(gt=0, description="Detection radius around an obstacle, metres (> r_m).")
    temp_target_distance_m: float = Field(
        gt=0,
        description=(
            "Distance of the temporary targets g1*, g2* from the obstacle centre, metres "
            "(the paper's d * r_m); must exceed r_m."
        ),
    )
    side_hysteresis_m: float = Field(
        default=0.1,
        ge=0,
        description=(
            "Lateral band around the goal-obstacle line, metres, inside which a UAV already "
            "avoiding on one side keeps that side (so regions 2 and 3 cannot flip every tick)."
        ),
    )

    @model_validator(mode="after")
    def _check_radii(self) -> Self:
        if self.r_m >= self.r_d:
            raise ValueError(
                f"r_m ({self.r_m}) must be smaller than r_d ({self.r_d}): the security circle "
                "lies inside the detection circle"
            )
        if self.temp_target_distance_m <= self.r_m:
            raise ValueError(
                f"temp_target_distance_m ({self.temp_target_distance_m}) must exceed r_m "
                f"({self.r_m}): a temporary target inside the security circle is unreachable"
            )
        if not self.paper_condition_holds:
            warnings.warn(
                f"temp_target_distance_m = {self.temp_target_distance_m} m is not beyond "
                f"r_m + r_d = {self.r_m + self.r_d} m (the paper's d > 1 + r_d/r_m): the "
                "temporary targets lie inside the detection area",
                PaperConditionWarning,
                stacklevel=2,
            )
        return self

    @property
    def paper_condition_holds(self) -> bool:
        """Whether the paper's condition ``d > 1 + r_d / r_m`` holds for the temporary targets."""
        return self.temp_target_distance_m > self.r_m + self.r_d


class Partition(NamedTuple):
    """The space partition around the obstacle in use, for plots and logs."""

    mu_rad: float
    """Angle of the obstacle-to-goal direction, radians, in (-pi, pi]."""
    theta_rad: float
    """Half-angle of the obstacle's shadow cone seen from the goal, radians."""
    p1: Vec2
    """Edge point of the shadow on the left of the obstacle-to-goal direction."""
    p2: Vec2
    """Edge point of the shadow on the right."""
    g1: Vec2
    """Temporary target g1* (on ``p2``'s side), pulled to in region 2."""
    g2: Vec2
    """Temporary target g2* (on ``p1``'s side), pulled to in region 3."""
    security_radius_m: float
    """r_m plus the obstacle's own radius, metres."""
    detection_radius_m: float
    """r_d plus the obstacle's own radius, metres."""


class LawResult:
    """One evaluation of the law (immutable; the partition is computed only when asked for)."""

    __slots__ = (
        "_goal",
        "_obstacle",
        "_params",
        "clearance_m",
        "force",
        "goal_blocked",
        "obstacle_index",
        "region",
    )

    force: Vec2
    """The force F_sigma, newtons (per the gains' units)."""
    region: int
    """sigma: 1 attract, 2/3 avoid (p2/p1 side), 4 repel."""
    obstacle_index: int | None
    """Index in the input sequence of the obstacle in use (nearest inside r_d), else None."""
    goal_blocked: bool
    """The goal lies inside the security circle of the obstacle in use: no valid partition."""
    clearance_m: float | None
    """Distance from the UAV to that obstacle's edge (centre distance minus its radius), metres."""

    def __init__(
        self,
        force: Vec2,
        region: int,
        obstacle_index: int | None,
        goal_blocked: bool,
        clearance_m: float | None,
        goal: Vec2,
        obstacle: Obstacle | None,
        params: MapofParams,
    ) -> None:
        self.force = force
        self.region = region
        self.obstacle_index = obstacle_index
        self.goal_blocked = goal_blocked
        self.clearance_m = clearance_m
        self._goal = goal
        self._obstacle = obstacle
        self._params = params

    @property
    def partition(self) -> Partition | None:
        """The partition around the obstacle in use (None when no obstacle is within r_d)."""
        if self._obstacle is None:
            return None
        return partition_around(self._goal, self._obstacle, self._params)

    def _key(self) -> tuple[object, ...]:
        return (self.force, self.region, self.obstacle_index, self.goal_blocked, self.clearance_m)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LawResult):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        return (
            f"LawResult(force={self.force!r}, region={self.region}, "
            f"obstacle_index={self.obstacle_index}, goal_blocked={self.goal_blocked}, "
            f"clearance_m={self.clearance_m!r})"
        )


def _raise_non_finite(position: Vec2, goal: Vec2, obstacles: Sequence[Obstacle]) -> None:
    if not (math.isfinite(position[0]) and math.isfinite(position[1])):
        raise NonFiniteInputError("position", tuple(position))
    if not (math.isfinite(goal[0]) and math.isfinite(goal[1])):
        raise NonFiniteInputError("goal", tuple(goal))
    isfinite = math.isfinite
    for index, (ox, oy, radius) in enumerate(obstacles):
        if not (isfinite(ox) and isfinite(oy) and isfinite(radius)) or radius < 0.0:
            raise NonFiniteInputError(f"obstacles[{index}]", (ox, oy, radius))
    raise NonFiniteInputError("input", "overflow")  # finite values whose sum overflowed


def nearest_in_range(
    position: Vec2, obstacles: Sequence[Obstacle], detection_radius_m: float
) -> tuple[int, float, float] | None:
    """Find the obstacle in use: the smallest clearance among those within detection range.

    Returns (index, centre distance m, clearance m), or None when no obstacle's centre is closer
    than ``detection_radius_m + radius``. Ties (coincident obstacles) go to the lowest index.
    Raises ``NonFiniteInputError`` on NaN/inf input.
    """
    if type(obstacles) is ObstacleArray and len(obstacles) >= _VECTORISE_FROM:
        found = _nearest_vectorised(position, position, obstacles, detection_radius_m)
    else:
        found = _nearest_loop(position, position, obstacles, detection_radius_m)
    return None if found[0] < 0 else found


def partition_around(goal: Vec2, obstacle: Obstacle, params: MapofParams) -> Partition:
    """Compute the partition geometry (mu, theta, p1, p2, g1*, g2*) of ``obstacle`` for ``goal``."""
    ox, oy, radius = obstacle
    ux = goal[0] - ox
    uy = goal[1] - oy
    goal_distance = math.hypot(ux, uy)
    security = params.r_m + radius
    target_distance = params.temp_target_distance_m + radius
    if goal_distance > 0.0:
        nx, ny = -uy / goal_distance, ux / goal_distance
    else:
        nx, ny = 0.0, 1.0
    return Partition(
        mu_rad=math.atan2(uy, ux),
        theta_rad=math.atan2(security, goal_distance),
        p1=Vec2(ox + security * nx, oy + security * ny),
        p2=Vec2(ox - security * nx, oy - security * ny),
        g1=Vec2(ox - target_distance * nx, oy - target_distance * ny),
        g2=Vec2(ox + target_distance * nx, oy + target_distance * ny),
        security_radius_m=security,
        detection_radius_m=params.r_d + radius,
    )


def mapof_law(
    position: Vec2,
    goal: Vec2,
    obstacles: Sequence[Obstacle],
    params: MapofParams,
    previous: LawResult | None = None,
) -> LawResult:
    """Evaluate the MAPOF law at ``position`` (eqs. 1 and 8 with the partition of eqs. 2-6).

    ``previous`` is the result of the last evaluation, used only to keep the avoidance side when
    the UAV is within ``side_hysteresis_m`` of the goal-obstacle line. Raises
    ``NonFiniteInputError`` (naming the argument) on NaN/inf input or a negative radius.

    Degenerate cases: UAV exactly on an obstacle centre -> region 4 with a push along the left
    normal of the goal direction (or +x if the goal is there too); goal inside the security circle
    -> no partition (region 1, ``goal_blocked``), region 4 still applies; UAV exactly on the
    goal-obstacle line -> the previous side, else region 3.
    """
    if type(obstacles) is ObstacleArray and len(obstacles) >= _VECTORISE_FROM:
        found = _nearest_vectorised(position, goal, obstacles, params.r_d)
    else:
        found = _nearest_loop(position, goal, obstacles, params.r_d)
    best_index, best_distance, best_clearance = found
    return _law_given_nearest(
        position, goal, obstacles, params, previous, best_index, best_distance, best_clearance
    )


_VECTORISE_FROM = 48
"""Obstacle count from which the numpy search beats the Python loop (measured, bench_law.py)."""


def _nearest_vectorised(
    position: Vec2, goal: Vec2, obstacles: ObstacleArray, r_d: float
) -> tuple[int, float, float]:
    # The same IEEE operations in the same order as the loop, so both paths agree to the bit.
    px, py = position
    dx = px - obstacles.x_m
    dy = py - obstacles.y_m
    distance_sq = dx * dx + dy * dy
    reach = r_d + obstacles.radius_m
    clearance = np.sqrt(distance_sq) - obstacles.radius_m
    checksum = float(clearance.sum()) + px + py + goal[0] + goal[1]
    if checksum - checksum != 0.0 or float(obstacles.radius_m.min()) < 0.0:
        _raise_non_finite(position, goal, obstacles)
    masked = np.where(distance_sq < reach * reach, clearance, np.inf)
    index = int(masked.argmin())
    if masked[index] == np.inf:
        return -1, 0.0, math.inf
    return index, float(math.sqrt(distance_sq[index])), float(clearance[index])


def _nearest_loop(
    position: Vec2, goal: Vec2, obstacles: Sequence[Obstacle], r_d: float
) -> tuple[int, float, float]:
    px, py = position
    gx, gy = goal
    # Finiteness of every input in one pass: a sum of floats is finite (x - x == 0) only if all
    # terms are; the slow path then names the culprit. Negative radii are caught the same way.
    checksum = px + py + gx + gy
    best_index = -1
    best_clearance = math.inf
    best_distance = 0.0
    min_radius = 0.0
    sqrt = math.sqrt
    for index, (ox, oy, radius) in enumerate(obstacles):
        checksum += ox + oy + radius
        min_radius = min(min_radius, radius)
        dx = px - ox
        dy = py - oy
        reach = r_d + radius
        distance_sq = dx * dx + dy * dy
        if distance_sq < reach * reach:
            distance = sqrt(distance_sq)
            clearance = distance - radius
            if clearance < best_clearance:
                best_index, best_clearance, best_distance = index, clearance, distance
    if checksum - checksum != 0.0 or min_radius < 0.0:
        _raise_non_finite(position, goal, obstacles)
    return best_index, best_distance, best_clearance


def _law_given_nearest(
    position: Vec2,
    goal: Vec2,
    obstacles: Sequence[Obstacle],
    params: MapofParams,
    previous: LawResult | None,
    best_index: int,
    best_distance: float,
    best_clearance: float,
) -> LawResult:
    px, py = position
    gx, gy = goal
    sqrt = math.sqrt
    if best_index < 0:
        return LawResult(
            Vec2(params.k_eta * (gx - px), params.k_eta * (gy - py)),
            REGION_ATTRACT,
            None,
            False,
            None,
            goal,
            None,
            params,
        )
    obstacle = obstacles[best_index]
    ox, oy, radius = obstacle
    security = params.r_m + radius
    ux = gx - ox
    uy = gy - oy
    goal_distance = sqrt(ux * ux + uy * uy)
    goal_blocked = goal_distance <= security
    wx = px - ox
    wy = py - oy

    if best_distance < security:
        if best_distance > 0.0:
            fx, fy = params.k_zeta * wx, params.k_zeta * wy
        else:
            # F4 = k_zeta (xi - zeta) vanishes at the centre; push out sideways instead.
            if goal_distance > 0.0:
                nx, ny = -uy / goal_distance, ux / goal_distance
            else:
                nx, ny = 1.0, 0.0
            fx, fy = params.k_zeta * security * nx, params.k_zeta * security * ny
        return LawResult(
            Vec2(fx, fy),
            REGION_REPEL,
            best_index,
            goal_blocked,
            best_clearance,
            goal,
            obstacle,
            params,
        )

    if not goal_blocked:
        ex = ux / goal_distance
        ey = uy / goal_distance
        along = wx * ex + wy * ey
        side = ey * -wx + ex * wy  # w . n with n = (-ey, ex), the left normal
        # Shadow: behind the obstacle (seen from the goal) and inside the cone of half-angle
        # theta at the goal: |side| / (goal_distance - along) <= security / goal_distance.
        if along <= 0.0 and abs(side) * goal_distance <= (goal_distance - along) * security:
            region = _avoid_side(side, best_index, previous, params.side_hysteresis_m)
            # Region 3 (p1's side, side > 0) pulls to g2* = zeta + D n, region 2 to g1*.
            reach = params.temp_target_distance_m + radius
            if region == REGION_AVOID_P2:
                reach = -reach
            k_g = params.k_g
            return LawResult(
                Vec2(k_g * (ox - reach * ey - px), k_g * (oy + reach * ex - py)),
                region,
                best_index,
                False,
                best_clearance,
                goal,
                obstacle,
                params,
            )

    return LawResult(
        Vec2(params.k_eta * (gx - px), params.k_eta * (gy - py)),
        REGION_ATTRACT,
        best_index,
        goal_blocked,
        best_clearance,
        goal,
        obstacle,
        params,
    )


def _avoid_side(side_m: float, index: int, previous: LawResult | None, hysteresis_m: float) -> int:
    if (
        previous is not None
        and previous.obstacle_index == index
        and previous.region in (REGION_AVOID_P1, REGION_AVOID_P2)
        and abs(side_m) <= hysteresis_m
    ):
        return previous.region
    if side_m < 0.0:
        return REGION_AVOID_P2
    return REGION_AVOID_P1
