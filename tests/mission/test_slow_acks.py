"""Slow acks leave the tick path: a setpoint send waiting on a round trip never delays a tick."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from mapof_service.vehicle.protocol import Setpoint
from mapof_service.vehicle.simulated import SimulatedVehicle
from peers.wire import CommandVerb, MissionState
from tests.mission.conftest import Fleet, wait_for, wait_state

S = MissionState
ACK_S = 1.0


def _slow_sends(every: bool) -> Any:
    """Make send_setpoint wait ACK_S for an ack after acting: the first (offboard.start) or every
    one (goto's DO_REPOSITION); record the loop's ticks and the sends made during each wait."""

    def prepare(vehicle: SimulatedVehicle) -> None:
        original = vehicle.send_setpoint
        vehicle.slow_waits = []  # type: ignore[attr-defined]

        calls = 0

        async def send(setpoint: Setpoint, **kwargs: Any) -> None:
            nonlocal calls
            calls += 1
            waits: list[tuple[int, int, int]] = vehicle.slow_waits  # type: ignore[attr-defined]
            await original(setpoint, **kwargs)  # the command acts at once, its ack is late
            if every or calls == 1:
                before = vehicle.ticks_seen()  # type: ignore[attr-defined]
                sent = vehicle.setpoints_sent
                await asyncio.sleep(ACK_S)
                waits.append((before, vehicle.ticks_seen(),  # type: ignore[attr-defined]
                              vehicle.setpoints_sent - sent))

        vehicle.send_setpoint = send  # type: ignore[method-assign]

    return prepare


@pytest.mark.parametrize(("output_mode", "every"), [("velocity", False), ("goto", True)])
async def test_a_send_waiting_on_an_ack_never_delays_a_tick(
    fleet: Fleet, output_mode: str, every: bool
) -> None:
    """A send waiting 1 s on its ack: the loop ticks on, the stream stays current, commands act."""
    config = fleet.config("uav1", goal=(12.0, 0.0), control={"output_mode": output_mode},
                          failsafe={"stall_timeout_s": 0.3})
    drone = await fleet.launch(config, prepare=_slow_sends(every))
    drone.vehicle.ticks_seen = lambda: drone.service.stats.ticks  # type: ignore[attr-defined]
    await wait_state(drone, S.READY)
    assert (await fleet.send(CommandVerb.START, "uav1")).accepted
    waits: list[tuple[int, int, int]] = drone.vehicle.slow_waits  # type: ignore[attr-defined]
    await wait_for(lambda: len(waits) >= 2 if every else len(waits) >= 1, 10, "slow sends")
    for before, after, sent_meanwhile in waits:
        assert after - before >= 5, waits  # ~20 at 20 Hz; a tick awaiting the ack: at most 1
        # velocity: the stream stays current beside the waiting start; goto: strictly serial
        assert (sent_meanwhile >= 5) if not every else (sent_meanwhile == 0), waits
    assert drone.service.watchdog.fire_count == 0  # the loop never stalled
    assert drone.state == S.AVOIDING
    if every:  # the gotos thinned out to about one per ack: the newest target wins
        assert drone.service.counters.get("setpoint_superseded", 0) >= 5
    hold = await fleet.send(CommandVerb.HOLD, "uav1")  # commands still act at once
    assert hold.accepted and hold.state == S.HOLDING
