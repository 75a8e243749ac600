"""End to end, velocity output's hand-over: killed with the goal's position target active."""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator
from pathlib import Path

import pytest
import pytest_asyncio

from mapof_service.core.copter import (
    CopterLimits,
    CopterState,
    MotionCommand,
    desired_horizontal_velocity,
    stopping_distance_m,
)
from mapof_service.demo.fleet import DemoFleet
from mapof_service.vehicle.sim import SimulatorSnapshot
from peers.wire import CommandVerb, MissionState
from tests.e2e.conftest import (
    MAX_SPEED_M_S,
    POLL_S,
    holds_for,
    ready_fleet,
    solo,
    solo_options,
    until,
)

pytestmark = [
    pytest.mark.timeout(90),
    pytest.mark.filterwarnings("ignore::mapof_service.core.law.PaperConditionWarning"),
]

HANDOVER_M = 1.0
GOAL = (0.0, 4.0)

SCENARIO = solo("e2e-kill-handover", "e2ehandover", (0.0, 0.0), GOAL)


@pytest_asyncio.fixture
async def fleet(tmp_path: Path) -> AsyncIterator[DemoFleet]:
    """One drone in velocity output mode (hand-over 1 m), READY on the ground."""
    options = solo_options("velocity", {"handover_distance_m": HANDOVER_M})
    async with ready_fleet(SCENARIO, options, tmp_path) as running:
        yield running


def to_goal_m(snapshot: SimulatorSnapshot) -> float:
    """Horizontal distance from the simulated copter to the goal, m."""
    return math.hypot(GOAL[0] - snapshot.east_m, GOAL[1] - snapshot.north_m)


def flying_target_at_goal(snapshot: SimulatorSnapshot) -> bool:
    """The FCU follows a position target at the goal (the hand-over happened)."""
    target = snapshot.guided_target
    return (
        target is not None
        and target.kind == "position"
        and math.hypot(target.east_m - GOAL[0], target.north_m - GOAL[1]) < 0.05
    )


def excursion_bound_m(distance_m: float, speed_m_s: float, limits: CopterLimits) -> float:
    """docs/service.md's combined-case bound: distance + S_guided(max(v, position demand))."""
    demand = math.hypot(
        *desired_horizontal_velocity(
            CopterState(up_m=10.0),
            MotionCommand(horizontal="position", vertical="altitude", up_m=10.0,
                          north_m=distance_m),
            limits,
        )
    )
    return distance_m + stopping_distance_m(max(speed_m_s, demand), limits)


async def test_killed_after_the_handover_the_copter_settles_on_the_goal(fleet: DemoFleet) -> None:
    """SIGKILL with the goal's position target active: flies to the goal within the bound, holds."""
    await fleet.command(CommandVerb.START)
    await fleet.wait_states(MissionState.AVOIDING, 30)
    sim = fleet.drones["solo"].simulator
    assert sim is not None
    await until(
        lambda: flying_target_at_goal(sim.snapshot()) and to_goal_m(sim.snapshot()) < 0.9,
        30,
        "the service handed over to the goal's position target",
    )
    fleet.kill_service("solo")
    at_kill = sim.snapshot()
    assert flying_target_at_goal(at_kill), at_kill.guided_target
    assert await fleet.wait_service_exit("solo", 5) == -9
    excursion_m = 0.0
    still_polls = 0
    for _ in range(int(10 / POLL_S)):  # the stop, sampled at the harness's poll rate
        here = sim.snapshot()
        excursion_m = max(
            excursion_m, math.hypot(here.east_m - at_kill.east_m, here.north_m - at_kill.north_m)
        )
        still_polls = still_polls + 1 if here.horizontal_speed_m_s < 0.05 else 0
        if still_polls * POLL_S >= 1.0:
            break
        await asyncio.sleep(POLL_S)
    else:
        pytest.fail("the copter did not stand still within 10 s of the kill")
    stopped = sim.snapshot()
    limits = CopterLimits(speed_limit_m_s=MAX_SPEED_M_S)  # WP_SPD = max speed (the service)
    bound_m = excursion_bound_m(to_goal_m(at_kill), at_kill.horizontal_speed_m_s, limits)
    print(f"hand-over kill {to_goal_m(at_kill):.2f} m from the goal at "
          f"{at_kill.horizontal_speed_m_s:.2f} m/s: excursion {excursion_m:.2f} m "
          f"(bound {bound_m:.2f}), stands {to_goal_m(stopped):.2f} m from the goal")
    assert excursion_m <= bound_m, (excursion_m, bound_m)
    assert to_goal_m(stopped) < 0.1, to_goal_m(stopped)
    await holds_for(lambda: to_goal_m(sim.snapshot()) < 0.1, 2.0, "hovering on the goal")
    final = sim.snapshot()
    assert final.armed and not final.landed and final.mode == "GUIDED"
    assert flying_target_at_goal(final)
