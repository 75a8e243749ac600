"""The simulated autopilot's parameter table: ArduCopter names of two firmware generations.

ArduPilot 4.7 renamed several parameters to SI units (``WPNAV_SPEED`` cm/s → ``WP_SPD`` m/s,
``RTL_ALT`` cm → ``RTL_ALT_M`` m, ``SYSID_THISMAV`` → ``MAV_SYSID``, …). Each simulated setting is
stored once, in SI units, under a *key*; every parameter name is a view of one key with its own
scale and MAVLink type, so ``WPNAV_SPEED`` and ``WP_SPD`` always agree.

Values travel as MAVLink ``param_value`` floats with ArduPilot's C-cast encoding (an INT16 of 50
is sent as 50.0, not bit-packed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Generation = Literal["both", "4.6", "4.7"]

MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_INT16 = 4
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9

_INT_RANGES: dict[int, tuple[int, int]] = {
    MAV_PARAM_TYPE_INT8: (-128, 127),
    MAV_PARAM_TYPE_INT16: (-32768, 32767),
    MAV_PARAM_TYPE_INT32: (-(2**31), 2**31 - 1),
}


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter name: which key it shows, in which unit, as which MAVLink type."""

    name: str
    """Parameter id as on the wire (≤ 16 characters)."""
    key: str
    """Storage key (SI units)."""
    scale: float
    """Wire value = stored value × scale (100 for cm-based names of metre keys)."""
    param_type: int
    """MAV_PARAM_TYPE of this name."""
    generation: Literal["4.6", "4.7", "all"]
    """Firmware generation that has this name ("all" = both)."""


@dataclass(frozen=True, slots=True)
class KeySpec:
    """A stored setting: its SI default and the smallest/largest value the autopilot accepts."""

    default: float
    minimum: float
    maximum: float


KEYS: dict[str, KeySpec] = {
    "system_id": KeySpec(1, 1, 255),
    "gcs_system_id": KeySpec(255, 1, 255),
    "speed_m_s": KeySpec(10.0, 0.2, 20.0),
    "accel_m_s2": KeySpec(2.5, 0.5, 10.0),
    "jerk_m_s3": KeySpec(5.0, 1.0, 20.0),
    "climb_rate_m_s": KeySpec(2.5, 0.1, 10.0),
    "descent_rate_m_s": KeySpec(1.5, 0.1, 5.0),
    "guided_timeout_s": KeySpec(3.0, 0.1, 5.0),
    "rtl_alt_m": KeySpec(15.0, 2.0, 3000.0),
    "rtl_speed_m_s": KeySpec(0.0, 0.0, 20.0),
    "rtl_loiter_time_s": KeySpec(5.0, 0.0, 60.0),
    "land_speed_m_s": KeySpec(0.5, 0.3, 2.0),
    "land_alt_low_m": KeySpec(10.0, 1.0, 100.0),
    "disarm_delay_s": KeySpec(10.0, 0.0, 127.0),
    "arming_check": KeySpec(1, 0, 2**31 - 1),
    "fs_gcs_enable": KeySpec(0, 0, 7),
    "fs_gcs_timeout_s": KeySpec(5.0, 2.0, 120.0),
    "fs_ekf_action": KeySpec(1, 0, 3),
}

SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("ARMING_CHECK", "arming_check", 1, MAV_PARAM_TYPE_INT32, "all"),
    ParamSpec("DISARM_DELAY", "disarm_delay_s", 1, MAV_PARAM_TYPE_INT8, "all"),
    ParamSpec("FS_GCS_ENABLE", "fs_gcs_enable", 1, MAV_PARAM_TYPE_INT8, "all"),
    ParamSpec("FS_GCS_TIMEOUT", "fs_gcs_timeout_s", 1, MAV_PARAM_TYPE_REAL32, "all"),
    ParamSpec("FS_EKF_ACTION", "fs_ekf_action", 1, MAV_PARAM_TYPE_INT8, "all"),
    ParamSpec("GUID_TIMEOUT", "guided_timeout_s", 1, MAV_PARAM_TYPE_REAL32, "all"),
    ParamSpec("LAND_ALT_LOW", "land_alt_low_m", 100, MAV_PARAM_TYPE_INT16, "all"),
    ParamSpec("LAND_SPEED", "land_speed_m_s", 100, MAV_PARAM_TYPE_INT16, "all"),
    ParamSpec("MAV_GCS_SYSID", "gcs_system_id", 1, MAV_PARAM_TYPE_INT16, "4.7"),
    ParamSpec("MAV_SYSID", "system_id", 1, MAV_PARAM_TYPE_INT16, "4.7"),
    ParamSpec("PSC_JERK_NE", "jerk_m_s3", 1, MAV_PARAM_TYPE_REAL32, "4.7"),
    ParamSpec("PSC_JERK_XY", "jerk_m_s3", 1, MAV_PARAM_TYPE_REAL32, "4.6"),
    ParamSpec("RTL_ALT", "rtl_alt_m", 100, MAV_PARAM_TYPE_INT32, "4.6"),
    ParamSpec("RTL_ALT_M", "rtl_alt_m", 1, MAV_PARAM_TYPE_REAL32, "4.7"),
    ParamSpec("RTL_LOIT_TIME", "rtl_loiter_time_s", 1000, MAV_PARAM_TYPE_INT32, "all"),
    ParamSpec("RTL_SPEED", "rtl_speed_m_s", 100, MAV_PARAM_TYPE_INT16, "all"),
    ParamSpec("SYSID_MYGCS", "gcs_system_id", 1, MAV_PARAM_TYPE_INT16, "4.6"),
    ParamSpec("SYSID_THISMAV", "system_id", 1, MAV_PARAM_TYPE_INT16, "4.6"),
    ParamSpec("WPNAV_ACCEL", "accel_m_s2", 100, MAV_PARAM_TYPE_REAL32, "4.6"),
    ParamSpec("WPNAV_SPEED", "speed_m_s", 100, MAV_PARAM_TYPE_REAL32, "4.6"),
    ParamSpec("WPNAV_SPEED_DN", "descent_rate_m_s", 100, MAV_PARAM_TYPE_REAL32, "4.6"),
    ParamSpec("WPNAV_SPEED_UP", "climb_rate_m_s", 100, MAV_PARAM_TYPE_REAL32, "4.6"),
    ParamSpec("WP_ACC", "accel_m_s2", 1, MAV_PARAM_TYPE_REAL32, "4.7"),
    ParamSpec("WP_SPD", "speed_m_s", 1, MAV_PARAM_TYPE_REAL32, "4.7"),
    ParamSpec("WP_SPD_DN", "descent_rate_m_s", 1, MAV_PARAM_TYPE_REAL32, "4.7"),
    ParamSpec("WP_SPD_UP", "climb_rate_m_s", 1, MAV_PARAM_TYPE_REAL32, "4.7"),
)


@dataclass(frozen=True, slots=True)
class ParamValue:
    """One PARAM_VALUE to send."""

    name: str
    value: float
    param_type: int
    index: int
    count: int


class ParamStore:
    """The parameter table of one simulated autopilot (not thread-safe; the simulator locks)."""

    def __init__(self, generation: Generation = "both", overrides: dict[str, float] | None = None):
        self._specs = tuple(
            s for s in SPECS if generation == "both" or s.generation in ("all", generation)
        )
        self._by_name = {s.name: s for s in self._specs}
        self._values: dict[str, float] = {k: spec.default for k, spec in KEYS.items()}
        for key, value in (overrides or {}).items():
            if key not in KEYS:
                raise KeyError(f"unknown parameter key {key!r}")
            self._values[key] = self._clamp(key, value)

    @property
    def count(self) -> int:
        """Number of parameter names this firmware generation exposes."""
        return len(self._specs)

    def names(self) -> list[str]:
        """Parameter names in index order."""
        return [s.name for s in self._specs]

    def value(self, key: str) -> float:
        """The stored SI value of ``key``."""
        return self._values[key]

    def set_value(self, key: str, value: float) -> None:
        """Set ``key`` in SI units (clamped to the accepted range)."""
        self._values[key] = self._clamp(key, value)

    def read(self, name: str) -> ParamValue | None:
        """PARAM_VALUE for ``name``, or ``None`` when the firmware has no such parameter."""
        spec = self._by_name.get(name)
        if spec is None:
            return None
        return self._render(spec)

    def read_index(self, index: int) -> ParamValue | None:
        """PARAM_VALUE for the parameter at ``index``, or ``None`` when out of range."""
        if not 0 <= index < len(self._specs):
            return None
        return self._render(self._specs[index])

    def write(self, name: str, wire_value: float) -> ParamValue | None:
        """Apply a PARAM_SET; returns the value now held (the reply), ``None`` if unknown.

        A non-finite value is refused (the current value is returned unchanged), integers are
        rounded and out-of-range values clamped, as ArduPilot does.
        """
        spec = self._by_name.get(name)
        if spec is None:
            return None
        if math.isfinite(wire_value):
            if spec.param_type in _INT_RANGES:
                low, high = _INT_RANGES[spec.param_type]
                wire_value = float(min(high, max(low, round(wire_value))))
            self._values[spec.key] = self._clamp(spec.key, wire_value / spec.scale)
        return self._render(spec)

    @staticmethod
    def _clamp(key: str, value: float) -> float:
        spec = KEYS[key]
        return min(spec.maximum, max(spec.minimum, float(value)))

    def _render(self, spec: ParamSpec) -> ParamValue:
        value = self._values[spec.key] * spec.scale
        if spec.param_type != MAV_PARAM_TYPE_REAL32:
            value = float(round(value))
        return ParamValue(spec.name, value, spec.param_type, self._specs.index(spec), self.count)
