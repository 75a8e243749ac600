"""ArduPilot's EKF_STATUS_REPORT flags and the readiness test the service applies to them (pure).

ArduCopter arms in GUIDED only when ``Copter::position_ok()`` holds (``AP_Arming_Copter::
mandatory_gps_checks``, "PreArm: Need Position Estimate"); armed, that needs an absolute
horizontal position and no constant-position mode (``ekf_has_absolute_position``, ArduCopter/
system.cpp). MAVSDK's health and ``is_armable`` (SYS_STATUS) can be true seconds earlier, so the
service waits for this signal too: ``EKF_POS_HORIZ_ABS`` set and ``EKF_CONST_POS_MODE`` clear.
"""

from __future__ import annotations

import json

MAVLINK_MSG_ID_EKF_STATUS_REPORT = 193
"""EKF_STATUS_REPORT (ardupilotmega dialect)."""

EKF_ATTITUDE = 1
EKF_VELOCITY_HORIZ = 2
EKF_VELOCITY_VERT = 4
EKF_POS_HORIZ_REL = 8
EKF_POS_HORIZ_ABS = 16
EKF_POS_VERT_ABS = 32
EKF_POS_VERT_AGL = 64
EKF_CONST_POS_MODE = 128
EKF_PRED_POS_HORIZ_REL = 256
EKF_PRED_POS_HORIZ_ABS = 512
EKF_UNINITIALIZED = 1024
EKF_GPS_GLITCHING = 32768


class EkfStatusParseError(ValueError):
    """An EKF_STATUS_REPORT whose ``flags`` could not be read (the message says why)."""


def parse_ekf_flags(fields_json: str) -> int:
    """Return ``flags`` of a MavlinkDirect EKF_STATUS_REPORT ``fields_json``."""
    try:
        fields = json.loads(fields_json)
        flags = fields["flags"]
    except (ValueError, TypeError, KeyError) as exc:
        raise EkfStatusParseError(f"no flags in {fields_json[:80]!r}: {exc}") from exc
    if isinstance(flags, bool) or not isinstance(flags, int) or not 0 <= flags <= 0xFFFF:
        raise EkfStatusParseError(f"flags={flags!r} is not a 16-bit unsigned integer")
    return flags


def ekf_position_ok(flags: int) -> bool:
    """Whether the EKF has what ArduCopter needs to arm and fly in GUIDED."""
    return bool(flags & EKF_POS_HORIZ_ABS) and not flags & EKF_CONST_POS_MODE


def describe_ekf_flags(flags: int) -> str:
    """Why ``flags`` are not ready, in words (empty when ``ekf_position_ok``)."""
    missing = []
    if not flags & EKF_POS_HORIZ_ABS:
        missing.append("no absolute horizontal position")
    if flags & EKF_CONST_POS_MODE:
        missing.append("constant-position mode")
    return ", ".join(missing)
