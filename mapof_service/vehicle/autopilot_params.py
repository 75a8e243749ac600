"""ArduCopter parameters the service sets at start-up, in both naming generations.

ArduPilot 4.7 renamed parameters to SI units (``RTL_ALT`` cm → ``RTL_ALT_M`` m, ``WPNAV_SPEED`` cm/s
→ ``WP_SPD`` m/s; notes §6), but a 4.7.0-dev build can still carry the old names. Each setting
lists the new name first; the adapter reads the autopilot's parameter list once and uses the
name the list has (``pick_listed``), so no name that does not exist is ever asked for. Pure data
and arithmetic, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass

from mapof_service.core.copter import FCU_PARAM_NAMES


@dataclass(frozen=True, slots=True)
class ParamName:
    """One autopilot parameter name and its unit relative to the SI value we hold."""

    name: str
    """Parameter id as the autopilot spells it."""
    scale: float
    """Autopilot value = SI value × scale (100 for cm and cm/s)."""

    def to_autopilot(self, si_value: float) -> float:
        """Return the autopilot-unit value for ``si_value``."""
        return si_value * self.scale

    def to_si(self, autopilot_value: float) -> float:
        """Return the SI value of ``autopilot_value``."""
        return autopilot_value / self.scale


#: Horizontal speed limit of GUIDED position targets (m/s).
SPEED_PARAMS: tuple[ParamName, ...] = (ParamName("WP_SPD", 1.0), ParamName("WPNAV_SPEED", 100.0))
#: GUIDED velocity/acceleration-target timeout (s): the copter stops when targets stop coming.
GUIDED_TIMEOUT_PARAMS: tuple[ParamName, ...] = (ParamName("GUID_TIMEOUT", 1.0),)
#: Return-to-launch altitude (m above home).
RTL_ALTITUDE_PARAMS: tuple[ParamName, ...] = (
    ParamName("RTL_ALT_M", 1.0),
    ParamName("RTL_ALT", 100.0),
)

#: Horizontal acceleration limit of GUIDED and waypoints (m/s²): the speed bound's ``a``.
ACCEL_PARAMS: tuple[ParamName, ...] = tuple(
    ParamName(name, 1.0 / to_si) for name, to_si in FCU_PARAM_NAMES["accel_limit_m_s2"]
)
#: Horizontal jerk limit of the position controller's shaping (m/s³): with ``a`` gives ``τ``.
JERK_PARAMS: tuple[ParamName, ...] = tuple(
    ParamName(name, 1.0 / to_si) for name, to_si in FCU_PARAM_NAMES["jerk_limit_m_s3"]
)


def pick_listed(names: tuple[ParamName, ...], listed: Collection[str]) -> ParamName | None:
    """Return the first of ``names`` the autopilot's parameter list has (``None``: none of them)."""
    for param in names:
        if param.name in listed:
            return param
    return None


def staggered_rtl_altitude_m(base_m: float, vehicle_index: int, step_m: float) -> float:
    """Return the RTL altitude of fleet member ``vehicle_index`` (0-based): base + index × step.

    Several drones' failsafe RTLs then never cruise home at the same altitude. Raises
    ``ValueError`` naming the bad argument.
    """
    if not (math.isfinite(base_m) and base_m > 0.0):
        raise ValueError(f"base_m={base_m!r} must be a positive number of metres")
    if vehicle_index < 0:
        raise ValueError(f"vehicle_index={vehicle_index!r} must be >= 0")
    if not (math.isfinite(step_m) and step_m >= 0.0):
        raise ValueError(f"step_m={step_m!r} must be a non-negative number of metres")
    return base_m + vehicle_index * step_m
