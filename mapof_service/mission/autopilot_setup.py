"""Configure the autopilot at start-up and check the speed bound against the FCU's own limits."""

from __future__ import annotations

import logging

from mapof_service.config import ServiceConfig, speed_bound_problem, speed_bound_terms
from mapof_service.logs import log_event
from mapof_service.vehicle.protocol import MotionLimits, Vehicle

_log = logging.getLogger(__name__)


class SpeedBoundError(ValueError):
    """The FCU's acceleration/jerk limits give a lower speed bound than the config's speed."""


async def configure_autopilot(config: ServiceConfig, vehicle: Vehicle) -> MotionLimits:
    """Write the service's FCU parameters, then check the speed bound with the FCU's limits.

    With ``control.set_autopilot_limits`` the config's acceleration and jerk limits are written
    too. Raises ``SpeedBoundError`` (naming ``control.max_speed_m_s``, its value, the limit and
    the terms read from the FCU) when the FCU's limits make the configured speed unsafe: the
    service then refuses every start rather than fly faster than the bound (docs/service.md).
    """
    control = config.control
    wanted = (
        MotionLimits(accel_m_s2=control.max_accel_m_s2, jerk_m_s3=control.max_jerk_m_s3)
        if control.set_autopilot_limits
        else None
    )
    fcu = await vehicle.configure_autopilot(
        max_speed_m_s=control.max_speed_m_s,
        guided_timeout_s=config.failsafe.guided_timeout_s,
        rtl_altitude_m=config.failsafe.rtl_altitude_effective_m,
        motion_limits=wanted,
    )
    if not isinstance(fcu, MotionLimits):  # a vehicle that reports nothing
        fcu = MotionLimits()
    if config.fcu.kind != "mavsdk" or (fcu.accel_m_s2 is None and fcu.jerk_m_s3 is None):
        return fcu
    problem = speed_bound_problem(
        config,
        accel_m_s2=fcu.accel_m_s2,
        jerk_m_s3=fcu.jerk_m_s3,
        source=f"the FCU's limits ({fcu.source})",
    )
    if problem is not None:
        raise SpeedBoundError(problem)
    terms = speed_bound_terms(config, accel_m_s2=fcu.accel_m_s2, jerk_m_s3=fcu.jerk_m_s3)
    log_event(
        _log,
        "speed_bound_checked",
        fcu_params=fcu.source,
        response_lag_s=round(terms.response_lag_s, 3),
        accel_m_s2=terms.accel_m_s2,
        largest_safe_speed_m_s=round(terms.largest_safe_speed_m_s, 3),
        max_speed_m_s=control.max_speed_m_s,
    )
    return fcu
