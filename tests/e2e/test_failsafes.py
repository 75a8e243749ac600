"""End to end, one shared fleet flight: signed commands, link silence, kill, pilot, abort, land.

Two drones on parallel lanes 24 m apart (no interaction) fly long legs through the demo's stack:
in-process simulators, one ``mapof-service run`` process each (real MAVSDK, real Zenoh), a
signing GCS. The checks run in file order on the same flight (each resumes the drone it needs);
short readiness (1 s) and 3 m altitude keep the module around a minute.
"""

from __future__ import annotations

import math
from collections.abc import AsyncIterator

import pytest
import pytest_asyncio
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from mapof_service.core.copter import CopterLimits, stopping_distance_m
from mapof_service.demo.fleet import DemoFleet
from peers.gcs import CommandOutcome
from peers.signing import CommandSigner
from peers.wire import CommandVerb, MissionCommand, MissionState
from tests.e2e.conftest import (
    GUIDED_TIMEOUT_S,
    MAX_ACCEL_M_S2,
    MAX_SPEED_M_S,
    ensure_avoiding,
    fast_options,
    holds_for,
    horizontal_m,
    ready_fleet,
    state_of,
    two_lanes,
    until,
)

pytestmark = [
    pytest.mark.asyncio(loop_scope="module"),
    pytest.mark.timeout(120),
    # The parameters (targets at 8 m < r_m + r_d) knowingly break the paper's condition.
    pytest.mark.filterwarnings("ignore::mapof_service.core.law.PaperConditionWarning"),
]

S = MissionState
V = CommandVerb

SCENARIO = two_lanes("e2e-failsafes", "e2e", 40.0)
OPTIONS = fast_options()


@pytest_asyncio.fixture(loop_scope="module", scope="module")
async def fleet(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[DemoFleet]:
    """The shared fleet, READY on the ground."""
    async with ready_fleet(SCENARIO, OPTIONS, tmp_path_factory.mktemp("e2e-failsafes")) as running:
        yield running


def _forged(fleet: DemoFleet, verb: CommandVerb) -> MissionCommand:
    """A well-formed command signed with a key the drones do not trust."""
    rogue = CommandSigner(Ed25519PrivateKey.generate())
    return rogue.sign(fleet.gcs.build_command(verb, "all"))


async def test_forged_start_is_ignored_by_every_drone(fleet: DemoFleet) -> None:
    """A start signed by an unknown key, or a signed one altered, is refused by every drone."""
    forged = _forged(fleet, V.START)
    results = await fleet.gcs.send_command(forged, timeout_s=5.0)
    assert {r.uav_id for r in results} == {"uav1", "uav2"}
    assert all(r.outcome is CommandOutcome.REFUSED for r in results), results
    assert all(r.reason.startswith("bad_signature") for r in results), results
    genuine = fleet.gcs.build_command(V.SET_OBSTACLES, ["uav1"], obstacles=[])
    altered = genuine.model_copy(update={"targets": "all", "verb": V.START, "obstacles": None})
    results = await fleet.gcs.send_command(altered, timeout_s=5.0)
    assert all(r.reason.startswith("bad_signature") for r in results), results
    await holds_for(
        lambda: all(state_of(fleet, u) is S.READY for u in fleet.drones), 1.0, "all READY"
    )
    assert all(not d.simulator.snapshot().armed for d in fleet.drones.values())


async def test_replayed_command_is_ignored_by_every_drone(fleet: DemoFleet) -> None:
    """A signed command accepted once is refused as a replay by every drone when sent again."""
    command = fleet.gcs.build_command(V.SET_OBSTACLES, "all", obstacles=[])
    first = await fleet.gcs.send_command(command, timeout_s=5.0)
    assert all(r.accepted for r in first) and len(first) == 2, first
    again = await fleet.gcs.send_command(command, timeout_s=5.0)
    assert len(again) == 2 and all(r.reason.startswith("replay") for r in again), again


async def test_signed_start_takes_off_and_flies(fleet: DemoFleet) -> None:
    """The GCS's signed start: every drone arms once, takes off and flies its leg in GUIDED."""
    await fleet.command(V.START)
    await fleet.wait_states(S.AVOIDING, 30)
    for handle in fleet.drones.values():
        sim = handle.simulator
        await until(lambda: sim.snapshot().horizontal_speed_m_s > 1.5, 10, "cruising")  # noqa: B023
        snap = sim.snapshot()
        assert snap.armed and snap.mode == "GUIDED" and snap.counters.get("arms") == 1


async def test_forged_and_replayed_commands_in_flight_are_ignored(fleet: DemoFleet) -> None:
    """In flight, a forged land and a replayed start change nothing on any drone."""
    results = await fleet.gcs.send_command(_forged(fleet, V.LAND), timeout_s=5.0)
    assert len(results) == 2 and all(r.reason.startswith("bad_signature") for r in results)
    command = fleet.gcs.build_command(V.SET_OBSTACLES, "all", obstacles=[])
    assert all(r.accepted for r in await fleet.gcs.send_command(command, timeout_s=5.0))
    replayed = await fleet.gcs.send_command(command, timeout_s=5.0)
    assert len(replayed) == 2 and all(r.reason.startswith("replay") for r in replayed)
    await holds_for(
        lambda: all(state_of(fleet, u) is S.AVOIDING for u in fleet.drones)
        and all(d.simulator.snapshot().mode == "GUIDED" for d in fleet.drones.values()),
        1.0,
        "both still avoiding in GUIDED",
    )


async def test_link_silence_holds_until_gcs_resume(fleet: DemoFleet) -> None:
    """FCU link silence → FAILSAFE reported, copter stops; link back → BRAKE until a resume."""
    await ensure_avoiding(fleet, "uav1")
    handle = fleet.drones["uav1"]
    sim = handle.simulator
    sim.silence_link(6.0)
    await fleet.wait_states(S.FAILSAFE, 3, uav_ids=["uav1"])
    await until(
        lambda: "fcu_link_lost" in handle.log_path.read_text(encoding="utf-8"), 3, "logged"
    )
    await until(lambda: sim.snapshot().horizontal_speed_m_s < 0.1, 4, "stopped while silent")
    assert sim.snapshot().link_silenced  # the autopilot's own GUID_TIMEOUT stopped it
    await fleet.wait_states(S.HOLDING, 10, uav_ids=["uav1"])
    await until(lambda: sim.snapshot().mode == "BRAKE", 5, "BRAKE once the link is back")
    await holds_for(
        lambda: state_of(fleet, "uav1") is S.HOLDING and sim.snapshot().mode == "BRAKE",
        3.0,
        "uav1 holding (never resumes on its own)",
    )
    await fleet.command(V.RESUME, ["uav1"])
    await fleet.wait_states(S.AVOIDING, 5, uav_ids=["uav1"])
    await until(lambda: sim.snapshot().horizontal_speed_m_s > 0.5, 10, "flying again")


async def test_pilot_mode_change_stands_down(fleet: DemoFleet) -> None:
    """A pilot's LOITER: STOOD_DOWN, logged; stops within the model's stop; stays in LOITER."""
    await ensure_avoiding(fleet, "uav2")
    sim = fleet.drones["uav2"].simulator
    at_switch = sim.snapshot()
    sim.force_mode("LOITER")
    await fleet.wait_states(S.STOOD_DOWN, 5, uav_ids=["uav2"])
    # The next HEARTBEATs come late (a loaded host did this on CI): the lapsing setpoint's
    # deadman must still leave the pilot's LOITER alone (it once BRAKEd it, blind).
    sim.silence_downlink(1.8)
    await until(lambda: sim.snapshot().horizontal_speed_m_s < 0.05, 10, "LOITER braked")
    travel_m = horizontal_m(at_switch, sim.snapshot())
    # docs/service.md: the FCU brakes at once (the calibrated model's stop, jerk-limited ramps in).
    bound_m = stopping_distance_m(
        MAX_SPEED_M_S, CopterLimits(accel_limit_m_s2=MAX_ACCEL_M_S2), "brake"
    )
    print(f"pilot LOITER: {travel_m:.2f} m flown after the switch (bound {bound_m:.2f} m)")
    assert travel_m <= bound_m + 0.3
    log = fleet.drones["uav2"].log_path.read_text(encoding="utf-8")
    assert "to_state=stood_down" in log and "standing down" in log
    await holds_for(
        lambda: state_of(fleet, "uav2") is S.STOOD_DOWN and sim.snapshot().mode == "LOITER",
        2.0,
        "uav2 stood down in the pilot's LOITER",
        lambda: f"state {state_of(fleet, 'uav2')}, mode {sim.snapshot().mode}",
    )
    await fleet.command(V.RESUME, ["uav2"])
    await fleet.wait_states(S.AVOIDING, 5, uav_ids=["uav2"])
    await until(lambda: sim.snapshot().mode == "GUIDED", 5, "GUIDED after the GCS resume")


async def test_killed_service_copter_stops_and_restart_adopts_in_hold(fleet: DemoFleet) -> None:
    """SIGKILL mid-flight: stop within v·GUID_TIMEOUT + v²/2a, no drift; restart holds, no arm."""
    await ensure_avoiding(fleet, "uav1")
    sim = fleet.drones["uav1"].simulator
    before = sim.snapshot().counters
    fleet.kill_service("uav1")
    at_kill = sim.snapshot()
    assert await fleet.wait_service_exit("uav1", 5) == -9
    await until(lambda: sim.snapshot().horizontal_speed_m_s < 0.05, 8, "copter stopped")
    stopped = sim.snapshot()
    # docs/service.md "How far the copter goes after a kill" (velocity output mode):
    # v_max·GUID_TIMEOUT + the shaped stop v·τ + v²/(2a) (core/copter.py; SITL: 3.47-3.51 m).
    bound_m = MAX_SPEED_M_S * GUIDED_TIMEOUT_S + stopping_distance_m(
        MAX_SPEED_M_S, CopterLimits(accel_limit_m_s2=MAX_ACCEL_M_S2)
    )
    travel_m = horizontal_m(at_kill, stopped)
    print(f"after SIGKILL at {at_kill.horizontal_speed_m_s:.2f} m/s: {travel_m:.2f} m travelled")
    assert travel_m <= bound_m + 0.2, (travel_m, bound_m)
    await holds_for(
        lambda: horizontal_m(sim.snapshot(), stopped) < 0.2, 2.0, "no drift after stopping"
    )
    assert stopped.armed and not stopped.landed and stopped.mode == "GUIDED"
    await fleet.start_service("uav1")
    await fleet.wait_states(S.HOLDING, 30, uav_ids=["uav1"])
    await until(lambda: sim.snapshot().mode == "BRAKE", 5, "adopted in BRAKE")
    snap = sim.snapshot()
    assert snap.armed and not snap.landed
    for event in ("arms", "disarms", "takeoffs"):  # never disarmed, re-armed or re-launched
        assert snap.counters.get(event, 0) == before.get(event, 0), event
    assert math.isclose(snap.up_m, SCENARIO.altitude_m, abs_tol=0.5)
    await fleet.command(V.RESUME, ["uav1"])
    await fleet.wait_states(S.AVOIDING, 5, uav_ids=["uav1"])


async def test_gcs_abort_holds_every_drone(fleet: DemoFleet) -> None:
    """GCS abort → every drone HOLDING in BRAKE, stopped in the air."""
    results = await fleet.command(V.ABORT)
    assert all(r.state is S.HOLDING for r in results), results
    await fleet.wait_states(S.HOLDING, 5)
    for handle in fleet.drones.values():
        sim = handle.simulator
        await until(
            lambda: sim.snapshot().mode == "BRAKE"  # noqa: B023
            and sim.snapshot().horizontal_speed_m_s < 0.1,  # noqa: B023
            5,
            f"{handle.uav_id} braked to a stop",
        )
        assert not sim.snapshot().landed


async def test_gcs_land_lands_and_disarms_every_drone(fleet: DemoFleet) -> None:
    """GCS land → every drone LANDED and disarmed (simulator: on the ground, motors off)."""
    await fleet.command(V.LAND)
    await fleet.wait_until(
        lambda states: all(
            u in states and states[u].state is S.LANDED and not states[u].armed
            for u in fleet.drones
        ),
        40,
        "all landed and disarmed",
    )
    for handle in fleet.drones.values():
        snap = handle.simulator.snapshot()
        assert snap.landed and not snap.armed
