"""End to end, position output mode: a killed service's copter stops at its last clamped target."""

from __future__ import annotations

from collections.abc import AsyncIterator
from pathlib import Path

import pytest
import pytest_asyncio

from mapof_service.demo.fleet import DemoFleet
from peers.wire import CommandVerb, MissionState
from tests.e2e.conftest import (
    MAX_SPEED_M_S,
    holds_for,
    horizontal_m,
    ready_fleet,
    solo,
    solo_options,
    until,
)

pytestmark = [
    pytest.mark.timeout(90),
    pytest.mark.filterwarnings("ignore::mapof_service.core.law.PaperConditionWarning"),
]

LOOKAHEAD_S = 1.0

SCENARIO = solo("e2e-kill-position", "e2epos", (-30.0, 0.0), (30.0, 0.0))


@pytest_asyncio.fixture
async def fleet(tmp_path: Path) -> AsyncIterator[DemoFleet]:
    """One drone in position output mode, READY on the ground."""
    options = solo_options("position", {"position_lookahead_s": LOOKAHEAD_S})
    async with ready_fleet(SCENARIO, options, tmp_path) as running:
        yield running


async def test_killed_service_copter_hovers_at_its_last_position_target(fleet: DemoFleet) -> None:
    """SIGKILL in position mode: stop within v_max·lookahead, hover in GUIDED, restart holds."""
    await fleet.command(CommandVerb.START)
    await fleet.wait_states(MissionState.AVOIDING, 30)
    sim = fleet.drones["solo"].simulator
    await until(lambda: sim.snapshot().horizontal_speed_m_s > 1.5, 10, "cruising")
    fleet.kill_service("solo")
    at_kill = sim.snapshot()
    assert await fleet.wait_service_exit("solo", 5) == -9
    await until(lambda: sim.snapshot().horizontal_speed_m_s < 0.05, 8, "copter stopped")
    stopped = sim.snapshot()
    # docs/service.md "How far the copter goes after a kill" (position/goto): v_max·lookahead.
    travel_m = horizontal_m(at_kill, stopped)
    print(f"position mode, after SIGKILL at {at_kill.horizontal_speed_m_s:.2f} m/s: "
          f"{travel_m:.2f} m travelled")
    assert travel_m <= MAX_SPEED_M_S * LOOKAHEAD_S + 0.2, travel_m
    await holds_for(
        lambda: horizontal_m(sim.snapshot(), stopped) < 0.2, 2.0, "hovering at the target"
    )
    assert stopped.armed and not stopped.landed and stopped.mode == "GUIDED"
    await fleet.start_service("solo")
    await fleet.wait_states(MissionState.HOLDING, 30)
    await until(lambda: sim.snapshot().mode == "BRAKE", 5, "adopted in BRAKE")
    assert sim.snapshot().counters.get("arms") == 1
    await fleet.command(CommandVerb.LAND)
    await fleet.wait_until(
        lambda states: states["solo"].state is MissionState.LANDED and not states["solo"].armed,
        30,
        "landed and disarmed",
    )
