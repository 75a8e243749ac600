"""MavsdkVehicle's readiness on a mocked MAVSDK: ready only when the EKF allows GUIDED arming."""

from __future__ import annotations

from collections.abc import AsyncIterator

import pytest
from mavsdk.plugins.mavlink_direct import MavlinkMessage
from mavsdk.plugins.telemetry import Health, HomePosition

from mapof_service.vehicle.ekf_status import (
    EkfStatusParseError,
    ekf_position_ok,
    parse_ekf_flags,
)
from mapof_service.vehicle.mavsdk_vehicle import MavsdkVehicle
from mapof_service.vehicle.protocol import VehicleRefused, VehicleTimeout
from tests.vehicle.test_mavsdk_vehicle_unit import (
    EKF_READY_FLAGS,
    EKF_WAITING_FLAGS,
    HOME,
    Fakes,
    connected_vehicle,
    make_fakes,
    settle,
)


@pytest.fixture
async def fakes() -> AsyncIterator[Fakes]:
    yield make_fakes()


@pytest.fixture
async def vehicle(fakes: Fakes) -> AsyncIterator[MavsdkVehicle]:
    v = await connected_vehicle(fakes, ekf_flags=None)
    yield v
    await v.close()


def _health_ok(fakes: Fakes) -> None:
    """What MAVSDK reports seconds before the EKF uses GPS: health all OK, armable, home."""
    fakes.tel.push("health", Health(True, True, True, True, True, True, True))
    fakes.tel.push("home", HomePosition(0, *HOME, 0.0))
    fakes.position(HOME[0], HOME[1], HOME[2], 0.0)


async def test_health_ok_is_not_ready_until_the_ekf_has_a_position(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """Health and armable true but the EKF in constant-position mode: wait_ready names the EKF."""
    _health_ok(fakes)
    fakes.ekf(EKF_WAITING_FLAGS)
    await settle()
    with pytest.raises(VehicleTimeout) as err:
        await vehicle.wait_ready(timeout_s=0.3)
    assert "EKF position for GUIDED arming" in str(err.value)
    assert "constant-position mode" in str(err.value)
    blocker = vehicle.telemetry().arm_blocker
    assert blocker is not None and "no absolute horizontal position" in blocker
    fakes.ekf(EKF_READY_FLAGS)
    await settle()
    await vehicle.wait_ready(timeout_s=1.0)
    assert vehicle.telemetry().arm_blocker is None


async def test_arm_refused_without_ekf_position_and_nothing_sent(
    vehicle: MavsdkVehicle, fakes: Fakes
) -> None:
    """arm() before the EKF allows it: VehicleRefused EKF_NOT_READY, no mode change, no arm."""
    _health_ok(fakes)
    fakes.ekf(EKF_WAITING_FLAGS)
    await settle()
    sent_before = fakes.mavlink_direct.send_command.await_count
    with pytest.raises(VehicleRefused) as err:
        await vehicle.arm()
    assert err.value.result == "EKF_NOT_READY"
    fakes.action.arm.assert_not_called()
    assert fakes.mavlink_direct.send_command.await_count == sent_before


async def test_no_or_stale_ekf_report_blocks_arming(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """No EKF_STATUS_REPORT yet, or one older than 5 s, counts as 'cannot arm'."""
    _health_ok(fakes)
    await settle()
    assert "no EKF_STATUS_REPORT" in (vehicle.telemetry().arm_blocker or "")
    fakes.ekf(EKF_READY_FLAGS)
    await settle()
    assert vehicle.telemetry().arm_blocker is None
    fakes.clock.now_s += 6.0
    assert "old" in (vehicle.telemetry().arm_blocker or "")


async def test_foreign_and_broken_ekf_reports_ignored(vehicle: MavsdkVehicle, fakes: Fakes) -> None:
    """Another system's report does not count; an unreadable one is dropped and counted."""
    _health_ok(fakes)
    fakes.ekf(EKF_READY_FLAGS, system_id=7)
    fakes.mav.push("EKF_STATUS_REPORT", MavlinkMessage("EKF_STATUS_REPORT", 1, 1, 0, 0, "{}"))
    await settle()
    assert vehicle.counters.bad_ekf_reports == 1
    assert "no EKF_STATUS_REPORT" in (vehicle.telemetry().arm_blocker or "")


def test_ekf_predicate_matches_arducopter() -> None:
    """horiz_pos_abs set and const_pos_mode clear is ready; either missing is not."""
    assert ekf_position_ok(EKF_READY_FLAGS)
    assert not ekf_position_ok(EKF_WAITING_FLAGS)
    assert not ekf_position_ok(EKF_READY_FLAGS | 0x80)
    assert not ekf_position_ok(EKF_READY_FLAGS & ~0x10)
    assert parse_ekf_flags('{"flags": 831}') == 831
    for bad in ('{"flags": -1}', '{"flags": true}', "[]", "not json"):
        with pytest.raises(EkfStatusParseError):
            parse_ekf_flags(bad)
