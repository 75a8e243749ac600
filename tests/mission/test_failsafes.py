"""Every failsafe of the service, each ending in a defined vehicle state (real Zenoh)."""

from __future__ import annotations

import asyncio
import math
import os
import signal

import pytest

from mapof_service.mission.runner import build_vehicle, run_from_config
from mapof_service.mission.service import MissionService
from mapof_service.vehicle.protocol import FlightMode
from mapof_service.vehicle.simulated import SimulatedVehicle
from peers.wire import CommandVerb, MissionState
from tests.mission.conftest import V_MAX, Fleet, wait_for, wait_state

S = MissionState
V = CommandVerb


async def _flying(fleet: Fleet, uav_id: str = "uav1", **kwargs: object):  # type: ignore[no-untyped-def]
    drone = await fleet.launch(fleet.config(uav_id, **kwargs))  # type: ignore[arg-type]
    await wait_state(drone, S.READY)
    assert (await fleet.send(V.START, uav_id)).accepted
    await wait_state(drone, S.AVOIDING, 5)
    await asyncio.sleep(0.5)
    return drone


def _speed(vehicle: SimulatedVehicle) -> float:
    _, _, vx, vy, _ = vehicle.local_state()
    return math.hypot(vx, vy)


async def test_fcu_link_lost_then_restored_holds(fleet: Fleet) -> None:
    """Link loss → FAILSAFE, no more setpoints, copter stops on GUID_TIMEOUT; restore → hold."""
    drone = await _flying(fleet, goal=(12.0, 0.0), failsafe={"guided_timeout_s": 0.5})
    lost_at = drone.position()
    drone.vehicle.set_link_alive(False)
    await wait_state(drone, S.FAILSAFE, 2)
    assert "link lost" in drone.service.reason
    sent = drone.vehicle.setpoints_sent
    await asyncio.sleep(1.5)
    assert drone.vehicle.setpoints_sent == sent  # stopped commanding
    # The autopilot's GUIDED timeout stopped it: at most v_max × (timeout + detection + m/k_d).
    assert math.dist(lost_at, drone.position()) < V_MAX * (0.5 + 0.2 + 0.2) + 0.1
    assert _speed(drone.vehicle) < 0.3
    drone.vehicle.set_link_alive(True)
    await wait_state(drone, S.HOLDING, 2)
    await wait_for(lambda: drone.vehicle.mode == FlightMode.BRAKE, 2, "BRAKE after restore")
    await asyncio.sleep(0.5)
    assert drone.state == S.HOLDING  # never resumes on its own
    assert (await fleet.send(V.RESUME, "uav1")).accepted
    await wait_state(drone, S.AVOIDING, 2)


@pytest.mark.parametrize(("action", "state", "mode"), [("hold", S.HOLDING, FlightMode.BRAKE),
                                                     ("rtl", S.RETURNING, FlightMode.RTL)])
async def test_gcs_lost_runs_configured_action_after_grace(
    fleet: Fleet, action: str, state: MissionState, mode: FlightMode
) -> None:
    """Once a GCS was seen, losing its liveliness token runs gcs_lost_action after the grace."""
    drone = await _flying(fleet, goal=(12.0, 0.0),
                          failsafe={"gcs_lost_action": action, "gcs_lost_grace_s": 0.5})
    assert fleet.gcs is not None
    await fleet.gcs.__aexit__(None, None, None)  # the GCS process goes away
    await wait_state(drone, state, 4)
    assert "gcs presence lost" in drone.service.reason
    await wait_for(lambda: drone.vehicle.mode == mode, 2, str(mode))


async def test_gcs_lost_default_continues(fleet: Fleet) -> None:
    """With the default gcs_lost_action=continue, the mission goes on to arrival."""
    drone = await _flying(fleet, goal=(3.5, 0.0), failsafe={"gcs_lost_grace_s": 0.2})
    assert fleet.gcs is not None
    await fleet.gcs.__aexit__(None, None, None)
    await wait_state(drone, S.ARRIVED, 15)
    assert drone.service.counters.get("gcs_lost_action", 0) == 0


async def test_loop_stall_watchdog_holds_from_its_thread(fleet: Fleet) -> None:
    """A 0.9 s block of the event loop: the watchdog thread holds the vehicle during the stall."""
    drone = await _flying(fleet, goal=(12.0, 0.0), failsafe={"stall_timeout_s": 0.3})
    drone.vehicle.stall_next_setpoint(0.9)
    await wait_state(drone, S.HOLDING, 3)
    assert "emergency_hold_sync" in drone.vehicle.actions
    assert drone.service.watchdog.fire_count == 1
    assert "loop stall" in drone.service.reason
    assert drone.vehicle.mode == FlightMode.BRAKE


async def test_pilot_mode_change_stands_down(fleet: Fleet) -> None:
    """A pilot's LOITER switch → STOOD_DOWN; the service never retakes GUIDED until resume."""
    drone = await _flying(fleet, goal=(12.0, 0.0))
    guided_calls = drone.vehicle.actions.count("set_guided")
    drone.vehicle.pilot_set_mode(FlightMode.LOITER)
    await wait_state(drone, S.STOOD_DOWN, 2)
    await asyncio.sleep(1.0)
    assert drone.vehicle.mode == FlightMode.LOITER
    assert drone.vehicle.actions.count("set_guided") == guided_calls
    result = await fleet.send(V.RESUME, "uav1")
    assert result.accepted
    await wait_state(drone, S.AVOIDING, 2)
    assert drone.vehicle.mode == FlightMode.GUIDED


async def test_low_battery_returns_to_launch(fleet: Fleet) -> None:
    """Battery at or below the threshold → RTL, ending LANDED at home."""
    drone = await _flying(fleet, goal=(12.0, 0.0), failsafe={"low_battery_percent": 25.0,
                                                             "rtl_altitude_m": 2.0})
    drone.vehicle.set_battery(24.0)
    await wait_state(drone, S.RETURNING, 2)
    # The state changes in step(); the executor's RTL action reaches the vehicle just after.
    await wait_for(lambda: drone.vehicle.mode == FlightMode.RTL, 2, "the vehicle in RTL")
    await wait_state(drone, S.LANDED, 15)


async def test_geofence_breach_runs_configured_action(fleet: Fleet) -> None:
    """Flying outside the fence radius runs geofence_action (land here).

    A goal beyond the fence is refused at start (core.goals), so the drone takes off outside
    the fence towards a goal inside it.
    """
    drone = await fleet.launch(fleet.config(
        "uav1", start=(2.5, 0.0), goal=(0.0, 0.0),
        failsafe={"geofence_max_distance_m": 2.0, "geofence_action": "land"},
    ))
    await wait_state(drone, S.READY)
    assert (await fleet.send(V.START, "uav1")).accepted
    # The breach comes right after liftoff, so LANDING may last a tick: read the transitions.
    await wait_state(drone, S.LANDED, 13)
    transitions = drone.service.transitions
    landing = [(old, why) for old, new, why in transitions if new is S.LANDING]
    assert len(landing) == 1 and landing[0][0] in (S.TAKEOFF, S.AVOIDING), transitions
    assert "geofence" in landing[0][1], landing
    assert 2.0 < math.hypot(*drone.position()) < 3.5


async def test_refused_arm_returns_to_ready(fleet: Fleet) -> None:
    """The autopilot denies arming: the start fails back to READY on the ground, reason kept."""
    drone = await fleet.launch(fleet.config("uav1"), prepare=lambda v: v.refuse("arm"))
    await wait_state(drone, S.READY)
    assert (await fleet.send(V.START, "uav1")).accepted
    await wait_for(lambda: "start failed" in drone.service.reason, 3, "start failure")
    assert drone.state == S.READY and not drone.vehicle.telemetry().in_air
    assert "takeoff" not in drone.vehicle.actions


async def test_restart_in_air_adopts_in_hold(fleet: Fleet) -> None:
    """A service started over an airborne vehicle holds it; it never arms or takes off itself."""
    drone = await fleet.launch(
        fleet.config("uav1"), prepare=lambda v: v.place_in_air(3.0, 1.0, 2.0, FlightMode.GUIDED)
    )
    await wait_state(drone, S.HOLDING, 5)
    assert "adopted" in drone.service.reason
    assert drone.vehicle.mode == FlightMode.BRAKE
    start = await fleet.send(V.START, "uav1")
    assert not start.accepted
    assert "arm" not in drone.vehicle.actions and "takeoff" not in drone.vehicle.actions


async def test_autopilot_configured_at_startup_for_service_death(fleet: Fleet) -> None:
    """Start-up sets speed limit, GUIDED timeout and RTL altitude (the 'service dies' cover)."""
    drone = await fleet.launch(fleet.config("uav1", failsafe={"guided_timeout_s": 0.7}))
    await wait_state(drone, S.READY)
    assert drone.vehicle.params == {"WP_SPD": V_MAX, "GUID_TIMEOUT": 0.7, "RTL_ALT_M": 15.0}


@pytest.mark.parametrize("output_mode", ["velocity", "position"])
async def test_service_killed_copter_stops_by_itself(fleet: Fleet, output_mode: str) -> None:
    """After the service dies mid-flight, the copter stops within the documented distance."""
    drone = await _flying(fleet, goal=(14.0, 0.0), failsafe={"guided_timeout_s": 0.5},
                          control={"output_mode": output_mode, "position_lookahead_s": 1.0})
    await wait_for(lambda: _speed(drone.vehicle) > 0.9 * V_MAX, 5, "cruise speed")
    killed_at = drone.position()
    drone.task.cancel()  # SIGKILL-like: no shutdown action, no watchdog, nothing of ours
    with pytest.raises(asyncio.CancelledError):
        await drone.task
    fleet.drones.pop("uav1")
    await asyncio.sleep(2.5)
    assert _speed(drone.vehicle) < 0.1
    travelled = math.dist(killed_at, drone.position())
    v_max = V_MAX
    # velocity: GUID_TIMEOUT plus the damping time constant m/k_d; position: the target is
    # never farther than v_max × lookahead.
    bound = v_max * (0.5 + 0.2) if output_mode == "velocity" else v_max * 1.0
    assert travelled <= bound + 0.1, (travelled, bound)
    await drone.vehicle.close()


@pytest.mark.parametrize(("signum", "final_mode"), [(signal.SIGTERM, FlightMode.BRAKE),
                                                     (signal.SIGINT, FlightMode.LAND)])
async def test_signal_runs_final_action_and_publishes_stopped(
    fleet: Fleet, signum: int, final_mode: FlightMode
) -> None:
    """SIGTERM (hold) / SIGINT (land): final action, final STOPPED state published, clean close."""
    action = "hold" if final_mode == FlightMode.BRAKE else "land"
    config = fleet.config("uav1", goal=(12.0, 0.0), failsafe={"shutdown_action": action},
                          health_file_path=str(fleet.tmp_path / "health.json"))
    vehicle = build_vehicle(config)
    assert isinstance(vehicle, SimulatedVehicle)
    ready: asyncio.Future[MissionService] = asyncio.get_running_loop().create_future()
    task = asyncio.create_task(run_from_config(config, vehicle, service_ready=ready))
    service = await asyncio.wait_for(ready, 15)
    await wait_for(lambda: service.state == S.READY, 10, "READY")
    assert (await fleet.send(V.START, "uav1")).accepted
    await wait_for(lambda: service.state == S.AVOIDING, 5, "AVOIDING")
    os.kill(os.getpid(), signum)
    assert await asyncio.wait_for(task, 10) == 0
    assert service.state == S.STOPPED
    assert vehicle.mode == final_mode and vehicle.actions[-2:] == [action, "close"]
    assert fleet.gcs is not None
    await wait_for(
        lambda: any(e.state.state == S.STOPPED for e in fleet.gcs.entries()), 2, "STOPPED seen"  # type: ignore[union-attr]
    )
    assert "stopped" in (fleet.tmp_path / "health.json").read_text()


async def test_unconfigured_autopilot_refuses_start(fleet: Fleet) -> None:
    """If the start-up parameters cannot be set, start is refused: no flight without the cover."""
    drone = await fleet.launch(fleet.config("uav1"),
                               prepare=lambda v: v.refuse("configure_autopilot"))
    await wait_state(drone, S.READY)
    assert "NOT configured" in drone.service.reason
    result = await fleet.send(V.START, "uav1")
    assert not result.accepted and result.reason.startswith("autopilot_not_configured")
    assert "arm" not in drone.vehicle.actions


async def test_takeoff_timeout_holds(fleet: Fleet) -> None:
    """A takeoff that does not reach the altitude in takeoff_timeout_s ends in hold."""
    config = fleet.config("uav1", flight={"takeoff_timeout_s": 0.5},
                          simulated={"climb_rate_m_s": 0.2})
    drone = await fleet.launch(config)
    await wait_state(drone, S.READY)
    assert (await fleet.send(V.START, "uav1")).accepted
    await wait_state(drone, S.HOLDING, 3)
    assert drone.service.reason.startswith("takeoff timeout")
    await wait_for(lambda: drone.vehicle.mode == FlightMode.BRAKE, 2, "BRAKE")
    altitude = drone.vehicle.local_state()[4]
    await asyncio.sleep(0.5)
    assert drone.vehicle.local_state()[4] == pytest.approx(altitude, abs=0.01)  # climb stopped


async def test_a_land_ended_by_a_pilots_mode_stands_down_without_a_fallback_hold(
    fleet: Fleet,
) -> None:
    """The adapter ends a GCS land MODE_CHANGED (a pilot's mode seen): stood_down, no hold sent."""
    drone = await _flying(fleet, goal=(12.0, 0.0))
    drone.vehicle.refuse("land", "MODE_CHANGED")
    assert (await fleet.send(V.LAND, "uav1")).accepted
    await wait_state(drone, S.STOOD_DOWN, 3)
    await asyncio.sleep(0.3)
    actions = drone.vehicle.actions
    assert "land-denied" in actions
    assert "hold" not in actions[actions.index("land-denied"):]
    assert drone.state == S.STOOD_DOWN
