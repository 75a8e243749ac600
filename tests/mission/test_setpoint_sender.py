"""The executor's setpoint sender (mission/executor.py): one long-lived task, order, round trips."""

from __future__ import annotations

import asyncio
import time

import pytest

from mapof_service.mission import executor
from mapof_service.mission.executor import SetpointSender
from mapof_service.mission.machine import SendSetpoint
from mapof_service.vehicle.protocol import Setpoint, VelocitySetpoint


class FakeVehicle:
    """Records sends; a send of ``north_m_s == 99`` waits on ``release`` (a slow round trip)."""

    def __init__(self) -> None:
        self.sent: list[tuple[float, float | None]] = []
        self.release = asyncio.Event()
        self.waiting = asyncio.Event()

    async def send_setpoint(self, setpoint: Setpoint, *, valid_for_s: float | None = None) -> None:
        assert isinstance(setpoint, VelocitySetpoint)
        if setpoint.north_m_s == 99.0:
            self.waiting.set()
            await asyncio.wait_for(self.release.wait(), 5.0)
        self.sent.append((setpoint.north_m_s, valid_for_s))


def _effect(north_m_s: float, lifetime_s: float = 10.0) -> SendSetpoint:
    setpoint = VelocitySetpoint(north_m_s, 0.0, 0.0, 0.0)
    return SendSetpoint(setpoint, time.monotonic() + lifetime_s, 0)


def _sender(vehicle: FakeVehicle, counters: dict[str, int]) -> SetpointSender:
    def count(name: str) -> None:
        counters[name] = counters.get(name, 0) + 1

    return SetpointSender(vehicle, time.monotonic, count)  # type: ignore[arg-type]


async def _ticks(count: int) -> None:
    for _ in range(count):
        await asyncio.sleep(0)


async def test_setpoints_of_successive_ticks_go_out_in_order_through_one_task() -> None:
    """One setpoint per tick: each is sent, in order, by the same sender task (none per tick)."""
    vehicle, counters = FakeVehicle(), {}
    async with asyncio.timeout(5.0), asyncio.TaskGroup() as tg:
        sender = _sender(vehicle, counters)
        sender.attach(tg)
        tasks = set()
        for north in range(5):
            sender.submit(_effect(float(north)))
            await _ticks(3)
            tasks.add(sender._task)
        sender.attach(None)  # stops the idle sender: the TaskGroup exits
    assert [north for north, _ in vehicle.sent] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert sender.sent == 5 and len(tasks) == 1 and counters == {}
    assert all(valid is not None and 9.0 < valid <= 10.0 for _, valid in vehicle.sent)


async def test_a_newer_setpoint_replaces_an_unsent_one_and_expired_ones_are_dropped() -> None:
    """Two submits before the sender runs: only the newer is sent; an expired one never is."""
    vehicle, counters = FakeVehicle(), {}
    async with asyncio.timeout(5.0), asyncio.TaskGroup() as tg:
        sender = _sender(vehicle, counters)
        sender.attach(tg)
        sender.submit(_effect(1.0))
        sender.submit(_effect(2.0))
        await _ticks(3)
        sender.submit(_effect(3.0, lifetime_s=-1.0))
        await _ticks(3)
        sender.attach(None)
    assert [north for north, _ in vehicle.sent] == [2.0]
    assert counters == {"setpoint_superseded": 1, "setpoint_expired_unsent": 1}


async def test_stream_setpoints_go_beside_a_slow_round_trip_and_cancel_abandons_it() -> None:
    """While a send waits on its ack, the next velocity setpoint still goes out; cancel ends it."""
    vehicle, counters = FakeVehicle(), {}
    async with asyncio.timeout(5.0), asyncio.TaskGroup() as tg:
        sender = _sender(vehicle, counters)
        sender.attach(tg)
        sender.submit(_effect(99.0))  # waits on its "ack"
        await vehicle.waiting.wait()
        sender.submit(_effect(1.0))
        await _ticks(3)
        assert [north for north, _ in vehicle.sent] == [1.0]
        sender.cancel()  # abandons the one in flight
        await _ticks(3)
        vehicle.release.set()
        await _ticks(3)
        assert [north for north, _ in vehicle.sent] == [1.0]
        sender.submit(_effect(2.0))  # a new sender task after the cancel
        await _ticks(3)
        sender.attach(None)
    assert [north for north, _ in vehicle.sent] == [1.0, 2.0]


async def test_a_send_waiting_past_the_timeout_is_abandoned_counted_and_the_next_goes_out(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A round trip longer than SETPOINT_SEND_TIMEOUT_S ends as setpoint_error; sending goes on."""
    monkeypatch.setattr(executor, "SETPOINT_SEND_TIMEOUT_S", 0.05)
    vehicle, counters = FakeVehicle(), {}
    async with asyncio.timeout(5.0), asyncio.TaskGroup() as tg:
        sender = _sender(vehicle, counters)
        sender.attach(tg)
        sender.submit(_effect(99.0))  # its "ack" never comes
        await vehicle.waiting.wait()
        await asyncio.sleep(0.15)
        assert counters == {"setpoint_error": 1}
        sender.submit(_effect(1.0))
        await _ticks(3)
        sender.attach(None)
    assert [north for north, _ in vehicle.sent] == [1.0] and sender.sent == 1
