"""The setpoint deadman: every setpoint expires; the adapter stops the copter below the loop.

Unit level (the deadman thread on a fake clock, MavsdkVehicle on mocked MAVSDK, the in-process
SimulatedVehicle) and end to end (real mavsdk against the MAVLink simulator, the event loop
blocked: the stop is read from the simulator's own log, in simulator ticks).
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections.abc import AsyncIterator, Callable

import pytest

from mapof_service.vehicle.deadman import SetpointDeadman
from mapof_service.vehicle.mavsdk_vehicle import DEADMAN_MODE_WAIT_S, MavsdkVehicle
from mapof_service.vehicle.protocol import FlightMode, VehicleRefused, VelocitySetpoint
from mapof_service.vehicle.sim.eventlog import stop_latency
from mapof_service.vehicle.simulated import SimulatedVehicle
from tests.vehicle.test_mavsdk_vehicle_integration import connected, take_off
from tests.vehicle.test_mavsdk_vehicle_unit import (
    FakeClock,
    Fakes,
    _guided_in_air,
    make_fakes,
    settle,
)

pytestmark = pytest.mark.timeout(90)

#: The acceptance bound: the FCU hears a stop within 0.5 s of the last valid setpoint; at the
#: simulator's 100 Hz that is 50 ticks.
MAX_STOP_TICKS = 50

Mocked = tuple[Fakes, MavsdkVehicle]
"""The mocked MAVSDK and the vehicle on it."""


def wait_until(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``predicate`` (10 ms) until it holds; fail naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"not within {timeout_s} s: {what}")
        time.sleep(0.01)


async def eventually(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    """The asyncio form of :func:`wait_until`."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"not within {timeout_s} s: {what}")
        await asyncio.sleep(0.01)


# ---------------------------------------------------------------- the deadman thread


def test_deadman_fires_once_after_the_validity_on_its_own_thread() -> None:
    """Armed for 0.3 s on a fake clock: nothing before, one call after, from the deadman thread."""
    clock = FakeClock()
    calls: list[tuple[float, str]] = []
    deadman = SetpointDeadman(
        lambda age: calls.append((age, threading.current_thread().name)), clock=clock
    )
    deadman.start()
    try:
        deadman.arm(0.3)
        clock.now_s += 0.29
        time.sleep(0.25)  # the thread re-checks the fake clock at least every 0.1 s
        assert calls == [] and deadman.armed
        clock.now_s += 0.02
        wait_until(lambda: len(calls) == 1, 2.0, "the expiry")
        assert calls[0][0] == pytest.approx(0.31) and calls[0][1] == "setpoint-deadman"
        assert deadman.trips == 1 and not deadman.armed
        clock.now_s += 10.0
        time.sleep(0.25)
        assert len(calls) == 1  # once per armed setpoint
    finally:
        deadman.stop()


def test_newer_setpoint_postpones_and_disarm_cancels() -> None:
    """Each arm() moves the deadline; disarm() (the adapter stopped itself) cancels the expiry."""
    clock = FakeClock()
    calls: list[float] = []
    deadman = SetpointDeadman(calls.append, clock=clock)
    deadman.start()
    try:
        for _ in range(5):
            deadman.arm(0.3)
            clock.now_s += 0.2
            time.sleep(0.12)
        assert calls == []
        deadman.disarm()
        clock.now_s += 5.0
        time.sleep(0.25)
        assert calls == [] and deadman.trips == 0
        assert not deadman.expire_now()  # nothing in force: nothing to end
    finally:
        deadman.stop()


def test_expire_now_fires_at_once_and_a_failing_action_is_survived() -> None:
    """expire_now() ends the setpoint without waiting; an exception in the action is logged."""
    clock = FakeClock()
    calls: list[float] = []

    def action(age_s: float) -> None:
        calls.append(age_s)
        raise RuntimeError("the stop path failed")

    deadman = SetpointDeadman(action, clock=clock)
    deadman.start()
    try:
        deadman.arm(30.0)
        assert deadman.expire_now()
        wait_until(lambda: len(calls) == 1, 2.0, "the forced expiry")
        deadman.arm(0.1)
        clock.now_s += 0.2
        wait_until(lambda: len(calls) == 2, 2.0, "a second expiry after the failure")
    finally:
        deadman.stop()


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_bad_validity_is_refused(bad: float) -> None:
    """A validity that is not a positive finite number is a ValueError naming valid_for_s."""
    deadman = SetpointDeadman(lambda _age: None)
    with pytest.raises(ValueError, match="valid_for_s"):
        deadman.arm(bad)


# ---------------------------------------------------------------- MavsdkVehicle, mocked MAVSDK


@pytest.fixture
async def mocked() -> AsyncIterator[Mocked]:
    """A MavsdkVehicle on mocked MAVSDK, connected, GUIDED in the air (closed afterwards)."""
    fakes = make_fakes()
    vehicle = await _vehicle(fakes)
    yield fakes, vehicle
    await vehicle.close()


async def _vehicle(fakes: Fakes) -> MavsdkVehicle:
    async def opener(*_args: object) -> object:
        return fakes.link

    vehicle = MavsdkVehicle(
        "udpin://127.0.0.1:1",
        command_timeout_s=0.3,
        param_timeout_s=0.3,
        mode_confirm_timeout_s=0.3,
        link_opener=opener,  # type: ignore[arg-type]
        clock=fakes.clock,
    )
    await vehicle.connect(timeout_s=1.0)
    await _guided_in_air(fakes)
    return vehicle


def _sync_calls(fakes: Fakes) -> list[str]:
    return [
        c[0]
        for c in fakes.manager.mock_calls
        if c[0] in {"offboard_sync.set_velocity_ned", "offboard_sync.stop", "action_sync.hold"}
    ]


async def test_expiry_zeroes_at_once_then_stops_when_nobody_takes_over(mocked: Mocked) -> None:
    """Expired: zero velocity at once; no caller action and GUIDED → offboard stop after 1.5 s."""
    fakes, vehicle = mocked
    await vehicle.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 90.0), valid_for_s=0.3)
    fakes.manager.reset_mock()
    fakes.clock.now_s += 0.31
    await eventually(lambda: vehicle.counters.setpoint_expiries == 1, 2.0, "the expiry")
    await eventually(lambda: _sync_calls(fakes) != [], 2.0, "the zero")
    zero = fakes.offboard_sync.set_velocity_ned.call_args.args[0]
    assert (zero.north_m_s, zero.east_m_s, zero.down_m_s, zero.yaw_deg) == (0, 0, 0, 90.0)
    assert _sync_calls(fakes) == ["offboard_sync.set_velocity_ned"]  # no stop at once
    fakes.heartbeat(FlightMode.GUIDED)
    await settle()
    await eventually(lambda: "offboard_sync.stop" in _sync_calls(fakes), 3.0, "the stop")
    assert vehicle.telemetry().setpoint_expiries == 1
    with pytest.raises(VehicleRefused) as refused:
        await vehicle.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 90.0))
    assert refused.value.result == "SETPOINT_EXPIRED"
    await vehicle.set_guided()  # the caller took notice: setpoints flow again
    await vehicle.send_setpoint(VelocitySetpoint(1.0, 0.0, 0.0, 90.0))


async def test_expiry_leaves_a_pilots_mode_alone(mocked: Mocked) -> None:
    """A heartbeat showing LOITER after the expiry: the stream is zeroed, no BRAKE is sent."""
    fakes, vehicle = mocked
    await vehicle.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 90.0), valid_for_s=0.3)
    fakes.manager.reset_mock()
    fakes.clock.now_s += 0.31
    await eventually(lambda: _sync_calls(fakes) != [], 2.0, "the zero")
    fakes.heartbeat(FlightMode.LOITER)
    await settle()
    await asyncio.sleep(0.2)
    assert _sync_calls(fakes) == ["offboard_sync.set_velocity_ned"]
    fakes.action_sync.hold.assert_not_called()


async def test_expiry_after_a_pilots_switch_never_brakes_even_without_a_newer_heartbeat(
    mocked: Mocked,
) -> None:
    """LOITER seen before the setpoint lapses, no HEARTBEAT after: zeroed, no BRAKE ever."""
    fakes, vehicle = mocked
    await vehicle.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 90.0), valid_for_s=0.3)
    fakes.heartbeat(FlightMode.LOITER)  # the pilot's switch; the service stands down on it
    await settle()
    fakes.manager.reset_mock()
    fakes.clock.now_s += 0.31  # the stand-down sends no newer setpoint: it lapses
    # A late next HEARTBEAT (a loaded host, a lossy downlink) must not matter: none comes.
    # The deadman's decision is over when it is idle again; before it, nothing was stopped.
    await eventually(
        lambda: vehicle.counters.setpoint_expiries == 1 and vehicle._deadman_idle.is_set(),
        2 * DEADMAN_MODE_WAIT_S + 1.0,
        "the deadman's decision",
    )
    assert _sync_calls(fakes) == ["offboard_sync.set_velocity_ned"]
    fakes.action_sync.hold.assert_not_called()


async def test_emergency_hold_leaves_a_pilots_mode_alone(mocked: Mocked) -> None:
    """The stall watchdog's emergency hold in the pilot's LOITER: zeroes, sends no BRAKE."""
    fakes, vehicle = mocked
    await vehicle.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 90.0), valid_for_s=30.0)
    fakes.offboard_sync.is_active.return_value = True
    fakes.heartbeat(FlightMode.LOITER)
    await settle()
    fakes.manager.reset_mock()
    await asyncio.to_thread(vehicle.emergency_hold_sync)
    assert _sync_calls(fakes) == ["offboard_sync.set_velocity_ned"]
    fakes.heartbeat(FlightMode.GUIDED)  # from GUIDED the same call stops the stream
    await settle()
    fakes.manager.reset_mock()
    await asyncio.to_thread(vehicle.emergency_hold_sync)
    assert _sync_calls(fakes) == ["offboard_sync.set_velocity_ned", "offboard_sync.stop"]


async def test_expire_setpoint_has_no_liveness_gate(mocked: Mocked) -> None:
    """Link declared down (telemetry old): expire_setpoint() still zeroes and, blind, stops."""
    fakes, vehicle = mocked
    await vehicle.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 90.0), valid_for_s=30.0)
    fakes.clock.now_s += 5.0  # no position, no heartbeat for 5 s: the link is "down"
    assert not vehicle.telemetry().link_alive
    fakes.manager.reset_mock()
    vehicle.expire_setpoint()
    # No heartbeat comes (a dead downlink): after DEADMAN_MODE_WAIT_S it stops blind.
    await eventually(lambda: "offboard_sync.stop" in _sync_calls(fakes), 4.0, "a blind stop")
    calls = _sync_calls(fakes)
    assert calls[0] == "offboard_sync.set_velocity_ned" and calls[-1] == "offboard_sync.stop"


async def test_a_caller_hold_after_the_expiry_replaces_the_deadman_stop(mocked: Mocked) -> None:
    """Expired, then the live caller holds itself: the deadman sends no second stop."""
    fakes, vehicle = mocked
    await vehicle.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 90.0), valid_for_s=0.3)
    fakes.clock.now_s += 0.31
    await eventually(lambda: vehicle.counters.setpoint_expiries == 1, 2.0, "the expiry")
    await vehicle.hold()
    fakes.manager.reset_mock()
    await asyncio.sleep(1.8)  # past DEADMAN_MODE_WAIT_S
    assert "offboard_sync.stop" not in _sync_calls(fakes)


async def test_hold_disarms_the_deadman(mocked: Mocked) -> None:
    """After the adapter's own hold() nothing is in force: no expiry, no second stop."""
    fakes, vehicle = mocked
    await vehicle.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 90.0), valid_for_s=0.3)
    await vehicle.hold()
    fakes.clock.now_s += 5.0
    await asyncio.sleep(0.25)
    assert vehicle.counters.setpoint_expiries == 0


# ---------------------------------------------------------------- the in-process simulated vehicle


@pytest.fixture
async def simulated() -> AsyncIterator[SimulatedVehicle]:
    """A SimulatedVehicle flying GUIDED at 2 m."""
    vehicle = SimulatedVehicle(
        origin_lat_deg=47.397742, origin_lon_deg=8.545594, origin_alt_amsl_m=488.0
    )
    await vehicle.connect(1.0)
    await vehicle.set_guided()
    await vehicle.arm()
    await vehicle.takeoff(2.0)
    yield vehicle
    await vehicle.close()


async def test_simulated_vehicle_has_the_same_deadman(simulated: SimulatedVehicle) -> None:
    """The in-process vehicle: an expired setpoint BRAKEs, is counted, latches until GUIDED."""
    for _ in range(5):
        await simulated.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 0.0), valid_for_s=0.2)
        await asyncio.sleep(0.05)
    await eventually(lambda: simulated.mode == FlightMode.BRAKE, 2.0, "BRAKE on expiry")
    assert simulated.telemetry().setpoint_expiries == 1
    with pytest.raises(VehicleRefused, match="SETPOINT_EXPIRED"):
        await simulated.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 0.0))
    await simulated.set_guided()
    await simulated.send_setpoint(VelocitySetpoint(1.0, 0.0, 0.0, 0.0), valid_for_s=5.0)
    assert simulated.mode == FlightMode.GUIDED


async def test_simulated_vehicle_leaves_a_pilots_mode_alone(simulated: SimulatedVehicle) -> None:
    """The in-process vehicle in the pilot's LOITER: an emergency hold does not BRAKE it."""
    await simulated.send_setpoint(VelocitySetpoint(2.0, 0.0, 0.0, 0.0), valid_for_s=5.0)
    simulated.pilot_set_mode(FlightMode.LOITER)
    simulated.emergency_hold_sync()
    assert simulated.mode == FlightMode.LOITER


# ---------------------------------------------------------------- end to end: real mavsdk


async def test_blocked_event_loop_the_fcu_hears_the_stop_within_the_tick_bound() -> None:
    """Loop blocked mid-stream: the simulator logs a zero setpoint ≤ 50 ticks after the last one."""
    async with connected() as (sim, vehicle):
        await take_off(sim, vehicle, 3.0)
        heading = vehicle.telemetry().heading_deg
        for k in range(20):  # distinct setpoints: the log tells fresh ones from MAVSDK re-sends
            await vehicle.send_setpoint(VelocitySetpoint(1.5 + 0.001 * k, 0.0, 0.0, heading))
            await asyncio.sleep(0.05)
        time.sleep(1.0)  # noqa: ASYNC251 -- the event loop is dead: only the deadman thread runs
        latency = stop_latency(sim.events())
        assert latency is not None, "the autopilot never heard a stop"
        print(f"deadman: stop heard {latency.ticks} ticks ({latency.seconds:.3f} s) after the last")
        assert latency.stop.is_zero_velocity
        assert latency.last_setpoint.data["vn"] == pytest.approx(1.519, abs=1e-4)
        assert 0 < latency.ticks <= MAX_STOP_TICKS
        await eventually(lambda: sim.snapshot().mode == "BRAKE", 5.0, "BRAKE after the zero")
        await eventually(lambda: sim.snapshot().horizontal_speed_m_s < 0.1, 5.0, "stopped")
        assert vehicle.telemetry().setpoint_expiries == 1


def _block_until(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Block the event loop (time.sleep polls) until ``predicate`` holds, ``timeout_s`` at most."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"not within {timeout_s} s with the loop blocked: {what}")
        time.sleep(0.01)  # called from the loop: it is meant to be dead here


async def test_blocked_event_loop_a_pilots_loiter_is_seen_and_left_alone() -> None:
    """Loop blocked, pilot takes LOITER: HEARTBEAT still read, the expiry zeroes, never BRAKEs."""
    async with connected() as (sim, vehicle):
        await take_off(sim, vehicle, 3.0)
        heading = vehicle.telemetry().heading_deg
        for _ in range(10):
            await vehicle.send_setpoint(VelocitySetpoint(1.5, 0.0, 0.0, heading), valid_for_s=30)
            await asyncio.sleep(0.05)
        sim.force_mode("LOITER", reason="pilot switch")
        # From here the loop is dead: only MAVSDK's, the simulator's and the deadman's threads.
        _block_until(lambda: vehicle.telemetry().mode is FlightMode.LOITER, 5.0, "LOITER seen")
        vehicle.expire_setpoint()
        _block_until(
            lambda: vehicle.counters.setpoint_expiries == 1 and vehicle._deadman_idle.is_set(),
            2 * DEADMAN_MODE_WAIT_S + 2.0,
            "the deadman's decision",
        )
        modes = [e.data["mode"] for e in sim.events() if e.kind == "mode"]
        assert modes[-1] == "LOITER" and "BRAKE" not in modes, modes
        await asyncio.sleep(0.5)
        assert sim.snapshot().mode == "LOITER"
