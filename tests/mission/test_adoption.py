"""A restarted service adopts an airborne copter before it writes the autopilot parameters."""

from __future__ import annotations

import asyncio
import time

from mapof_service.vehicle.protocol import FlightMode, Telemetry
from mapof_service.vehicle.simulated import SimulatedVehicle
from peers.wire import CommandVerb as V
from peers.wire import MissionState as S
from tests.mission.conftest import Fleet, wait_for, wait_state

#: How long the slow autopilot below takes to write its parameters, s.
SLOW_CONFIGURE_S = 3.0


def _slow_configure(vehicle: SimulatedVehicle) -> None:
    original = vehicle.configure_autopilot

    async def slow(**kwargs: float) -> None:
        await asyncio.sleep(SLOW_CONFIGURE_S)  # parameter round trips on a slow link
        await original(**kwargs)

    vehicle.configure_autopilot = slow  # type: ignore[method-assign]


async def test_adoption_in_the_air_does_not_wait_for_the_parameter_writes(fleet: Fleet) -> None:
    """In the air: hold at once, parameters after; once landed, start is accepted (configured)."""
    started_s = time.monotonic()

    def prepare(vehicle: SimulatedVehicle) -> None:
        vehicle.place_in_air(3.0, 1.0, 2.0, FlightMode.GUIDED)
        _slow_configure(vehicle)

    drone = await fleet.launch(fleet.config("uav1"), prepare=prepare)
    await wait_state(drone, S.HOLDING, SLOW_CONFIGURE_S)
    assert time.monotonic() - started_s < SLOW_CONFIGURE_S
    assert drone.vehicle.mode == FlightMode.BRAKE and "WP_SPD" not in drone.vehicle.params
    await wait_for(lambda: "WP_SPD" in drone.vehicle.params, SLOW_CONFIGURE_S + 3, "parameters")
    assert (await fleet.send(V.LAND, "uav1")).accepted
    await wait_state(drone, S.LANDED, 15)
    assert (await fleet.send(V.START, "uav1")).accepted  # the service-death cover is in place


async def test_on_the_ground_ready_only_after_the_parameters(fleet: Fleet) -> None:
    """On the ground the service reports READY only once the parameters are written."""
    drone = await fleet.launch(fleet.config("uav1"), prepare=_slow_configure)
    await wait_state(drone, S.READY, SLOW_CONFIGURE_S + 5)
    assert drone.vehicle.params["WP_SPD"] > 0


async def test_an_airborne_copter_whose_landed_state_comes_late_is_adopted_not_ready(
    fleet: Fleet,
) -> None:
    """Ready at once, in_air reported only 0.8 s later (EXTENDED_SYS_STATE): adopted, not READY."""
    import dataclasses

    def prepare(vehicle: SimulatedVehicle) -> None:
        vehicle.place_in_air(3.0, 1.0, 2.0, FlightMode.GUIDED)
        original = vehicle.telemetry
        reported_from_s = time.monotonic() + 0.8

        def late_landed_state() -> Telemetry:
            telemetry = original()
            if time.monotonic() < reported_from_s:
                return dataclasses.replace(telemetry, in_air=False)  # not reported yet
            return telemetry

        vehicle.telemetry = late_landed_state  # type: ignore[method-assign]

    drone = await fleet.launch(fleet.config("uav1"), prepare=prepare)
    seen: set[S] = set()
    deadline = time.monotonic() + 5.0
    while drone.state != S.HOLDING and time.monotonic() < deadline:
        seen.add(drone.state)
        await asyncio.sleep(0.01)
    assert drone.state == S.HOLDING and S.READY not in seen, seen
    await wait_for(lambda: drone.vehicle.mode == FlightMode.BRAKE, 2, "the hold in BRAKE")
