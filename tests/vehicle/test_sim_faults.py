"""Fault injection of the simulator, observed through the real mavsdk 4.1.0."""

from __future__ import annotations

import asyncio
import math
import time
from contextlib import aclosing

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError, ActionResult
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectError
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirectResult

from mapof_service.vehicle.sim.testing import connected_mavsdk, running_simulator
from tests.vehicle.test_sim_mavsdk import (
    GUIDED,
    LOITER,
    set_mode,
    take_off,
    wait_for,
    wait_ready,
    wait_snapshot,
)

pytestmark = pytest.mark.timeout(90)


async def test_link_silence_disconnects_and_reconnects() -> None:
    """During silence_link MAVSDK loses the vehicle; afterwards it is connected again."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        states: list[bool] = []

        async def watch() -> None:
            async with aclosing(system.is_connected_state()) as stream:
                async for connected in stream:
                    states.append(connected)

        watcher = asyncio.create_task(watch())
        await asyncio.sleep(0.3)
        sim.silence_link(4.0)
        assert sim.snapshot().link_silenced
        await wait_for(lambda: False in states, 4.5, "MAVSDK to report disconnection")
        await wait_for(lambda: states[-1] is True, 4.0, "MAVSDK to reconnect")
        watcher.cancel()
        snap = sim.snapshot()
        assert not snap.link_silenced
        assert snap.counters.get("rx_dropped_silenced", 0) > 0  # MAVSDK's heartbeats


async def test_silenced_vehicle_ignores_commands() -> None:
    """While silenced a command gets no ack (TIMEOUT) and is not executed."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await wait_ready(TelemetryAsync(system))
        sim.silence_link(3.0)
        with pytest.raises(MavlinkDirectError) as no_ack:
            await set_mode(system, LOITER)
        assert no_ack.value.result == MavlinkDirectResult.TIMEOUT
        assert sim.snapshot().mode == "STABILIZE"


async def test_ack_delay_delays_the_ack_not_the_command() -> None:
    """With set_ack_delay(1.5) a mode change takes effect at once but is acked ≥ 1.5 s later."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        sim.set_ack_delay(1.5)  # below MAVSDK's 2 s command timeout (re-sends every 0.5 s)
        started = time.monotonic()
        task = asyncio.create_task(set_mode(system, GUIDED))
        await wait_snapshot(sim, lambda s: s.mode == "GUIDED", 1.0, "mode change")
        assert not task.done()
        assert await task == 0
        assert time.monotonic() - started >= 1.5


async def test_dropped_acks_time_out_in_mavsdk_but_commands_execute() -> None:
    """drop_acks(True): MAVSDK's arm() ends in TIMEOUT, yet the vehicle armed."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await wait_ready(TelemetryAsync(system))
        assert await set_mode(system, GUIDED) == 0
        sim.drop_acks(True)
        with pytest.raises(ActionError) as timed_out:
            await ActionAsync(system).arm()
        assert timed_out.value.result == ActionResult.TIMEOUT
        snap = sim.snapshot()
        assert snap.armed
        assert snap.counters["acks_dropped"] >= 1
        sim.drop_acks(False)
        await ActionAsync(system).disarm()
        assert not sim.snapshot().armed


async def test_refused_mode_changes() -> None:
    """refuse_mode_changes: listed modes are refused (FAILED + STATUSTEXT), others accepted."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        telemetry = TelemetryAsync(system)
        await wait_ready(telemetry)
        texts: list[str] = []

        async def collect() -> None:
            async with aclosing(telemetry.subscribe_status_text()) as stream:
                async for status in stream:
                    texts.append(status.text)

        collector = asyncio.create_task(collect())
        await asyncio.sleep(0.2)
        sim.refuse_mode_changes({"GUIDED"})
        assert await set_mode(system, GUIDED) == 4
        assert await set_mode(system, LOITER) == 0
        await wait_for(lambda: any("mode change failed" in t for t in texts), 3.0, "STATUSTEXT")
        sim.refuse_mode_changes("all")
        assert await set_mode(system, GUIDED) == 4
        assert sim.snapshot().mode == "LOITER"
        sim.refuse_mode_changes(None)
        assert await set_mode(system, GUIDED) == 0
        collector.cancel()


async def test_forced_mode_change_like_a_pilot_or_failsafe() -> None:
    """force_mode('LAND', reason) mid-flight: MAVSDK sees LAND and the text; the copter lands."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        telemetry = TelemetryAsync(system)
        await take_off(system, sim, 2.0)
        texts: list[str] = []
        modes: list[FlightMode] = []

        async def collect() -> None:
            async with aclosing(telemetry.subscribe_status_text()) as stream:
                async for status in stream:
                    texts.append(status.text)

        async def watch_mode() -> None:
            async with aclosing(telemetry.subscribe_flight_mode()) as stream:
                async for mode in stream:
                    modes.append(mode)

        tasks = [asyncio.create_task(collect()), asyncio.create_task(watch_mode())]
        await asyncio.sleep(0.2)
        sim.force_mode("LAND", "Battery failsafe")
        await wait_for(lambda: FlightMode.LAND in modes, 3.0, "LAND in the heartbeat")
        await wait_for(lambda: "Battery failsafe" in texts, 3.0, "failsafe STATUSTEXT")
        await wait_snapshot(sim, lambda s: s.velocity_up_m_s < -0.3, 3.0, "descending")
        for task in tasks:
            task.cancel()
        assert sim.snapshot().counters["forced_mode_changes"] == 1


async def test_gps_glitch_shifts_reported_position_and_moves_the_copter() -> None:
    """A 6 m east glitch: MAVSDK sees a jump east, the holding copter physically flies west."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        telemetry = TelemetryAsync(system)
        await wait_ready(telemetry)
        await take_off(system, sim, 2.0)
        offboard = OffboardAsync(system)
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -2.0, 0.0))
        await offboard.start()
        await asyncio.sleep(0.5)
        before = await telemetry.position()
        sim.gps_glitch(6.0, 0.0, 4.0)
        await asyncio.sleep(0.3)
        during = await telemetry.position()
        east_jump_m = (
            (during.longitude_deg - before.longitude_deg)
            * 111_320.0
            * math.cos(math.radians(before.latitude_deg))
        )
        assert east_jump_m > 4.0  # reported: moved east (minus what the controller took back)
        pulled = await wait_snapshot(sim, lambda s: s.east_m < -5.0, 4.0, "pulled west")
        assert pulled.gps_glitch_active
        await wait_snapshot(
            sim, lambda s: not s.gps_glitch_active and abs(s.east_m) < 0.2, 12.0, "recovered"
        )
