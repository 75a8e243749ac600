"""What the service writes out, as pure builders.

The published ``UavState``, the flight recorder's mission header and its per-tick record.
"""

from __future__ import annotations

import math
from typing import Any

from mapof_service.config import ServiceConfig
from mapof_service.core.frames import is_valid_fix
from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.core.law import LawResult
from mapof_service.mission.machine import OpenMission
from mapof_service.vehicle.protocol import PositionSetpoint, Setpoint, Telemetry, VelocitySetpoint
from peers.wire import MissionState, UavStateEncoder


def publishable(telemetry: Telemetry) -> bool:
    """A valid fix and finite kinematics: what a ``UavState`` needs."""
    return is_valid_fix(telemetry.lat_deg, telemetry.lon_deg) and all(
        math.isfinite(v)
        for v in (
            telemetry.alt_amsl_m,
            telemetry.alt_rel_m,
            telemetry.velocity_north_m_s,
            telemetry.velocity_east_m_s,
            telemetry.velocity_down_m_s,
            telemetry.heading_deg,
        )
    )


def uav_state_json(
    encoder: UavStateEncoder,
    telemetry: Telemetry,
    state: MissionState,
    *,
    seq: int,
    stamp_s: float,
    tick_rate_hz: float,
    period_error_p99_ms: float,
) -> bytes:
    """The drone's wire state (``UavState``'s JSON) from ``telemetry``, through ``encoder``.

    The encoder carries the constant fields (fleet, id, boot id, radius, speed limit); check
    ``publishable`` first. A battery reading outside 0-100 % is published as unknown.
    """
    battery = telemetry.battery_percent
    if battery is not None and not 0.0 <= battery <= 100.0:
        battery = None
    return encoder.encode(
        seq=seq,
        stamp_s=stamp_s,
        lat_deg=telemetry.lat_deg,
        lon_deg=telemetry.lon_deg,
        alt_amsl_m=telemetry.alt_amsl_m,
        alt_rel_m=telemetry.alt_rel_m,
        velocity_north_m_s=telemetry.velocity_north_m_s,
        velocity_east_m_s=telemetry.velocity_east_m_s,
        velocity_down_m_s=telemetry.velocity_down_m_s,
        heading_deg=telemetry.heading_deg,
        state=state,
        armed=telemetry.armed,
        battery_percent=battery,
        tick_rate_hz=tick_rate_hz,
        period_error_p99_ms=period_error_p99_ms,
    )


def mission_header(
    config: ServiceConfig, effect: OpenMission, *, path: str, t_s: float, wall_s: float
) -> dict[str, Any]:
    """The recorder file's first record: origin, goal, static obstacles, radii, output mode."""
    return {
        "type": "mission",
        "t_s": t_s,
        "wall_s": wall_s,
        "uav_id": config.uav_id,
        "fleet": config.fleet,
        "path": path,
        "origin": config.origin.model_dump(),
        "goal": list(effect.goal) if effect.goal is not None else None,
        "obstacles": [list(o) for o in effect.static_obstacles],
        "r_m": config.mapof.r_m,
        "r_d": config.mapof.r_d,
        "vehicle_radius_m": config.control.vehicle_radius_m,
        "output_mode": config.control.output_mode,
        "max_speed_m_s": config.control.max_speed_m_s,
    }


def tick_record(
    *,
    now_s: float,
    state: MissionState,
    telemetry: Telemetry,
    position: Vec2,
    law: LawResult | None,
    setpoint: Setpoint | None,
    obstacles: list[Obstacle],
    statics: int,
    period_error_s: float,
    compute_s: float,
    mission_progress: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """One tick for the recorder; ``obstacles[statics:]`` are the peers.

    ``mission_progress``: ``(k, n)`` waypoints reached of a mission's n, recorded as
    ``"mission": [k, n]`` (null without a mission).
    """
    nearest: dict[str, Any] | None = None
    best = math.inf
    for index, obstacle in enumerate(obstacles):
        clearance = (
            math.hypot(obstacle.x_m - position.x, obstacle.y_m - position.y) - obstacle.radius_m
        )
        if clearance < best:
            best = clearance
            nearest = {
                "index": index,
                "x_m": obstacle.x_m,
                "y_m": obstacle.y_m,
                "radius_m": obstacle.radius_m,
                "clearance_m": clearance,
                "peer": index >= statics,
            }
    return {
        "type": "tick",
        "t_s": now_s,
        "state": state.value,
        "x_m": position.x,
        "y_m": position.y,
        "lat_deg": telemetry.lat_deg,
        "lon_deg": telemetry.lon_deg,
        "alt_rel_m": telemetry.alt_rel_m,
        "vn_m_s": telemetry.velocity_north_m_s,
        "ve_m_s": telemetry.velocity_east_m_s,
        "mode": telemetry.mode.value,
        "sigma": law.region if law else None,
        "force": list(law.force) if law else None,
        "obstacle_index": law.obstacle_index if law else None,
        "setpoint": _setpoint_record(setpoint),
        "nearest": nearest,
        "peers": [[o.x_m, o.y_m, o.radius_m] for o in obstacles[statics:]],
        "period_error_ms": 1e3 * period_error_s,
        "compute_ms": 1e3 * compute_s,
        "mission": list(mission_progress) if mission_progress is not None else None,
    }


def _setpoint_record(setpoint: Setpoint | None) -> dict[str, Any] | None:
    if setpoint is None:
        return None
    if isinstance(setpoint, VelocitySetpoint):
        return {
            "kind": "velocity",
            "north_m_s": setpoint.north_m_s,
            "east_m_s": setpoint.east_m_s,
            "down_m_s": setpoint.down_m_s,
        }
    kind = "position" if isinstance(setpoint, PositionSetpoint) else "goto"
    return {"kind": kind, "lat_deg": setpoint.lat_deg, "lon_deg": setpoint.lon_deg}
