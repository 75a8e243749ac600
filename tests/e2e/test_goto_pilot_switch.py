"""End to end, goto output mode: a pilot's switch wins over the gotos still on the link."""

from __future__ import annotations

from collections.abc import AsyncIterator
from pathlib import Path

import pytest
import pytest_asyncio

from mapof_service.demo.fleet import DemoFleet
from mapof_service.vehicle.sim import CopterSimulator
from peers.wire import CommandVerb, MissionState
from tests.e2e.conftest import holds_for, ready_fleet, solo, solo_options, state_of, until

pytestmark = [
    pytest.mark.timeout(120),
    pytest.mark.filterwarnings("ignore::mapof_service.core.law.PaperConditionWarning"),
]

SCENARIO = solo("e2e-goto-pilot", "e2egoto", (-20.0, 0.0), (20.0, 0.0))


@pytest_asyncio.fixture
async def fleet(tmp_path: Path) -> AsyncIterator[DemoFleet]:
    """One drone in goto output mode, READY on the ground."""
    async with ready_fleet(SCENARIO, solo_options("goto", {}), tmp_path) as running:
        yield running


async def cruise(fleet: DemoFleet) -> CopterSimulator:
    """Start the mission and return the drone's simulator once it cruises on gotos."""
    await fleet.command(CommandVerb.START)
    await fleet.wait_states(MissionState.AVOIDING, 30)
    sim = fleet.drones["solo"].simulator
    assert sim is not None
    await until(lambda: sim.snapshot().horizontal_speed_m_s > 1.0, 15, "cruising on gotos")
    return sim


async def pilot_takes_loiter(
    fleet: DemoFleet, sim: CopterSimulator, *, spike_s: float, delay_s: float
) -> None:
    """Delay the link by ``delay_s`` for ``spike_s``, switch to LOITER; the service stands down
    and LOITER holds for 3 s."""
    sim.latency_spike(spike_s, delay_s)
    sim.force_mode("LOITER")
    await fleet.wait_states(MissionState.STOOD_DOWN, 10)
    await holds_for(
        lambda: sim.snapshot().mode == "LOITER",
        3.0,
        "the pilot's LOITER",
        lambda: f"mode {sim.snapshot().mode}",
    )


async def test_a_pilots_loiter_holds_against_gotos_in_flight_and_resume_flies_on(
    fleet: DemoFleet,
) -> None:
    """Gotos delayed 0.15 s land after the pilot's LOITER: DENIED, LOITER stays; resume arrives."""
    sim = await cruise(fleet)
    guided_entries = sim.snapshot().counters.get("mode_GUIDED", 0)
    refused_before = sim.snapshot().counters.get("commands_refused", 0)
    # Every DO_REPOSITION sent lands 0.15 s late (3 ticks); positions stay fresh (age < 0.3 s).
    await pilot_takes_loiter(fleet, sim, spike_s=3.0, delay_s=0.15)
    snap = sim.snapshot()
    assert snap.counters.get("mode_GUIDED", 0) == guided_entries  # nothing took GUIDED back
    refused = snap.counters.get("commands_refused", 0) - refused_before
    print(f"gotos refused after the pilot's switch: {refused}")
    assert state_of(fleet, "solo") is MissionState.STOOD_DOWN
    await fleet.command(CommandVerb.RESUME)
    await fleet.wait_states(MissionState.AVOIDING, 10)
    await until(lambda: sim.snapshot().mode == "GUIDED", 5, "GUIDED after the GCS resume")
    await fleet.wait_states(MissionState.ARRIVED, 60)


async def test_the_link_back_hold_never_replaces_a_pilots_loiter(
    fleet: DemoFleet, tmp_path: Path
) -> None:
    """Late positions trip failsafe, the pilot picks LOITER: link-back stands down, no BRAKE."""
    sim = await cruise(fleet)
    brakes = sim.snapshot().counters.get("mode_BRAKE", 0)
    # 0.5 s with nothing received (> telemetry_max_age_s): failsafe; the link is back when the
    # late positions flow, while the last HEARTBEAT received still shows GUIDED.
    await pilot_takes_loiter(fleet, sim, spike_s=2.0, delay_s=0.5)
    assert sim.snapshot().counters.get("mode_BRAKE", 0) == brakes
    logs = "".join(
        p.read_text(errors="replace") for p in (tmp_path / "logs").rglob("*") if p.is_file()
    )
    assert "fcu link restored in LOITER" in logs  # the stand-down came from the link-back rule
