"""The simulator driven by the real mavsdk 4.1.0 (``mavsdk.asyncio``) over loopback UDP."""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import Callable
from contextlib import aclosing
from typing import Any

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError, ActionResult
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from mapof_service.vehicle.sim import CopterSimulator, SimulatorSnapshot
from mapof_service.vehicle.sim.testing import connected_mavsdk, running_simulator

pytestmark = pytest.mark.timeout(90)

GUIDED, LOITER, RTL, LAND, BRAKE = 4, 5, 6, 9, 17


async def wait_for(
    predicate: Callable[[], bool], timeout_s: float, what: str, period_s: float = 0.05
) -> None:
    """Poll ``predicate`` until true; fail the test naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(period_s)


async def wait_snapshot(
    sim: CopterSimulator,
    predicate: Callable[[SimulatorSnapshot], bool],
    timeout_s: float,
    what: str,
) -> SimulatorSnapshot:
    """Wait until the simulator's snapshot satisfies ``predicate``; return that snapshot."""
    found: list[SimulatorSnapshot] = []

    def check() -> bool:
        snap = sim.snapshot()
        if predicate(snap):
            found.append(snap)
            return True
        return False

    try:
        await wait_for(check, timeout_s, what)
    except AssertionError as error:
        raise AssertionError(f"{error}; last snapshot {sim.snapshot()}") from None
    return found[0]


async def send_command(system: Any, command: int, **params: float) -> int:
    """Send a COMMAND_LONG through MavlinkDirect; return the ack's MAV_RESULT."""
    fields: dict[str, float] = {
        "target_system": 1,
        "target_component": 1,
        "command": command,
        "confirmation": 0,
    }
    for index in range(1, 8):
        fields[f"param{index}"] = params.get(f"param{index}", 0.0)
    direct = MavlinkDirectAsync(system)
    ack = await direct.send_command(MavlinkMessage("COMMAND_LONG", 0, 0, 1, 1, json.dumps(fields)))
    return int(json.loads(ack.fields_json)["result"])


async def set_mode(system: Any, mode: int) -> int:
    """DO_SET_MODE(custom mode) the way the service does it; returns the MAV_RESULT."""
    return await send_command(system, 176, param1=1.0, param2=float(mode))


async def wait_ready(telemetry: TelemetryAsync, timeout_s: float = 10.0) -> None:
    """Wait for MAVSDK's health to say global position, home and armable are all OK."""

    async def _wait() -> None:
        async with aclosing(telemetry.subscribe_health()) as healths:
            async for health in healths:
                if (
                    health.is_global_position_ok
                    and health.is_home_position_ok
                    and health.is_armable
                ):
                    return

    await asyncio.wait_for(_wait(), timeout_s)


async def take_off(system: Any, sim: CopterSimulator, altitude_m: float = 3.0) -> None:
    """GUIDED, arm, take off and wait until the simulator is near ``altitude_m``."""
    telemetry, action = TelemetryAsync(system), ActionAsync(system)
    await wait_ready(telemetry)
    assert await set_mode(system, GUIDED) == 0
    await action.set_takeoff_altitude(altitude_m)
    await action.arm()
    await action.takeoff()
    await wait_snapshot(sim, lambda s: s.up_m > altitude_m - 0.15, 15.0, "takeoff altitude")


async def test_discovery_reports_an_ardupilot_quadrotor() -> None:
    """MAVSDK discovers the simulator as an ArduPilot autopilot and sees its heartbeat mode."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        assert (await system.autopilot_type()).name == "ARDUPILOT"
        assert await system.get_system_id() == 1
        telemetry = TelemetryAsync(system)
        async with aclosing(telemetry.subscribe_flight_mode()) as modes:
            async for mode in modes:
                assert mode == FlightMode.STABILIZED
                break


async def test_second_instance_uses_its_own_system_id() -> None:
    """A simulator with system_id 3 is discovered with that id."""
    async with running_simulator(system_id=3, ready_after_s=0.5) as sim:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

        config = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        async with Mavsdk(config) as sdk:
            await sdk.add_any_connection(sim.mavsdk_url)
            system = await sdk.first_autopilot(timeout_s=10.0)
            assert system is not None
            assert await system.get_system_id() == 3


async def test_position_is_zero_and_arming_refused_before_readiness() -> None:
    """Before ready_after_s: lat = lon = 0, not armable, arm refused with the PreArm text."""
    async with running_simulator(ready_after_s=30.0) as sim, connected_mavsdk(sim) as system:
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        async with aclosing(telemetry.subscribe_position()) as positions:
            async for position in positions:
                assert position.latitude_deg == 0.0 and position.longitude_deg == 0.0
                break
        health = await telemetry.health()
        assert not health.is_armable
        assert not health.is_home_position_ok
        assert await set_mode(system, GUIDED) == 0  # GUIDED is accepted before a position
        texts: list[str] = []

        async def collect() -> None:
            async with aclosing(telemetry.subscribe_status_text()) as stream:
                async for status in stream:
                    texts.append(status.text)

        collector = asyncio.create_task(collect())
        await asyncio.sleep(0.2)
        with pytest.raises(ActionError) as refused:
            await action.arm()
        assert refused.value.result == ActionResult.FAILED
        await wait_for(lambda: any("Need Position Estimate" in t for t in texts), 3.0, "PreArm")
        collector.cancel()
        assert not sim.snapshot().armed


async def test_readiness_arrives_after_ready_after_s() -> None:
    """Health turns OK and home appears only after ready_after_s, at the start position."""
    async with (
        running_simulator(ready_after_s=1.5, start_east_m=10.0, start_north_m=-5.0) as sim,
        connected_mavsdk(sim) as system,
    ):
        telemetry = TelemetryAsync(system)
        started = time.monotonic()
        await wait_ready(telemetry)
        assert sim.snapshot().time_s >= 1.5
        assert time.monotonic() - started < 5.0
        home = await telemetry.home()
        position = await telemetry.position()
        assert home.latitude_deg == pytest.approx(position.latitude_deg, abs=1e-6)
        assert home.latitude_deg < sim.config.home_lat_deg  # 5 m south of the reference
        assert home.longitude_deg > sim.config.home_lon_deg  # 10 m east of it


async def test_position_comes_before_armable_like_arducopter() -> None:
    """With position_after_s < ready_after_s: position and home first, arming only later."""
    async with (
        running_simulator(position_after_s=0.3, ready_after_s=4.0) as sim,
        connected_mavsdk(sim) as system,
    ):
        telemetry = TelemetryAsync(system)

        async def position_and_home() -> None:
            async with aclosing(telemetry.subscribe_health()) as healths:
                async for health in healths:
                    if health.is_global_position_ok and health.is_home_position_ok:
                        assert not health.is_armable
                        return

        await asyncio.wait_for(position_and_home(), 5.0)
        assert sim.snapshot().has_position and not sim.snapshot().ready
        assert (await telemetry.position()).latitude_deg != 0.0
        assert await send_command(system, 400, param1=1.0) == 4  # PreArm: not yet
        await wait_ready(telemetry)
        assert await set_mode(system, GUIDED) == 0
        assert await send_command(system, 400, param1=1.0) == 0


async def test_armable_before_the_ekf_uses_gps_like_sitl() -> None:
    """armable_after_s < ready_after_s: MAVSDK says armable, GUIDED arming still refused."""
    async with (
        running_simulator(position_after_s=0.2, armable_after_s=0.4, ready_after_s=30.0) as sim,
        connected_mavsdk(sim) as system,
    ):
        telemetry = TelemetryAsync(system)
        await wait_ready(telemetry)  # health all OK and is_armable: what MAVSDK offers
        direct = MavlinkDirectAsync(system)

        async def ekf_flags() -> int:
            async with aclosing(direct.subscribe_message("EKF_STATUS_REPORT")) as reports:
                async for report in reports:
                    return int(json.loads(report.fields_json)["flags"])
            raise AssertionError("no EKF_STATUS_REPORT")

        assert "EKF_STATUS_REPORT" not in sim.stream_rates_hz()  # as SITL: only when asked
        assert await send_command(system, 511, param1=193.0, param2=500_000.0) == 0
        flags = await asyncio.wait_for(ekf_flags(), 5.0)
        assert flags & 0x80 and not flags & 0x10  # const_pos_mode, no horiz_pos_abs
        assert await set_mode(system, GUIDED) == 0
        assert await send_command(system, 400, param1=1.0) == 4  # PreArm: Need Position Estimate
        assert not sim.snapshot().armed


async def test_params_speed_under_both_generations_names() -> None:
    """WPNAV_SPEED (cm/s) and WP_SPD (m/s) are one value; setting either changes both."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        param = ParamAsync(system)
        assert await param.get_param_float("WPNAV_SPEED") == pytest.approx(1000.0)
        assert await param.get_param_float("WP_SPD") == pytest.approx(10.0)
        await param.set_param_float("WP_SPD", 4.0)
        assert await param.get_param_float("WPNAV_SPEED") == pytest.approx(400.0)
        await param.set_param_float("WPNAV_ACCEL", 150.0)
        assert await param.get_param_float("WP_ACC") == pytest.approx(1.5)
        assert await param.get_param_int("RTL_ALT") == 1500
        assert await param.get_param_float("RTL_ALT_M") == pytest.approx(15.0)
        await param.set_param_int("RTL_ALT", 800)
        assert await param.get_param_float("RTL_ALT_M") == pytest.approx(8.0)
        assert await param.get_param_float("GUID_TIMEOUT") == pytest.approx(3.0)
        assert await param.get_param_int("DISARM_DELAY") == 10
        assert await param.get_param_int("SYSID_THISMAV") == 1
        assert await param.get_param_int("MAV_SYSID") == 1
        assert await param.get_param_int("ARMING_CHECK") == 1
        assert sim.param("WPNAV_SPEED") == pytest.approx(400.0)


async def test_old_firmware_lacks_new_names() -> None:
    """With param_generation 4.6 the 4.7 names do not exist (MAVSDK gets no answer)."""
    async with (
        running_simulator(ready_after_s=0.5, param_generation="4.6") as sim,
        connected_mavsdk(sim) as system,
    ):
        param = ParamAsync(system)
        assert await param.get_param_float("WPNAV_SPEED") == pytest.approx(1000.0)
        with pytest.raises(ParamError):
            await param.get_param_float("WP_SPD")


async def test_all_params_listed_with_count() -> None:
    """PARAM_REQUEST_LIST returns every parameter (count and indices right)."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        params = await ParamAsync(system).get_all_params()
        names = {p.name for p in params.int_params} | {p.name for p in params.float_params}
        assert {"WPNAV_SPEED", "WP_SPD", "GUID_TIMEOUT", "RTL_ALT", "DISARM_DELAY"} <= names


async def test_set_message_interval_changes_stream_rates() -> None:
    """MAVSDK's set_rate_* (SET_MESSAGE_INTERVAL) sets the simulator's stream rates."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        assert sim.stream_rates_hz()["GLOBAL_POSITION_INT"] == pytest.approx(10.0)
        telemetry = TelemetryAsync(system)
        await telemetry.set_rate_position(25.0)
        await telemetry.set_rate_battery(0.5)
        rates = sim.stream_rates_hz()
        assert rates["GLOBAL_POSITION_INT"] == pytest.approx(25.0)
        assert rates["BATTERY_STATUS"] == pytest.approx(0.5)
        assert rates["HEARTBEAT"] == pytest.approx(1.0)
        disable = await send_command(system, 511, param1=33.0, param2=-1.0)
        assert disable == 0
        assert "GLOBAL_POSITION_INT" not in sim.stream_rates_hz()
        assert await send_command(system, 511, param1=9999.0, param2=1e6) == 4  # unknown


async def test_guided_mode_set_and_reported() -> None:
    """DO_SET_MODE GUIDED is accepted and reported back in the heartbeat."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        assert await set_mode(system, GUIDED) == 0
        assert sim.snapshot().mode == "GUIDED"
        telemetry = TelemetryAsync(system)
        async with aclosing(telemetry.subscribe_flight_mode()) as modes:
            async for mode in modes:
                if mode == FlightMode.OFFBOARD:  # MAVSDK's name for ArduCopter GUIDED
                    break


async def test_arm_refused_in_brake() -> None:
    """ArduCopter cannot arm in BRAKE (checked with a raw command, never mavsdk arm())."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await wait_ready(TelemetryAsync(system))
        assert await set_mode(system, BRAKE) == 0
        assert await send_command(system, 400, param1=1.0) == 4  # MAV_RESULT_FAILED
        assert not sim.snapshot().armed
        assert await set_mode(system, GUIDED) == 0
        assert await send_command(system, 400, param1=1.0) == 0
        assert sim.snapshot().armed


async def test_takeoff_needs_guided_and_armed() -> None:
    """Takeoff is refused disarmed, and climbs to the requested altitude armed in GUIDED."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        await wait_ready(telemetry)
        assert await set_mode(system, GUIDED) == 0
        assert await send_command(system, 22, param7=3.0) == 4  # not armed
        await action.set_takeoff_altitude(3.0)
        await action.arm()
        await action.takeoff()
        snap = await wait_snapshot(sim, lambda s: s.up_m > 2.9, 10.0, "3 m")
        assert not snap.landed
        await asyncio.sleep(1.0)
        position = await telemetry.position()
        assert position.relative_altitude_m == pytest.approx(3.0, abs=0.15)
        assert await telemetry.in_air()


async def send_velocity_once(system: Any, north_m_s: float, east_m_s: float) -> None:
    """One SET_POSITION_TARGET_LOCAL_NED velocity setpoint, not re-sent (unlike offboard)."""
    fields = {
        "time_boot_ms": 0,
        "target_system": 1,
        "target_component": 1,
        "coordinate_frame": 1,
        "type_mask": 2503,
        "x": 0.0,
        "y": 0.0,
        "z": 0.0,
        "vx": north_m_s,
        "vy": east_m_s,
        "vz": 0.0,
        "afx": 0.0,
        "afy": 0.0,
        "afz": 0.0,
        "yaw": 0.0,
        "yaw_rate": 0.0,
    }
    await MavlinkDirectAsync(system).send_message(
        MavlinkMessage("SET_POSITION_TARGET_LOCAL_NED", 0, 0, 1, 1, json.dumps(fields))
    )


async def test_offboard_velocity_flies_at_the_setpoint() -> None:
    """offboard.set_velocity_ned moves the copter at the commanded velocity."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await take_off(system, sim)
        offboard = OffboardAsync(system)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 0.0))  # 2 m/s east
        await offboard.start()
        snap = await wait_snapshot(
            sim, lambda s: abs(s.velocity_east_m_s - 2.0) < 0.02, 5.0, "2 m/s east"
        )
        assert abs(snap.velocity_north_m_s) < 0.02
        assert snap.guided_target is not None and snap.guided_target.kind == "velocity"


async def test_velocity_target_stops_after_guid_timeout() -> None:
    """A velocity setpoint that is not refreshed is dropped after GUID_TIMEOUT: the copter stops."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await take_off(system, sim)
        await ParamAsync(system).set_param_float("GUID_TIMEOUT", 1.5)
        await send_velocity_once(system, 0.0, 2.0)
        moving = await wait_snapshot(sim, lambda s: s.velocity_east_m_s > 1.0, 2.0, "moving east")
        stopped = await wait_snapshot(
            sim, lambda s: s.horizontal_speed_m_s < 0.02, 5.0, "stop after GUID_TIMEOUT"
        )
        # It kept flying for the timeout, then braked (2 m/s at 2.5 m/s² takes 0.8 s).
        assert stopped.time_s - moving.time_s > 1.0
        assert stopped.mode == "GUIDED"
        assert stopped.counters.get("guided_velocity_timeouts", 0) >= 1
        await asyncio.sleep(0.5)
        assert sim.snapshot().east_m == pytest.approx(stopped.east_m, abs=0.05)


async def test_position_target_held_without_refresh() -> None:
    """A position setpoint is flown to and held; position targets never time out."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await take_off(system, sim)
        await ParamAsync(system).set_param_float("GUID_TIMEOUT", 0.5)
        offboard = OffboardAsync(system)
        await offboard.set_position_ned(PositionNedYaw(4.0, -3.0, -3.0, 0.0))
        await offboard.start()
        await wait_snapshot(
            sim,
            lambda s: math.hypot(s.north_m - 4.0, s.east_m + 3.0) < 0.1,
            10.0,
            "position target",
        )
        sim.silence_link(2.0)  # no refresh for 4 × GUID_TIMEOUT
        await asyncio.sleep(2.2)
        snap = sim.snapshot()
        assert math.hypot(snap.north_m - 4.0, snap.east_m + 3.0) < 0.1
        assert snap.up_m == pytest.approx(3.0, abs=0.1)


async def test_speed_limit_respected_in_flight() -> None:
    """A far position target is flown at no more than WPNAV_SPEED."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await ParamAsync(system).set_param_float("WPNAV_SPEED", 300.0)
        await take_off(system, sim)
        offboard = OffboardAsync(system)
        await offboard.set_position_ned(PositionNedYaw(40.0, 0.0, -3.0, 0.0))
        await offboard.start()
        peak = 0.0
        for _ in range(40):
            await asyncio.sleep(0.1)
            peak = max(peak, sim.snapshot().horizontal_speed_m_s)
        assert 2.9 < peak <= 3.0 + 1e-6


async def test_goto_location_uses_do_reposition() -> None:
    """goto_location (COMMAND_INT DO_REPOSITION) flies to the geodetic target."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        # One Telemetry instance for the whole flight: a fresh one created after another was
        # destroyed may never receive HOME_POSITION (MAVSDK stops requesting it).
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        await wait_ready(telemetry)
        await take_off(system, sim)
        home = await telemetry.home()
        assert math.isfinite(home.latitude_deg) and home.latitude_deg != 0.0
        lat = home.latitude_deg + 8.0 / 111_195.0  # ~8 m north
        await action.goto_location(lat, home.longitude_deg, home.absolute_altitude_m + 4.0, 0.0)
        snap = await wait_snapshot(
            sim, lambda s: abs(s.north_m - 8.0) < 0.2 and abs(s.up_m - 4.0) < 0.1, 15.0, "goto"
        )
        assert abs(snap.east_m) < 0.2
        assert snap.counters.get("setpoints_accepted", 0) >= 1


async def test_return_to_launch_climbs_returns_lands_and_disarms() -> None:
    """RTL climbs to RTL_ALT, flies home, lands and disarms."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        param = ParamAsync(system)
        await param.set_param_int("RTL_ALT", 500)
        await param.set_param_int("RTL_LOIT_TIME", 0)
        await param.set_param_int("LAND_SPEED", 200)
        await take_off(system, sim)
        offboard = OffboardAsync(system)
        await offboard.set_position_ned(PositionNedYaw(6.0, 0.0, -3.0, 0.0))
        await offboard.start()
        await wait_snapshot(sim, lambda s: s.north_m > 5.9, 10.0, "away from home")
        await ActionAsync(system).return_to_launch()
        climbed = await wait_snapshot(sim, lambda s: s.up_m > 4.85, 5.0, "RTL climb")
        assert climbed.north_m > 5.0  # climbs before it returns
        await wait_snapshot(sim, lambda s: not s.armed, 30.0, "RTL landing and disarm")
        snap = sim.snapshot()
        assert snap.mode == "RTL" and snap.landed
        assert math.hypot(snap.north_m, snap.east_m) < 0.3


async def test_land_descends_and_disarms() -> None:
    """land() switches to LAND, the copter descends and disarms itself on the ground."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await ParamAsync(system).set_param_int("LAND_SPEED", 200)
        await take_off(system, sim)
        telemetry = TelemetryAsync(system)
        await ActionAsync(system).land()
        assert sim.snapshot().mode == "LAND"
        await wait_snapshot(sim, lambda s: not s.armed, 15.0, "disarm after landing")
        assert sim.snapshot().landed
        await wait_for(lambda: not telemetry._plugin.armed(), 3.0, "MAVSDK sees disarmed")


async def test_disarm_delay_on_the_ground() -> None:
    """A copter armed and left on the ground disarms after DISARM_DELAY."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await ParamAsync(system).set_param_int("DISARM_DELAY", 2)
        await wait_ready(TelemetryAsync(system))
        assert await set_mode(system, GUIDED) == 0
        await ActionAsync(system).arm()
        armed_at = sim.snapshot().time_s
        snap = await wait_snapshot(sim, lambda s: not s.armed, 5.0, "auto-disarm")
        # armed_at is read after the ack (late by the round trip), snap by the poll period.
        assert 1.7 < snap.time_s - armed_at < 2.8


async def test_setpoints_ignored_outside_guided() -> None:
    """SET_POSITION_TARGET_* is ignored in LOITER (counted), the copter holds."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        await take_off(system, sim)
        assert await set_mode(system, LOITER) == 0
        offboard = OffboardAsync(system)
        await offboard.set_velocity_ned(VelocityNedYaw(3.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(1.0)
        snap = sim.snapshot()
        assert snap.mode == "LOITER"
        assert snap.horizontal_speed_m_s < 0.05
        assert snap.counters.get("setpoints_ignored_not_guided", 0) >= 1


async def test_tcp_transport_flies_and_accepts_a_new_client() -> None:
    """Over TCP (MAVSDK tcpout://) the copter is discovered, flies, and serves a reconnect."""
    async with running_simulator(ready_after_s=0.5, transport="tcp") as sim:
        assert sim.mavsdk_url.startswith("tcpout://127.0.0.1:")
        async with connected_mavsdk(sim) as system:
            await take_off(system, sim, 2.0)
        async with connected_mavsdk(sim) as system:  # a restarted client adopts it in the air
            telemetry = TelemetryAsync(system)
            async with aclosing(telemetry.subscribe_position()) as positions:
                async for position in positions:
                    assert position.relative_altitude_m == pytest.approx(2.0, abs=0.2)
                    break
            async with aclosing(telemetry.subscribe_armed()) as armed:
                async for is_armed in armed:
                    assert is_armed
                    break
        assert sim.snapshot().counters["tcp_connections"] == 2
