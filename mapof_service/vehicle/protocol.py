"""The ``Vehicle`` protocol: what the mission service needs from a flight controller.

Implementations: ``MavsdkVehicle`` (real ArduPilot through mavsdk >= 4.1) and the in-process
simulated vehicles. The service only ever talks to this protocol, so failsafe logic can be tested
without MAVSDK and the MAVSDK adapter can be tested without the service.

Frames and units: geodetic positions in degrees (WGS-84), altitudes in metres (AMSL or relative to
home, as the name says), velocities in the local NED frame in m/s, headings in degrees clockwise
from north. Monotonic stamps are ``time.monotonic()`` seconds on the companion computer.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable


class FlightMode(enum.StrEnum):
    """ArduCopter flight modes the service distinguishes (others map to ``OTHER``)."""

    STABILIZE = "STABILIZE"
    ALT_HOLD = "ALT_HOLD"
    AUTO = "AUTO"
    GUIDED = "GUIDED"
    LOITER = "LOITER"
    RTL = "RTL"
    LAND = "LAND"
    BRAKE = "BRAKE"
    POSHOLD = "POSHOLD"
    OTHER = "OTHER"
    UNKNOWN = "UNKNOWN"


#: Modes in which calling MAVSDK's ``arm()`` is forbidden (its pre-arm switch to BRAKE can abort
#: the whole process, and ArduCopter refuses to arm in BRAKE anyway; see docs/mavsdk-notes).
NO_ARM_MODES: frozenset[FlightMode] = frozenset(
    {FlightMode.LAND, FlightMode.RTL, FlightMode.AUTO, FlightMode.BRAKE}
)


@dataclass(frozen=True, slots=True)
class Telemetry:
    """A cached snapshot of the vehicle's state; reading it never waits on the link."""

    position_stamp_s: float
    """Monotonic time the position below was received (``nan`` before the first one)."""
    lat_deg: float
    """Latitude, WGS-84 degrees (``nan`` until the autopilot has a position estimate)."""
    lon_deg: float
    """Longitude, WGS-84 degrees (``nan`` until the autopilot has a position estimate)."""
    alt_amsl_m: float
    """Altitude above mean sea level, metres."""
    alt_rel_m: float
    """Altitude above home, metres."""
    velocity_north_m_s: float
    """Velocity north, m/s (NED)."""
    velocity_east_m_s: float
    """Velocity east, m/s (NED)."""
    velocity_down_m_s: float
    """Velocity down, m/s (NED)."""
    heading_deg: float
    """Heading, degrees clockwise from north, in [0, 360)."""
    mode: FlightMode
    """Current flight mode."""
    armed: bool
    """Motors armed."""
    in_air: bool
    """The autopilot reports the vehicle airborne."""
    battery_percent: float | None
    """Remaining battery, 0-100 %, or ``None`` when the autopilot does not report it."""
    link_alive: bool
    """The FCU link is up (heartbeats arriving)."""
    home_lat_deg: float | None = None
    """Home latitude, degrees, once the autopilot has sent HOME_POSITION."""
    home_lon_deg: float | None = None
    """Home longitude, degrees, once known."""
    home_alt_amsl_m: float | None = None
    """Home altitude AMSL, metres, once known."""
    fcu_unix_time_s: float | None = None
    """UNIX time the autopilot reported (SYSTEM_TIME, GPS-derived), seconds; ``None`` until one
    arrived. ArduPilot sends 0 before GPS lock: check plausibility (``vehicle.clock``)."""
    fcu_unix_time_stamp_s: float | None = None
    """Monotonic time ``fcu_unix_time_s`` was received (``None`` with it)."""
    arm_blocker: str | None = None
    """Why the autopilot would refuse to arm in GUIDED now (e.g. its EKF has no absolute
    position yet); ``None`` when the adapter sees nothing against arming."""
    setpoint_expiries: int = 0
    """How many times the adapter's deadman found the streamed setpoint expired (no newer one
    within its ``valid_for_s``) and zeroed and stopped it (BRAKE). A rise the service did not ask
    for (``expire_setpoint``) means its loop stopped commanding while flying."""
    mode_stamp_s: float = math.nan
    """Monotonic time the report ``mode`` comes from was received (an ArduPilot HEARTBEAT, 1 Hz);
    ``nan`` when the vehicle has no separate, slower mode report (``mode`` is always current)."""


@dataclass(frozen=True, slots=True)
class VelocitySetpoint:
    """Fly at this NED velocity (GUIDED velocity target); stops after the autopilot's timeout."""

    north_m_s: float
    east_m_s: float
    down_m_s: float
    yaw_deg: float
    """Yaw to hold, degrees clockwise from north (pass the current heading)."""


@dataclass(frozen=True, slots=True)
class PositionSetpoint:
    """Fly to this global position (GUIDED position target, no round trip per tick)."""

    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    """Altitude relative to home, metres."""
    yaw_deg: float
    """Yaw to hold, degrees clockwise from north (pass the current heading)."""


@dataclass(frozen=True, slots=True)
class GotoSetpoint:
    """The paper's DroneKit-style goto: one DO_REPOSITION per call (one ack round trip)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    """Altitude above mean sea level, metres (home AMSL + relative altitude)."""
    yaw_deg: float
    """Ignored by ArduCopter for DO_REPOSITION; kept for the record."""


Setpoint = VelocitySetpoint | PositionSetpoint | GotoSetpoint


@dataclass(frozen=True, slots=True)
class MotionLimits:
    """The autopilot's horizontal acceleration and jerk limits (the speed bound's ``a`` and ``j``).

    As an argument of ``configure_autopilot``: the values to write. As its result: the values
    the autopilot holds now (``None`` = this vehicle does not have or did not report one).
    """

    accel_m_s2: float | None = None
    """Horizontal acceleration limit, m/s² (``WPNAV_ACCEL`` / ``WP_ACC``)."""
    jerk_m_s3: float | None = None
    """Horizontal jerk limit, m/s³ (``PSC_JERK_XY`` / ``PSC_JERK_NE``)."""
    source: str = ""
    """Which parameters the values came from, e.g. ``"WPNAV_ACCEL=250, PSC_JERK_XY=5"``."""


class VehicleError(Exception):
    """A vehicle action failed; ``action`` names it and ``result`` is the autopilot's answer."""

    def __init__(self, action: str, result: str, detail: str = "") -> None:
        self.action = action
        self.result = result
        self.detail = detail
        message = f"{action} failed: {result}"
        super().__init__(f"{message} ({detail})" if detail else message)


class VehicleTimeout(VehicleError):
    """A vehicle action or wait did not complete within its timeout."""


class VehicleRefused(VehicleError):
    """The adapter refused an action itself because it is unsafe in the current state."""


class LinkLost(VehicleError):
    """The FCU link is down; the action was not attempted."""


@runtime_checkable
class Vehicle(Protocol):
    """An ArduCopter-like vehicle as the mission service sees it.

    Every coroutine has a bounded duration (its own timeout) and raises ``VehicleError`` (or a
    subclass) on failure; none of them blocks the event loop.
    """

    async def connect(self, timeout_s: float) -> None:
        """Open the link and wait until the autopilot is discovered."""
        ...

    async def wait_ready(self, timeout_s: float) -> None:
        """Wait until global position, home and the armable flag are all OK."""
        ...

    def telemetry(self) -> Telemetry:
        """Return the latest cached telemetry without waiting."""
        ...

    async def configure_autopilot(
        self,
        *,
        max_speed_m_s: float,
        guided_timeout_s: float,
        rtl_altitude_m: float,
        motion_limits: MotionLimits | None = None,
    ) -> MotionLimits:
        """Set the autopilot-side limits that keep the copter safe if this service dies.

        Sets the horizontal speed limit (``WP_SPD``/``WPNAV_SPEED``), the GUIDED velocity-target
        timeout (``GUID_TIMEOUT``) and the RTL altitude (``RTL_ALT_M``/``RTL_ALT``) under the
        names the autopilot has, and the acceleration/jerk limits when ``motion_limits`` is
        given. Returns the acceleration and jerk limits the autopilot holds afterwards.
        """
        ...

    async def set_guided(self) -> None:
        """Switch to GUIDED (allowed while disarmed); re-allows setpoints after an expiry."""
        ...

    async def arm(self) -> None:
        """Arm; refuses (``VehicleRefused``) in LAND/RTL/AUTO/BRAKE, never calling MAVSDK then."""
        ...

    async def takeoff(self, altitude_rel_m: float) -> None:
        """Command a takeoff to ``altitude_rel_m`` (armed, GUIDED, landed); returns on the ack."""
        ...

    async def send_setpoint(self, setpoint: Setpoint, *, valid_for_s: float | None = None) -> None:
        """Send one setpoint, valid for ``valid_for_s`` seconds from now.

        Velocity/position setpoints cost no round trip, a goto one ack.
        ``valid_for_s`` (s, > 0; ``None``: the adapter's default, 0.3 s) is the setpoint's
        expiry: unless a newer setpoint arrives first, the adapter's deadman (its own thread, not
        the event loop) zeroes the streamed setpoint and stops the stream (BRAKE) when it lapses,
        whatever the link, the loop or the caller do. A goto is not streamed (the autopilot holds
        its target, as after a kill): it ends the stream and nothing is left to expire. After an
        expiry setpoints are refused (``VehicleRefused``, ``SETPOINT_EXPIRED``) until
        ``set_guided()`` is called again.
        """
        ...

    def expire_setpoint(self) -> None:
        """End the streamed setpoint now: the deadman's zero-and-stop, with no liveness gate.

        Returns at once (the stop runs on the deadman thread); a no-op when nothing streams.
        """
        ...

    async def hold(self) -> None:
        """Stop and hold position (ArduCopter BRAKE/LOITER); zeroes any streamed setpoint."""
        ...

    async def land(self) -> None:
        """Land at the current position."""
        ...

    async def rtl(self) -> None:
        """Return to launch."""
        ...

    def emergency_hold_sync(self) -> None:
        """Zero the streamed setpoint and command hold, from any thread, without the event loop.

        Used by the loop-stall watchdog thread; must not touch asyncio objects.
        """
        ...

    async def close(self) -> None:
        """Stop streaming and release the link."""
        ...
