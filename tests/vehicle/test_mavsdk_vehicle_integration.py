"""Integration tests: MavsdkVehicle with the REAL mavsdk library against the project's simulator.

Every test runs a ``CopterSimulator`` (pymavlink, ArduCopter semantics) on a free loopback UDP
port and flies it through ``MavsdkVehicle`` exactly as the service would. Waits are bounded
polls of the vehicle's telemetry or the simulator's snapshot; no test asserts a duration.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import pymap3d
import pytest

from mapof_service.core.copter import CopterLimits, stopping_distance_m
from mapof_service.vehicle.autopilot_params import ParamName
from mapof_service.vehicle.clock import FcuWallClock
from mapof_service.vehicle.mavsdk_vehicle import MavsdkVehicle
from mapof_service.vehicle.protocol import (
    FlightMode,
    GotoSetpoint,
    PositionSetpoint,
    VehicleError,
    VehicleRefused,
    VehicleTimeout,
    VelocitySetpoint,
)
from mapof_service.vehicle.sim import CopterSimulator, SimulatorSnapshot
from mapof_service.vehicle.sim.testing import free_udp_port, running_simulator

pytestmark = pytest.mark.timeout(90)

_REPO = Path(__file__).resolve().parents[2]


@asynccontextmanager
async def connected(**sim_overrides: Any) -> AsyncIterator[tuple[CopterSimulator, MavsdkVehicle]]:
    """A running simulator and a MavsdkVehicle connected to it (closed afterwards)."""
    sim_overrides.setdefault("ready_after_s", 1.0)
    async with running_simulator(**sim_overrides) as sim:
        vehicle = MavsdkVehicle(sim.mavsdk_url, system_id=sim.config.system_id)
        await vehicle.connect(timeout_s=10.0)
        try:
            yield sim, vehicle
        finally:
            await vehicle.close()


async def eventually(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``predicate`` every 50 ms until it holds; fail naming ``what`` after ``timeout_s``."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            pytest.fail(f"not within {timeout_s} s: {what}")
        await asyncio.sleep(0.05)


async def stream(
    vehicle: MavsdkVehicle, make: Callable[[], Any], until: Callable[[], bool], timeout_s: float
) -> None:
    """Send ``make()`` at 10 Hz until ``until()`` holds (bounded by ``timeout_s``)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not until():
        if loop.time() > deadline:
            pytest.fail(f"setpoint stream did not reach its goal within {timeout_s} s")
        await vehicle.send_setpoint(make())
        await asyncio.sleep(0.1)


def horizontal_m(a: SimulatorSnapshot, b: SimulatorSnapshot) -> float:
    return math.hypot(a.east_m - b.east_m, a.north_m - b.north_m)


async def take_off(sim: CopterSimulator, vehicle: MavsdkVehicle, altitude_m: float) -> None:
    """The service's start sequence: ready, limits, GUIDED, arm, takeoff, wait for altitude."""
    await vehicle.wait_ready(timeout_s=15.0)
    await vehicle.configure_autopilot(max_speed_m_s=3.0, guided_timeout_s=1.0, rtl_altitude_m=5.0)
    await vehicle.set_guided()
    await vehicle.arm()
    await vehicle.takeoff(altitude_m)
    await eventually(
        lambda: vehicle.telemetry().alt_rel_m > altitude_m - 0.3, 15.0, "takeoff altitude"
    )
    assert sim.snapshot().mode == "GUIDED"


def offset(vehicle: MavsdkVehicle, east_m: float, north_m: float) -> tuple[float, float]:
    """Lat/lon ``east_m``/``north_m`` from home (pymap3d)."""
    t = vehicle.telemetry()
    assert t.home_lat_deg is not None and t.home_lon_deg is not None
    lat, lon, _ = pymap3d.enu2geodetic(east_m, north_m, 0.0, t.home_lat_deg, t.home_lon_deg, 0.0)
    return float(lat), float(lon)


# ---------------------------------------------------------------- on the ground


async def test_connect_and_wait_ready_waits_out_the_not_ready_period() -> None:
    """Before the simulated EKF is up wait_ready times out naming what is missing; then succeeds."""
    async with connected(ready_after_s=2.5) as (sim, vehicle):
        t = vehicle.telemetry()
        assert t.link_alive and math.isnan(t.lat_deg)  # (0, 0) positions are not positions
        with pytest.raises(VehicleTimeout) as err:
            await vehicle.wait_ready(timeout_s=0.3)
        assert "armable" in str(err.value)
        await vehicle.wait_ready(timeout_s=15.0)
        assert sim.snapshot().ready
        t = vehicle.telemetry()
        assert t.home_alt_amsl_m == pytest.approx(sim.config.home_alt_amsl_m, abs=0.1)
        assert t.lat_deg == pytest.approx(sim.config.home_lat_deg, abs=1e-5)
        assert t.mode.value == sim.snapshot().mode  # exact mode from HEARTBEAT custom_mode
        assert vehicle.counters.rate_request_failures == 0


def thread_names() -> list[str]:
    """The ``comm`` names of this process's threads (Linux /proc)."""
    return [Path(t, "comm").read_text().strip() for t in Path("/proc/self/task").iterdir()]


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="thread names need Linux /proc")
async def test_mavsdk_callback_thread_keeps_one_thread_state_and_threads_are_named() -> None:
    """MAVSDK's callback thread gets one kept Python thread state, not one per callback; named."""
    async with connected() as (_sim, vehicle):
        await eventually(lambda: vehicle._state.heartbeat_count >= 2, 10.0, "two heartbeats")
        # ~20 positions and a dozen 1-2 Hz callbacks a second: all on one kept thread state.
        assert vehicle.counters.callback_thread_states_kept == 1
        names = thread_names()
        assert names.count("mavsdk-callback") == 1
        assert "mavsdk-core" in names  # its I/O thread


async def test_ready_only_once_the_ekf_allows_guided_arming() -> None:
    """Health and armable come first (the SITL gap); ready and arming only with the EKF's position.

    During the gap the simulator itself refuses GUIDED arming with "PreArm: Need Position
    Estimate" (MAVSDK's health says armable all the while); the adapter refuses before asking.
    """
    async with connected(position_after_s=0.2, armable_after_s=0.5, ready_after_s=3.0) as (
        sim,
        vehicle,
    ):
        await eventually(
            lambda: vehicle._state.armable and vehicle._state.home_position_ok,
            10.0,
            "MAVSDK health OK and armable",
        )
        assert not sim.snapshot().ready  # the gap: armable in SYS_STATUS, EKF not using GPS
        blocker = vehicle.telemetry().arm_blocker
        assert blocker is not None and "EKF" in blocker
        with pytest.raises(VehicleTimeout) as err:
            await vehicle.wait_ready(timeout_s=0.2)
        assert "EKF position for GUIDED arming" in str(err.value)
        await vehicle.set_guided()
        with pytest.raises(VehicleRefused) as refused:
            await vehicle.arm()
        assert refused.value.result == "EKF_NOT_READY"
        assert sim.snapshot().counters.get("arms", 0) == 0
        await vehicle.wait_ready(timeout_s=15.0)
        assert sim.snapshot().ready and vehicle.telemetry().arm_blocker is None
        await vehicle.arm()  # GUIDED arming works from the moment wait_ready returns
        assert sim.snapshot().armed


async def test_fcu_gps_time_reaches_telemetry_and_the_wall_clock() -> None:
    """The FCU's SYSTEM_TIME (an hour off the host) reaches telemetry and FcuWallClock follows it.

    Before readiness (no GPS lock) the FCU sends 0 and the clock answers from the system clock;
    after a link silence longer than max_age_s it falls back again, then returns to the FCU.
    """
    offset_s = 3600.0
    async with connected(ready_after_s=2.0, fcu_clock_offset_s=offset_s) as (sim, vehicle):
        clock = FcuWallClock(vehicle.telemetry, max_age_s=1.5)
        await eventually(
            lambda: vehicle.telemetry().fcu_unix_time_s is not None, 5.0, "a SYSTEM_TIME"
        )
        if not sim.snapshot().ready:
            assert vehicle.telemetry().fcu_unix_time_s == 0.0
            assert abs(clock() - time.time()) < 2.0
            assert clock.source == "system"
        await eventually(lambda: bool(vehicle.telemetry().fcu_unix_time_s), 10.0, "GPS time")
        fcu_s = vehicle.telemetry().fcu_unix_time_s
        assert fcu_s is not None and abs(fcu_s - (time.time() + offset_s)) < 2.0
        assert abs(clock() - (time.time() + offset_s)) < 2.0
        assert clock.source == "fcu"
        assert vehicle.counters.rate_request_failures == 0

        sim.silence_link(3.0)
        await eventually(lambda: clock() < time.time() + 60.0, 5.0, "system-clock fallback")
        assert clock.source == "system"
        await eventually(
            lambda: abs(clock() - (time.time() + offset_s)) < 2.0, 10.0, "FCU time again"
        )
        assert clock.source == "fcu"
        assert clock.source_changes >= 3


async def test_connect_errors_are_mapped() -> None:
    """A missing serial device, a silent port and a foreign system id each give their error."""
    with pytest.raises(VehicleError) as err:
        await MavsdkVehicle("serial:///dev/mapof-no-such-tty:921600").connect(timeout_s=1.0)
    assert (err.value.action, err.value.result) == ("connect", "CONNECTION_ERROR")
    with pytest.raises(VehicleTimeout) as timeout:
        await MavsdkVehicle(f"udpin://127.0.0.1:{free_udp_port()}").connect(timeout_s=0.5)
    assert timeout.value.result == "NO_AUTOPILOT"
    async with running_simulator(system_id=7) as sim:
        with pytest.raises(VehicleError) as wrong:
            await MavsdkVehicle(sim.mavsdk_url, system_id=1).connect(timeout_s=5.0)
        assert wrong.value.result == "WRONG_SYSTEM_ID"
        other = MavsdkVehicle(sim.mavsdk_url, system_id=7)  # the right id connects
        await other.connect(timeout_s=5.0)
        await other.set_guided()
        assert sim.snapshot().mode == "GUIDED"
        await other.close()


async def test_core_log_goes_to_logging_not_stdout(
    caplog: pytest.LogCaptureFixture, capfd: pytest.CaptureFixture[str]
) -> None:
    """MAVSDK's core log lines (e.g. the new-system line) reach `logging`, none reach stdout."""
    with caplog.at_level(logging.DEBUG, logger="mapof_service.vehicle.mavsdk_core"):
        async with connected():
            await asyncio.sleep(0.2)
    core = [r for r in caplog.records if r.name == "mapof_service.vehicle.mavsdk_core"]
    assert core, "no MAVSDK core log line was routed into logging"
    assert "MAVSDK" not in capfd.readouterr().out


@pytest.mark.parametrize(
    ("generation", "speed", "rtl", "accel"),
    [
        ("4.7", ("WP_SPD", 2.5), ("RTL_ALT_M", 17.0), "WP_ACC=2.5"),
        ("4.6", ("WPNAV_SPEED", 250.0), ("RTL_ALT", 1700.0), "WPNAV_ACCEL=250"),
    ],
)
async def test_configure_autopilot_both_generations(
    generation: str, speed: tuple[str, float], rtl: tuple[str, float], accel: str, tmp_path: Path
) -> None:
    """One parameter list picks each generation's names (none absent asked); close restores."""
    originals = tmp_path / "fcu-params-1.json"
    async with running_simulator(ready_after_s=1.0, param_generation=generation) as sim:
        vehicle = MavsdkVehicle(sim.mavsdk_url, original_params_path=originals)
        await vehicle.connect(timeout_s=10.0)
        try:
            before = {name: sim.param(name) for name in (speed[0], rtl[0], "GUID_TIMEOUT")}
            limits = await vehicle.configure_autopilot(
                max_speed_m_s=2.5, guided_timeout_s=1.5, rtl_altitude_m=17.0
            )
            assert sim.param(speed[0]) == pytest.approx(speed[1])
            assert sim.param(rtl[0]) == pytest.approx(rtl[1])
            assert sim.param("GUID_TIMEOUT") == pytest.approx(1.5)
            counters = sim.snapshot().counters
            assert counters.get("param_lists") == 1
            assert counters.get("param_unknown", 0) == 0  # no name the FCU lacks was asked for
            assert limits.accel_m_s2 == pytest.approx(2.5) and accel in limits.source
            assert limits.jerk_m_s3 == pytest.approx(5.0)
            assert originals.exists()
        finally:
            await vehicle.close()
        assert {name: sim.param(name) for name in before} == pytest.approx(before)
        assert not originals.exists()


async def test_integer_parameter_written_as_int() -> None:
    """An INT16 parameter (LAND_SPEED, cm/s) goes through the integer path and reads back."""
    async with connected() as (sim, vehicle):
        used = await vehicle.set_param_any_generation(
            "land_speed_m_s", (ParamName("LAND_SPEED", 100.0),), 1.2
        )
        assert used == "LAND_SPEED"
        assert sim.param("LAND_SPEED") == 120.0


async def test_set_guided_on_the_ground() -> None:
    """set_guided switches the disarmed copter to GUIDED; the exact mode shows in telemetry."""
    async with connected() as (sim, vehicle):
        await vehicle.set_guided()
        assert vehicle.telemetry().mode is FlightMode.GUIDED
        assert sim.snapshot().mode == "GUIDED"


async def test_arm_refused_in_brake_without_calling_arm() -> None:
    """In BRAKE (MAVSDK says HOLD) arm() is refused by the adapter; no arm reaches the copter."""
    async with connected() as (sim, vehicle):
        await vehicle.wait_ready(timeout_s=15.0)
        sim.force_mode("BRAKE")
        await eventually(lambda: vehicle.telemetry().mode is FlightMode.BRAKE, 5.0, "BRAKE seen")
        refused_before = sim.snapshot().counters.get("commands_refused", 0)
        with pytest.raises(VehicleRefused):
            await vehicle.arm()
        snap = sim.snapshot()
        assert not snap.armed and snap.mode == "BRAKE"
        assert snap.counters.get("arms", 0) == 0
        # An arm command in BRAKE would have been refused by the copter: none was.
        assert snap.counters.get("commands_refused", 0) == refused_before


async def test_arm_before_position_estimate_is_refused_naming_the_ekf() -> None:
    """Arming before the EKF is up is refused (EKF_NOT_READY, with the flags) before sending."""
    async with connected(ready_after_s=30.0) as (sim, vehicle):
        await vehicle.set_guided()  # GUIDED is accepted before a position estimate (notes §6)
        await eventually(lambda: vehicle._state.ekf_flags is not None, 5.0, "EKF report")
        refused_before = sim.snapshot().counters.get("commands_refused", 0)
        with pytest.raises(VehicleRefused) as err:
            await vehicle.arm()
        assert (err.value.action, err.value.result) == ("arm", "EKF_NOT_READY")
        assert "no absolute horizontal position" in err.value.detail
        snap = sim.snapshot()
        assert not snap.armed and snap.counters.get("commands_refused", 0) == refused_before


async def test_link_loss_detected_and_recovered() -> None:
    """A silent link reads link_alive False within ~3 s, and True again once it talks again."""
    async with connected() as (sim, vehicle):
        await vehicle.wait_ready(timeout_s=15.0)
        assert vehicle.telemetry().link_alive
        sim.silence_link(4.0)
        await eventually(lambda: not vehicle.telemetry().link_alive, 3.5, "link loss seen")
        await eventually(lambda: vehicle.telemetry().link_alive, 10.0, "link back")


# ---------------------------------------------------------------- flying


async def test_velocity_setpoints_move_and_hold_stops_then_land() -> None:
    """Velocity flight; hold() stops it for good (BRAKE); land; re-arm only after set_guided."""
    async with connected() as (sim, vehicle):
        await take_off(sim, vehicle, 3.0)
        start = sim.snapshot()
        heading = vehicle.telemetry().heading_deg
        await stream(
            vehicle,
            lambda: VelocitySetpoint(2.0, 0.0, 0.0, heading),
            lambda: sim.snapshot().north_m - start.north_m > 3.0,
            15.0,
        )
        assert sim.snapshot().velocity_north_m_s > 1.0
        assert abs(sim.snapshot().heading_deg - heading) < 5.0  # yaw = current heading
        # Velocity and heading reach the cache with each position (one MAVSDK callback).
        seen = vehicle.telemetry()
        assert seen.velocity_north_m_s > 1.0 and abs(seen.velocity_east_m_s) < 0.5
        assert abs((seen.heading_deg - sim.snapshot().heading_deg + 180.0) % 360.0 - 180.0) < 5.0
        await vehicle.hold()
        await eventually(lambda: sim.snapshot().horizontal_speed_m_s < 0.1, 10.0, "stopped")
        stopped = sim.snapshot()
        assert stopped.mode == "BRAKE"
        await asyncio.sleep(1.5)  # MAVSDK's re-sent setpoint must not move it again
        assert horizontal_m(sim.snapshot(), stopped) < 0.3
        await vehicle.set_param_any_generation(
            "land_speed_m_s", (ParamName("LAND_SPEED", 100.0),), 2.0
        )
        await vehicle.land()
        await eventually(lambda: sim.snapshot().landed, 20.0, "touchdown")
        await eventually(lambda: vehicle.telemetry().mode is FlightMode.LAND, 3.0, "LAND seen")
        # After the landing the copter disarms in LAND: arming again there is the notes' abort
        # path (MAVSDK's pre-arm BRAKE switch), so it is refused until an explicit set_guided.
        await eventually(lambda: not vehicle.telemetry().armed, 10.0, "disarmed after landing")
        arms = sim.snapshot().counters.get("arms", 0)
        with pytest.raises(VehicleRefused):
            await vehicle.arm()
        assert sim.snapshot().counters.get("arms", 0) == arms and not sim.snapshot().armed
        await vehicle.set_guided()
        await vehicle.arm()
        assert sim.snapshot().armed and sim.snapshot().mode == "GUIDED"


async def test_position_setpoints_pilot_mode_change_and_rtl() -> None:
    """Position targets fly; pilot LOITER is seen and stops setpoints; set_guided restarts; RTL."""
    async with connected() as (sim, vehicle):
        await take_off(sim, vehicle, 3.0)
        lat, lon = offset(vehicle, 0.0, 6.0)
        heading = vehicle.telemetry().heading_deg
        await stream(
            vehicle,
            lambda: PositionSetpoint(lat, lon, 3.0, heading),
            lambda: abs(sim.snapshot().north_m - sim.config.start_north_m - 6.0) < 0.5,
            20.0,
        )
        sim.force_mode("LOITER", reason="pilot switch")
        await eventually(lambda: vehicle.telemetry().mode is FlightMode.LOITER, 3.0, "LOITER")
        with pytest.raises(VehicleRefused):
            await vehicle.send_setpoint(PositionSetpoint(lat, lon, 3.0, heading))
        assert sim.snapshot().mode == "LOITER"  # the adapter did not take GUIDED back
        await vehicle.set_guided()
        lat2, lon2 = offset(vehicle, 4.0, 6.0)
        await stream(
            vehicle,
            lambda: PositionSetpoint(lat2, lon2, 3.0, heading),
            lambda: abs(sim.snapshot().east_m - sim.config.start_east_m - 4.0) < 0.5,
            20.0,
        )
        assert vehicle.counters.offboard_restarts >= 2
        await vehicle.rtl()
        await eventually(lambda: vehicle.telemetry().mode is FlightMode.RTL, 3.0, "RTL seen")
        assert sim.snapshot().mode == "RTL"
        await eventually(
            lambda: (
                math.hypot(
                    sim.snapshot().east_m - sim.config.start_east_m,
                    sim.snapshot().north_m - sim.config.start_north_m,
                )
                < 1.0
            ),
            30.0,
            "back over home",
        )


async def test_goto_and_emergency_hold_from_a_thread() -> None:
    """A goto (DO_REPOSITION, AMSL) flies east; emergency_hold_sync brakes while the loop stalls."""
    async with connected() as (sim, vehicle):
        await take_off(sim, vehicle, 3.0)
        lat, lon = offset(vehicle, 10.0, 0.0)
        home_amsl = vehicle.telemetry().home_alt_amsl_m
        assert home_amsl is not None
        # One goto, valid long enough to be flown (the deadman is not under test here).
        await vehicle.send_setpoint(
            GotoSetpoint(lat, lon, home_amsl + 3.0, 0.0), valid_for_s=30.0
        )
        await eventually(
            lambda: sim.snapshot().east_m - sim.config.start_east_m > 3.0, 15.0, "moving east"
        )
        # A loop stall: the event loop is blocked while the watchdog thread commands the hold.
        errors: list[BaseException] = []

        def watchdog() -> None:
            try:
                vehicle.emergency_hold_sync()
            except BaseException as exc:
                errors.append(exc)

        thread = threading.Thread(target=watchdog, name="stall-watchdog")
        thread.start()
        thread.join(timeout=5.0)  # deliberately blocks the event loop: this is the stall
        assert not thread.is_alive() and not errors
        assert sim.snapshot().mode == "BRAKE"  # braked while the loop was still blocked
        await eventually(lambda: sim.snapshot().horizontal_speed_m_s < 0.1, 10.0, "stopped")
        assert sim.snapshot().east_m - sim.config.start_east_m < 9.0  # it did not fly on


# ---------------------------------------------------------------- the service dies (SIGKILL)

# A stand-in for the service: configures the autopilot-side failsafe settings, takes off, streams
# setpoints north at 2 m/s (velocity) or a target 4 m ahead (position: v_max 2 m/s × lookahead
# 2 s), says STREAMING and keeps the stream up until it is killed.
_SERVICE_CHILD = r"""
import asyncio, sys
import pymap3d
from mapof_service.vehicle.mavsdk_vehicle import MavsdkVehicle
from mapof_service.vehicle.protocol import PositionSetpoint, VelocitySetpoint

async def main(url: str, mode: str) -> None:
    v = MavsdkVehicle(url)
    await v.connect(10.0)
    await v.wait_ready(15.0)
    await v.configure_autopilot(max_speed_m_s=2.0, guided_timeout_s=1.0, rtl_altitude_m=5.0)
    await v.set_guided()
    await v.arm()
    await v.takeoff(3.0)
    while v.telemetry().alt_rel_m < 2.7:
        await asyncio.sleep(0.05)
    heading = v.telemetry().heading_deg
    for tick in range(1000):
        t = v.telemetry()
        if mode == "velocity":
            setpoint = VelocitySetpoint(2.0, 0.0, 0.0, heading)
        else:
            lat, lon, _ = pymap3d.enu2geodetic(0.0, 4.0, 0.0, t.lat_deg, t.lon_deg, 0.0)
            setpoint = PositionSetpoint(float(lat), float(lon), 3.0, heading)
        await v.send_setpoint(setpoint)
        if tick == 30:
            print("STREAMING", flush=True)
        await asyncio.sleep(0.1)

asyncio.run(main(sys.argv[1], sys.argv[2]))
"""


# Velocity: GUID_TIMEOUT (1 s, set by configure_autopilot) ends the target, then GUIDED's shaped
# stop: travel ≤ v·T + stopping_distance_m(v) = 2·1 + 1.59 = 3.59 m (+0.5 m margin; SITL flew
# 3.47-3.51 m, docs/simulator.md); ArduCopter's default 3 s gives 7.6 m.
_VELOCITY_KILL_TRAVEL_M = 2.0 * 1.0 + stopping_distance_m(2.0, CopterLimits()) + 0.5


@pytest.mark.parametrize(
    ("mode", "max_travel_m"), [("velocity", _VELOCITY_KILL_TRAVEL_M), ("position", 4.5)]
)
async def test_after_sigkill_the_autopilot_stops_by_itself(mode: str, max_travel_m: float) -> None:
    """After a SIGKILL mid-stream the copter stops by itself within the per-mode bound."""
    # Position: the last target (≤ 4 m ahead) is flown to and held, GUIDED, for ever.
    repo = _REPO
    async with running_simulator(ready_after_s=1.0) as sim:
        env = dict(os.environ, PYTHONPATH=str(repo))
        child = await asyncio.create_subprocess_exec(
            sys.executable,
            "-c",
            _SERVICE_CHILD,
            sim.mavsdk_url,
            mode,
            cwd=repo,
            env=env,
            stdout=asyncio.subprocess.PIPE,
        )
        try:
            assert child.stdout is not None
            line = await asyncio.wait_for(child.stdout.readline(), 45.0)
            assert line.strip() == b"STREAMING", line
            at_kill = sim.snapshot()
            assert at_kill.velocity_north_m_s > 1.0  # flying north when killed
            child.send_signal(signal.SIGKILL)
            await asyncio.wait_for(child.wait(), 10.0)
        finally:
            if child.returncode is None:
                child.kill()
                await child.wait()
        await eventually(lambda: sim.snapshot().horizontal_speed_m_s < 0.05, 20.0, "stopped")
        stopped = sim.snapshot()
        travel_m = horizontal_m(stopped, at_kill)
        assert travel_m <= max_travel_m, f"{mode}: flew {travel_m:.2f} m after the kill"
        assert stopped.mode == "GUIDED" and stopped.armed and not stopped.landed
        timeouts = stopped.counters.get("guided_velocity_timeouts", 0)
        assert (timeouts >= 1) if mode == "velocity" else (timeouts == 0)
        await asyncio.sleep(1.0)  # and it stays put
        assert horizontal_m(sim.snapshot(), stopped) < 0.1


async def test_close_zeroes_the_stream_and_a_restart_adopts_in_hold() -> None:
    """close() mid-stream leaves a stopped copter; a new adapter on the same link holds it."""
    async with running_simulator(ready_after_s=1.0) as sim:
        first = MavsdkVehicle(sim.mavsdk_url)
        await first.connect(timeout_s=10.0)
        await take_off(sim, first, 3.0)
        heading = first.telemetry().heading_deg
        start = sim.snapshot()
        await stream(
            first,
            lambda: VelocitySetpoint(2.0, 0.0, 0.0, heading),
            lambda: sim.snapshot().north_m - start.north_m > 2.0,
            15.0,
        )
        await first.close()  # the zero velocity goes out before MAVSDK is destroyed
        at_close = sim.snapshot()
        await eventually(lambda: sim.snapshot().horizontal_speed_m_s < 0.05, 10.0, "stopped")
        # A zeroed target's shaped stop from 2 m/s: v·τ + v²/(2a) = 1.59 m (core/copter.py),
        # not GUID_TIMEOUT's 2 m more.
        stop_m = stopping_distance_m(2.0, CopterLimits())
        assert horizontal_m(sim.snapshot(), at_close) < stop_m + 0.3
        second = MavsdkVehicle(sim.mavsdk_url)
        await second.connect(timeout_s=10.0)
        try:
            await eventually(lambda: second.telemetry().in_air, 5.0, "in air seen")
            await second.hold()
            await eventually(lambda: second.telemetry().mode is FlightMode.BRAKE, 3.0, "BRAKE")
            assert sim.snapshot().armed and not sim.snapshot().landed
        finally:
            await second.close()
