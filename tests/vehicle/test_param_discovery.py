"""MavsdkVehicle's FCU parameters on a mocked MAVSDK: one list read, originals kept, restore."""

from __future__ import annotations

import json
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest
from mavsdk.plugins.param import AllParams, FloatParam, IntParam

from mapof_service.vehicle.mavsdk_vehicle import MavsdkVehicle
from mapof_service.vehicle.param_backup import OriginalParams, OriginalParamsError
from mapof_service.vehicle.protocol import MotionLimits, VehicleError
from tests.vehicle.test_mavsdk_vehicle_unit import (
    FakeParams,
    Fakes,
    FlightMode,
    connected_vehicle,
    make_fakes,
    settle,
)

# What this 4.7.0-dev SITL's list holds (old names) and what a renamed 4.7 holds.
OLD_NAMES = {
    "WPNAV_SPEED": (False, 1000.0),
    "GUID_TIMEOUT": (False, 3.0),
    "RTL_ALT": (True, 1500.0),
    "WPNAV_ACCEL": (False, 250.0),
    "PSC_JERK_XY": (False, 5.0),
}
NEW_NAMES = {
    "WP_SPD": (False, 10.0),
    "GUID_TIMEOUT": (False, 3.0),
    "RTL_ALT_M": (False, 15.0),
    "WP_ACC": (False, 2.5),
    "PSC_JERK_NE": (False, 5.0),
}


class ListedFakeParams(FakeParams):
    """FakeParams that also answer ``get_all_params`` (one PARAM_REQUEST_LIST) and count reads."""

    def attach(self, port: Any) -> None:
        super().attach(port)

        async def get_all() -> AllParams:
            return AllParams(
                int_params=[IntParam(n, int(v)) for n, (i, v) in self.params.items() if i],
                float_params=[FloatParam(n, v) for n, (i, v) in self.params.items() if not i],
            )

        port.get_all_params.side_effect = get_all


async def _vehicle(fakes: Fakes, path: Path | None) -> MavsdkVehicle:
    return await connected_vehicle(fakes, original_params_path=path)


async def _configured(
    fakes: Fakes, store: ListedFakeParams, path: Path | None
) -> MavsdkVehicle:
    """A connected vehicle on ``store`` that has run configure_autopilot once (0.7 m/s, 18 m)."""
    store.attach(fakes.param)
    vehicle = await _vehicle(fakes, path)
    await vehicle.configure_autopilot(max_speed_m_s=0.7, guided_timeout_s=1.0, rtl_altitude_m=18.0)
    return vehicle


@pytest.fixture
async def fakes() -> AsyncIterator[Fakes]:
    yield make_fakes()


def _requested_names(fakes: Fakes) -> set[str]:
    port = fakes.param
    calls = [*port.get_param_float.await_args_list, *port.get_param_int.await_args_list]
    return {c.args[0] for c in calls}


@pytest.mark.parametrize(("names", "speed"), [(OLD_NAMES, "WPNAV_SPEED"), (NEW_NAMES, "WP_SPD")])
async def test_list_picks_the_names_the_fcu_has(
    fakes: Fakes, names: dict[str, tuple[bool, float]], speed: str
) -> None:
    """One list read picks each generation's names: no request ever names an absent parameter."""
    store = ListedFakeParams(names)
    store.attach(fakes.param)
    vehicle = await _vehicle(fakes, None)
    limits = await vehicle.configure_autopilot(
        max_speed_m_s=0.7, guided_timeout_s=1.0, rtl_altitude_m=18.0
    )
    fakes.param.get_all_params.assert_awaited_once()
    assert _requested_names(fakes) <= set(names)  # only read-backs of listed names
    assert store.params[speed][1] == pytest.approx(70.0 if speed == "WPNAV_SPEED" else 0.7)
    assert limits.accel_m_s2 == pytest.approx(2.5) and limits.jerk_m_s3 == pytest.approx(5.0)
    assert ("WPNAV_ACCEL=250" if speed == "WPNAV_SPEED" else "WP_ACC=2.5") in limits.source
    assert vehicle.param_list_duration_s is not None
    await vehicle.close()


async def test_limits_set_only_when_asked(fakes: Fakes) -> None:
    """Acceleration and jerk are written only with motion_limits, in the FCU's units."""
    store = ListedFakeParams(OLD_NAMES)
    store.attach(fakes.param)
    vehicle = await _vehicle(fakes, None)
    await vehicle.configure_autopilot(max_speed_m_s=0.7, guided_timeout_s=1.0, rtl_altitude_m=18.0)
    assert store.params["WPNAV_ACCEL"] == (False, 250.0)
    limits = await vehicle.configure_autopilot(
        max_speed_m_s=0.7,
        guided_timeout_s=1.0,
        rtl_altitude_m=18.0,
        motion_limits=MotionLimits(accel_m_s2=4.0, jerk_m_s3=8.0),
    )
    assert store.params["WPNAV_ACCEL"] == (False, 400.0) and store.params["PSC_JERK_XY"] == (
        False,
        8.0,
    )
    assert (limits.accel_m_s2, limits.jerk_m_s3) == (pytest.approx(4.0), pytest.approx(8.0))
    await vehicle.close()


async def test_originals_persisted_and_restored_at_a_clean_close(
    fakes: Fakes, tmp_path: Path
) -> None:
    """The values before the change go to the file first; close() on the ground restores them."""
    path = tmp_path / "fcu-params-1.json"
    store = ListedFakeParams(OLD_NAMES)
    vehicle = await _configured(fakes, store, path)
    saved = json.loads(path.read_text())
    assert saved["system_id"] == 1
    assert saved["params"]["WPNAV_SPEED"] == {"value": 1000.0, "is_int": False}
    assert saved["params"]["RTL_ALT"] == {"value": 1500.0, "is_int": True}
    assert store.params["RTL_ALT"] == (True, 1800.0)
    await vehicle.close()
    assert store.params == OLD_NAMES and not path.exists()


async def test_restarted_service_keeps_the_first_originals(fakes: Fakes, tmp_path: Path) -> None:
    """After a crash the FCU shows our values; the restarted service still restores the first."""
    path = tmp_path / "fcu-params-1.json"
    store = ListedFakeParams(OLD_NAMES)
    await _configured(fakes, store, path)
    # a crash: no close(); the FCU keeps the service's values and the file stays
    assert store.params["WPNAV_SPEED"] == (False, 70.0) and path.exists()
    second_fakes = make_fakes()
    store.attach(second_fakes.param)
    second = await _vehicle(second_fakes, path)
    await second.configure_autopilot(
        max_speed_m_s=0.6, guided_timeout_s=1.0, rtl_altitude_m=18.0
    )
    assert json.loads(path.read_text())["params"]["WPNAV_SPEED"]["value"] == 1000.0
    await second.close()
    assert store.params == OLD_NAMES and not path.exists()


async def test_armed_close_keeps_the_service_values(fakes: Fakes, tmp_path: Path) -> None:
    """Closing while armed (holding in the air) leaves the parameters and the originals file."""
    path = tmp_path / "fcu-params-1.json"
    store = ListedFakeParams(OLD_NAMES)
    vehicle = await _configured(fakes, store, path)
    fakes.heartbeat(FlightMode.BRAKE, armed=True)
    await settle()
    await vehicle.close()
    assert store.params["GUID_TIMEOUT"] == (False, 1.0) and path.exists()


async def test_unreadable_originals_refuse_configuration(fakes: Fakes, tmp_path: Path) -> None:
    """A corrupt originals file: configure refuses (ORIGINALS_UNREADABLE), nothing is written."""
    path = tmp_path / "fcu-params-1.json"
    path.write_text("{not json")
    store = ListedFakeParams(OLD_NAMES)
    store.attach(fakes.param)
    vehicle = await _vehicle(fakes, path)
    with pytest.raises(VehicleError) as err:
        await vehicle.configure_autopilot(
            max_speed_m_s=0.7, guided_timeout_s=1.0, rtl_altitude_m=18.0
        )
    assert err.value.result == "ORIGINALS_UNREADABLE" and str(path) in str(err.value)
    assert store.params == OLD_NAMES
    await vehicle.close()


async def test_missing_setting_in_the_list_is_named(fakes: Fakes) -> None:
    """A list without either speed name: DOES_NOT_EXIST naming both, no per-name guessing."""
    store = ListedFakeParams({k: v for k, v in OLD_NAMES.items() if k != "WPNAV_SPEED"})
    store.attach(fakes.param)
    vehicle = await _vehicle(fakes, None)
    with pytest.raises(VehicleError) as err:
        await vehicle.configure_autopilot(
            max_speed_m_s=0.7, guided_timeout_s=1.0, rtl_altitude_m=18.0
        )
    assert err.value.result == "DOES_NOT_EXIST" and "WP_SPD, WPNAV_SPEED" in str(err.value)
    assert "WP_SPD" not in _requested_names(fakes)
    await vehicle.close()


def test_original_params_file_of_another_vehicle_is_refused(tmp_path: Path) -> None:
    """An originals file written for another system id is an error naming both ids."""
    path = tmp_path / "o.json"
    OriginalParams(path, 2).remember("RTL_ALT", 1500, is_int=True)
    with pytest.raises(OriginalParamsError, match="system_id=2, this FCU is 1"):
        OriginalParams(path, 1)
