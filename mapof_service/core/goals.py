"""Goal validity: the one check every goal passes before a drone flies to it (pure).

A goal is refused when no law could settle on it:

- it lies inside the security circle of a static obstacle (``r_m + radius_m`` around its centre):
  the law keeps the drone out of that circle, so it would hover at the edge forever;
- it lies outside the geofence (a horizontal circle of ``geofence_max_distance_m`` around the
  local origin, the service's ``failsafe.geofence_max_distance_m``);
- it is not finite.

``check_goal`` is used by the ``start``/``goal`` commands, ``check-config``, ``simulate`` and the
mission waypoints, so every entry point refuses the same goals with the same reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from mapof_service.core.geometry import Obstacle


class GoalValidity(NamedTuple):
    """The verdict on one goal: ``valid`` and, when not, a human-readable ``reason``."""

    valid: bool
    """Whether a drone may be sent to the goal."""
    reason: str
    """Why the goal is refused (names the obstacle or the fence and the distances); "" if valid."""
    obstacle_index: int | None = None
    """Index (in the given sequence) of the obstacle whose security circle holds the goal."""

    def __bool__(self) -> bool:
        return self.valid


VALID_GOAL = GoalValidity(True, "")
"""The verdict for a valid goal."""


def check_goal(
    goal: tuple[float, float],
    static_obstacles: Sequence[Obstacle | tuple[float, float, float]],
    security_radius_m: float,
    geofence_max_distance_m: float | None = None,
) -> GoalValidity:
    """Whether ``goal`` (local metres) can be flown to: outside every security circle, in the fence.

    ``security_radius_m`` is the law's ``r_m``; each obstacle's own ``radius_m`` is added to it
    (the same inflation the law applies). ``geofence_max_distance_m`` is the allowed horizontal
    distance from the local origin (None: no fence). The first obstacle whose circle holds the
    goal is named. A goal exactly on a circle's edge is valid (the law may settle there).
    """
    gx, gy = float(goal[0]), float(goal[1])
    if not (math.isfinite(gx) and math.isfinite(gy)):
        return GoalValidity(False, f"goal ({gx}, {gy}) is not finite")
    for index, obstacle in enumerate(static_obstacles):
        ox, oy = float(obstacle[0]), float(obstacle[1])
        radius = float(obstacle[2]) if len(obstacle) > 2 else 0.0
        security = security_radius_m + radius
        distance = math.hypot(gx - ox, gy - oy)
        if distance < security:
            return GoalValidity(
                False,
                f"goal ({gx:g}, {gy:g}) m lies inside the security circle of obstacle "
                f"{index} at ({ox:g}, {oy:g}) m: {distance:.2f} m from its centre, less than "
                f"r_m + radius = {security:g} m",
                index,
            )
    if geofence_max_distance_m is not None:
        from_origin = math.hypot(gx, gy)
        if from_origin > geofence_max_distance_m:
            return GoalValidity(
                False,
                f"goal ({gx:g}, {gy:g}) m lies outside the geofence: {from_origin:.1f} m from "
                f"the origin, more than {geofence_max_distance_m:g} m",
            )
    return VALID_GOAL
