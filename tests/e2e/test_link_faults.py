"""End to end, one shared flight: one-way link faults, loss, latency, FCU reboots, GPS loss.

Two drones on parallel lanes 24 m apart fly long legs through the demo's stack (in-process
MAVLink simulators, one ``mapof-service run`` process each with real MAVSDK and Zenoh, a signing
GCS). Each check injects one fault into a cruising drone's simulator and asserts the vehicle
state it ends in and the distance flown after the fault against the bound in docs/service.md
("After a link or sensor fault"); the checks run in file order (uav1: downlink, latency, reboot
in the air, reboot on the ground; uav2: uplink, loss, GPS loss).
"""

from __future__ import annotations

from collections.abc import AsyncIterator

import pytest
import pytest_asyncio

from mapof_service.core.copter import CopterLimits, stopping_distance_m
from mapof_service.demo.fleet import DemoFleet
from mapof_service.vehicle.sim import CopterSimulator, SimulatorSnapshot
from mapof_service.vehicle.sim.eventlog import first_stop
from peers.wire import CommandVerb, MissionState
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
    pytest.mark.filterwarnings("ignore::mapof_service.core.law.PaperConditionWarning"),
]

S = MissionState
V = CommandVerb

TELEMETRY_MAX_AGE_S = 0.3
RATE_HZ = 20.0
LIMITS = CopterLimits(accel_limit_m_s2=MAX_ACCEL_M_S2)
"""The simulator's limits: the SITL-calibrated model (jerk-limited shaping, ArduCopter defaults)."""
GUIDED_STOP_M = stopping_distance_m(MAX_SPEED_M_S, LIMITS, "guided")
"""Stop from v_max under a zero GUIDED setpoint (deadman, GUID_TIMEOUT), calibrated model: 1.59 m
(v²/2a alone is 0.8 m; the jerk-limited ramps add v·τ)."""
BRAKE_M = stopping_distance_m(MAX_SPEED_M_S, LIMITS, "brake")
"""Stop from v_max in BRAKE (and the BRAKE-like stop of LAND/LOITER), calibrated model: 3.25 m."""
SIM_TICK_S = 0.01
"""The simulator steps at 100 Hz."""
MARGIN_M = 0.3
"""Snapshot timing: the fault and the 'stopped' snapshots are taken by a 50 ms poll."""

SCENARIO = two_lanes("e2e-link-faults", "e2elink", 60.0)
OPTIONS = fast_options(
    {"control": {"rate_hz": RATE_HZ}, "fcu": {"telemetry_max_age_s": TELEMETRY_MAX_AGE_S}}
)


@pytest_asyncio.fixture(loop_scope="module", scope="module")
async def fleet(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[DemoFleet]:
    """The shared fleet, flying its legs (both AVOIDING and cruising)."""
    base = tmp_path_factory.mktemp("e2e-link-faults")
    async with ready_fleet(SCENARIO, OPTIONS, base) as running:
        await running.command(V.START)
        await running.wait_states(S.AVOIDING, 30)
        yield running


async def cruising(fleet: DemoFleet, uav_id: str) -> CopterSimulator:
    """Resume ``uav_id`` if needed and return its simulator once it cruises at > 1.5 m/s."""
    await ensure_avoiding(fleet, uav_id)
    return fleet.drones[uav_id].simulator


async def stopped(sim: CopterSimulator, timeout_s: float) -> SimulatorSnapshot:
    """Wait until the copter stands still (< 0.05 m/s) and return that snapshot."""
    await until(lambda: sim.snapshot().horizontal_speed_m_s < 0.05, timeout_s, "copter stopped")
    return sim.snapshot()


def log_text(fleet: DemoFleet, uav_id: str) -> str:
    """The service's own log so far."""
    return fleet.drones[uav_id].log_path.read_text(encoding="utf-8")


def report(name: str, travel_m: float, bound_m: float) -> None:
    """Print the measured distance (the figures in docs/service.md come from these lines)."""
    print(f"{name}: {travel_m:.2f} m flown after the fault (bound {bound_m:.2f} m)")


async def test_downlink_only_silence_zeroes_at_once_and_holds(fleet: DemoFleet) -> None:
    """Downlink dead, uplink alive: the FCU hears a zero ≤ 45 ticks in; stops; link back → HOLD."""
    sim = await cruising(fleet, "uav1")
    tick = sim.tick
    at_fault = sim.snapshot()
    sim.silence_downlink(6.0)
    await fleet.wait_states(S.FAILSAFE, 10, uav_ids=["uav1"])  # the GCS still hears the bus
    halt = await stopped(sim, 10)
    assert "downlink_silent" in halt.active_faults  # stopped while the downlink was still dead
    stop = first_stop(sim.events(tick))
    assert stop is not None and stop.is_zero_velocity, "the zero setpoint never reached the FCU"
    # Telemetry age limit + one tick + the adapter's reaction, in simulator ticks.
    stop_bound_ticks = round((TELEMETRY_MAX_AGE_S + 2 / RATE_HZ + 0.1) / SIM_TICK_S)
    print(f"downlink-only: zero heard {stop.tick - tick} ticks after the fault")
    assert stop.tick - tick <= stop_bound_ticks
    bound_m = MAX_SPEED_M_S * (TELEMETRY_MAX_AGE_S + 2 / RATE_HZ) + GUIDED_STOP_M
    travel_m = horizontal_m(at_fault, halt)
    report("downlink-only", travel_m, bound_m)
    assert travel_m <= bound_m + MARGIN_M
    log = log_text(fleet, "uav1")
    assert "fcu_link_lost" in log and "zero_setpoint_failed" not in log
    await fleet.wait_states(S.HOLDING, 15, uav_ids=["uav1"])
    await until(lambda: sim.snapshot().mode == "BRAKE", 5, "BRAKE once the downlink is back")
    assert horizontal_m(sim.snapshot(), halt) < 0.5  # never flew on


async def test_latency_spike_stops_the_copter_and_holds(fleet: DemoFleet) -> None:
    """500 ms latency both ways: telemetry too old → FAILSAFE, the delayed zero stops it; HOLD."""
    sim = await cruising(fleet, "uav1")
    at_fault = sim.snapshot()
    sim.latency_spike(3.0, 0.5)
    await fleet.wait_states(S.FAILSAFE, 5, uav_ids=["uav1"])
    halt = await stopped(sim, 12)
    bound_m = MAX_SPEED_M_S * (TELEMETRY_MAX_AGE_S + 2 / RATE_HZ + 0.5) + BRAKE_M
    travel_m = horizontal_m(at_fault, halt)
    report("latency 500 ms", travel_m, bound_m)
    assert travel_m <= bound_m + MARGIN_M
    await fleet.wait_states(S.HOLDING, 15, uav_ids=["uav1"])
    await until(lambda: sim.snapshot().mode == "BRAKE", 5, "BRAKE after the spike")


async def test_fcu_reboot_in_the_air_holds_and_never_rearms(fleet: DemoFleet) -> None:
    """FCU reboots in flight (back airborne, STABILIZE): FAILSAFE, then HOLD in BRAKE; no arm."""
    sim = await cruising(fleet, "uav1")
    before = sim.snapshot()
    sim.reboot(3.0, airborne=True)
    await fleet.wait_states(S.FAILSAFE, 5, uav_ids=["uav1"])
    halt = await stopped(sim, 10)
    travel_m = horizontal_m(before, halt)
    report("reboot in the air", travel_m, BRAKE_M)
    assert travel_m <= BRAKE_M + MARGIN_M
    await fleet.wait_states(S.HOLDING, 20, uav_ids=["uav1"])
    await until(lambda: sim.snapshot().mode == "BRAKE", 5, "held in BRAKE after the reboot")
    snap = sim.snapshot()
    assert snap.armed and not snap.landed
    for event in ("arms", "takeoffs"):
        assert snap.counters.get(event, 0) == before.counters.get(event, 0), event


async def test_fcu_reboot_on_the_ground_waits_in_ready_and_never_rearms(fleet: DemoFleet) -> None:
    """FCU reboot that leaves it disarmed on the ground: READY, never arms or takes off again."""
    sim = await cruising(fleet, "uav1")
    before = sim.snapshot()
    sim.reboot(3.0, airborne=False)
    await fleet.wait_states(S.FAILSAFE, 5, uav_ids=["uav1"])
    await fleet.wait_states(S.READY, 20, uav_ids=["uav1"])
    after = sim.snapshot()
    assert horizontal_m(before, after) <= MARGIN_M  # it dropped where it was
    await holds_for(
        lambda: state_of(fleet, "uav1") is S.READY and not sim.snapshot().armed,
        3.0,
        "uav1 waits in READY, disarmed",
    )
    snap = sim.snapshot()
    # STABILIZE after the boot, or BRAKE if the adapter's blind stop (sent while the link was
    # dead, re-sent by MAVSDK) lands after it: harmless on the ground, and no arming either way.
    assert snap.landed and snap.mode in ("STABILIZE", "BRAKE")
    for event in ("arms", "takeoffs"):
        assert snap.counters.get(event, 0) == before.counters.get(event, 0), event
    assert "a new start is needed" in log_text(fleet, "uav1")


async def test_uplink_only_silence_guid_timeout_stops_the_copter(fleet: DemoFleet) -> None:
    """Uplink dead (setpoints lost, telemetry fine): GUID_TIMEOUT stops it within v·T + v²/2a."""
    sim = await cruising(fleet, "uav2")
    at_fault = sim.snapshot()
    sim.silence_uplink(4.0)
    halt = await stopped(sim, 10)
    assert "uplink_silent" in halt.active_faults and halt.mode == "GUIDED"
    bound_m = MAX_SPEED_M_S * GUIDED_TIMEOUT_S + GUIDED_STOP_M
    travel_m = horizontal_m(at_fault, halt)
    report("uplink-only", travel_m, bound_m)
    assert travel_m <= bound_m + MARGIN_M
    assert halt.counters.get("guided_velocity_timeouts", 0) > 0  # the autopilot's own timeout
    await until(lambda: "uplink_silent" not in sim.snapshot().active_faults, 5, "uplink back")
    # The companion cannot see an uplink-only fault: the mission goes on once it is back.
    await until(lambda: sim.snapshot().horizontal_speed_m_s > 1.0, 10, "flying again")
    assert state_of(fleet, "uav2") is S.AVOIDING


async def test_thirty_percent_loss_each_way_keeps_a_defined_state(fleet: DemoFleet) -> None:
    """30 % loss both ways for 8 s: never faster than v_max; AVOIDING, or HOLDING if declared."""
    sim = await cruising(fleet, "uav2")
    start = sim.snapshot()
    sim.set_loss(8.0, downlink=0.3, uplink=0.3, seed=9)
    top_speed = 0.0
    deviation = 0.0

    def watch() -> bool:
        nonlocal top_speed, deviation
        snap = sim.snapshot()
        top_speed = max(top_speed, snap.horizontal_speed_m_s)
        deviation = max(deviation, abs(snap.north_m - start.north_m))
        return "loss" not in snap.active_faults

    await until(watch, 12, "the loss period over")
    snap = sim.snapshot()
    print(
        f"30 % loss: top speed {top_speed:.2f} m/s, off the lane {deviation:.2f} m, "
        f"dropped {snap.counters.get('tx_dropped_loss', 0)} down / "
        f"{snap.counters.get('rx_dropped_loss', 0)} up; state {state_of(fleet, 'uav2')}"
    )
    assert top_speed <= MAX_SPEED_M_S * 1.05 and deviation < 0.5
    state = state_of(fleet, "uav2")
    assert state in (S.AVOIDING, S.FAILSAFE, S.HOLDING), state
    if state is not S.AVOIDING:  # a declared link loss ends in hold once the link is clean
        await fleet.wait_states(S.HOLDING, 10, uav_ids=["uav2"])
        await until(lambda: sim.snapshot().mode == "BRAKE", 5, "BRAKE")
    else:
        assert snap.mode == "GUIDED"


async def test_gps_loss_ekf_failsafe_lands_and_the_service_stands_down(fleet: DemoFleet) -> None:
    """GPS lost: ArduCopter's EKF failsafe LANDs ~2 s later; the service stands down, says why."""
    sim = await cruising(fleet, "uav2")
    at_fault = sim.snapshot()
    sim.gps_loss(60.0)
    await until(lambda: sim.snapshot().mode == "LAND", 5, "EKF failsafe LAND")
    await fleet.wait_states(S.STOOD_DOWN, 5, uav_ids=["uav2"])
    halt = await stopped(sim, 10)
    # 1 s dead reckoning + 10 failed 10 Hz EKF checks, then LAND brakes.
    bound_m = MAX_SPEED_M_S * 2.1 + BRAKE_M
    travel_m = horizontal_m(at_fault, halt)
    report("GPS loss", travel_m, bound_m)
    assert travel_m <= bound_m + MARGIN_M
    assert "standing down" in log_text(fleet, "uav2")
    await until(lambda: sim.snapshot().landed and not sim.snapshot().armed, 20, "landed")
    assert horizontal_m(sim.snapshot(), halt) < 0.5  # LAND held it where it stopped
    assert state_of(fleet, "uav2") is S.STOOD_DOWN
