"""A mission (waypoints) through the pure step(): acceptance, refusal by index, k/n, hold, end."""

from __future__ import annotations

from typing import Any

import pytest
from pydantic import ValidationError

from mapof_service.mission import machine
from mapof_service.mission.machine import Ack, Command, MachineState
from mapof_service.vehicle.protocol import FlightMode
from peers.bus import MAX_COMMAND_BYTES
from peers.wire import (
    MAX_WAYPOINTS,
    CommandVerb,
    GeoObstacle,
    MissionCommand,
    MissionEnd,
    MissionState,
    MissionWaypoint,
)
from tests.mission.test_machine import (
    FRAME,
    T0,
    WALL_S,
    _avoiding_streaming,
    _tick,
    reach,
    telemetry,
    tokens,
)

S = MissionState


def _mission(*points: tuple[float, float, float], end: MissionEnd = MissionEnd.HOLD,
             **fields: Any) -> MissionCommand:
    return MissionCommand(
        command_id="c-mission", issued_at_s=WALL_S, issuer="gcs", counter=1, targets=["uav1"],
        verb=CommandVerb.MISSION, mission_end=end,
        waypoints=[MissionWaypoint(x_m=x, y_m=y, alt_rel_m=2.0, hold_s=h) for x, y, h in points],
        **fields,
    )


def _send(m: MachineState, command: MissionCommand, now_s: float = T0) -> tuple[MachineState, Ack]:
    m, effects = machine.step(m, Command(command, telemetry(now_s), WALL_S), now_s)
    (ack,) = [e for e in effects if isinstance(e, Ack)]
    return m, ack


def test_waypoints_flown_in_order_with_hold_then_mission_end() -> None:
    """Progress 0/3 → 3/3; a 1 s hold keeps the drone at waypoint 1; after the last: LAND."""
    m, ack = _send(_avoiding_streaming(),
                   _mission((3.0, 0.0, 0.0), (3.0, 3.0, 1.0), (0.0, 3.0, 0.0), end=MissionEnd.LAND))
    assert ack.accepted and "3 waypoints" in ack.reason
    assert m.mission_progress == (0, 3) and m.goal == (3.0, 0.0)
    m, _ = _tick(m, T0 + 0.1, x_m=3.0, y_m=0.0)
    assert m.mission_progress == (1, 3) and m.goal == (3.0, 3.0) and m.mission == S.AVOIDING
    m, _ = _tick(m, T0 + 0.2, x_m=3.0, y_m=3.0)  # the hold starts
    m, effects = _tick(m, T0 + 0.9, x_m=3.0, y_m=3.0)
    assert m.mission_progress == (1, 3) and "setpoint" in tokens(effects)  # still hovering
    m, _ = _tick(m, T0 + 1.3, x_m=3.0, y_m=3.0)
    assert m.mission_progress == (2, 3) and m.goal == (0.0, 3.0)
    m, effects = _tick(m, T0 + 1.4, x_m=0.0, y_m=3.0)
    assert m.mission_progress == (3, 3)
    assert m.mission == S.LANDING and "run:land" in tokens(effects), m.reason
    assert m.reason.startswith("mission done (3/3)")


def test_resume_after_a_finished_mission_arrives_again() -> None:
    """ARRIVED after n/n, resume: at the last waypoint again, ARRIVED (no waypoint n+1)."""
    m, _ = _send(_avoiding_streaming(), _mission((3.0, 0.0, 0.0)))
    m, _ = _tick(m, T0 + 0.1, x_m=3.0, y_m=0.0)
    assert m.mission == S.ARRIVED and m.mission_progress == (1, 1)
    m, _ = machine.step(m, machine.ActionDone(m.epoch, FlightMode.GUIDED), T0 + 0.2)
    resume = MissionCommand(command_id="r", issued_at_s=WALL_S, issuer="gcs", counter=3,
                            targets=["uav1"], verb=CommandVerb.RESUME)
    m, _ = machine.step(m, Command(resume, telemetry(T0 + 0.3), WALL_S), T0 + 0.3)
    assert m.mission == S.AVOIDING
    m, _ = _tick(m, T0 + 0.4, x_m=3.0, y_m=0.0)
    assert m.mission == S.ARRIVED and m.mission_progress == (1, 1)


def test_every_unreachable_waypoint_is_refused_by_index() -> None:
    """A waypoint beyond the geofence or inside an exclusion zone: refused, naming its index."""
    before = _avoiding_streaming()
    fence = {"obstacles": [{"lat_deg": FRAME.to_geodetic(5.0, 0.0)[0],
                            "lon_deg": FRAME.to_geodetic(5.0, 0.0)[1], "radius_m": 1.0}]}
    m, ack = _send(before, _mission((3.0, 3.0, 0.0), (5.0, 0.5, 0.0), (500.0, 0.0, 0.0),
                                    **fence))
    assert not ack.accepted and m is before
    assert "waypoint 1: goal (5, 0.5) m lies inside the security circle" in ack.reason
    assert "waypoint 2: goal (500, 0) m lies outside the geofence" in ack.reason
    assert "waypoint 0" not in ack.reason


def test_mission_on_the_ground_is_flown_by_start_from_its_takeoff_altitude() -> None:
    """READY: accepted, start takes off to takeoff_alt_rel_m, then flies waypoint 0's altitude."""
    m, ack = _send(reach(S.READY), _mission((4.0, 0.0, 0.0), takeoff_alt_rel_m=3.0))
    assert ack.accepted and "start flies it" in ack.reason and m.altitude_m == 3.0
    assert m.fence_obstacles == () and m.mission_progress == (0, 1)


def test_refused_in_stood_down_and_ended_by_set_goal() -> None:
    """STOOD_DOWN refuses a mission (table); a set_goal ends a running one."""
    _, ack = _send(reach(S.STOOD_DOWN), _mission((1.0, 1.0, 0.0)))
    assert not ack.accepted and ack.reason.startswith("state_refused")
    m, _ = _send(_avoiding_streaming(), _mission((1.0, 1.0, 0.0)))
    lat, lon = FRAME.to_geodetic(4.0, 4.0)
    goal = MissionCommand(command_id="g", issued_at_s=WALL_S, issuer="gcs", counter=2,
                          targets=["uav1"], verb=CommandVerb.SET_GOAL, goal_lat_deg=lat,
                          goal_lon_deg=lon, goal_alt_rel_m=2.0)
    m, _ = machine.step(m, Command(goal, telemetry(T0), WALL_S), T0)
    assert m.mission_progress is None


def test_wire_mission_bounds_and_arguments() -> None:
    """256 waypoints + 256 zones fit the 64 KiB command bound; 257 or bad arguments: refused."""
    zones = [GeoObstacle(lat_deg=-89.123456789012, lon_deg=-179.123456789012,
                         radius_m=9999.123456789) for _ in range(256)]
    big = MissionCommand(
        command_id="c" * 64, issued_at_s=WALL_S, issuer="f" * 16, counter=2**62,
        targets=["u" * 64], verb=CommandVerb.MISSION, mission_end=MissionEnd.RTL,
        waypoints=[MissionWaypoint(lat_deg=-89.123456789012, lon_deg=-179.123456789012,
                                   alt_rel_m=999.123456789, hold_s=3599.123456789)] * MAX_WAYPOINTS,
        obstacles=zones, takeoff_alt_rel_m=999.123456789, signature="A" * 88,
    )
    assert len(big.model_dump_json().encode()) < MAX_COMMAND_BYTES
    with pytest.raises(ValidationError, match="at most 256"):
        _mission(*[(1.0, 1.0, 0.0)] * 257)
    with pytest.raises(ValidationError, match="either lat_deg/lon_deg or x_m/y_m"):
        MissionWaypoint(lat_deg=1.0, lon_deg=1.0, x_m=1.0, y_m=1.0, alt_rel_m=2.0)
    with pytest.raises(ValidationError, match="needs waypoints"):
        MissionCommand(command_id="c", issued_at_s=WALL_S, issuer="gcs", counter=1,
                       targets=["uav1"], verb=CommandVerb.MISSION)
    with pytest.raises(ValidationError, match="takes no waypoints"):
        MissionCommand(command_id="c", issued_at_s=WALL_S, issuer="gcs", counter=1,
                       targets=["uav1"], verb=CommandVerb.HOLD, mission_end=MissionEnd.HOLD)
