"""The classic additive artificial potential field (Khatib), the paper's foil.

F = k_eta (eta - xi) + sum_j k_zeta (1/d_j - 1/r_d) (1/d_j^2) u_j for every obstacle with
d_j < r_d, where d_j is the clearance to obstacle j (centre distance minus its radius) and u_j the
unit vector from the obstacle to the UAV. Same gains as MAPOF so the two can be compared.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from mapof_service.core.geometry import NonFiniteInputError, Obstacle, Vec2
from mapof_service.core.law import MapofParams

_MIN_CLEARANCE_M = 1e-3
"""Clearances are floored here so the 1/d^2 term stays finite on (or inside) an obstacle."""


class ApfResult(NamedTuple):
    """One evaluation of the additive APF."""

    force: Vec2
    """Total force, newtons."""
    active: tuple[int, ...]
    """Indices of the obstacles whose repulsion is active (clearance < r_d)."""


def apf_law(
    position: Vec2, goal: Vec2, obstacles: Sequence[Obstacle], params: MapofParams
) -> ApfResult:
    """Evaluate the additive APF at ``position``; raises ``NonFiniteInputError`` on NaN/inf."""
    px, py = position
    gx, gy = goal
    for name, (a, b) in (("position", position), ("goal", goal)):
        if not (math.isfinite(a) and math.isfinite(b)):
            raise NonFiniteInputError(name, (a, b))
    fx = params.k_eta * (gx - px)
    fy = params.k_eta * (gy - py)
    active: list[int] = []
    r_d = params.r_d
    for index, (ox, oy, radius) in enumerate(obstacles):
        if not (math.isfinite(ox) and math.isfinite(oy) and math.isfinite(radius)):
            raise NonFiniteInputError(f"obstacles[{index}]", (ox, oy, radius))
        dx = px - ox
        dy = py - oy
        distance = math.hypot(dx, dy)
        clearance = max(distance - radius, _MIN_CLEARANCE_M)
        if clearance < r_d:
            active.append(index)
            if distance > 0.0:
                ux, uy = dx / distance, dy / distance
            else:
                ux, uy = 1.0, 0.0
            magnitude = params.k_zeta * (1.0 / clearance - 1.0 / r_d) / (clearance * clearance)
            fx += magnitude * ux
            fy += magnitude * uy
    return ApfResult(Vec2(fx, fy), tuple(active))
