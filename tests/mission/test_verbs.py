"""Every GCS verb through real Zenoh and signed commands: accepted or refused per state."""

from __future__ import annotations

import asyncio
import math
import time

from mapof_service.vehicle.protocol import FlightMode
from peers.gcs import GeoObstacle
from peers.wire import CommandVerb, MissionState
from tests.mission.conftest import (
    FRAME,
    Fleet,
    closest_while_avoiding,
    geo_goal,
    wait_for,
    wait_state,
)

S = MissionState
V = CommandVerb


async def test_refusals_carry_state_and_reason(fleet: Fleet) -> None:
    """On the ground, hold/resume/land/rtl/abort are refused with the state named in the reason."""
    drone = await fleet.launch(fleet.config("uav1"))
    await wait_state(drone, S.READY)
    for verb in (V.HOLD, V.RESUME, V.LAND, V.RTL, V.ABORT):
        result = await fleet.send(verb, "uav1")
        assert not result.accepted, verb
        assert "state_refused" in result.reason and "'ready'" in result.reason, result.reason
        assert result.state == S.READY
    assert "arm" not in drone.vehicle.actions


async def test_start_without_goal_is_refused(fleet: Fleet) -> None:
    """A start with no goal in the config or the command is refused; nothing arms."""
    drone = await fleet.launch(fleet.config("uav1", goal=None))
    await wait_state(drone, S.READY)
    result = await fleet.send(V.START, "uav1")
    assert not result.accepted and result.reason.startswith("no_goal")
    assert "arm" not in drone.vehicle.actions and drone.state == S.READY


async def test_stale_start_is_refused(fleet: Fleet) -> None:
    """A validly signed start issued longer ago than control.start_timeout_s is refused."""
    drone = await fleet.launch(fleet.config("uav1", control={"start_timeout_s": 2.0}))
    await wait_state(drone, S.READY)
    assert fleet.gcs is not None
    command = fleet.gcs.build_command(V.START, ["uav1"])
    old = command.model_copy(update={"issued_at_s": time.time() - 5.0, "signature": None})
    results = await fleet.gcs.send_command(fleet.signer.sign(old), timeout_s=3.0)
    assert not results[0].accepted and results[0].reason.startswith("stale_start"), results
    assert "arm" not in drone.vehicle.actions


async def test_start_with_goal_then_refused_while_flying(fleet: Fleet) -> None:
    """A start carrying a goal flies there; a second start while avoiding is refused."""
    drone = await fleet.launch(fleet.config("uav1", goal=None))
    await wait_state(drone, S.READY)
    result = await fleet.send(V.START, "uav1", goal=geo_goal(3.0, 2.0))
    assert result.accepted and result.state == S.TAKEOFF
    await wait_state(drone, S.AVOIDING, 5)
    again = await fleet.send(V.START, "uav1", goal=geo_goal(3.0, 2.0))
    assert not again.accepted and "'avoiding'" in again.reason
    await wait_state(drone, S.ARRIVED, 15)
    x, y = drone.position()
    assert math.hypot(x - 3.0, y - 2.0) < 0.8
    assert drone.vehicle.mode == FlightMode.BRAKE


async def test_hold_then_resume(fleet: Fleet) -> None:
    """hold stops the drone in BRAKE; resume retakes GUIDED and it arrives."""
    drone = await fleet.launch(fleet.config("uav1", goal=(6.0, 0.0)))
    await wait_state(drone, S.READY)
    assert (await fleet.send(V.START, "uav1")).accepted
    await wait_state(drone, S.AVOIDING, 5)
    await asyncio.sleep(0.5)
    result = await fleet.send(V.HOLD, "uav1")
    assert result.accepted and result.state == S.HOLDING
    await wait_for(lambda: drone.vehicle.mode == FlightMode.BRAKE, 2, "BRAKE")
    await asyncio.sleep(0.5)
    held = drone.position()
    await asyncio.sleep(1.0)
    assert math.dist(held, drone.position()) < 0.2
    assert drone.state == S.HOLDING
    result = await fleet.send(V.RESUME, "uav1")
    assert result.accepted and result.state == S.AVOIDING
    await wait_state(drone, S.ARRIVED, 15)


async def test_land_lands_and_disarms(fleet: Fleet) -> None:
    """land descends to the ground; the service ends LANDED with the vehicle disarmed."""
    drone = await fleet.launch(fleet.config("uav1"))
    await wait_state(drone, S.READY)
    assert (await fleet.send(V.START, "uav1")).accepted
    await wait_state(drone, S.AVOIDING, 5)
    result = await fleet.send(V.LAND, "uav1")
    assert result.accepted and result.state == S.LANDING
    await wait_state(drone, S.LANDED, 5)
    assert not drone.vehicle.telemetry().armed and drone.vehicle.mode == FlightMode.LAND
    again = await fleet.send(V.LAND, "uav1")
    assert not again.accepted


async def test_abort_holds(fleet: Fleet) -> None:
    """abort cancels the mission during takeoff or flight and holds where the drone is."""
    drone = await fleet.launch(fleet.config("uav1"))
    await wait_state(drone, S.READY)
    assert (await fleet.send(V.START, "uav1")).accepted
    result = await fleet.send(V.ABORT, "uav1")
    assert result.accepted and result.state == S.HOLDING
    await wait_for(lambda: drone.vehicle.mode == FlightMode.BRAKE, 5, "BRAKE after abort")
    assert (await fleet.send(V.LAND, "uav1")).accepted
    await wait_state(drone, S.LANDED, 10)


async def test_rtl_returns_home_at_staggered_altitude(fleet: Fleet) -> None:
    """rtl flies home and lands; the RTL altitude set at start-up is staggered by slot."""
    config = fleet.config(
        "uav1", goal=(8.0, 0.0),
        failsafe={"rtl_altitude_m": 3.0, "rtl_altitude_step_m": 1.0, "rtl_altitude_slot": 2},
    )
    drone = await fleet.launch(config)
    await wait_state(drone, S.READY)
    assert drone.vehicle.params["RTL_ALT_M"] == 5.0
    assert (await fleet.send(V.START, "uav1")).accepted
    await wait_state(drone, S.AVOIDING, 5)
    await asyncio.sleep(0.8)
    result = await fleet.send(V.RTL, "uav1")
    assert result.accepted and result.state == S.RETURNING
    await wait_for(lambda: drone.vehicle.local_state()[4] > 4.5, 5, "RTL climb")
    await wait_state(drone, S.LANDED, 15)
    assert math.dist(drone.position(), (0.0, 0.0)) < 0.5


async def test_set_goal_in_flight(fleet: Fleet) -> None:
    """set_goal while avoiding redirects the drone to the new goal."""
    drone = await fleet.launch(fleet.config("uav1", goal=(10.0, 0.0)))
    await wait_state(drone, S.READY)
    assert (await fleet.send(V.START, "uav1")).accepted
    await wait_state(drone, S.AVOIDING, 5)
    result = await fleet.send(V.SET_GOAL, "uav1", goal=geo_goal(0.0, 3.0))
    assert result.accepted
    await wait_state(drone, S.ARRIVED, 15)
    assert math.dist(drone.position(), (0.0, 3.0)) < 0.8


async def test_set_obstacles_replaces_static_obstacles(fleet: Fleet) -> None:
    """set_obstacles replaces the static set (GPS → local) and the drone avoids the new one."""
    drone = await fleet.launch(fleet.config("uav1", goal=(9.0, 0.3)))
    await wait_state(drone, S.READY)
    lat, lon = FRAME.to_geodetic(4.5, 0.0)
    result = await fleet.send(
        V.SET_OBSTACLES, "uav1", obstacles=[GeoObstacle(lat_deg=lat, lon_deg=lon, radius_m=0.5)]
    )
    assert result.accepted
    (obstacle,) = drone.service.static_obstacles
    assert math.dist((obstacle.x_m, obstacle.y_m), (4.5, 0.0)) < 0.01 and obstacle.radius_m == 0.5
    assert (await fleet.send(V.START, "uav1")).accepted
    await wait_state(drone, S.AVOIDING, 5)
    closest = await closest_while_avoiding(drone, lambda x, y: math.dist((x, y), (4.5, 0.0)))
    assert drone.state == S.ARRIVED, drone.service.reason
    assert closest > 2.0, closest  # r_m (2) + obstacle radius (0.5) + own radius, minus slack


async def test_goal_inside_a_security_circle_or_outside_the_fence_is_refused(
    fleet: Fleet,
) -> None:
    """start and set_goal refuse a goal the law cannot settle on (core.goals), naming why."""
    drone = await fleet.launch(fleet.config(
        "uav1", goal=None, obstacles=[{"x_m": 5.0, "y_m": 0.0, "radius_m": 0.0}],
        failsafe={"geofence_max_distance_m": 50.0},
    ))
    await wait_state(drone, S.READY)
    inside = await fleet.send(V.START, "uav1", goal=geo_goal(5.5, 0.5))
    assert not inside.accepted and inside.reason.startswith("unreachable_goal:"), inside
    assert "obstacle 0" in inside.reason and drone.service.goal is None
    far = await fleet.send(V.SET_GOAL, "uav1", goal=geo_goal(80.0, 0.0))
    assert not far.accepted and "geofence" in far.reason, far
    ok = await fleet.send(V.SET_GOAL, "uav1", goal=geo_goal(10.0, 0.0))
    assert ok.accepted, ok
    assert "arm" not in drone.vehicle.actions
