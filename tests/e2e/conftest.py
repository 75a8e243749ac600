"""Harness for the end-to-end tests: the demo's stack (``mapof_service.demo.fleet.DemoFleet``).

In-process ArduCopter simulators (so tests inject faults directly), one real
``mapof-service run`` OS process per drone (real MAVSDK, real Zenoh) and a real signing GCS, all
on loopback. Waits poll observed states with timeouts; :func:`holds_for` watches that a
condition *stays* true over a window (an observation, not a synchronisation).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable

import pytest

from mapof_service.demo.fleet import DemoFleet
from mapof_service.vehicle.sim import SimulatorSnapshot
from peers.wire import CommandVerb, MissionState

POLL_S = 0.05


async def until(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``predicate`` until it holds; fail naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"not within {timeout_s:g} s: {what}")
        await asyncio.sleep(POLL_S)


async def holds_for(predicate: Callable[[], bool], window_s: float, what: str) -> None:
    """Fail as soon as ``predicate`` is false during the next ``window_s`` seconds."""
    deadline = time.monotonic() + window_s
    while time.monotonic() < deadline:
        if not predicate():
            pytest.fail(f"stopped holding within {window_s:g} s: {what}")
        await asyncio.sleep(POLL_S)


def horizontal_m(a: SimulatorSnapshot, b: SimulatorSnapshot) -> float:
    """Horizontal distance between two simulator snapshots, m."""
    return math.hypot(a.east_m - b.east_m, a.north_m - b.north_m)


def state_of(fleet: DemoFleet, uav_id: str) -> MissionState | None:
    """The drone's last published mission state (``None`` if never heard)."""
    state = fleet.states().get(uav_id)
    return state.state if state is not None else None


async def ensure_avoiding(fleet: DemoFleet, uav_id: str) -> None:
    """Resume ``uav_id`` if a previous check left it holding, then wait until it cruises."""
    if state_of(fleet, uav_id) in (MissionState.HOLDING, MissionState.STOOD_DOWN):
        await fleet.command(CommandVerb.RESUME, [uav_id])
    await fleet.wait_states(MissionState.AVOIDING, 10, uav_ids=[uav_id])
    sim = fleet.drones[uav_id].simulator
    await until(lambda: sim.snapshot().horizontal_speed_m_s > 1.5, 10, f"{uav_id} cruising")
