"""Start-up configuration: the FCU's own acceleration/jerk limits re-check the speed bound."""

from __future__ import annotations

from typing import Any

import pytest

from mapof_service.config import ServiceConfig
from mapof_service.mission.autopilot_setup import SpeedBoundError, configure_autopilot
from mapof_service.vehicle.protocol import MotionLimits

pytestmark = pytest.mark.filterwarnings("ignore::mapof_service.core.law.PaperConditionWarning")


class FcuStub:
    """Just ``configure_autopilot``: records its arguments, answers with the FCU's limits."""

    def __init__(self, limits: MotionLimits | None) -> None:
        self.limits = limits
        self.calls: list[dict[str, Any]] = []

    async def configure_autopilot(self, **kwargs: Any) -> MotionLimits | None:
        self.calls.append(kwargs)
        return self.limits


def _config(**control: Any) -> ServiceConfig:
    return ServiceConfig(
        uav_id="uav1",
        fleet="f",
        origin={"lat_deg": 47.0, "lon_deg": 8.0},
        mapof={"k_eta": 1, "k_g": 2, "k_zeta": 2, "r_m": 3, "r_d": 6,
               "temp_target_distance_m": 9.5},
        signing={"insecure": True},
        control_law="mapof",  # D_act = r_d: the bound of issue 8 (0.75 m/s at the defaults)
        control={"max_speed_m_s": 0.7, **control},
    )


async def test_fcu_with_the_config_limits_passes_and_nothing_extra_is_written() -> None:
    """ArduCopter's defaults on the FCU fit the config; accel/jerk are not written by default."""
    fcu = FcuStub(MotionLimits(2.5, 5.0, "WPNAV_ACCEL=250, PSC_JERK_XY=5"))
    assert await configure_autopilot(_config(), fcu) == fcu.limits  # type: ignore[arg-type]
    (call,) = fcu.calls
    assert call["motion_limits"] is None and call["max_speed_m_s"] == 0.7


async def test_slower_fcu_is_refused_naming_field_value_limit_and_terms() -> None:
    """WPNAV_ACCEL 100, PSC_JERK_XY 1 lower the bound below 0.7 m/s: refused with every term."""
    fcu = FcuStub(MotionLimits(1.0, 1.0, "WPNAV_ACCEL=100, PSC_JERK_XY=1"))
    with pytest.raises(SpeedBoundError) as err:
        await configure_autopilot(_config(), fcu)  # type: ignore[arg-type]
    message = str(err.value)
    assert "control.max_speed_m_s = 0.7 m/s" in message and "WPNAV_ACCEL=100" in message
    assert "a = 1.00 m/s²" in message and "limit of 0." in message


async def test_set_autopilot_limits_writes_the_config_values() -> None:
    """control.set_autopilot_limits: the config's accel and jerk go to the FCU."""
    fcu = FcuStub(MotionLimits(3.0, 6.0, "WPNAV_ACCEL=300, PSC_JERK_XY=6"))
    await configure_autopilot(  # type: ignore[arg-type]
        _config(set_autopilot_limits=True, max_accel_m_s2=3.0, max_jerk_m_s3=6.0), fcu
    )
    assert fcu.calls[0]["motion_limits"] == MotionLimits(accel_m_s2=3.0, jerk_m_s3=6.0)


async def test_vehicle_without_limits_keeps_the_config_bound() -> None:
    """A vehicle reporting no limits (None or an empty MotionLimits) is checked by the config."""
    for answer in (None, MotionLimits()):
        assert await configure_autopilot(_config(), FcuStub(answer)) == MotionLimits()  # type: ignore[arg-type]
