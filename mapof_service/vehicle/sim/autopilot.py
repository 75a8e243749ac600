"""The simulated ArduCopter's flight logic: modes, arming rules, GUIDED targets, RTL, LAND.

No sockets and no clocks here: :class:`SimulatedAutopilot` advances by explicit time steps and
answers decoded commands with MAVLink result codes, so the wire side
(:mod:`mapof_service.vehicle.sim.simulator`) only translates messages. Motion comes from the pure
:mod:`mapof_service.core.copter` model.

Positions inside the autopilot are what its *estimate* says (true position + GPS error + any
injected glitch), in the simulator's east/north/up frame; the controller flies the estimate, so a
GPS glitch physically moves the vehicle, as on a real copter.
"""

from __future__ import annotations

import collections
import enum
import math
import random
from dataclasses import dataclass, replace
from typing import Literal

from mapof_service.core.copter import (
    CopterLimits,
    CopterState,
    GustState,
    MotionCommand,
    step,
    step_gust,
    step_position_error,
)
from mapof_service.vehicle.ekf_status import (
    EKF_ATTITUDE,
    EKF_CONST_POS_MODE,
    EKF_GPS_GLITCHING,
    EKF_POS_HORIZ_ABS,
    EKF_POS_HORIZ_REL,
    EKF_POS_VERT_ABS,
    EKF_PRED_POS_HORIZ_ABS,
    EKF_PRED_POS_HORIZ_REL,
    EKF_VELOCITY_HORIZ,
    EKF_VELOCITY_VERT,
)
from mapof_service.vehicle.sim.config import SimulatorConfig
from mapof_service.vehicle.sim.params import ParamStore

# MAV_RESULT values.
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4

# MAV_SEVERITY values used in STATUSTEXT.
SEVERITY_CRITICAL = 2
SEVERITY_WARNING = 4
SEVERITY_NOTICE = 5
SEVERITY_INFO = 6

ARM_FORCE_MAGIC = 21196.0
"""param2 of COMPONENT_ARM_DISARM that skips checks (MAVSDK's ``arm_force``/``kill``)."""

LAND_DETECT_S = 1.0
"""Seconds on the ground, not climbing, before the land detector reports landed (ArduCopter)."""

DEAD_RECKON_DECLARE_S = 1.0
"""GPS silence after which the EKF has no position any more (EKF3 ``deadReckonDeclare_ms``)."""
EKF_CHECK_PERIOD_S = 0.1
"""ArduCopter's ``ekf_check`` runs at 10 Hz."""
EKF_CHECK_ITERATIONS_MAX = 10
"""Failed checks in a row before the EKF failsafe (1 s, ArduCopter ``ekf_check.cpp``)."""
#: Modes that need a position (``requires_GPS()``): the EKF failsafe acts only in these.
GPS_MODES_NAMES = ("GUIDED", "LOITER", "RTL", "AUTO", "POSHOLD", "BRAKE", "SMART_RTL")


class CopterMode(enum.IntEnum):
    """ArduCopter flight mode numbers (HEARTBEAT ``custom_mode``)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    FLIP = 14
    AUTOTUNE = 15
    POSHOLD = 16
    BRAKE = 17
    THROW = 18
    AVOID_ADSB = 19
    GUIDED_NOGPS = 20
    SMART_RTL = 21
    FLOWHOLD = 22
    FOLLOW = 23
    ZIGZAG = 24
    SYSTEMID = 25
    AUTOROTATE = 26
    AUTO_RTL = 27
    TURTLE = 28


#: ArduCopter refuses to arm in these modes (``allows_arming() == false``).
NO_ARM_MODES: frozenset[CopterMode] = frozenset(
    {CopterMode.AUTO, CopterMode.RTL, CopterMode.LAND, CopterMode.BRAKE, CopterMode.SMART_RTL}
)

#: Modes the simulator flies. RTL-like ones are RTL; AUTO (no missions here), STABILIZE, ALT_HOLD
#: and POSHOLD hold position like LOITER (centred sticks).
SUPPORTED_MODES: frozenset[CopterMode] = frozenset(
    {
        CopterMode.STABILIZE,
        CopterMode.ALT_HOLD,
        CopterMode.AUTO,
        CopterMode.GUIDED,
        CopterMode.LOITER,
        CopterMode.RTL,
        CopterMode.LAND,
        CopterMode.POSHOLD,
        CopterMode.BRAKE,
        CopterMode.SMART_RTL,
    }
)

#: Modes that need a position estimate to be entered (GUIDED is accepted before, arming waits).
POSITION_MODES: frozenset[CopterMode] = frozenset(
    {
        CopterMode.AUTO,
        CopterMode.LOITER,
        CopterMode.RTL,
        CopterMode.POSHOLD,
        CopterMode.BRAKE,
        CopterMode.SMART_RTL,
    }
)


def parse_mode(mode: str | int) -> CopterMode:
    """An ArduCopter mode from its name (case-insensitive) or number; ValueError names the input."""
    if isinstance(mode, int):
        try:
            return CopterMode(mode)
        except ValueError:
            raise ValueError(f"unknown ArduCopter mode number {mode!r}") from None
    try:
        return CopterMode[mode.strip().upper()]
    except KeyError:
        raise ValueError(f"unknown ArduCopter mode name {mode!r}") from None


@dataclass(frozen=True, slots=True)
class GuidedTarget:
    """The current GUIDED target, in the simulator frame (east/north/up metres, m/s)."""

    kind: Literal["position", "velocity", "position_velocity"]
    """What is followed; velocity parts time out after GUID_TIMEOUT, positions never."""
    east_m: float = math.nan
    north_m: float = math.nan
    up_m: float = math.nan
    """Target height above ground, m (``nan`` = keep the current one)."""
    velocity_east_m_s: float = 0.0
    velocity_north_m_s: float = 0.0
    velocity_up_m_s: float = 0.0
    heading_deg: float | None = None
    """Commanded heading, deg (``None`` = keep)."""
    updated_s: float = 0.0
    """Simulation time the target was last set, s."""


@dataclass(frozen=True, slots=True)
class SimEvent:
    """One entry of the autopilot's own log, stamped with its tick count and simulation time.

    ``kind``: ``"setpoint"`` (a GUIDED target received: ``target`` kind, ``accepted``, NED
    velocity ``vn``/``ve``/``vd`` m/s and the ``east``/``north``/``up`` target m) or ``"mode"``
    (``mode`` entered, ``previous`` mode, ``source``: command / forced / failsafe / reboot).
    """

    tick: int
    """Simulation steps done when it happened (``1 / rate_hz`` s each)."""
    time_s: float
    """Simulation time, s."""
    kind: str
    data: dict[str, float | str | bool]

    @property
    def is_zero_velocity(self) -> bool:
        """A velocity setpoint of (0, 0, 0): a stop."""
        return (
            self.kind == "setpoint"
            and self.data.get("target") == "velocity"
            and all(abs(float(self.data.get(k, 1.0))) < 1e-6 for k in ("vn", "ve", "vd"))
        )


#: How many events the autopilot keeps (about 10 min of 20 Hz setpoints).
EVENT_LOG_LENGTH = 12_000


@dataclass(slots=True)
class Home:
    """Home and EKF origin in the simulator frame (east/north metres, ground altitude AMSL)."""

    east_m: float
    north_m: float
    alt_amsl_m: float


class SimulatedAutopilot:
    """ArduCopter-like flight controller state machine for one simulated copter."""

    def __init__(self, config: SimulatorConfig) -> None:
        self.config = config
        self.params = ParamStore(
            config.param_generation,
            {
                "system_id": config.system_id,
                "speed_m_s": config.speed_limit_m_s,
                "accel_m_s2": config.accel_limit_m_s2,
                # The FCU's PSC_JERK_XY; the model shapes with it only when calibrated (not None).
                "jerk_m_s3": config.jerk_limit_m_s3 or 5.0,
            },
        )
        self.time_s = 0.0
        self.state = CopterState(
            east_m=config.start_east_m,
            north_m=config.start_north_m,
            heading_deg=config.start_heading_deg,
        )
        self.mode = CopterMode.STABILIZE
        self.armed = False
        self.landed = True
        self.ready = False
        """Armable: the position estimate is good enough for GUIDED arming (``ready_after_s``)."""
        self.has_position = False
        """The EKF origin and home are set, positions are reported (``position_after_s``)."""
        self.prearm_reported = False
        """SYS_STATUS reports the pre-arm checks passed (``armable_after_s``): MAVSDK's
        ``is_armable``, possibly before GUIDED arming is really possible (``ready``)."""
        self.home: Home | None = None
        self.origin: Home | None = None
        self.home_changed = False
        """Set when home moves; the wire side sends HOME_POSITION and clears it."""
        self.guided: GuidedTarget | None = None
        self.takeoff_up_m: float | None = None
        self.speed_override_m_s: float | None = None
        self.battery_percent = config.battery_start_percent
        self.consumed_mah = 0.0
        self.statustexts: list[tuple[int, str]] = []
        """STATUSTEXTs to send (severity, text); the wire side drains it."""
        self.counters: dict[str, int] = {}
        self.tick = 0
        """Simulation steps done."""
        self.events: collections.deque[SimEvent] = collections.deque(maxlen=EVENT_LOG_LENGTH)
        """The autopilot's own log: received setpoints and mode changes (see ``SimEvent``)."""
        self._rng = random.Random(config.seed)
        self._gust = GustState()
        self._gps_error = (0.0, 0.0)
        self._glitch = (0.0, 0.0)
        self._glitch_until_s = -math.inf
        self._hold: tuple[float, float] | None = None
        self._stop_in_guided = False
        """The current stop is a GUIDED velocity timeout's (zero velocity), not BRAKE's."""
        self._hold_up_m = 0.0
        self._rtl_phase: Literal["climb", "return", "loiter", "land"] = "climb"
        self._rtl_alt_m = 0.0
        self._phase_started_s = 0.0
        self._landed_since_s = 0.0
        self._last_motion = MotionCommand()
        self._last_gcs_heartbeat_s: float | None = None
        self._ground_since_s: float | None = None
        self._gcs_failsafe = False
        self._battery_failsafe = False
        self._boot_s = 0.0
        self._gps_lost_since_s: float | None = None
        self._gps_back_s = -math.inf
        self._ekf_fail_count = 0
        self._ekf_bad = False
        self._ekf_failsafe = False
        self._ekf_check_s = 0.0

    # ----------------------------------------------------------------- derived quantities
    def count(self, name: str) -> None:
        """Increment the named event counter."""
        self.counters[name] = self.counters.get(name, 0) + 1

    def log_event(self, kind: str, **data: float | str | bool) -> None:
        """Append a ``SimEvent`` stamped with the current tick and time."""
        self.events.append(SimEvent(self.tick, self.time_s, kind, data))

    def say(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT."""
        self.statustexts.append((severity, text[:50]))

    @property
    def estimate_offset_m(self) -> tuple[float, float]:
        """Estimate minus truth, m (east, north): GPS error plus any active glitch."""
        glitch = self._glitch if self.time_s < self._glitch_until_s else (0.0, 0.0)
        return self._gps_error[0] + glitch[0], self._gps_error[1] + glitch[1]

    @property
    def estimate(self) -> CopterState:
        """What the autopilot believes its state is (the true state shifted by the GPS error)."""
        offset_east, offset_north = self.estimate_offset_m
        return replace(
            self.state,
            east_m=self.state.east_m + offset_east,
            north_m=self.state.north_m + offset_north,
        )

    @property
    def glitch_active(self) -> bool:
        """A GPS glitch is being injected now."""
        return self.time_s < self._glitch_until_s

    @property
    def gust(self) -> GustState:
        """The current wind gust."""
        return self._gust

    def limits(self) -> CopterLimits:
        """Controller limits from the current parameters."""
        return CopterLimits(
            speed_limit_m_s=self.params.value("speed_m_s"),
            accel_limit_m_s2=self.params.value("accel_m_s2"),
            climb_rate_m_s=self.params.value("climb_rate_m_s"),
            descent_rate_m_s=self.params.value("descent_rate_m_s"),
            jerk_limit_m_s3=(
                self.params.value("jerk_m_s3") if self.config.jerk_limit_m_s3 is not None else None
            ),
        )

    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE: 1 on ground, 2 in air, 3 taking off, 4 landing."""
        if self.landed:
            return 1
        if self.takeoff_up_m is not None:
            return 3
        if self.mode == CopterMode.LAND or (
            self.mode in (CopterMode.RTL, CopterMode.SMART_RTL) and self._rtl_phase == "land"
        ):
            return 4
        return 2

    # ----------------------------------------------------------------- failsafes
    def note_gcs_heartbeat(self) -> None:
        """A HEARTBEAT from the GCS system id (``SYSID_MYGCS`` / ``MAV_GCS_SYSID``) arrived."""
        self._last_gcs_heartbeat_s = self.time_s
        if self._gcs_failsafe:
            self._gcs_failsafe = False
            self.say(SEVERITY_INFO, "GCS Failsafe Cleared")

    def _ekf_check(self) -> None:
        """ArduCopter's ``ekf_check`` (10 Hz): 10 failed checks in a row → EKF failsafe."""
        if not self.gps_lost:
            self._gps_lost_since_s = None
        if self.time_s - self._ekf_check_s < EKF_CHECK_PERIOD_S or not self.has_position:
            return
        self._ekf_check_s = self.time_s
        if not self.ekf_position_ok:
            if self._ekf_bad:
                return
            self._ekf_fail_count += 1
            if self._ekf_fail_count >= EKF_CHECK_ITERATIONS_MAX:
                self._ekf_bad = True
                self.say(SEVERITY_CRITICAL, "EKF variance")
                self._ekf_failsafe_event()
            return
        if self._ekf_fail_count > 0:
            self._ekf_fail_count -= 1
            if self._ekf_bad and self._ekf_fail_count == 0:
                self._ekf_bad = False
                if self._ekf_failsafe:
                    self._ekf_failsafe = False
                    self.say(SEVERITY_CRITICAL, "EKF Failsafe Cleared")

    def _ekf_failsafe_event(self) -> None:
        """``failsafe_ekf_event``: LAND (FS_EKF_ACTION 1, 3) or ALT_HOLD (2) in a GPS mode."""
        if not self.armed:
            return
        self._ekf_failsafe = True
        self.count("ekf_failsafes")
        action = int(self.params.value("fs_ekf_action"))
        needs_gps = self.mode.name in GPS_MODES_NAMES
        if action == 0 or self.mode == CopterMode.LAND or (not needs_gps and action != 3):
            self.say(SEVERITY_CRITICAL, "EKF Failsafe")
            return
        target = CopterMode.ALT_HOLD if action == 2 else CopterMode.LAND
        self._enter(target, "failsafe")
        self.say(SEVERITY_CRITICAL, f"EKF Failsafe: changed to {target.name} Mode")

    def _check_failsafes(self) -> None:
        self._ekf_check()
        flying = self.armed and not self.landed
        enable = int(self.params.value("fs_gcs_enable"))
        last = self._last_gcs_heartbeat_s
        if (
            enable
            and flying
            and last is not None
            and not self._gcs_failsafe
            and self.time_s - last > self.params.value("fs_gcs_timeout_s")
        ):
            self._gcs_failsafe = True
            self.count("gcs_failsafes")
            action = CopterMode.LAND if enable == 5 or self.home is None else CopterMode.RTL
            if enable == 7:
                action = CopterMode.BRAKE
            if self.mode not in (CopterMode.LAND, action):
                self._enter(action)
            self.say(SEVERITY_CRITICAL, "GCS Failsafe")
        threshold = self.config.battery_failsafe_percent
        if (
            threshold > 0.0
            and flying
            and not self._battery_failsafe
            and self.battery_percent <= threshold
        ):
            self._battery_failsafe = True
            self.count("battery_failsafes")
            if self.mode != CopterMode.LAND:
                self._enter(CopterMode.LAND)
            self.say(SEVERITY_CRITICAL, "Battery 1 is low: failsafe LAND")

    # ----------------------------------------------------------------- fault injection
    @property
    def time_since_boot_s(self) -> float:
        """Simulation time since the last (re)boot, s."""
        return self.time_s - self._boot_s

    @property
    def gps_lost(self) -> bool:
        """The GPS reports no fix now (an injected loss)."""
        return self.time_s < self._gps_back_s

    @property
    def ekf_position_ok(self) -> bool:
        """The EKF has a position: GPS fixes arrived within ``DEAD_RECKON_DECLARE_S``."""
        since = self._gps_lost_since_s
        return not (
            self.gps_lost and since is not None and self.time_s - since > DEAD_RECKON_DECLARE_S
        )

    def lose_gps(self, duration_s: float) -> None:
        """No GPS fix for ``duration_s`` s (the EKF dead-reckons, then its failsafe acts)."""
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f"gps loss duration_s must be finite and >= 0, got {duration_s!r}")
        if not self.gps_lost:
            self._gps_lost_since_s = self.time_s
        self._gps_back_s = self.time_s + duration_s
        self.count("gps_losses")
        self.say(SEVERITY_WARNING, "GPS 1: no fix")

    def reboot(self, *, airborne: bool) -> None:
        """The FCU restarts: boot mode STABILIZE, targets and failsafes gone, readiness again.

        ``airborne``: still flying and armed (hovering, sticks centred); else disarmed on the
        ground where it was.
        """
        self.count("reboots")
        self.log_event(
            "mode", mode=CopterMode.STABILIZE.name, previous=self.mode.name, source="reboot"
        )
        self.mode = CopterMode.STABILIZE
        self.guided = None
        self.takeoff_up_m = None
        self.speed_override_m_s = None
        self._hold = None
        self._hold_up_m = self.state.up_m
        self._gcs_failsafe = self._battery_failsafe = False
        self._last_gcs_heartbeat_s = None
        self._ekf_fail_count, self._ekf_bad, self._ekf_failsafe = 0, False, False
        self._boot_s = self.time_s
        self.ready = False
        self.prearm_reported = False
        self.has_position = False
        if not airborne:
            self.armed = False
            self.landed = True
            self.state = replace(
                self.state,
                up_m=0.0,
                velocity_east_m_s=0.0,
                velocity_north_m_s=0.0,
                velocity_up_m_s=0.0,
            )
        else:
            self.armed = True
            self.landed = False

    def gps_glitch(self, offset_east_m: float, offset_north_m: float, duration_s: float) -> None:
        """Shift the position estimate by the offset for ``duration_s`` seconds."""
        for name, value in (
            ("offset_east_m", offset_east_m),
            ("offset_north_m", offset_north_m),
            ("duration_s", duration_s),
        ):
            if not math.isfinite(value):
                raise ValueError(f"gps_glitch {name} must be finite, got {value!r}")
        if duration_s < 0:
            raise ValueError(f"gps_glitch duration_s must be >= 0, got {duration_s!r}")
        self._glitch = (offset_east_m, offset_north_m)
        self._glitch_until_s = self.time_s + duration_s
        self.count("gps_glitches")

    # ----------------------------------------------------------------- modes
    def set_mode(
        self, mode: CopterMode, *, reason: str | None = None, source: str = "command"
    ) -> int:
        """Enter ``mode`` if ArduCopter would; returns a MAV_RESULT."""
        if mode not in SUPPORTED_MODES:
            self.say(SEVERITY_WARNING, f"Flight mode change failed: {mode.name} not simulated")
            return MAV_RESULT_FAILED
        if mode in POSITION_MODES and not self.has_position:
            self.say(SEVERITY_WARNING, "Flight mode change failed")
            return MAV_RESULT_FAILED
        if mode.name in GPS_MODES_NAMES and self.has_position and not self.ekf_position_ok:
            self.say(SEVERITY_WARNING, f"Flight mode change failed: {mode.name} needs position")
            return MAV_RESULT_FAILED
        if mode == self.mode:
            return MAV_RESULT_ACCEPTED
        self._enter(mode, source)
        if reason:
            self.say(SEVERITY_CRITICAL, reason)
        return MAV_RESULT_ACCEPTED

    def _enter(self, mode: CopterMode, source: str = "failsafe") -> None:
        estimate = self.estimate
        self.log_event("mode", mode=mode.name, previous=self.mode.name, source=source)
        self.mode = mode
        self._hold = None
        self._stop_in_guided = False
        self._hold_up_m = estimate.up_m
        self.speed_override_m_s = None
        self.guided = None
        self.takeoff_up_m = None
        self._phase_started_s = self.time_s
        if mode in (CopterMode.RTL, CopterMode.SMART_RTL):
            self._rtl_phase = "climb"
            self._rtl_alt_m = max(estimate.up_m, self.params.value("rtl_alt_m"))
        self.count(f"mode_{mode.name}")

    # ----------------------------------------------------------------- arming
    def arm(self, force: bool) -> int:
        """COMPONENT_ARM_DISARM(1); returns a MAV_RESULT (with a STATUSTEXT on refusal)."""
        if self.armed:
            return MAV_RESULT_ACCEPTED
        if self.mode in NO_ARM_MODES:
            self.say(SEVERITY_CRITICAL, "Arm: Mode not armable")
            return MAV_RESULT_FAILED
        if not force and not self.ready:
            self.say(SEVERITY_CRITICAL, "PreArm: Need Position Estimate")
            return MAV_RESULT_FAILED
        if not self.landed:
            self.say(SEVERITY_CRITICAL, "Arm: vehicle not on the ground")
            return MAV_RESULT_FAILED
        self.armed = True
        self._landed_since_s = self.time_s
        self.say(SEVERITY_INFO, "Arming motors")
        self.count("arms")
        return MAV_RESULT_ACCEPTED

    def disarm(self, force: bool) -> int:
        """COMPONENT_ARM_DISARM(0); in the air only with the force magic (then it falls)."""
        if not self.armed:
            return MAV_RESULT_ACCEPTED
        if not self.landed and not force:
            self.say(SEVERITY_CRITICAL, "Disarm: not landed")
            return MAV_RESULT_FAILED
        self._disarm("Disarming motors")
        return MAV_RESULT_ACCEPTED

    def _disarm(self, text: str) -> None:
        self.armed = False
        self.takeoff_up_m = None
        self.guided = None
        self.say(SEVERITY_INFO, text)
        self.count("disarms")

    # ----------------------------------------------------------------- GUIDED
    def takeoff(self, up_m: float) -> int:
        """NAV_TAKEOFF: only armed, in GUIDED and landed; climbs to ``up_m`` above home."""
        if not (math.isfinite(up_m) and up_m > 0.0):
            self.say(SEVERITY_WARNING, f"Takeoff: bad altitude {up_m!r}")
            return MAV_RESULT_FAILED
        if self.mode != CopterMode.GUIDED or not self.armed or not self.landed:
            self.say(SEVERITY_WARNING, "Takeoff: need armed, GUIDED and landed")
            return MAV_RESULT_FAILED
        estimate = self.estimate
        self.takeoff_up_m = up_m
        self.landed = False
        self.guided = GuidedTarget(
            kind="position",
            east_m=estimate.east_m,
            north_m=estimate.north_m,
            up_m=up_m,
            updated_s=self.time_s,
        )
        self.count("takeoffs")
        return MAV_RESULT_ACCEPTED

    def set_guided_target(self, target: GuidedTarget) -> bool:
        """Follow ``target`` if in GUIDED (else it is ignored and counted, like ArduCopter)."""
        accepted = self.mode == CopterMode.GUIDED
        self.log_event(
            "setpoint",
            target=target.kind,
            accepted=accepted,
            vn=target.velocity_north_m_s,
            ve=target.velocity_east_m_s,
            vd=-target.velocity_up_m_s,
            east=target.east_m,
            north=target.north_m,
            up=target.up_m,
        )
        if not accepted:
            self.count("setpoints_ignored_not_guided")
            return False
        # Like ArduCopter's GUIDED, any new target ends the takeoff sub-mode (its own height
        # or climb rate applies from now on).
        self.takeoff_up_m = None
        self.guided = replace(target, updated_s=self.time_s)
        self.count("setpoints_accepted")
        return True

    def set_speed(self, speed_m_s: float) -> int:
        """DO_CHANGE_SPEED: horizontal speed for the current mode (not the parameter)."""
        if not (math.isfinite(speed_m_s) and speed_m_s > 0.0):
            return MAV_RESULT_FAILED
        self.speed_override_m_s = speed_m_s
        return MAV_RESULT_ACCEPTED

    def set_heading(self, heading_deg: float) -> int:
        """CONDITION_YAW in GUIDED: turn to ``heading_deg``."""
        if self.mode != CopterMode.GUIDED or not math.isfinite(heading_deg):
            return MAV_RESULT_FAILED
        current = self.guided or GuidedTarget(
            kind="position",
            east_m=self.estimate.east_m,
            north_m=self.estimate.north_m,
            up_m=self.estimate.up_m,
        )
        self.guided = replace(current, heading_deg=heading_deg % 360.0)
        return MAV_RESULT_ACCEPTED

    # ----------------------------------------------------------------- home
    def set_home_here(self) -> None:
        """Home (and, the first time, the EKF origin) at the current estimated position."""
        estimate = self.estimate
        self.home = Home(estimate.east_m, estimate.north_m, self.config.home_alt_amsl_m)
        self.home_changed = True

    def _acquire_position(self) -> None:
        self.has_position = True
        if self.config.home_at_start:
            estimate = self.estimate
            self.origin = Home(estimate.east_m, estimate.north_m, self.config.home_alt_amsl_m)
        else:
            self.origin = Home(0.0, 0.0, self.config.home_alt_amsl_m)
        self.home = replace(self.origin)
        self.home_changed = True
        self.say(SEVERITY_INFO, "EKF3 IMU0 origin set")

    def _become_ready(self) -> None:
        self.ready = True
        self.prearm_reported = True
        self.say(SEVERITY_INFO, "EKF3 IMU0 is using GPS")

    @property
    def ekf_status_flags(self) -> int:
        """EKF_STATUS_REPORT.flags as ArduPilot's EKF3 reports them.

        Before it uses GPS the EKF is in constant-position mode with no horizontal position;
        from ``ready_after_s`` on it has an absolute horizontal position (what ArduCopter's
        ``position_ok()`` needs for arming in GUIDED). A GPS glitch sets the glitching bit.
        """
        flags = EKF_ATTITUDE | EKF_VELOCITY_VERT | EKF_POS_VERT_ABS
        if self.ready and self.ekf_position_ok:  # a GPS loss ends it after dead reckoning
            flags |= (
                EKF_VELOCITY_HORIZ
                | EKF_POS_HORIZ_REL
                | EKF_POS_HORIZ_ABS
                | EKF_PRED_POS_HORIZ_REL
                | EKF_PRED_POS_HORIZ_ABS
            )
        else:
            flags |= EKF_CONST_POS_MODE
        if self.glitch_active:
            flags |= EKF_GPS_GLITCHING
        return flags

    # ----------------------------------------------------------------- stepping
    def step(self, dt_s: float) -> None:
        """Advance the whole vehicle by ``dt_s`` seconds."""
        self.tick += 1
        self.time_s += dt_s
        if not self.has_position and self.time_since_boot_s >= self.config.position_time_s:
            self._acquire_position()
        if not self.prearm_reported and self.time_since_boot_s >= self.config.armable_time_s:
            self.prearm_reported = True
        if not self.ready and self.time_since_boot_s >= self.config.ready_after_s:
            self._become_ready()
        self._step_environment(dt_s)

        estimate = self.estimate
        command = self._motion_command(estimate)
        self._last_motion = command
        limits = self.limits()
        new_estimate = step(
            estimate,
            command,
            dt_s,
            limits,
            disturbance_east_m_s=self._gust.east_m_s if not self.landed else 0.0,
            disturbance_north_m_s=self._gust.north_m_s if not self.landed else 0.0,
        )
        offset_east, offset_north = self.estimate_offset_m
        self.state = replace(
            new_estimate,
            east_m=new_estimate.east_m - offset_east,
            north_m=new_estimate.north_m - offset_north,
        )
        self._after_motion(new_estimate, dt_s)
        self._check_failsafes()

    def _step_environment(self, dt_s: float) -> None:
        config = self.config
        if config.wind_gust_m_s > 0.0:
            self._gust = step_gust(
                self._gust,
                self._rng.gauss(0.0, 1.0),
                self._rng.gauss(0.0, 1.0),
                dt_s,
                config.wind_gust_m_s,
            )
        if config.gps_cep_m > 0.0:
            if self.time_s <= dt_s * 1.5:
                # Start from the stationary distribution, not from a perfect fix.
                sigma = config.gps_cep_m / math.sqrt(2.0 * math.log(2.0))
                self._gps_error = (self._rng.gauss(0.0, sigma), self._rng.gauss(0.0, sigma))
            self._gps_error = step_position_error(
                self._gps_error[0],
                self._gps_error[1],
                self._rng.gauss(0.0, 1.0),
                self._rng.gauss(0.0, 1.0),
                dt_s,
                config.gps_cep_m,
            )
        if self.armed and config.battery_drain_percent_per_min > 0.0:
            self.battery_percent = max(
                0.0, self.battery_percent - config.battery_drain_percent_per_min * dt_s / 60.0
            )
            self.consumed_mah += self.current_a * dt_s / 3.6

    @property
    def current_a(self) -> float:
        """Battery current, A (a plausible figure for a 2 kg quad: 15 A hover, 1 A idle)."""
        if not self.armed:
            return 0.5
        return 1.0 if self.landed else 15.0 + 2.0 * self.state.horizontal_speed_m_s

    @property
    def voltage_v(self) -> float:
        """Battery voltage, V (a 4S pack: 16.8 V full to 13.2 V empty, linear in charge)."""
        return 13.2 + 3.6 * self.battery_percent / 100.0

    def _hold_command(self, estimate: CopterState, up_m: float) -> MotionCommand:
        """Brake to a stop, then hold where it stopped, at ``up_m``.

        After a GUIDED velocity timeout the stop is GUIDED's own (a zero velocity target shaped
        with WPNAV_ACCEL, ``ModeGuided::velaccel_control_run``), elsewhere BRAKE's.
        """
        if self._hold is None:
            if estimate.horizontal_speed_m_s > 0.05 or (
                abs(estimate.accel_east_m_s2) + abs(estimate.accel_north_m_s2) > 0.05
            ):
                if self._stop_in_guided:
                    return MotionCommand(horizontal="velocity", vertical="altitude", up_m=up_m)
                return MotionCommand(horizontal="brake", vertical="altitude", up_m=up_m)
            self._hold = (estimate.east_m, estimate.north_m)
        return MotionCommand(
            horizontal="position",
            vertical="altitude",
            east_m=self._hold[0],
            north_m=self._hold[1],
            up_m=up_m,
        )

    def _land_rate_m_s(self, estimate: CopterState) -> float:
        if estimate.up_m > self.params.value("land_alt_low_m"):
            return self.params.value("descent_rate_m_s")
        return self.params.value("land_speed_m_s")

    def _motion_command(self, estimate: CopterState) -> MotionCommand:
        if not self.armed:
            return MotionCommand(vertical="fall" if estimate.up_m > 0.0 else "ground")
        if self.landed:
            return MotionCommand(vertical="ground")
        mode = self.mode
        if mode == CopterMode.GUIDED:
            return self._guided_command(estimate)
        if mode == CopterMode.LAND:
            hold = self._hold_command(estimate, estimate.up_m)
            return replace(
                hold, vertical="climb_rate", velocity_up_m_s=-self._land_rate_m_s(estimate)
            )
        if mode in (CopterMode.RTL, CopterMode.SMART_RTL):
            return self._rtl_command(estimate)
        return self._hold_command(estimate, self._hold_up_m)

    def _guided_command(self, estimate: CopterState) -> MotionCommand:
        target = self.guided
        speed = self.speed_override_m_s
        if target is None:
            return self._hold_command(estimate, self._hold_up_m)
        up_m = target.up_m if math.isfinite(target.up_m) else self._hold_up_m
        if target.kind != "position":
            timeout_s = self.params.value("guided_timeout_s")
            if self.time_s - target.updated_s > timeout_s:
                self.count("guided_velocity_timeouts")
                if target.kind == "velocity":
                    self._hold = None
                    self._hold_up_m = estimate.up_m
                    self.guided = None
                    self._stop_in_guided = True
                    return self._hold_command(estimate, self._hold_up_m)
                target = replace(
                    target,
                    kind="position",
                    velocity_east_m_s=0.0,
                    velocity_north_m_s=0.0,
                    velocity_up_m_s=0.0,
                )
                self.guided = target
        if target.kind == "velocity":
            self._hold_up_m = estimate.up_m
            return MotionCommand(
                horizontal="velocity",
                vertical="climb_rate",
                velocity_east_m_s=target.velocity_east_m_s,
                velocity_north_m_s=target.velocity_north_m_s,
                velocity_up_m_s=target.velocity_up_m_s,
                heading_deg=target.heading_deg,
                speed_limit_m_s=speed,
            )
        self._hold_up_m = up_m
        return MotionCommand(
            horizontal="position" if target.kind == "position" else "position_velocity",
            vertical="altitude",
            east_m=target.east_m,
            north_m=target.north_m,
            up_m=up_m,
            velocity_east_m_s=target.velocity_east_m_s,
            velocity_north_m_s=target.velocity_north_m_s,
            heading_deg=target.heading_deg,
            speed_limit_m_s=speed,
        )

    def _rtl_command(self, estimate: CopterState) -> MotionCommand:
        home = self.home or Home(estimate.east_m, estimate.north_m, self.config.home_alt_amsl_m)
        speed = self.speed_override_m_s or self.params.value("rtl_speed_m_s") or None
        if self._rtl_phase == "climb":
            if estimate.up_m >= self._rtl_alt_m - 0.2:
                self._rtl_phase = "return"
                self._phase_started_s = self.time_s
            else:
                return self._hold_command(estimate, self._rtl_alt_m)
        if self._rtl_phase == "return":
            distance = math.hypot(home.east_m - estimate.east_m, home.north_m - estimate.north_m)
            if distance < 0.3 and estimate.horizontal_speed_m_s < 0.3:
                self._rtl_phase = "loiter"
                self._phase_started_s = self.time_s
            return MotionCommand(
                horizontal="position",
                vertical="altitude",
                east_m=home.east_m,
                north_m=home.north_m,
                up_m=self._rtl_alt_m,
                speed_limit_m_s=speed,
            )
        if self._rtl_phase == "loiter" and (
            self.time_s - self._phase_started_s >= self.params.value("rtl_loiter_time_s")
        ):
            self._rtl_phase = "land"
            self.say(SEVERITY_INFO, "RTL: landing")
        command = MotionCommand(
            horizontal="position",
            vertical="altitude",
            east_m=home.east_m,
            north_m=home.north_m,
            up_m=self._rtl_alt_m,
        )
        if self._rtl_phase == "land":
            command = replace(
                command, vertical="climb_rate", velocity_up_m_s=-self._land_rate_m_s(estimate)
            )
        return command

    def _after_motion(self, estimate: CopterState, dt_s: float) -> None:
        del dt_s
        if self.takeoff_up_m is not None and estimate.up_m >= self.takeoff_up_m - 0.1:
            self.takeoff_up_m = None
            self.count("takeoffs_complete")
        # ArduCopter's land detector: on the ground, not climbing, for LAND_DETECT_S.
        on_ground = estimate.up_m <= 0.0 and estimate.velocity_up_m_s <= 0.0
        if not on_ground or self.landed or self.takeoff_up_m is not None:
            self._ground_since_s = None
        elif self._ground_since_s is None:
            self._ground_since_s = self.time_s
        elif self.time_s - self._ground_since_s >= LAND_DETECT_S:
            self._ground_since_s = None
            self.landed = True
            self._landed_since_s = self.time_s
            self.guided = None
            self.count("touchdowns")
        if not self.armed or not self.landed:
            return
        if self.mode in (CopterMode.LAND, CopterMode.RTL, CopterMode.SMART_RTL):
            self._disarm("Land complete: disarming")
            return
        delay_s = self.params.value("disarm_delay_s")
        if delay_s > 0.0 and self.time_s - self._landed_since_s >= delay_s:
            self._disarm("Auto disarm: landed for DISARM_DELAY")
