"""How the MAPOF force becomes an autopilot setpoint, per output mode (pure functions).

- ``velocity``: ``v = F / k_d`` (the steady state of the paper's eq. (9)-(10) model), clipped to
  ``max_speed_m_s``; in region 1 (nothing within r_d) the speed is raised to at least
  ``min_approach_speed_m_s`` so the exponential approach does not crawl, and within
  ``handover_distance_m`` of the goal (region 1 only) a position target *at* the goal is sent
  instead, so the copter settles on the goal without our loop. Altitude is held by a small vertical
  velocity toward the flight altitude.
- ``position``: the paper's target ``ξ + F``, clamped to at most ``max_speed_m_s ×
  position_lookahead_s`` ahead of the copter, sent with ``set_position_global``.
- ``goto``: the same target as ``position``, sent as one DO_REPOSITION (AMSL altitude).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mapof_service.core.frames import LocalFrame
from mapof_service.core.geometry import Vec2
from mapof_service.vehicle.protocol import (
    GotoSetpoint,
    PositionSetpoint,
    Setpoint,
    VelocitySetpoint,
)

#: Vertical speed limit of the altitude-hold term in velocity mode, m/s.
MAX_VERTICAL_SPEED_M_S = 0.5
#: Gain of that altitude-hold term, 1/s.
VERTICAL_GAIN_1_S = 1.0


@dataclass(frozen=True, slots=True)
class ShapingLimits:
    """The limits the shaping applies (from ``ControlConfig``)."""

    output_mode: str
    max_speed_m_s: float
    k_d: float
    min_approach_speed_m_s: float
    handover_distance_m: float
    position_lookahead_s: float


@dataclass(frozen=True, slots=True)
class ShapedSetpoint:
    """The setpoint plus what it means in the local frame, for the recorder."""

    setpoint: Setpoint
    commanded_velocity: Vec2 | None
    """Velocity mode: the commanded horizontal velocity (east, north), m/s."""
    target: Vec2 | None
    """Position, goto and hand-over: the local target point, metres."""
    clipped: bool
    """A limit changed the raw mapping."""


def clip_norm(vector: Vec2, limit: float) -> tuple[Vec2, bool]:
    """``vector`` scaled down to at most ``limit`` in length; also whether it was scaled."""
    norm = math.hypot(vector.x, vector.y)
    if norm <= limit or norm == 0.0:
        return vector, False
    scale = limit / norm
    return Vec2(vector.x * scale, vector.y * scale), True


def shape_setpoint(
    *,
    limits: ShapingLimits,
    position: Vec2,
    goal: Vec2,
    force: Vec2,
    region: int,
    heading_deg: float,
    altitude_rel_m: float,
    target_altitude_rel_m: float,
    home_alt_amsl_m: float,
    frame: LocalFrame,
) -> ShapedSetpoint:
    """Turn the force ``F`` at ``position`` into the setpoint of ``limits.output_mode``."""
    to_goal = math.hypot(goal.x - position.x, goal.y - position.y)
    if limits.output_mode == "velocity":
        if region == 1 and to_goal <= limits.handover_distance_m:
            lat, lon = frame.to_geodetic(goal.x, goal.y)
            return ShapedSetpoint(
                PositionSetpoint(lat, lon, target_altitude_rel_m, heading_deg), None, goal, True
            )
        raw = Vec2(force.x / limits.k_d, force.y / limits.k_d)
        velocity, clipped = clip_norm(raw, limits.max_speed_m_s)
        speed = math.hypot(velocity.x, velocity.y)
        floor = min(limits.min_approach_speed_m_s, limits.max_speed_m_s)
        if region == 1 and 0.0 < speed < floor:
            velocity = Vec2(velocity.x * floor / speed, velocity.y * floor / speed)
            clipped = True
        climb = VERTICAL_GAIN_1_S * (target_altitude_rel_m - altitude_rel_m)
        climb = max(-MAX_VERTICAL_SPEED_M_S, min(MAX_VERTICAL_SPEED_M_S, climb))
        return ShapedSetpoint(
            VelocitySetpoint(velocity.y, velocity.x, -climb, heading_deg), velocity, None, clipped
        )
    step, clipped = clip_norm(force, limits.max_speed_m_s * limits.position_lookahead_s)
    target = Vec2(position.x + step.x, position.y + step.y)
    lat, lon = frame.to_geodetic(target.x, target.y)
    if limits.output_mode == "position":
        setpoint: Setpoint = PositionSetpoint(lat, lon, target_altitude_rel_m, heading_deg)
    else:
        setpoint = GotoSetpoint(lat, lon, home_alt_amsl_m + target_altitude_rel_m, heading_deg)
    return ShapedSetpoint(setpoint, None, target, clipped)


def zero_velocity(heading_deg: float) -> VelocitySetpoint:
    """A stop: zero NED velocity at the current heading."""
    return VelocitySetpoint(0.0, 0.0, 0.0, heading_deg)
