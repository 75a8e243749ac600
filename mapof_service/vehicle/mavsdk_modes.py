"""ArduCopter flight modes as seen on the wire, and how they map to our ``FlightMode``.

MAVSDK's telemetry folds several ArduCopter modes into one (LOITER and BRAKE both read ``HOLD``),
so the exact mode comes from HEARTBEAT ``custom_mode`` (notes §2); MAVSDK's own ``FlightMode`` is
only a fallback until the first autopilot HEARTBEAT has been seen. Pure functions, no I/O.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping

from mapof_service.vehicle.protocol import FlightMode

#: ArduCopter ``custom_mode`` numbers (ArduCopter/mode.h) of the modes we name.
COPTER_MODE_NUMBERS: Mapping[FlightMode, int] = {
    FlightMode.STABILIZE: 0,
    FlightMode.AUTO: 3,
    FlightMode.ALT_HOLD: 2,
    FlightMode.GUIDED: 4,
    FlightMode.LOITER: 5,
    FlightMode.RTL: 6,
    FlightMode.LAND: 9,
    FlightMode.POSHOLD: 16,
    FlightMode.BRAKE: 17,
}

_MODE_BY_NUMBER: Mapping[int, FlightMode] = {n: m for m, n in COPTER_MODE_NUMBERS.items()}

#: MAVLink constants used by the mode helpers.
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_REPOSITION = 192
MAV_FRAME_GLOBAL_INT = 5
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAVLINK_MSG_ID_SYS_STATUS = 1
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6

#: MAV_RESULT numbers to names (COMMAND_ACK.result).
MAV_RESULT_NAMES: Mapping[int, str] = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}

#: MAVSDK ``telemetry.FlightMode`` names to ours. ``HOLD`` is LOITER *or* BRAKE on ArduCopter;
#: it maps to BRAKE, the conservative choice (BRAKE refuses arming).
_MAVSDK_MODE_NAMES: Mapping[str, FlightMode] = {
    "STABILIZED": FlightMode.STABILIZE,
    "ALTCTL": FlightMode.ALT_HOLD,
    "MISSION": FlightMode.AUTO,
    "OFFBOARD": FlightMode.GUIDED,
    "HOLD": FlightMode.BRAKE,
    "RETURN_TO_LAUNCH": FlightMode.RTL,
    "LAND": FlightMode.LAND,
    "POSCTL": FlightMode.POSHOLD,
    "UNKNOWN": FlightMode.UNKNOWN,
}

#: MAVSDK modes in which its ``arm()`` first sends DO_SET_MODE BRAKE (the abort path, notes §2).
MAVSDK_PRE_ARM_SWITCH_MODES: frozenset[str] = frozenset({"MISSION", "RETURN_TO_LAUNCH", "LAND"})


def mode_from_custom_mode(custom_mode: int) -> FlightMode:
    """Return our mode for an ArduCopter HEARTBEAT ``custom_mode`` (unnamed ones are ``OTHER``)."""
    return _MODE_BY_NUMBER.get(custom_mode, FlightMode.OTHER)


def mode_from_mavsdk_name(name: str) -> FlightMode:
    """Return our mode for a MAVSDK ``telemetry.FlightMode`` member name (fallback only)."""
    return _MAVSDK_MODE_NAMES.get(name, FlightMode.OTHER)


class HeartbeatParseError(ValueError):
    """A HEARTBEAT's ``fields_json`` could not be read."""


def parse_heartbeat(fields_json: str) -> tuple[int, int, int, int]:
    """Return ``(type, autopilot, base_mode, custom_mode)`` from MavlinkDirect ``fields_json``.

    Raises ``HeartbeatParseError`` naming the missing or bad key.
    """
    try:
        fields = json.loads(fields_json)
    except json.JSONDecodeError as exc:
        raise HeartbeatParseError(f"HEARTBEAT fields_json is not JSON: {fields_json!r}") from exc
    if not isinstance(fields, dict):
        raise HeartbeatParseError(f"HEARTBEAT fields_json is not an object: {fields_json!r}")
    values: list[int] = []
    for key in ("type", "autopilot", "base_mode", "custom_mode"):
        value = fields.get(key)
        if not isinstance(value, int) or isinstance(value, bool):
            raise HeartbeatParseError(f"HEARTBEAT field {key!r} is {value!r}, expected an integer")
        values.append(value)
    return values[0], values[1], values[2], values[3]


def set_mode_command_fields(
    mode: FlightMode,
    *,
    armed: bool,
    target_system: int,
    target_component: int,
    confirmation: int = 0,
) -> str:
    """Return the COMMAND_LONG ``fields_json`` of DO_SET_MODE to ArduCopter ``mode``.

    Raises ``ValueError`` for a mode without an ArduCopter number (``OTHER``/``UNKNOWN``).
    """
    if mode not in COPTER_MODE_NUMBERS:
        raise ValueError(f"mode={mode!s} has no ArduCopter custom_mode number")
    return custom_mode_command_fields(
        COPTER_MODE_NUMBERS[mode],
        armed=armed,
        target_system=target_system,
        target_component=target_component,
        confirmation=confirmation,
    )


def custom_mode_command_fields(
    custom_mode: int,
    *,
    armed: bool,
    target_system: int,
    target_component: int,
    confirmation: int = 0,
) -> str:
    """Return the COMMAND_LONG ``fields_json`` of DO_SET_MODE to ArduCopter ``custom_mode``.

    Any mode number (a pilot's SMART_RTL has no ``FlightMode`` of ours). ``confirmation``: 0 for
    the first send, +1 for each re-send (MAVLink's command protocol). Raises ``ValueError`` for a
    negative number.
    """
    if custom_mode < 0:
        raise ValueError(f"custom_mode={custom_mode!r} must be >= 0")
    base_mode = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return json.dumps(
        {
            "target_system": target_system,
            "target_component": target_component,
            "command": MAV_CMD_DO_SET_MODE,
            "confirmation": confirmation,
            "param1": float(base_mode),
            "param2": float(custom_mode),
            "param3": 0.0,
            "param4": 0.0,
            "param5": 0.0,
            "param6": 0.0,
            "param7": 0.0,
        }
    )


def reposition_command_fields(
    lat_deg: float,
    lon_deg: float,
    alt_amsl_m: float,
    yaw_deg: float,
    *,
    target_system: int,
    target_component: int,
) -> str:
    """Return the COMMAND_INT ``fields_json`` of DO_REPOSITION to a geodetic target (AMSL).

    As MAVSDK's ``goto_location`` sends it (frame GLOBAL_INT, x/y = deg·1e7, z = AMSL m, yaw in
    rad, default speed) but with ``param2 = 0``: without ``MAV_DO_REPOSITION_FLAGS_CHANGE_MODE``
    ArduCopter answers DENIED outside GUIDED (``handle_command_int_do_reposition``), so a goto
    can never take GUIDED from a pilot. Raises ``ValueError`` for a non-finite coordinate.
    """
    if not all(math.isfinite(v) for v in (lat_deg, lon_deg, alt_amsl_m)):
        raise ValueError(
            f"reposition target lat_deg={lat_deg!r} lon_deg={lon_deg!r} "
            f"alt_amsl_m={alt_amsl_m!r} must be finite"
        )
    return json.dumps(
        {
            "target_system": target_system,
            "target_component": target_component,
            "command": MAV_CMD_DO_REPOSITION,
            "frame": MAV_FRAME_GLOBAL_INT,
            "current": 0,
            "autocontinue": 0,
            "param1": -1.0,  # ground speed: the autopilot's default
            "param2": 0.0,  # flags: no CHANGE_MODE
            "param3": 0.0,
            "param4": math.radians(yaw_deg) if math.isfinite(yaw_deg) else 0.0,
            "x": round(lat_deg * 1e7),
            "y": round(lon_deg * 1e7),
            "z": float(alt_amsl_m),
        }
    )


def ack_command_result(fields_json: str) -> tuple[int, int] | None:
    """Return ``(command, result)`` of a COMMAND_ACK ``fields_json``; ``None`` if unreadable."""
    try:
        fields = json.loads(fields_json)
    except json.JSONDecodeError:
        return None
    if not isinstance(fields, dict):
        return None
    command, result = fields.get("command"), fields.get("result")
    if not (isinstance(command, int) and isinstance(result, int)):
        return None
    if isinstance(command, bool) or isinstance(result, bool) or command < 0 or result < 0:
        return None
    return command, result


def message_interval_command_fields(
    message_id: int, rate_hz: float, *, target_system: int, target_component: int
) -> str:
    """Return the COMMAND_LONG ``fields_json`` of SET_MESSAGE_INTERVAL(``message_id``, rate).

    Raises ``ValueError`` for a non-positive ``rate_hz``.
    """
    if not rate_hz > 0.0:
        raise ValueError(f"rate_hz={rate_hz!r} must be positive")
    return json.dumps(
        {
            "target_system": target_system,
            "target_component": target_component,
            "command": MAV_CMD_SET_MESSAGE_INTERVAL,
            "confirmation": 0,
            "param1": float(message_id),
            "param2": 1e6 / rate_hz,  # interval, microseconds
            "param3": 0.0,
            "param4": 0.0,
            "param5": 0.0,
            "param6": 0.0,
            "param7": 0.0,
        }
    )


def ack_result(fields_json: str) -> tuple[int, str]:
    """Return ``(result, name)`` of a COMMAND_ACK ``fields_json``; ``(-1, "NO_ACK")`` if none."""
    try:
        fields = json.loads(fields_json) if fields_json else {}
    except json.JSONDecodeError:
        return -1, "NO_ACK"
    result = fields.get("result") if isinstance(fields, dict) else None
    if not isinstance(result, int) or isinstance(result, bool) or result < 0:
        return -1, "NO_ACK"  # MAV_RESULT is a uint8: anything else is no usable ack
    return result, MAV_RESULT_NAMES.get(result, f"MAV_RESULT_{result}")
