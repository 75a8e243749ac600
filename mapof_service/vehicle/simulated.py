"""An in-process simulated ArduCopter-like ``Vehicle``: the paper's second-order model plus modes.

Horizontal motion follows eqs. (9)-(10), ``m ξ'' = F − k_d ξ'``, stepped on its own thread at
``step_hz`` with ``mapof_service.core.dynamics.second_order_step``. The autopilot's controllers are
modelled by the force they apply:

- GUIDED velocity target ``v``: ``F = k_d · v`` (steady state = the commanded velocity). A target
  older than ``GUID_TIMEOUT`` (set by ``configure_autopilot``) is dropped and the copter stops, as
  ArduCopter does.
- GUIDED position/goto target, BRAKE/LOITER hold, RTL: ``F = k_d · clip(k_p · (target − ξ), v_wp)``
  with ``v_wp`` the autopilot's speed parameter (``WP_SPD``).
- Vertical motion is kinematic at ``climb_rate_m_s``; LAND descends and disarms on the ground.

Fault injection for tests: ``set_link_alive(False)`` (telemetry freezes, commands raise
``LinkLost``), ``pilot_set_mode(mode)`` (a pilot or autopilot failsafe changes the mode),
``refuse(action)`` (the next call of that action is denied), ``stall_next_setpoint(seconds)``
(``send_setpoint`` blocks the calling thread, i.e. starves the event loop), ``set_battery(...)``,
``block_arming(reason)`` (the autopilot cannot arm, e.g. no EKF position: ``arm_blocker``).

The setpoint deadman has the MAVSDK adapter's semantics, checked on the physics thread (never the
event loop): a setpoint not followed by a newer one within its ``valid_for_s`` is zeroed and the
vehicle BRAKEs (if the link is up; a cut link leaves it to ``GUID_TIMEOUT``; a mode other than
GUIDED, a pilot's or the autopilot's, is left alone), counted in ``Telemetry.setpoint_expiries``;
setpoints are then refused until ``set_guided()``. ``emergency_hold_sync`` BRAKEs from GUIDED only.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from dataclasses import dataclass

from mapof_service.core.dynamics import second_order_step
from mapof_service.core.frames import LocalFrame
from mapof_service.vehicle.deadman import DEFAULT_SETPOINT_VALID_FOR_S, check_valid_for_s
from mapof_service.vehicle.protocol import (
    NO_ARM_MODES,
    FlightMode,
    GotoSetpoint,
    LinkLost,
    MotionLimits,
    PositionSetpoint,
    Setpoint,
    Telemetry,
    VehicleError,
    VehicleRefused,
    VelocitySetpoint,
)

_HOLD_MODES = frozenset({FlightMode.BRAKE, FlightMode.LOITER, FlightMode.POSHOLD})


@dataclass(slots=True)
class SimulatedPhysics:
    """Parameters of the simulated copter."""

    mass_kg: float = 0.619
    k_d: float = 3.0
    position_gain_1_s: float = 1.0
    climb_rate_m_s: float = 2.0
    step_hz: float = 100.0
    battery_drain_percent_s: float = 0.0
    default_speed_m_s: float = 5.0
    """The autopilot's position-controller speed before ``configure_autopilot`` sets it."""


class SimulatedVehicle:
    """A thread-stepped simulated copter implementing the ``Vehicle`` protocol."""

    def __init__(
        self,
        *,
        origin_lat_deg: float,
        origin_lon_deg: float,
        origin_alt_amsl_m: float,
        start_x_m: float = 0.0,
        start_y_m: float = 0.0,
        physics: SimulatedPhysics | None = None,
    ) -> None:
        self._physics = physics or SimulatedPhysics()
        self._lat0 = origin_lat_deg
        self._lon0 = origin_lon_deg
        self._alt0 = origin_alt_amsl_m
        self._frame = LocalFrame(origin_lat_deg, origin_lon_deg, origin_alt_amsl_m)
        self._home_geodetic = self._frame.to_geodetic(start_x_m, start_y_m)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # State (guarded by _lock).
        self._x = start_x_m
        self._y = start_y_m
        self._home = (start_x_m, start_y_m)
        self._vx = 0.0
        self._vy = 0.0
        self._alt = 0.0
        self._alt_target = 0.0
        self._armed = False
        self._in_air = False
        self._mode = FlightMode.STABILIZE
        self._battery = 100.0
        self._link_alive = True
        self._connected = False
        self._stamp = math.nan
        #: What telemetry reports: (x, y, alt, vx, vy, stamp); frozen while the link is cut.
        self._published = (start_x_m, start_y_m, 0.0, 0.0, 0.0, math.nan)
        self._yaw_deg = 0.0
        self._velocity_target: tuple[float, float, float] | None = None  # (vn, ve, stamp)
        self._position_target: tuple[float, float] | None = None
        self._hold_point: tuple[float, float] | None = None
        self._rtl_phase = ""
        # The deadman: monotonic deadline of the setpoint in force; the expiry latch.
        self._setpoint_deadline_s: float | None = None
        self._setpoint_expired = False
        self.setpoint_expiries = 0
        """Setpoints that expired (the deadman zeroed them and commanded BRAKE)."""
        # Autopilot parameters (configure_autopilot).
        self.params: dict[str, float] = {}
        self._speed_m_s = self._physics.default_speed_m_s
        self._guided_timeout_s = 3.0
        self._rtl_alt_m = 15.0
        # Fault injection.
        self._refusals: dict[str, str] = {}
        self._arm_blocker: str | None = None
        self._stall_s = 0.0
        #: Every action called, in order (setpoints are counted, not listed).
        self.actions: list[str] = []
        self.setpoints_sent = 0
        self.last_setpoint: Setpoint | None = None

    # ----------------------------------------------------------------- fault injection / tests
    def set_link_alive(self, alive: bool) -> None:
        """Cut or restore the FCU link (telemetry freezes and commands raise ``LinkLost``)."""
        with self._lock:
            self._link_alive = alive

    def pilot_set_mode(self, mode: FlightMode) -> None:
        """Change the mode as a pilot's RC switch or an autopilot failsafe would."""
        with self._lock:
            self._set_mode_locked(mode)

    def refuse(self, action: str, result: str = "COMMAND_DENIED") -> None:
        """Make every later call of ``action`` (e.g. ``"arm"``) fail with ``result``."""
        self._refusals[action] = result

    def block_arming(self, reason: str | None) -> None:
        """Make the autopilot unable to arm (``reason``, e.g. no EKF position) or able again."""
        with self._lock:
            self._arm_blocker = reason

    def stall_next_setpoint(self, seconds: float) -> None:
        """Make the next ``send_setpoint`` block its thread (the event loop) for ``seconds``."""
        self._stall_s = seconds

    def set_battery(self, percent: float) -> None:
        """Set the remaining battery, percent."""
        with self._lock:
            self._battery = percent

    def place_in_air(self, x_m: float, y_m: float, alt_m: float, mode: FlightMode) -> None:
        """Start airborne and armed in ``mode`` (a service restart in flight)."""
        with self._lock:
            self._x, self._y, self._alt, self._alt_target = x_m, y_m, alt_m, alt_m
            self._armed = True
            self._in_air = True
            self._set_mode_locked(mode)

    def local_state(self) -> tuple[float, float, float, float, float]:
        """(x east m, y north m, vx m/s, vy m/s, altitude m) for tests and benchmarks."""
        with self._lock:
            return (self._x, self._y, self._vx, self._vy, self._alt)

    @property
    def mode(self) -> FlightMode:
        """The current flight mode."""
        return self._mode

    # --------------------------------------------------------------------------- protocol
    async def connect(self, timeout_s: float) -> None:
        """Start the physics thread (the simulated link is up at once)."""
        self.actions.append("connect")
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="simulated-vehicle", daemon=True)
            self._thread.start()
        self._connected = True
        await asyncio.sleep(0)

    async def wait_ready(self, timeout_s: float) -> None:
        """Wait for the first physics step (position and home known)."""
        deadline = time.monotonic() + timeout_s
        while math.isnan(self._stamp):
            if time.monotonic() > deadline:
                raise VehicleError("wait_ready", "TIMEOUT", "no simulated position")
            await asyncio.sleep(0.005)

    def telemetry(self) -> Telemetry:
        """Return the latest state (frozen while the link is cut)."""
        with self._lock:
            x, y, alt, vx, vy, stamp = self._published
            mode, armed, in_air = self._mode, self._armed, self._in_air
            battery, link = self._battery, self._link_alive
            yaw = self._yaw_deg
            arm_blocker = self._arm_blocker
        lat, lon = self._frame.to_geodetic(x, y)
        home_lat, home_lon = self._home_geodetic
        return Telemetry(
            position_stamp_s=stamp,
            lat_deg=float(lat),
            lon_deg=float(lon),
            alt_amsl_m=self._alt0 + alt,
            alt_rel_m=alt,
            velocity_north_m_s=vy,
            velocity_east_m_s=vx,
            velocity_down_m_s=0.0,
            heading_deg=yaw % 360.0,
            mode=mode,
            armed=armed,
            in_air=in_air,
            battery_percent=battery,
            link_alive=link,
            home_lat_deg=home_lat,
            home_lon_deg=home_lon,
            home_alt_amsl_m=self._alt0,
            arm_blocker=arm_blocker,
            setpoint_expiries=self.setpoint_expiries,
        )

    async def configure_autopilot(
        self,
        *,
        max_speed_m_s: float,
        guided_timeout_s: float,
        rtl_altitude_m: float,
        motion_limits: MotionLimits | None = None,
    ) -> MotionLimits:
        """Store the speed, GUIDED timeout and RTL altitude as ArduPilot 4.7 parameters.

        The paper's model has no acceleration or jerk limit: ``motion_limits`` is ignored and
        the result reports none (the speed bound then uses the config's own values).
        """
        self._command("configure_autopilot")
        with self._lock:
            self._speed_m_s = max_speed_m_s
            self._guided_timeout_s = guided_timeout_s
            self._rtl_alt_m = rtl_altitude_m
            self.params.update(
                {
                    "WP_SPD": max_speed_m_s,
                    "GUID_TIMEOUT": guided_timeout_s,
                    "RTL_ALT_M": rtl_altitude_m,
                }
            )
        await asyncio.sleep(0)
        return MotionLimits()

    async def set_guided(self) -> None:
        """Switch to GUIDED (and re-allow setpoints after an expiry)."""
        self._command("set_guided")
        with self._lock:
            self._setpoint_expired = False
            self._set_mode_locked(FlightMode.GUIDED)
        await asyncio.sleep(0)

    async def arm(self) -> None:
        """Arm (refused in LAND/RTL/AUTO/BRAKE, like the MAVSDK adapter)."""
        with self._lock:
            mode = self._mode
        if mode in NO_ARM_MODES:
            self.actions.append("arm-refused")
            raise VehicleRefused("arm", "REFUSED", f"arming in {mode} is unsafe")
        with self._lock:
            blocker = self._arm_blocker
        if blocker is not None:
            self.actions.append("arm-refused")
            raise VehicleError("arm", "FAILED", f"autopilot: PreArm: {blocker}")
        self._command("arm")
        with self._lock:
            self._armed = True
        await asyncio.sleep(0)

    async def takeoff(self, altitude_rel_m: float) -> None:
        """Climb to ``altitude_rel_m`` (needs armed, GUIDED, landed)."""
        self._command("takeoff")
        with self._lock:
            if not self._armed or self._mode != FlightMode.GUIDED or self._in_air:
                raise VehicleError("takeoff", "COMMAND_DENIED", "needs armed, GUIDED and landed")
            self._alt_target = altitude_rel_m
            self._in_air = True
            self._hold_point = (self._x, self._y)
        await asyncio.sleep(0)

    async def send_setpoint(self, setpoint: Setpoint, *, valid_for_s: float | None = None) -> None:
        """Apply a GUIDED target valid for ``valid_for_s`` s (ignored outside GUIDED)."""
        valid = (
            DEFAULT_SETPOINT_VALID_FOR_S if valid_for_s is None else check_valid_for_s(valid_for_s)
        )
        if self._stall_s > 0:
            stall, self._stall_s = self._stall_s, 0.0
            time.sleep(stall)  # noqa: ASYNC251 -- deliberately blocks the loop: the stall under test
        if self._setpoint_expired:
            raise VehicleRefused("send_setpoint", "SETPOINT_EXPIRED", "set_guided() first")
        if not self._link_alive:
            raise LinkLost("send_setpoint", "NO_LINK")
        self.setpoints_sent += 1
        self.last_setpoint = setpoint
        with self._lock:
            if self._mode != FlightMode.GUIDED:
                return
            # Streamed setpoints expire; a goto target is held by the autopilot (not re-sent).
            streamed = not isinstance(setpoint, GotoSetpoint)
            self._setpoint_deadline_s = time.monotonic() + valid if streamed else None
            self._yaw_deg = setpoint.yaw_deg
            if isinstance(setpoint, VelocitySetpoint):
                self._velocity_target = (setpoint.north_m_s, setpoint.east_m_s, time.monotonic())
                self._position_target = None
            else:
                self._position_target = self._to_local(setpoint)
                self._velocity_target = None

    async def hold(self) -> None:
        """BRAKE at the current position (zeroes the streamed target)."""
        self._command("hold")
        with self._lock:
            self._set_mode_locked(FlightMode.BRAKE)
        await asyncio.sleep(0)

    async def land(self) -> None:
        """Land here."""
        self._command("land")
        with self._lock:
            self._set_mode_locked(FlightMode.LAND)
        await asyncio.sleep(0)

    async def rtl(self) -> None:
        """Return to launch at the configured RTL altitude."""
        self._command("rtl")
        with self._lock:
            self._set_mode_locked(FlightMode.RTL)
        await asyncio.sleep(0)

    def expire_setpoint(self) -> None:
        """End the setpoint in force now (the physics thread zeroes it and BRAKEs)."""
        with self._lock:
            if self._setpoint_deadline_s is not None:
                self._setpoint_deadline_s = -math.inf

    def emergency_hold_sync(self) -> None:
        """Zero the target and BRAKE, from any thread (from GUIDED only: never a pilot's mode)."""
        self.actions.append("emergency_hold_sync")
        with self._lock:
            if self._mode == FlightMode.GUIDED:
                self._set_mode_locked(FlightMode.BRAKE)

    async def close(self) -> None:
        """Stop the physics thread."""
        self.actions.append("close")
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            await asyncio.to_thread(thread.join, 1.0)
        self._connected = False

    # --------------------------------------------------------------------------- internals
    def _command(self, action: str) -> None:
        if not self._link_alive:
            self.actions.append(f"{action}-nolink")
            raise LinkLost(action, "NO_LINK")
        result = self._refusals.get(action)
        if result is not None:
            self.actions.append(f"{action}-denied")
            raise VehicleError(action, result, "injected refusal")
        self.actions.append(action)

    def _to_local(self, setpoint: PositionSetpoint | GotoSetpoint) -> tuple[float, float]:
        return self._frame.to_local(setpoint.lat_deg, setpoint.lon_deg)

    def _set_mode_locked(self, mode: FlightMode) -> None:
        self._mode = mode
        self._setpoint_deadline_s = None
        self._velocity_target = None
        self._position_target = None
        self._hold_point = (self._x, self._y)
        self._rtl_phase = "climb" if mode == FlightMode.RTL else ""
        if mode in _HOLD_MODES:
            self._alt_target = self._alt  # BRAKE/LOITER hold the altitude too (stops a takeoff)

    def _run(self) -> None:
        dt = 1.0 / self._physics.step_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += dt
            with self._lock:
                self._step(dt)
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_t = time.monotonic()

    def _toward(self, tx: float, ty: float) -> tuple[float, float]:
        # The autopilot's position controller: a speed-limited velocity toward the target.
        gain = self._physics.position_gain_1_s
        vx, vy = gain * (tx - self._x), gain * (ty - self._y)
        speed = math.hypot(vx, vy)
        if speed > self._speed_m_s:
            vx, vy = vx * self._speed_m_s / speed, vy * self._speed_m_s / speed
        return (vx, vy)

    def _expire_setpoint_locked(self, now: float) -> None:
        deadline = self._setpoint_deadline_s
        if deadline is None or now < deadline:
            return
        self._setpoint_deadline_s = None
        self._setpoint_expired = True
        self.setpoint_expiries += 1
        self.actions.append("setpoint_expired")
        # The zero and the BRAKE reach the autopilot only over a link; a mode we did not command
        # (a pilot's LOITER, the autopilot's RTL) is not ours to change.
        if self._link_alive and self._mode == FlightMode.GUIDED:
            self._set_mode_locked(FlightMode.BRAKE)

    def _step(self, dt: float) -> None:
        p = self._physics
        now = time.monotonic()
        self._expire_setpoint_locked(now)
        want_vx = want_vy = 0.0
        if self._in_air:
            if self._mode == FlightMode.GUIDED:
                if self._velocity_target is not None:
                    vn, ve, stamp = self._velocity_target
                    if now - stamp <= self._guided_timeout_s:
                        want_vx, want_vy = ve, vn
                    else:
                        self._velocity_target = None
                        self._hold_point = (self._x, self._y)
                elif self._position_target is not None:
                    want_vx, want_vy = self._toward(*self._position_target)
                elif self._hold_point is not None:
                    want_vx, want_vy = self._toward(*self._hold_point)
            elif self._mode == FlightMode.RTL:
                self._step_rtl()
                if self._rtl_phase in ("home", "land") or self._hold_point is None:
                    want_vx, want_vy = self._toward(*self._home)
                else:
                    want_vx, want_vy = self._toward(*self._hold_point)
            elif self._hold_point is not None:
                want_vx, want_vy = self._toward(*self._hold_point)
            fx, fy = p.k_d * want_vx, p.k_d * want_vy
            self._x, self._y, self._vx, self._vy = second_order_step(
                self._x,
                self._y,
                self._vx,
                self._vy,
                fx,
                fy,
                mass_kg=p.mass_kg,
                k_d=p.k_d,
                dt_s=dt,
            )
            if self._mode == FlightMode.LAND or self._rtl_phase == "land":
                self._alt_target = 0.0
            step = p.climb_rate_m_s * dt
            self._alt += max(-step, min(step, self._alt_target - self._alt))
            if self._alt <= 0.0 and self._alt_target <= 0.0:
                self._alt = 0.0
                self._in_air = False
                self._armed = False
                self._vx = self._vy = 0.0
        elif self._armed and self._mode == FlightMode.LAND:
            self._armed = False  # ArduCopter's land detector disarms a copter landed in LAND
        if self._armed:
            self._battery = max(0.0, self._battery - p.battery_drain_percent_s * dt)
        self._stamp = now
        if self._link_alive:
            self._published = (self._x, self._y, self._alt, self._vx, self._vy, now)

    def _step_rtl(self) -> None:
        if self._rtl_phase == "climb":
            self._alt_target = max(self._alt, self._rtl_alt_m)
            if self._alt >= self._alt_target - 0.05:
                self._rtl_phase = "home"
        elif (
            self._rtl_phase == "home"
            and math.hypot(self._x - self._home[0], self._y - self._home[1]) < 0.3
        ):
            self._rtl_phase = "land"
