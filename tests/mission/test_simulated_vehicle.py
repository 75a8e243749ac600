"""The in-process simulated vehicle: the paper's model, ArduCopter-like modes, fault injection."""

from __future__ import annotations

import asyncio
import math

import pytest

from mapof_service.core.frames import LocalFrame
from mapof_service.vehicle.protocol import (
    FlightMode,
    LinkLost,
    PositionSetpoint,
    Vehicle,
    VehicleError,
    VehicleRefused,
    VelocitySetpoint,
)
from mapof_service.vehicle.simulated import SimulatedVehicle

ORIGIN = (47.3977, 8.5456, 500.0)
FRAME = LocalFrame(*ORIGIN)


async def _airborne() -> SimulatedVehicle:
    vehicle = SimulatedVehicle(origin_lat_deg=ORIGIN[0], origin_lon_deg=ORIGIN[1],
                               origin_alt_amsl_m=ORIGIN[2])
    await vehicle.connect(1.0)
    await vehicle.wait_ready(1.0)
    await vehicle.configure_autopilot(max_speed_m_s=2.0, guided_timeout_s=0.3,
                                      rtl_altitude_m=3.0)
    await vehicle.set_guided()
    await vehicle.arm()
    await vehicle.takeoff(1.0)
    return vehicle


async def test_implements_the_protocol_and_reports_geodetic_telemetry() -> None:
    """It is a Vehicle; telemetry is geodetic around the origin with home and AMSL altitude."""
    vehicle = await _airborne()
    try:
        assert isinstance(vehicle, Vehicle)
        await asyncio.sleep(0.8)
        telemetry = vehicle.telemetry()
        assert telemetry.in_air and telemetry.armed and telemetry.mode == FlightMode.GUIDED
        assert telemetry.alt_rel_m == pytest.approx(1.0, abs=0.05)
        assert telemetry.alt_amsl_m == pytest.approx(501.0, abs=0.05)
        assert math.dist(FRAME.to_local(telemetry.lat_deg, telemetry.lon_deg), (0, 0)) < 0.01
        assert (telemetry.home_lat_deg, telemetry.home_lon_deg) == pytest.approx(ORIGIN[:2])
    finally:
        await vehicle.close()


async def test_velocity_target_reaches_steady_state_then_times_out() -> None:
    """F = k_d·v gives the commanded velocity (time constant m/k_d); GUID_TIMEOUT stops it."""
    vehicle = await _airborne()
    try:
        for _ in range(10):
            # Valid longer than GUID_TIMEOUT: the autopilot's own timeout is under test here.
            await vehicle.send_setpoint(VelocitySetpoint(1.0, 0.5, 0.0, 0.0), valid_for_s=10.0)
            await asyncio.sleep(0.1)
        _, _, vx, vy, _ = vehicle.local_state()
        assert (vx, vy) == pytest.approx((0.5, 1.0), abs=0.05)
        await asyncio.sleep(1.5)
        _, _, vx, vy, _ = vehicle.local_state()
        assert math.hypot(vx, vy) < 0.1
    finally:
        await vehicle.close()


async def test_position_target_is_flown_at_the_speed_parameter() -> None:
    """A position target is approached no faster than WP_SPD and reached."""
    vehicle = await _airborne()
    try:
        lat, lon = FRAME.to_geodetic(3.0, 0.0)
        await vehicle.send_setpoint(PositionSetpoint(lat, lon, 1.0, 0.0), valid_for_s=10.0)
        top_speed = 0.0
        for _ in range(150):
            x, y, vx, vy, _ = vehicle.local_state()
            top_speed = max(top_speed, math.hypot(vx, vy))
            if math.dist((x, y), (3.0, 0.0)) < 0.2:
                break
            await asyncio.sleep(0.02)
        assert math.dist((x, y), (3.0, 0.0)) < 0.2 and 1.5 < top_speed <= 2.0 + 1e-6
    finally:
        await vehicle.close()


async def test_arm_refused_in_no_arm_modes_and_injected_faults() -> None:
    """No arm in LAND/RTL/AUTO/BRAKE; injected refusals and link loss raise our errors."""
    vehicle = SimulatedVehicle(origin_lat_deg=ORIGIN[0], origin_lon_deg=ORIGIN[1],
                               origin_alt_amsl_m=ORIGIN[2])
    await vehicle.connect(1.0)
    try:
        vehicle.pilot_set_mode(FlightMode.LAND)
        with pytest.raises(VehicleRefused):
            await vehicle.arm()
        vehicle.refuse("set_guided")
        with pytest.raises(VehicleError, match="COMMAND_DENIED"):
            await vehicle.set_guided()
        vehicle.set_link_alive(False)
        with pytest.raises(LinkLost):
            await vehicle.hold()
        assert not vehicle.telemetry().link_alive
    finally:
        await vehicle.close()


async def test_land_and_rtl_end_on_the_ground_disarmed() -> None:
    """LAND descends and disarms; RTL climbs to RTL altitude, flies home and lands."""
    vehicle = await _airborne()
    try:
        for _ in range(15):
            await vehicle.send_setpoint(VelocitySetpoint(0.0, 2.0, 0.0, 0.0))
            await asyncio.sleep(0.05)
        await vehicle.rtl()
        peak = 0.0
        for _ in range(200):
            peak = max(peak, vehicle.local_state()[4])
            if not vehicle.telemetry().in_air:
                break
            await asyncio.sleep(0.05)
        x, y, _, _, alt = vehicle.local_state()
        assert peak == pytest.approx(3.0, abs=0.1) and alt == 0.0
        assert math.dist((x, y), (0, 0)) < 0.4 and not vehicle.telemetry().armed
    finally:
        await vehicle.close()
