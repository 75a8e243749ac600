"""A pilot's mode switch always wins: a command of ours still on the link never keeps GUIDED.

Real mavsdk, ``MavsdkVehicle`` and the project's MAVLink simulator (ArduCopter semantics:
DO_REPOSITION without CHANGE_MODE is DENIED outside GUIDED, DO_SET_MODE from any mode). The
simulator's link faults hold our command back while ``force_mode`` plays the pilot's switch, so
the command lands after it: the window docs/service.md (Failsafes) describes.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import pytest

from mapof_service.vehicle.protocol import (
    FlightMode,
    GotoSetpoint,
    VehicleError,
    VehicleRefused,
)
from mapof_service.vehicle.sim import CopterSimulator
from tests.vehicle.test_mavsdk_vehicle_integration import connected, eventually, offset, take_off

pytestmark = pytest.mark.timeout(90)


async def holds_for(predicate: Callable[[], bool], duration_s: float, what: str) -> None:
    """Fail naming ``what`` if ``predicate`` stops holding within ``duration_s`` (50 ms polls)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + duration_s
    while loop.time() < deadline:
        assert predicate(), f"no longer true: {what}"
        await asyncio.sleep(0.05)


def guided_entries(sim: CopterSimulator) -> int:
    """How many times the simulated copter entered GUIDED."""
    return sim.snapshot().counters.get("mode_GUIDED", 0)


async def test_a_goto_landing_after_the_pilots_switch_is_denied() -> None:
    """A goto held back 0.8 s lands after the pilot's LOITER: DENIED, the copter stays LOITER."""
    async with connected() as (sim, vehicle):
        await take_off(sim, vehicle, 3.0)
        lat, lon = offset(vehicle, 10.0, 0.0)
        home_amsl = vehicle.telemetry().home_alt_amsl_m
        assert home_amsl is not None
        entries = guided_entries(sim)
        # The pilot's switch, then our goto: the HEARTBEAT showing LOITER is 0.8 s away, so our
        # view is still GUIDED, and the DO_REPOSITION lands 0.8 s after it left.
        sim.latency_spike(3.0, 0.8)
        sim.force_mode("LOITER")
        with pytest.raises(VehicleError) as err:
            await vehicle.send_setpoint(
                GotoSetpoint(lat, lon, home_amsl + 3.0, 0.0), valid_for_s=30.0
            )
        assert (err.value.action, err.value.result) == ("goto_location", "DENIED")
        await holds_for(lambda: sim.snapshot().mode == "LOITER", 2.5, "the pilot's LOITER")
        assert guided_entries(sim) == entries
        assert sim.snapshot().counters.get("commands_refused", 0) >= 1
        await eventually(
            lambda: vehicle.telemetry().mode is FlightMode.LOITER, 3.0, "LOITER seen"
        )
        assert vehicle.counters.guided_while_stood_down == 0


async def test_a_lost_guided_request_is_not_resent_over_the_pilots_switch() -> None:
    """set_guided's first DO_SET_MODE is lost, the pilot picks LOITER: no re-send, LOITER stays."""
    async with connected() as (sim, vehicle):
        await take_off(sim, vehicle, 3.0)
        await vehicle.hold()
        await eventually(lambda: vehicle.telemetry().mode is FlightMode.BRAKE, 3.0, "BRAKE")
        entries = guided_entries(sim)
        sim.silence_uplink(1.0)  # the first send and a re-send within 1 s would be lost
        resume = asyncio.create_task(vehicle.set_guided())
        await asyncio.sleep(0.1)
        sim.force_mode("LOITER")
        with pytest.raises(VehicleRefused) as err:
            await resume
        assert err.value.result == "MODE_CHANGED"
        # MAVSDK's own send_command re-sends every 0.5 s, whatever the mode: its send at 1.0 or
        # 1.5 s would land in GUIDED.
        await holds_for(lambda: sim.snapshot().mode == "LOITER", 2.5, "the pilot's LOITER")
        assert guided_entries(sim) == entries
        assert vehicle.counters.mode_requests_abandoned == 1


async def test_a_late_guided_of_ours_is_undone_once_the_pilots_mode_is_seen() -> None:
    """Our GUIDED lands 1.2 s late, after the pilot's LOITER: counted, LOITER restored, once."""
    async with connected() as (sim, vehicle):
        await take_off(sim, vehicle, 3.0)
        await vehicle.hold()
        await eventually(lambda: vehicle.telemetry().mode is FlightMode.BRAKE, 3.0, "BRAKE")
        entries = guided_entries(sim)
        # The pilot's switch, then our resume: ours lands 1.2 s after it left, more than a
        # HEARTBEAT period after the switch, so one HEARTBEAT shows LOITER before it.
        sim.latency_spike(6.0, 1.2)
        sim.force_mode("LOITER")
        resume = asyncio.create_task(vehicle.set_guided())
        await eventually(lambda: guided_entries(sim) > entries, 4.0, "our late GUIDED landing")
        with pytest.raises(VehicleRefused) as err:
            await resume
        assert err.value.result == "MODE_CHANGED"
        await eventually(lambda: sim.snapshot().mode == "LOITER", 8.0, "LOITER restored")
        await holds_for(lambda: sim.snapshot().mode == "LOITER", 3.0, "the pilot's LOITER")
        assert vehicle.counters.guided_while_stood_down >= 1
        assert vehicle.counters.pilot_mode_restores == 1


def mode_entries(sim: CopterSimulator, mode: str) -> int:
    """How many times the simulated copter entered ``mode``."""
    return sim.snapshot().counters.get(f"mode_{mode}", 0)


async def test_a_lost_hold_is_not_resent_over_the_pilots_switch() -> None:
    """hold()'s first BRAKE is lost, the pilot picks LOITER: no re-send, LOITER stays, no BRAKE."""
    async with connected() as (sim, vehicle):
        await take_off(sim, vehicle, 3.0)
        brakes = mode_entries(sim, "BRAKE")
        sim.silence_uplink(1.0)  # the first send and a re-send within 1 s would be lost
        hold = asyncio.create_task(vehicle.hold())
        await asyncio.sleep(0.1)
        sim.force_mode("LOITER")
        with pytest.raises(VehicleRefused) as err:
            await hold
        assert (err.value.action, err.value.result) == ("hold", "MODE_CHANGED")
        # MAVSDK's offboard.stop / action.hold re-send every 0.5 s, whatever the mode: its send
        # at 1.5 s would land and replace the pilot's LOITER with BRAKE.
        await holds_for(lambda: sim.snapshot().mode == "LOITER", 2.5, "the pilot's LOITER")
        assert mode_entries(sim, "BRAKE") == brakes
        assert vehicle.counters.mode_requests_abandoned == 1


async def test_a_failsafe_hold_and_land_get_through_a_silent_uplink() -> None:
    """Nobody else switched: a lost BRAKE is re-sent and lands, MAVSDK's stream stops, then LAND."""
    async with connected() as (sim, vehicle):
        await take_off(sim, vehicle, 3.0)
        link = vehicle._link
        assert link is not None
        sim.silence_uplink(0.7)  # the first send is lost; a HEARTBEAT >= 0.5 s later shows GUIDED
        await vehicle.hold()
        assert sim.snapshot().mode == "BRAKE"
        await eventually(lambda: not link.offboard_sync.is_active(), 3.0, "MAVSDK's stream off")
        sim.silence_uplink(0.7)
        await vehicle.land()
        assert sim.snapshot().mode == "LAND"
        assert vehicle.counters.mode_requests_abandoned == 0
