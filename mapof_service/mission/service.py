"""The mission service: state machine, the fixed-rate MAPOF loop, failsafes, recorder, publishing.

One asyncio task group owns everything: the control loop and at most one vehicle *action* at a
time (takeoff sequence, hold, land, rtl, resume), so a slow command ack never delays a tick. The
loop takes the latest cached telemetry (never waits), runs the failsafe checks, the law and the
setpoint shaping, sends the setpoint and publishes the drone's state. A stall watchdog on its own
thread holds the vehicle if the loop stops ticking.

See docs/service.md for the states, transitions and failsafes.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
import uuid
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any, Protocol

from mapof_service.config import ServiceConfig
from mapof_service.core.frames import LocalFrame, is_valid_fix
from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.core.law import LawResult, mapof_law
from mapof_service.logs import log_event
from mapof_service.mission.monitors import LoopStats, StuckDetector, geofence_breach
from mapof_service.mission.recorder import FlightRecorder
from mapof_service.mission.shaping import ShapingLimits, shape_setpoint, zero_velocity
from mapof_service.mission.states import (
    AIRBORNE_STATES,
    COMMANDING_STATES,
    EXPECTED_MODES,
    HOLD_MODES,
    refusal_reason,
)
from mapof_service.mission.watchdog import StallWatchdog
from mapof_service.vehicle.protocol import (
    FlightMode,
    PositionSetpoint,
    Setpoint,
    Telemetry,
    Vehicle,
    VehicleError,
    VelocitySetpoint,
)
from peers.peer_table import PeerTable
from peers.wire import CommandAck, CommandVerb, MissionCommand, MissionState, UavState

_log = logging.getLogger(__name__)

S = MissionState

#: The event loop's timer granularity on Linux (epoll waits in whole milliseconds, rounded up).
#: The loop sleeps half of it less than the delay, centring the wake-up error on the schedule.
TIMER_GRANULARITY_S = 1e-3

#: Upper bound on any single vehicle action (each adapter call also has its own timeout), s.
ACTION_TIMEOUT_S = 15.0

#: After an action, the mode from before it may still show this long (heartbeats are 1 Hz), s.
MODE_CONFIRM_GRACE_S = 3.0


class StatePublisher(Protocol):
    """What the service needs from the fleet bus (``peers.bus.FleetBus`` satisfies it)."""

    def publish_state(self, state: UavState) -> None:
        """Publish this drone's state (non-blocking)."""
        ...

    @property
    def gcs_present(self) -> bool | None:
        """True while a GCS is present; ``None`` if none was ever seen."""
        ...


class ServiceHooks(Protocol):
    """The deployment's hooks (systemd notify, health file); must not block."""

    def on_ready(self) -> None:
        """Start-up is done (connected, configured, in READY or adopted in HOLDING)."""
        ...

    def on_tick(self, state: str, tick: int) -> None:
        """Called every tick (implementations rate-limit their own I/O)."""
        ...

    def on_transition(self, state: str, reason: str) -> None:
        """Called on every state transition."""
        ...

    def on_stopping(self, tick: int) -> None:
        """The service is shutting down."""
        ...


@dataclass(slots=True)
class TickRecord:
    """What one tick computed (kept for tests and the recorder)."""

    position: Vec2
    law: LawResult | None
    setpoint: Setpoint | None


class MissionService:
    """The companion-computer service for one drone.

    Usage: build it, ``attach_bus(bus)`` (the bus calls ``handle_command``), then
    ``await run(stop_event)``; ``run`` returns after the stop event is set and the final action,
    the final state and the vehicle close are done.
    """

    def __init__(
        self,
        config: ServiceConfig,
        vehicle: Vehicle,
        *,
        peer_table: PeerTable | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        hooks: ServiceHooks | None = None,
    ) -> None:
        self.config = config
        self.vehicle = vehicle
        self.peer_table = (
            peer_table
            if peer_table is not None
            else PeerTable(
                config.fleet,
                config.uav_id,
                stale_after_s=config.peer_stale_after_s,
                forget_after_s=config.peer_forget_after_s,
            )
        )
        self._clock = clock
        self._wall_clock = wall_clock
        self._hooks = hooks
        self._bus: StatePublisher | None = None
        origin = config.origin
        self.frame = LocalFrame(origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
        self.state: MissionState = S.CONNECTING
        self.reason = "starting"
        self.transitions: list[tuple[MissionState, MissionState, str]] = []
        self.goal: Vec2 | None = None
        self.altitude_m = config.flight.altitude_m
        if config.goal is not None:
            self.goal = self._point(
                config.goal.x_m, config.goal.y_m, config.goal.lat_deg, config.goal.lon_deg
            )
        self.static_obstacles: list[Obstacle] = [
            Obstacle(*self._point(o.x_m, o.y_m, o.lat_deg, o.lon_deg), o.radius_m)
            for o in config.obstacles
        ]
        control = config.control
        self.limits = ShapingLimits(
            output_mode=control.output_mode,
            max_speed_m_s=control.max_speed_m_s,
            k_d=control.k_d,
            min_approach_speed_m_s=control.min_approach_speed_m_s,
            handover_distance_m=control.handover_distance_m,
            position_lookahead_s=control.position_lookahead_s,
        )
        self.stats = LoopStats(window=max(20, int(control.rate_hz * 20)))
        self.stuck = StuckDetector(
            config.failsafe.stuck_time_s, config.failsafe.stuck_min_progress_m
        )
        self.watchdog = StallWatchdog(config.failsafe.stall_timeout_s, self._emergency_hold)
        self.recorder = (
            FlightRecorder(config.recorder.folder, config.uav_id)
            if config.recorder.enabled
            else None
        )
        self.counters: dict[str, int] = {}
        self.last_tick: TickRecord | None = None
        self._boot_id = uuid.uuid4().hex[:16]
        self._seq = 0
        self._tg: asyncio.TaskGroup | None = None
        self._action: asyncio.Task[None] | None = None
        self._epoch = 0
        self._expected_modes: frozenset[FlightMode] | None = None
        self._stale_mode: FlightMode | None = None
        self._stale_mode_until_s = 0.0
        self._previous_law: LawResult | None = None
        self._autopilot_configured = False
        self._link_ok = False
        self._takeoff_started_s = 0.0
        self._gcs_lost_since_s: float | None = None
        self._gcs_action_done = False
        self._battery_rtl_done = False
        self._tick_count = 0
        self._stats_logged_s = 0.0
        self._health_s = 0.0
        self._snapshot_s = 0.0
        self._published_p99_ms = 0.0
        self._published_rate_hz = 0.0
        self._period_error_s = 0.0

    # ------------------------------------------------------------------ wiring

    def attach_bus(self, bus: StatePublisher) -> None:
        """Use ``bus`` to publish state and read GCS presence."""
        self._bus = bus

    def _point(
        self, x_m: float | None, y_m: float | None, lat_deg: float | None, lon_deg: float | None
    ) -> Vec2:
        if x_m is not None and y_m is not None:
            return Vec2(x_m, y_m)
        assert lat_deg is not None and lon_deg is not None
        return self.frame.to_local(lat_deg, lon_deg)

    def _count(self, name: str) -> None:
        self.counters[name] = self.counters.get(name, 0) + 1

    # ------------------------------------------------------------------ lifecycle

    async def run(self, stop: asyncio.Event) -> None:
        """Connect, serve the mission until ``stop`` is set, then shut down cleanly."""
        self.watchdog.start()
        try:
            try:
                async with asyncio.TaskGroup() as tg:
                    self._tg = tg
                    loop_task = tg.create_task(self._control_loop(stop), name="control-loop")
                    startup = tg.create_task(self._startup(stop), name="startup")
                    await stop.wait()
                    startup.cancel()
                    loop_task.cancel()
                    self._cancel_action()
            except Exception:
                # A bug escaped a task: still leave the vehicle in the configured final state.
                _log.exception("service task failed; shutting down with the final action")
                self._tg = None
                await self._shutdown()
                raise
            self._tg = None
            await self._shutdown()
        finally:
            self.watchdog.stop()
            if self.recorder is not None:
                self.recorder.close()

    async def _startup(self, stop: asyncio.Event) -> None:
        cfg = self.config
        while not stop.is_set():
            try:
                await self.vehicle.connect(cfg.fcu.connect_timeout_s)
                try:
                    await self.vehicle.wait_ready(cfg.fcu.ready_timeout_s)
                except VehicleError as exc:
                    if not self.vehicle.telemetry().in_air:
                        raise
                    log_event(_log, "ready_wait_failed_in_air", logging.WARNING, error=str(exc))
                break
            except Exception as exc:  # VehicleError, or anything the adapter let through
                log_event(_log, "connect_failed", logging.ERROR, error=str(exc), retry_s=2.0)
                self.reason = f"connect failed: {exc}"
                await asyncio.sleep(2.0)
        try:
            await asyncio.wait_for(
                self.vehicle.configure_autopilot(
                    max_speed_m_s=cfg.control.max_speed_m_s,
                    guided_timeout_s=cfg.failsafe.guided_timeout_s,
                    rtl_altitude_m=cfg.failsafe.rtl_altitude_effective_m,
                ),
                ACTION_TIMEOUT_S,
            )
            self._autopilot_configured = True
            log_event(
                _log,
                "autopilot_configured",
                max_speed_m_s=cfg.control.max_speed_m_s,
                guided_timeout_s=cfg.failsafe.guided_timeout_s,
                rtl_altitude_m=cfg.failsafe.rtl_altitude_effective_m,
            )
        except Exception as exc:  # start stays refused: the service-death cover is missing
            log_event(_log, "autopilot_configure_failed", logging.ERROR, error=str(exc))
        telemetry = self.vehicle.telemetry()
        if telemetry.in_air:
            if self.recorder is not None:
                # The adopted leg is a mission too: record it from adoption on.
                self._record_mission_header(str(self.recorder.open_mission()))
            self._begin(
                S.HOLDING,
                "adopted in the air after a restart: holding for the GCS",
                self.vehicle.hold,
                HOLD_MODES,
            )
        else:
            self._transition(
                S.READY,
                "connected"
                if self._autopilot_configured
                else "connected, autopilot NOT configured (start refused)",
            )
        if self._hooks is not None:
            self._hooks.on_ready()

    async def _shutdown(self) -> None:
        cfg = self.config
        self.watchdog.disarm()
        if self._hooks is not None:
            self._hooks.on_stopping(self._tick_count)
        telemetry = self.vehicle.telemetry()
        if telemetry.in_air and self.state in COMMANDING_STATES | {S.FAILSAFE}:
            action = cfg.failsafe.shutdown_action
            log_event(_log, "shutdown_action", action=action, state=self.state.value)
            call = self.vehicle.hold if action == "hold" else self.vehicle.land
            try:
                await asyncio.wait_for(call(), ACTION_TIMEOUT_S)
            except (VehicleError, TimeoutError) as exc:
                log_event(_log, "shutdown_action_failed", logging.ERROR, error=str(exc))
                with contextlib.suppress(Exception):
                    await asyncio.to_thread(self.vehicle.emergency_hold_sync)
        self._transition(
            S.STOPPED, f"service stopped (final action: {cfg.failsafe.shutdown_action})"
        )
        self._publish(self.vehicle.telemetry())
        try:
            await asyncio.wait_for(self.vehicle.close(), 5.0)
        except (VehicleError, TimeoutError) as exc:
            log_event(_log, "vehicle_close_failed", logging.ERROR, error=str(exc))

    # ------------------------------------------------------------------ state machine

    def _transition(self, new: MissionState, reason: str) -> None:
        old = self.state
        self.state = new
        self.reason = reason
        if old == new:
            log_event(_log, "state_reason", state=new.value, reason=reason)
            return
        self.transitions.append((old, new, reason))
        if self._hooks is not None:
            try:
                self._hooks.on_transition(new.value, reason)
            except Exception:
                self._count("hook_error")
                _log.exception("transition hook failed")
        level = logging.WARNING if new in (S.FAILSAFE, S.STOOD_DOWN) else logging.INFO
        log_event(
            _log, "transition", level, from_state=old.value, to_state=new.value, reason=reason
        )
        if self.recorder is not None:
            self.recorder.record(
                {
                    "type": "transition",
                    "t_s": self._clock(),
                    "from": old.value,
                    "to": new.value,
                    "reason": reason,
                }
            )
        if new == S.AVOIDING:
            self.watchdog.arm()
        else:
            self.watchdog.disarm()
        self._publish(self.vehicle.telemetry())

    def _cancel_action(self) -> None:
        if self._action is not None and not self._action.done():
            self._action.cancel()
        self._action = None

    def _begin(
        self,
        state: MissionState,
        reason: str,
        action: Callable[[], Awaitable[None]] | None,
        expected: frozenset[FlightMode] | None,
        *,
        on_failure: Callable[[VehicleError | TimeoutError], None] | None = None,
    ) -> None:
        """Enter ``state`` now and run ``action`` as the one vehicle action in flight."""
        self._cancel_action()
        self._epoch += 1
        epoch = self._epoch
        self._expected_modes = None
        self._transition(state, reason)
        if action is None:
            self._expected_modes = expected
            return

        async def runner() -> None:
            mode_before = self.vehicle.telemetry().mode
            try:
                await asyncio.wait_for(action(), ACTION_TIMEOUT_S)
            except (VehicleError, TimeoutError) as exc:
                if epoch != self._epoch:
                    return
                log_event(
                    _log,
                    "action_failed",
                    logging.ERROR,
                    state=state.value,
                    error=str(exc) or type(exc).__name__,
                )
                if on_failure is not None:
                    on_failure(exc)
                else:
                    self._fallback_hold(f"{state.value} action failed: {exc}")
                return
            if epoch == self._epoch:
                # The ack can arrive before a HEARTBEAT shows the new mode (1 Hz on ArduPilot):
                # the mode from before the action is not a pilot's switch for a short while.
                self._stale_mode = mode_before
                self._stale_mode_until_s = self._clock() + MODE_CONFIRM_GRACE_S
                self._expected_modes = expected

        if self._tg is None:
            raise RuntimeError("service is not running")
        self._action = self._tg.create_task(runner(), name=f"action-{state.value}")

    def _fallback_hold(self, reason: str) -> None:
        if self.state == S.HOLDING and self._expected_modes is None:
            self._transition(S.FAILSAFE, f"hold failed: {reason}")
            return

        def hold_failed(exc: VehicleError | TimeoutError) -> None:
            self._transition(S.FAILSAFE, f"{reason}; hold failed too: {exc}")

        self._begin(S.HOLDING, reason, self.vehicle.hold, HOLD_MODES, on_failure=hold_failed)

    def _do(self, action: str, reason: str) -> None:
        """Run a terminal failsafe/GCS action: hold, land, rtl (``continue`` does nothing)."""
        if action == "hold":
            self._begin(S.HOLDING, reason, self.vehicle.hold, HOLD_MODES)
        elif action == "land":
            self._begin(S.LANDING, reason, self.vehicle.land, EXPECTED_MODES[S.LANDING])
        elif action == "rtl":
            self._begin(S.RETURNING, reason, self.vehicle.rtl, EXPECTED_MODES[S.RETURNING])

    def _emergency_hold(self) -> None:
        # Watchdog thread: only the vehicle's synchronous path, no asyncio objects.
        self.vehicle.emergency_hold_sync()

    # ------------------------------------------------------------------ commands

    async def handle_command(self, command: MissionCommand) -> CommandAck:
        """Accept or refuse a verified GCS command (fast: vehicle actions run as a task)."""
        try:
            accepted, reason = self._apply(command)
        except Exception as exc:  # never let a command crash the service
            _log.exception("command %s failed", command.command_id)
            accepted, reason = False, f"internal_error: {type(exc).__name__}: {exc}"
        log_event(
            _log,
            "command",
            verb=command.verb.value,
            command_id=command.command_id,
            issuer=command.issuer,
            accepted=accepted,
            reason=reason,
            state=self.state.value,
        )
        self._count(f"cmd_{command.verb.value}_{'accepted' if accepted else 'refused'}")
        return CommandAck(
            command_id=command.command_id,
            uav_id=self.config.uav_id,
            accepted=accepted,
            reason=reason[:500],
            state=self.state,
        )

    def _apply(self, command: MissionCommand) -> tuple[bool, str]:
        verb = command.verb
        refused = refusal_reason(self.state, verb)
        if refused is not None:
            return False, refused
        telemetry = self.vehicle.telemetry()
        if verb is CommandVerb.SET_OBSTACLES:
            assert command.obstacles is not None
            self.static_obstacles = [
                Obstacle(*self.frame.to_local(o.lat_deg, o.lon_deg), o.radius_m)
                for o in command.obstacles
            ]
            self._previous_law = None
            return True, f"{len(self.static_obstacles)} static obstacles"
        if verb is CommandVerb.SET_GOAL:
            self._set_goal(command)
            return (
                True,
                f"goal set to ({self.goal.x:.1f}, {self.goal.y:.1f}) m" if self.goal else "",
            )
        vehicle_verbs = {
            CommandVerb.START,
            CommandVerb.RESUME,
            CommandVerb.HOLD,
            CommandVerb.LAND,
            CommandVerb.RTL,
            CommandVerb.ABORT,
        }
        if verb in vehicle_verbs and not self._telemetry_fresh(telemetry):
            return False, "link_lost: no fresh FCU telemetry"
        if verb is CommandVerb.START:
            return self._start(command, telemetry)
        if verb is CommandVerb.RESUME:
            if not telemetry.in_air:
                return False, "not_in_air: resume needs an airborne vehicle"
            if self.goal is None:
                return False, "no_goal: set a goal first"
            self._resume_avoiding("resumed by the GCS")
            return True, "resuming"
        if verb is CommandVerb.HOLD or verb is CommandVerb.ABORT:
            # abort = stop the mission where every drone is (issue 5: "abort → all hold").
            self._do("hold", f"{verb.value} by the GCS ({command.issuer})")
            return True, "holding"
        if verb is CommandVerb.LAND:
            self._do("land", f"land by the GCS ({command.issuer})")
            return True, "landing"
        if verb is CommandVerb.RTL:
            self._do("rtl", f"rtl by the GCS ({command.issuer})")
            return True, "returning"
        return False, f"unknown verb {verb.value}"

    def _set_goal(self, command: MissionCommand) -> None:
        assert command.goal_lat_deg is not None and command.goal_lon_deg is not None
        self.goal = self.frame.to_local(command.goal_lat_deg, command.goal_lon_deg)
        if command.goal_alt_rel_m is not None and command.goal_alt_rel_m > 0.5:
            self.altitude_m = min(
                command.goal_alt_rel_m, self.config.failsafe.geofence_max_altitude_m
            )
        self._previous_law = None
        self.stuck.reset(self._clock())

    def _start(self, command: MissionCommand, telemetry: Telemetry) -> tuple[bool, str]:
        age_s = self._wall_clock() - command.issued_at_s
        if age_s > self.config.control.start_timeout_s:
            limit_s = self.config.control.start_timeout_s
            return False, f"stale_start: issued {age_s:.1f} s ago (> {limit_s:g} s)"
        if not self._autopilot_configured:
            return False, "autopilot_not_configured: speed/timeout/RTL parameters not set"
        if telemetry.in_air:
            return False, "in_air: start needs a landed vehicle"
        if not is_valid_fix(telemetry.lat_deg, telemetry.lon_deg):
            return False, "no_position: no valid GPS fix"
        if command.goal_lat_deg is not None:
            self._set_goal(command)
        if self.goal is None:
            return False, "no_goal: neither the config nor the command gives a goal"
        if self.recorder is not None:
            path = self.recorder.open_mission()
            self._record_mission_header(str(path))
        altitude = self.altitude_m

        async def takeoff_sequence() -> None:
            await self.vehicle.set_guided()
            await self.vehicle.arm()
            await self.vehicle.takeoff(altitude)

        def takeoff_failed(exc: VehicleError | TimeoutError) -> None:
            if self.vehicle.telemetry().in_air:
                self._fallback_hold(f"takeoff failed in the air: {exc}")
            else:
                self._transition(S.READY, f"start failed: {exc}")

        self._takeoff_started_s = self._clock()
        self._battery_rtl_done = False
        self._gcs_action_done = False
        self._begin(
            S.TAKEOFF,
            f"start by the GCS ({command.issuer})",
            takeoff_sequence,
            EXPECTED_MODES[S.TAKEOFF],
            on_failure=takeoff_failed,
        )
        return True, "taking off"

    def _resume_avoiding(self, reason: str) -> None:
        self._previous_law = None
        self.stuck.reset(self._clock())
        self._begin(S.AVOIDING, reason, self.vehicle.set_guided, EXPECTED_MODES[S.AVOIDING])

    # ------------------------------------------------------------------ the loop

    async def _control_loop(self, stop: asyncio.Event) -> None:
        period_s = 1.0 / self.config.control.rate_hz
        next_s = self._clock()
        while not stop.is_set():
            delay = next_s - self._clock() - TIMER_GRANULARITY_S / 2
            if delay > 0:
                await asyncio.sleep(delay)
            start_s = self._clock()
            self._period_error_s = start_s - next_s
            self.watchdog.kick()
            try:
                await self._tick(start_s)
            except Exception:  # nothing may kill the loop: hold and report
                self._count("tick_error")
                _log.exception("tick failed")
                if self.state == S.AVOIDING:
                    self._fallback_hold("internal error in the control loop")
            end_s = self._clock()
            self.stats.record(
                start_s=start_s, period_error_s=start_s - next_s, compute_s=end_s - start_s
            )
            next_s += period_s
            behind_s = end_s - next_s
            if behind_s > period_s:
                missed = int(behind_s / period_s)
                next_s += missed * period_s
                self.stats.record_missed(missed)
                log_event(_log, "ticks_missed", logging.WARNING, missed=missed)

    async def _tick(self, now_s: float) -> None:
        self._tick_count += 1
        telemetry = self.vehicle.telemetry()
        fresh = self._telemetry_fresh(telemetry)
        self._check_link(fresh, telemetry)
        if self.watchdog.fired:
            self.watchdog.acknowledge()
            self._count("loop_stall")
            self._begin(S.HOLDING, "loop stall: the watchdog commanded hold", None, HOLD_MODES)
        if fresh:
            self._check_mode(telemetry)
            self._check_progress_states(now_s, telemetry)
            self._check_battery(telemetry)
            self._check_gcs(now_s)
        position = (
            self.frame.to_local(telemetry.lat_deg, telemetry.lon_deg)
            if is_valid_fix(telemetry.lat_deg, telemetry.lon_deg)
            else None
        )
        law: LawResult | None = None
        shaped_setpoint: Setpoint | None = None
        obstacles: list[Obstacle] = []
        if position is not None and fresh:
            obstacles = self._obstacles(now_s)
            if self.state == S.AVOIDING and self.goal is not None:
                law, shaped_setpoint = await self._avoid(now_s, telemetry, position, obstacles)
            elif self.state in COMMANDING_STATES:
                self._check_geofence(telemetry, position)
        if position is not None:
            self.last_tick = TickRecord(position, law, shaped_setpoint)
        self._publish(telemetry)
        if self.recorder is not None and position is not None and self.state in AIRBORNE_STATES:
            self._record_tick(now_s, telemetry, position, law, shaped_setpoint, obstacles)
        self._periodic(now_s)

    async def _avoid(
        self, now_s: float, telemetry: Telemetry, position: Vec2, obstacles: list[Obstacle]
    ) -> tuple[LawResult | None, Setpoint | None]:
        assert self.goal is not None
        if self._check_geofence(telemetry, position):
            return None, None
        goal = self.goal
        law = mapof_law(position, goal, obstacles, self.config.mapof, self._previous_law)
        if self._previous_law is not None and law.region != self._previous_law.region:
            self._count("region_switch")
            log_event(
                _log,
                "region_switch",
                logging.DEBUG,
                from_region=self._previous_law.region,
                to_region=law.region,
                obstacle=law.obstacle_index,
            )
        self._previous_law = law
        distance = math.hypot(goal.x - position.x, goal.y - position.y)
        if distance <= self.config.flight.arrival_tolerance_m:
            self._arrive(distance)
            return law, None
        if self.stuck.update(now_s, distance):
            self._count("stuck")
            self._do(
                "hold",
                f"stuck: no progress of {self.config.failsafe.stuck_min_progress_m:g} m "
                f"toward the goal for {self.config.failsafe.stuck_time_s:g} s "
                f"({distance:.1f} m to go)",
            )
            return law, None
        if self._expected_modes is None:
            return law, None  # the GUIDED switch of a resume is still in flight
        shaped = shape_setpoint(
            limits=self.limits,
            position=position,
            goal=goal,
            force=law.force,
            region=law.region,
            heading_deg=telemetry.heading_deg,
            altitude_rel_m=telemetry.alt_rel_m,
            target_altitude_rel_m=self.altitude_m,
            home_alt_amsl_m=telemetry.home_alt_amsl_m
            if telemetry.home_alt_amsl_m is not None
            else self.config.origin.alt_amsl_m,
            frame=self.frame,
        )
        try:
            await self.vehicle.send_setpoint(shaped.setpoint)
        except VehicleError as exc:
            self._count("setpoint_error")
            log_event(_log, "setpoint_failed", logging.WARNING, error=str(exc))
        return law, shaped.setpoint

    def _arrive(self, distance_m: float) -> None:
        reason = f"arrived within {distance_m:.2f} m of the goal"
        if self.config.flight.arrived_action == "land":
            self._begin(S.LANDING, reason, self.vehicle.land, EXPECTED_MODES[S.LANDING])
        else:
            self._begin(S.ARRIVED, reason, self.vehicle.hold, EXPECTED_MODES[S.ARRIVED])

    def _obstacles(self, now_s: float) -> list[Obstacle]:
        own = self.config.control.vehicle_radius_m
        out = [Obstacle(o.x_m, o.y_m, o.radius_m + own) for o in self.static_obstacles]
        for entry in self.peer_table.entries(now_s):
            state = entry.state
            if not is_valid_fix(state.lat_deg, state.lon_deg):
                continue
            x, y = self.frame.to_local(state.lat_deg, state.lon_deg)
            out.append(Obstacle(x, y, entry.obstacle_radius_m + own))
        return out

    # ------------------------------------------------------------------ checks

    def _telemetry_fresh(self, telemetry: Telemetry) -> bool:
        age_s = self._clock() - telemetry.position_stamp_s
        return telemetry.link_alive and age_s <= self.config.fcu.telemetry_max_age_s

    def _check_link(self, fresh: bool, telemetry: Telemetry) -> None:
        if fresh == self._link_ok:
            return
        self._link_ok = fresh
        if not fresh:
            self._count("link_lost")
            log_event(
                _log,
                "fcu_link_lost",
                logging.ERROR,
                state=self.state.value,
                age_s=self._clock() - telemetry.position_stamp_s,
            )
            if self.state in (S.TAKEOFF, S.AVOIDING):
                self._cancel_action()
                self._epoch += 1
                self._expected_modes = None
                if self._tg is not None:
                    self._tg.create_task(self._zero_setpoint(telemetry.heading_deg))
                self._transition(S.FAILSAFE, "fcu link lost: setpoint zeroed, not commanding")
            return
        log_event(_log, "fcu_link_up", state=self.state.value)
        if self.state == S.FAILSAFE and telemetry.in_air:
            self._do("hold", "fcu link restored: holding for the GCS (never resumes on its own)")
        elif self.state == S.FAILSAFE:
            self._transition(S.READY, "fcu link restored on the ground: a new start is needed")

    async def _zero_setpoint(self, heading_deg: float) -> None:
        # MAVSDK re-sends the last setpoint; replace it with a stop (fails harmlessly if unlinked).
        try:
            await asyncio.wait_for(self.vehicle.send_setpoint(zero_velocity(heading_deg)), 2.0)
        except (VehicleError, TimeoutError) as exc:
            log_event(_log, "zero_setpoint_failed", logging.WARNING, error=str(exc))

    def _check_mode(self, telemetry: Telemetry) -> None:
        expected = self._expected_modes
        if expected is None or self.state not in EXPECTED_MODES:
            return
        mode = telemetry.mode
        if mode in expected or mode == FlightMode.UNKNOWN:
            self._stale_mode = None
            return
        if mode == self._stale_mode and self._clock() < self._stale_mode_until_s:
            return
        self._count("stood_down")
        self._cancel_action()
        self._epoch += 1
        self._expected_modes = None
        self._transition(
            S.STOOD_DOWN,
            f"mode changed to {mode.value} by the pilot or an "
            f"autopilot failsafe in {self.state.value}: standing down",
        )

    def _check_progress_states(self, now_s: float, telemetry: Telemetry) -> None:
        flight = self.config.flight
        if self.state == S.TAKEOFF and self._expected_modes is not None:
            if telemetry.alt_rel_m >= self.altitude_m - flight.takeoff_altitude_tolerance_m:
                self._resume_avoiding(f"takeoff done at {telemetry.alt_rel_m:.1f} m")
            elif now_s - self._takeoff_started_s > flight.takeoff_timeout_s:
                self._do(
                    "hold",
                    f"takeoff timeout: {telemetry.alt_rel_m:.1f} m after "
                    f"{flight.takeoff_timeout_s:g} s",
                )
        elif self.state in (S.LANDING, S.RETURNING) and not telemetry.in_air:
            self._begin(S.LANDED, "on the ground", None, None)
            if self.recorder is not None:
                self.recorder.close()

    def _check_battery(self, telemetry: Telemetry) -> None:
        battery = telemetry.battery_percent
        if battery is None or self._battery_rtl_done or self.state not in COMMANDING_STATES:
            return
        if battery <= self.config.failsafe.low_battery_percent:
            self._battery_rtl_done = True
            self._count("low_battery")
            self._do(
                "rtl",
                f"low battery: {battery:.0f} % <= {self.config.failsafe.low_battery_percent:g} %",
            )

    def _check_gcs(self, now_s: float) -> None:
        if self._bus is None:
            return
        present = self._bus.gcs_present
        if present is not False:
            if self._gcs_lost_since_s is not None:
                log_event(_log, "gcs_presence_restored")
            self._gcs_lost_since_s = None
            self._gcs_action_done = False
            return
        if self._gcs_lost_since_s is None:
            self._gcs_lost_since_s = now_s
            log_event(
                _log,
                "gcs_presence_lost",
                logging.WARNING,
                grace_s=self.config.failsafe.gcs_lost_grace_s,
                action=self.config.failsafe.gcs_lost_action,
            )
        action = self.config.failsafe.gcs_lost_action
        if (
            not self._gcs_action_done
            and action != "continue"
            and now_s - self._gcs_lost_since_s >= self.config.failsafe.gcs_lost_grace_s
            and self.state in COMMANDING_STATES
        ):
            self._gcs_action_done = True
            self._count("gcs_lost_action")
            self._do(
                action, f"gcs presence lost for {now_s - self._gcs_lost_since_s:.1f} s: {action}"
            )

    def _check_geofence(self, telemetry: Telemetry, position: Vec2) -> bool:
        fs = self.config.failsafe
        breach = geofence_breach(
            x_m=position.x,
            y_m=position.y,
            alt_rel_m=telemetry.alt_rel_m,
            max_distance_m=fs.geofence_max_distance_m,
            max_altitude_m=fs.geofence_max_altitude_m,
        )
        if breach is None or self.state not in (S.AVOIDING, S.TAKEOFF, S.ARRIVED, S.HOLDING):
            return False
        if self.state == S.HOLDING and fs.geofence_action == "hold":
            return False
        self._count("geofence")
        self._do(fs.geofence_action, f"geofence: {breach}")
        return True

    # ------------------------------------------------------------------ output

    def _publish(self, telemetry: Telemetry) -> None:
        if self._bus is None:
            return
        if not is_valid_fix(telemetry.lat_deg, telemetry.lon_deg) or not all(
            math.isfinite(v)
            for v in (
                telemetry.alt_amsl_m,
                telemetry.alt_rel_m,
                telemetry.velocity_north_m_s,
                telemetry.velocity_east_m_s,
                telemetry.velocity_down_m_s,
                telemetry.heading_deg,
            )
        ):
            self._count("publish_skipped_no_fix")
            skipped = self.counters["publish_skipped_no_fix"]
            if skipped == 1 or skipped % 200 == 0:
                log_event(_log, "publish_skipped_no_fix", logging.WARNING, skipped=skipped,
                          state=self.state.value)
            return
        battery = telemetry.battery_percent
        if battery is not None and not 0.0 <= battery <= 100.0:
            battery = None
        self._seq += 1
        state = UavState(
            fleet=self.config.fleet,
            uav_id=self.config.uav_id,
            seq=self._seq,
            stamp_s=self._clock(),
            boot_id=self._boot_id,
            lat_deg=telemetry.lat_deg,
            lon_deg=telemetry.lon_deg,
            alt_amsl_m=telemetry.alt_amsl_m,
            alt_rel_m=telemetry.alt_rel_m,
            velocity_north_m_s=telemetry.velocity_north_m_s,
            velocity_east_m_s=telemetry.velocity_east_m_s,
            velocity_down_m_s=telemetry.velocity_down_m_s,
            heading_deg=telemetry.heading_deg,
            state=self.state,
            armed=telemetry.armed,
            battery_percent=battery,
            radius_m=self.config.control.vehicle_radius_m,
            max_speed_m_s=self.config.control.max_speed_m_s,
            tick_rate_hz=self._published_rate_hz,
            period_error_p99_ms=self._published_p99_ms,
        )
        try:
            self._bus.publish_state(state)
        except Exception as exc:
            self._count("publish_error")
            log_event(_log, "publish_failed", logging.WARNING, error=str(exc))

    def _periodic(self, now_s: float) -> None:
        if self._hooks is not None:
            try:
                self._hooks.on_tick(self.state.value, self._tick_count)
            except Exception:
                self._count("hook_error")
                _log.exception("tick hook failed")
        if now_s - self._snapshot_s >= 1.0 or (
            self._published_rate_hz == 0.0 and self.stats.ticks >= 2
        ):
            self._snapshot_s = now_s
            snap = self.stats.snapshot()
            self._published_p99_ms = snap.period_error_p99_ms
            self._published_rate_hz = snap.tick_rate_hz
        if now_s - self._stats_logged_s >= self.config.control.stats_interval_s:
            self._stats_logged_s = now_s
            snap = self.stats.snapshot()
            log_event(
                _log,
                "loop_stats",
                state=self.state.value,
                ticks=snap.ticks,
                missed=snap.missed_ticks,
                rate_hz=round(snap.tick_rate_hz, 2),
                period_error_p50_ms=round(snap.period_error_p50_ms, 3),
                period_error_p99_ms=round(snap.period_error_p99_ms, 3),
                compute_p50_ms=round(snap.compute_p50_ms, 3),
                compute_p99_ms=round(snap.compute_p99_ms, 3),
                peers=len(self.peer_table),
                watchdog_fired=self.watchdog.fire_count,
                counters=",".join(f"{k}:{v}" for k, v in sorted(self.counters.items())) or "-",
            )

    def _record_mission_header(self, path: str) -> None:
        assert self.recorder is not None
        params = self.config.mapof
        self.recorder.record(
            {
                "type": "mission",
                "t_s": self._clock(),
                "wall_s": self._wall_clock(),
                "uav_id": self.config.uav_id,
                "fleet": self.config.fleet,
                "path": path,
                "origin": self.config.origin.model_dump(),
                "goal": list(self.goal) if self.goal else None,
                "obstacles": [list(o) for o in self.static_obstacles],
                "r_m": params.r_m,
                "r_d": params.r_d,
                "vehicle_radius_m": self.config.control.vehicle_radius_m,
                "output_mode": self.config.control.output_mode,
                "max_speed_m_s": self.config.control.max_speed_m_s,
            }
        )

    def _record_tick(
        self,
        now_s: float,
        telemetry: Telemetry,
        position: Vec2,
        law: LawResult | None,
        setpoint: Setpoint | None,
        obstacles: list[Obstacle],
    ) -> None:
        assert self.recorder is not None
        nearest: dict[str, Any] | None = None
        best = math.inf
        for index, obstacle in enumerate(obstacles):
            clearance = (
                math.hypot(obstacle.x_m - position.x, obstacle.y_m - position.y) - obstacle.radius_m
            )
            if clearance < best:
                best = clearance
                nearest = {
                    "index": index,
                    "x_m": obstacle.x_m,
                    "y_m": obstacle.y_m,
                    "radius_m": obstacle.radius_m,
                    "clearance_m": clearance,
                    "peer": index >= len(self.static_obstacles),
                }
        last_error_ms = 1e3 * self._period_error_s
        last_compute_ms = 1e3 * self.stats.last_compute_s
        self.recorder.record(
            {
                "type": "tick",
                "t_s": now_s,
                "state": self.state.value,
                "x_m": position.x,
                "y_m": position.y,
                "lat_deg": telemetry.lat_deg,
                "lon_deg": telemetry.lon_deg,
                "alt_rel_m": telemetry.alt_rel_m,
                "vn_m_s": telemetry.velocity_north_m_s,
                "ve_m_s": telemetry.velocity_east_m_s,
                "mode": telemetry.mode.value,
                "sigma": law.region if law else None,
                "force": list(law.force) if law else None,
                "obstacle_index": law.obstacle_index if law else None,
                "setpoint": _setpoint_record(setpoint),
                "nearest": nearest,
                "peers": [
                    [o.x_m, o.y_m, o.radius_m] for o in obstacles[len(self.static_obstacles) :]
                ],
                "period_error_ms": last_error_ms,
                "compute_ms": last_compute_ms,
            }
        )


def _setpoint_record(setpoint: Setpoint | None) -> dict[str, Any] | None:
    if setpoint is None:
        return None
    if isinstance(setpoint, VelocitySetpoint):
        return {
            "kind": "velocity",
            "north_m_s": setpoint.north_m_s,
            "east_m_s": setpoint.east_m_s,
            "down_m_s": setpoint.down_m_s,
        }
    kind = "position" if isinstance(setpoint, PositionSetpoint) else "goto"
    return {"kind": kind, "lat_deg": setpoint.lat_deg, "lon_deg": setpoint.lon_deg}
