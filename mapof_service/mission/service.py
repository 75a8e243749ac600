"""The mission service: wiring of the pure state machine, the effect executor and the 20 Hz loop.

Every decision is ``mission.machine.step(state, event, now)``: a pure function from one immutable
state and one input to the next state and a list of effects. This module only feeds it inputs
(a tick's cached telemetry and obstacles, verified GCS commands, start-up and shutdown) and hands
the effects to ``mission.executor.EffectExecutor``, which never waits: vehicle actions run as one
task at a time under the service's ``TaskGroup`` and report back as events, setpoints go to a
sender task, so no ack round trip (``offboard.start``, a goto's DO_REPOSITION) delays a tick. A
stall watchdog on its own thread holds the vehicle if the loop stops ticking.

See docs/service.md for the states, transitions (generated from ``machine.TABLE``) and failsafes.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from mapof_service.config import ServiceConfig, make_peer_table, plus_params
from mapof_service.core.frames import LocalFrame, is_valid_fix
from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.core.law import LawResult
from mapof_service.core.law_plus import (
    MapofPlusLaw,
    PeerState,
    PlusCommand,
    Route,
    plan_route_yielding,
)
from mapof_service.logs import log_event
from mapof_service.mission import machine, records
from mapof_service.mission.autopilot_setup import configure_autopilot
from mapof_service.mission.executor import EffectExecutor
from mapof_service.mission.machine import (
    AutopilotConfigured,
    Command,
    Connected,
    ConnectFailed,
    Event,
    InternalError,
    MachineConfig,
    MachineState,
    OpenMission,
    Orphan,
    Shutdown,
    Tick,
    telemetry_fresh,
)
from mapof_service.mission.monitors import LoopStats
from mapof_service.mission.recorder import FlightRecorder
from mapof_service.mission.shaping import ShapingLimits
from mapof_service.mission.states import AIRBORNE_STATES
from mapof_service.mission.watchdog import StallWatchdog
from mapof_service.vehicle.protocol import (
    Setpoint,
    Telemetry,
    Vehicle,
    VehicleError,
)
from peers.peer_table import PeerTable
from peers.wire import (
    CommandAck,
    LocalPoint,
    MissionCommand,
    MissionState,
    UavState,
    UavStateEncoder,
)

_log = logging.getLogger(__name__)

#: How often start-up checks whether the vehicle reports being in the air, s.
AIRBORNE_POLL_S = 0.05
#: Time after connecting within which the autopilot's landed state has arrived, s (ArduPilot's
#: EXTENDED_SYS_STATE, requested at 2 Hz; MAVSDK asks for 1 Hz itself).
IN_AIR_REPORT_S = 1.5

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

    def state_encoder(
        self, *, boot_id: str, radius_m: float, max_speed_m_s: float
    ) -> UavStateEncoder:
        """A pre-validated encoder of the drone's own state (built once per bus)."""
        ...

    def publish_state_json(
        self, payload: bytes, encoder: UavStateEncoder, state: MissionState
    ) -> None:
        """Publish a state ``encoder`` encoded (non-blocking)."""
        ...

    def status_due(self) -> bool:
        """Whether a display-only status would be published now (<= 2 Hz)."""
        ...

    def flush_states(self) -> None:
        """Decode the peer states received since the last call into the peer table."""
        ...

    def publish_status(
        self,
        *,
        region: int | None = None,
        temporary_target: tuple[float, float] | None = None,
        waypoint_index: int | None = None,
        waypoint_count: int | None = None,
        goal_distance_m: float | None = None,
        display: dict[str, Any] | None = None,
    ) -> bool:
        """Publish the display-only status (rate limited by the bus)."""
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


def machine_config(config: ServiceConfig, frame: LocalFrame) -> MachineConfig:
    """The state machine's view of ``config``."""
    control, flight, fs = config.control, config.flight, config.failsafe
    return MachineConfig(
        frame=frame,
        mapof=config.mapof,
        limits=ShapingLimits(
            output_mode=control.output_mode,
            max_speed_m_s=control.max_speed_m_s,
            k_d=control.k_d,
            min_approach_speed_m_s=control.min_approach_speed_m_s,
            handover_distance_m=control.handover_distance_m,
            position_lookahead_s=control.position_lookahead_s,
        ),
        home_alt_amsl_m=config.origin.alt_amsl_m,
        telemetry_max_age_s=config.fcu.telemetry_max_age_s,
        # Unsent after this, a setpoint is older than the telemetry the loop would still fly on.
        setpoint_lifetime_s=1.0 / control.rate_hz + config.fcu.telemetry_max_age_s,
        start_timeout_s=control.start_timeout_s,
        arrival_tolerance_m=flight.arrival_tolerance_m,
        arrived_action=flight.arrived_action,
        takeoff_altitude_tolerance_m=flight.takeoff_altitude_tolerance_m,
        takeoff_timeout_s=flight.takeoff_timeout_s,
        stuck_time_s=fs.stuck_time_s,
        stuck_min_progress_m=fs.stuck_min_progress_m,
        stuck_crowd_time_s=fs.stuck_crowd_time_s,
        gcs_lost_grace_s=fs.gcs_lost_grace_s,
        gcs_lost_action=fs.gcs_lost_action,
        geofence_max_distance_m=fs.geofence_max_distance_m,
        geofence_max_altitude_m=fs.geofence_max_altitude_m,
        geofence_action=fs.geofence_action,
        low_battery_percent=fs.low_battery_percent,
        shutdown_action=fs.shutdown_action,
        action_timeout_s=ACTION_TIMEOUT_S,
        mode_confirm_grace_s=MODE_CONFIRM_GRACE_S,
        orphan_hold_after_s=config.orphan_hold_after_s,
        orphan_hold_distance_m=config.orphan_hold_distance_m,
        vehicle_radius_m=control.vehicle_radius_m,
    )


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
            else make_peer_table(config)
        )
        self._clock = clock
        self._wall_clock = wall_clock
        self._hooks = hooks
        self._bus: StatePublisher | None = None
        self._state_encoder: UavStateEncoder | None = None
        origin = config.origin
        self.frame = LocalFrame(origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
        goal = (
            self._point(config.goal.x_m, config.goal.y_m, config.goal.lat_deg, config.goal.lon_deg)
            if config.goal is not None
            else None
        )
        self.machine: MachineState = machine.initial_state(
            machine_config(config, self.frame),
            goal=goal,
            altitude_m=config.flight.altitude_m,
            static_obstacles=[
                Obstacle(*self._point(o.x_m, o.y_m, o.lat_deg, o.lon_deg), o.radius_m)
                for o in config.obstacles
            ],
        )
        self.stats = LoopStats(window=max(20, int(config.control.rate_hz * 20)))
        self.watchdog = StallWatchdog(config.failsafe.stall_timeout_s, vehicle.emergency_hold_sync)
        self.recorder = (
            FlightRecorder(config.recorder.folder, config.uav_id)
            if config.recorder.enabled
            else None
        )
        self.executor = EffectExecutor(
            vehicle,
            feed=self._feed,
            clock=clock,
            watchdog=self.watchdog,
            recorder=self.recorder,
            publish=lambda: self._publish(self.vehicle.telemetry()),
            forget_peer=self.peer_table.forget,
            on_transition=hooks.on_transition if hooks is not None else None,
            mission_header=self._mission_header,
        )
        self.counters = self.executor.counters
        self.transitions = self.executor.transitions
        self.last_tick: TickRecord | None = None
        self._boot_id = uuid.uuid4().hex[:16]
        self._seq = 0
        self._tick_count = 0
        self._stats_logged_s = 0.0
        self._snapshot_s = 0.0
        self._published_p99_ms = 0.0
        self._published_rate_hz = 0.0
        self._period_error_s = 0.0
        # mapof_plus (the default law): its memory and route live here, not in the pure machine;
        # routes are planned off the loop (an executor thread) whenever goal or obstacles change.
        self._plus = (
            MapofPlusLaw(config.mapof, plus_params(config), config.uav_id)
            if config.control_law == "mapof_plus"
            else None
        )
        self._plus_key: tuple[object, ...] | None = None
        self._grown_key: tuple[tuple[Obstacle, ...], tuple[Obstacle, ...]] | None = None
        self._grown: tuple[Obstacle, ...] = ()
        self._status_route_key: Sequence[Vec2] | None = None
        self._status_route_points: list[LocalPoint] = []
        self._status_waypoints_key: tuple[machine.MissionPoint, ...] | None = None
        self._status_waypoint_points: list[LocalPoint] = []
        self._route_job: asyncio.Future[tuple[Route | None, bool]] | None = None

    # ------------------------------------------------------------------ the machine's view

    @property
    def state(self) -> MissionState:
        """The mission state."""
        return self.machine.mission

    @property
    def reason(self) -> str:
        """Why the service is in its state."""
        return self.machine.reason

    @property
    def goal(self) -> Vec2 | None:
        """The goal in the local frame, m."""
        return self.machine.goal

    @property
    def altitude_m(self) -> float:
        """The flight altitude above home, m."""
        return self.machine.altitude_m

    @property
    def static_obstacles(self) -> list[Obstacle]:
        """The static obstacles and a mission's exclusion zones, local (own radius not added)."""
        return list(self.machine.all_static_obstacles)

    def _feed(self, event: Event) -> machine.Ack | None:
        """Run ``event`` through the machine and perform the effects (never waits)."""
        try:
            self.machine, effects = machine.step(self.machine, event, self._clock())
        except Exception:  # a bug in a rule: report it, and still end in a defined state
            self.executor.count("machine_error")
            _log.exception("state machine failed on %s", type(event).__name__)
            if isinstance(event, InternalError):
                return None
            self.machine, effects = machine.step(
                self.machine, InternalError(type(event).__name__), self._clock()
            )
        return self.executor.perform(effects)

    # ------------------------------------------------------------------ wiring

    def attach_bus(self, bus: StatePublisher) -> None:
        """Use ``bus`` to publish state and read GCS presence."""
        self._bus = bus
        self._state_encoder = None

    def _point(
        self, x_m: float | None, y_m: float | None, lat_deg: float | None, lon_deg: float | None
    ) -> Vec2:
        if x_m is not None and y_m is not None:
            return Vec2(x_m, y_m)
        assert lat_deg is not None and lon_deg is not None
        return self.frame.to_local(lat_deg, lon_deg)

    # ------------------------------------------------------------------ lifecycle

    async def run(self, stop: asyncio.Event) -> None:
        """Connect, serve the mission until ``stop`` is set, then shut down cleanly."""
        log_event(_log, "control_law", law=self.config.control_law)
        self.watchdog.start()
        try:
            try:
                async with asyncio.TaskGroup() as tg:
                    self.executor.attach(tg)
                    loop_task = tg.create_task(self._control_loop(stop), name="control-loop")
                    startup = tg.create_task(self._startup(stop), name="startup")
                    await stop.wait()
                    startup.cancel()
                    loop_task.cancel()
                    self.executor.attach(None)
            except Exception:
                # A bug escaped a task: still leave the vehicle in the configured final state.
                _log.exception("service task failed; shutting down with the final action")
                self.executor.attach(None)
                await self._shutdown()
                raise
            self.executor.attach(None)
            await self._shutdown()
        finally:
            if self._route_job is not None:
                self._route_job.cancel()
            self.watchdog.stop()
            if self.recorder is not None:
                self.recorder.close()

    async def _startup(self, stop: asyncio.Event) -> None:
        cfg = self.config
        while not stop.is_set():
            try:
                await self.vehicle.connect(cfg.fcu.connect_timeout_s)
                try:
                    await self._wait_ready_or_airborne(cfg.fcu.ready_timeout_s)
                except VehicleError as exc:
                    if not self.vehicle.telemetry().in_air:
                        raise
                    log_event(_log, "ready_wait_failed_in_air", logging.WARNING, error=str(exc))
                break
            except Exception as exc:  # VehicleError, or anything the adapter let through
                log_event(_log, "connect_failed", logging.ERROR, error=str(exc), retry_s=2.0)
                self._feed(ConnectFailed(str(exc)))
                await asyncio.sleep(2.0)
        if self.vehicle.telemetry().in_air:
            # Adopt first (hold), configure after: the parameter round trips must not delay it.
            self._feed(Connected(True, False))
            if await self._configure_autopilot():
                self._feed(AutopilotConfigured())
        else:
            configured = await self._configure_autopilot()
            # Looked at again after the round trips: airborne now means adopt, never READY.
            self._feed(Connected(self.vehicle.telemetry().in_air, configured))
        if self._hooks is not None:
            self._hooks.on_ready()

    async def _wait_ready_or_airborne(self, timeout_s: float) -> None:
        """Wait for readiness; return at once if the vehicle reports being in the air.

        A restart in flight adopts the copter with a hold, which needs no readiness: the health
        flags come with ArduPilot's 1 Hz HEARTBEAT/SYS_STATUS and would delay it by up to 1 s.
        "On the ground" is only believed once the landed state has had ``IN_AIR_REPORT_S``
        since the connection to arrive (EXTENDED_SYS_STATE comes at 1-2 Hz; before it the
        adapter reports ``in_air`` False): an autopilot that is ready at once (a restart over an
        airborne copter) must not be taken for one standing on the ground.
        """
        loop = asyncio.get_running_loop()
        landed_state_due_s = loop.time() + IN_AIR_REPORT_S
        ready = asyncio.create_task(self.vehicle.wait_ready(timeout_s), name="wait-ready")
        try:
            while not ready.done() or loop.time() < landed_state_due_s:
                if self.vehicle.telemetry().in_air:
                    return
                if ready.done():
                    ready.result()  # a failed wait raises now
                    await asyncio.sleep(AIRBORNE_POLL_S)
                else:
                    await asyncio.wait({ready}, timeout=AIRBORNE_POLL_S)
            ready.result()
        finally:
            if not ready.done():
                ready.cancel()
                with contextlib.suppress(asyncio.CancelledError, VehicleError):
                    await ready

    async def _configure_autopilot(self) -> bool:
        """Write the service-death cover (speed, GUID_TIMEOUT, RTL altitude); whether it took."""
        cfg = self.config
        try:
            await asyncio.wait_for(configure_autopilot(cfg, self.vehicle), ACTION_TIMEOUT_S)
        except Exception as exc:  # start stays refused: the service-death cover is missing
            log_event(_log, "autopilot_configure_failed", logging.ERROR, error=str(exc))
            return False
        log_event(
            _log,
            "autopilot_configured",
            max_speed_m_s=cfg.control.max_speed_m_s,
            guided_timeout_s=cfg.failsafe.guided_timeout_s,
            rtl_altitude_m=cfg.failsafe.rtl_altitude_effective_m,
        )
        return True

    async def _shutdown(self) -> None:
        self.watchdog.disarm()
        if self._hooks is not None:
            self._hooks.on_stopping(self._tick_count)
        self.machine, effects = machine.step(
            self.machine, Shutdown(self.vehicle.telemetry().in_air), self._clock()
        )
        await self.executor.perform_final(effects)
        self._publish(self.vehicle.telemetry())
        try:
            await asyncio.wait_for(self.vehicle.close(), 5.0)
        except (VehicleError, TimeoutError) as exc:
            log_event(_log, "vehicle_close_failed", logging.ERROR, error=str(exc))

    # ------------------------------------------------------------------ commands

    async def handle_command(self, command: MissionCommand) -> CommandAck:
        """Accept or refuse a verified GCS command (fast: vehicle actions run as a task)."""
        try:
            ack = self._feed(Command(command, self.vehicle.telemetry(), self._wall_clock()))
            accepted, reason = (ack.accepted, ack.reason) if ack else (False, "internal_error")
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
        self.executor.count(f"cmd_{command.verb.value}_{'accepted' if accepted else 'refused'}")
        return CommandAck(
            command_id=command.command_id,
            uav_id=self.config.uav_id,
            accepted=accepted,
            reason=reason[:500],
            state=self.state,
        )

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
                self._tick(start_s)
            except Exception:  # nothing may kill the loop: hold and report
                self.executor.count("tick_error")
                _log.exception("tick failed")
                self._feed(InternalError("tick"))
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

    def _tick(self, now_s: float) -> None:
        self._tick_count += 1
        if self._bus is not None:
            self._bus.flush_states()  # peer states do not wake the loop on arrival
        telemetry = self.vehicle.telemetry()
        position = (
            self.frame.to_local(telemetry.lat_deg, telemetry.lon_deg)
            if is_valid_fix(telemetry.lat_deg, telemetry.lon_deg)
            else None
        )
        obstacles: list[Obstacle] = []
        stale: frozenset[str] = frozenset()
        orphans: tuple[Orphan, ...] = ()
        plus: PlusCommand | None = None
        if position is not None and telemetry_fresh(self.machine.config, telemetry, now_s):
            obstacles, stale, orphans, peers = self._obstacles(now_s)
            if self._plus is not None and self.state == MissionState.AVOIDING:
                plus = self._plus_command(position, telemetry, peers)
        stall_fired = self.watchdog.fired
        if stall_fired:
            self.watchdog.acknowledge()
        self._feed(
            Tick(
                telemetry,
                position,
                tuple(obstacles),
                gcs_present=self._bus.gcs_present if self._bus is not None else None,
                stall_fired=stall_fired,
                stale_peers=stale,
                orphans=orphans,
                plus=plus,
            )
        )
        law, setpoint = self.executor.last_law, self.executor.last_setpoint
        if position is not None:
            self.last_tick = TickRecord(position, law, setpoint)
        self._publish(telemetry)
        if self._bus is not None and self._bus.status_due():
            self._publish_status(law, plus, position)
        if self.recorder is not None and position is not None and self.state in AIRBORNE_STATES:
            # Built on the recorder's thread (the tick stays short); the arguments are
            # immutable snapshots, the obstacle list is this tick's own.
            self.recorder.record_deferred(
                records.tick_record,
                now_s=now_s,
                state=self.state,
                telemetry=telemetry,
                position=position,
                law=law,
                setpoint=setpoint,
                obstacles=obstacles,
                statics=len(self.machine.all_static_obstacles),
                mission_progress=self.machine.mission_progress,
                period_error_s=self._period_error_s,
                compute_s=self.stats.last_compute_s,
            )
        self._periodic(now_s)

    def _obstacles(
        self, now_s: float
    ) -> tuple[list[Obstacle], frozenset[str], tuple[Orphan, ...], list[PeerState]]:
        own = self.config.control.vehicle_radius_m
        out = list(self._grown_statics())
        stale: list[str] = []
        orphans: list[Orphan] = []
        peers: list[PeerState] = []
        for entry in self.peer_table.entries(now_s):
            state = entry.state
            if entry.stale:
                stale.append(state.uav_id)
            if not is_valid_fix(state.lat_deg, state.lon_deg):
                continue
            x, y = self.frame.to_local(state.lat_deg, state.lon_deg)
            out.append(Obstacle(x, y, entry.obstacle_radius_m + own))
            if entry.orphan:
                orphans.append(Orphan(state.uav_id, Vec2(x, y), entry.age_s))
            if self._plus is not None:
                peers.append(
                    PeerState(
                        state.uav_id,
                        Vec2(x, y),
                        Vec2(state.velocity_east_m_s, state.velocity_north_m_s),
                        entry.age_s,
                        entry.obstacle_radius_m + own,
                        cooperative=state.state == MissionState.AVOIDING and not entry.stale,
                    )
                )
        return out, frozenset(stale), tuple(orphans), peers

    def _grown_statics(self) -> tuple[Obstacle, ...]:
        """The static obstacles and exclusion zones grown by our own radius (local frame).

        Rebuilt only when the machine's obstacle tuples change (``set_obstacles``, a mission),
        not per tick: with a few hundred obstacles that was a few hundred objects every tick.
        """
        m = self.machine
        key = self._grown_key
        if key is None or key[0] is not m.static_obstacles or key[1] is not m.fence_obstacles:
            own = self.config.control.vehicle_radius_m
            self._grown = tuple(
                Obstacle(o.x_m, o.y_m, o.radius_m + own) for o in m.all_static_obstacles
            )
            self._grown_key = (m.static_obstacles, m.fence_obstacles)
        return self._grown

    def _plus_command(
        self, position: Vec2, telemetry: Telemetry, peers: list[PeerState]
    ) -> PlusCommand | None:
        """mapof_plus's command; (re)plans the route off the loop when goal or obstacles change."""
        law, goal = self._plus, self.goal
        if law is None or goal is None:
            return None
        statics = self.machine.all_static_obstacles
        key = (goal, statics)
        if key != self._plus_key:
            law.set_static_obstacles(list(self._grown_statics()))
            law.set_route(None)
            self._plus_key = key
            self._plan_route(position, goal, key, replace_running=True)
        velocity = Vec2(telemetry.velocity_east_m_s, telemetry.velocity_north_m_s)
        command = law.command(position, velocity, goal, peers)
        if command.replan_needed:
            self._plan_route(position, goal, key, replace_running=False)
        return command

    def _plan_route(
        self, start: Vec2, goal: Vec2, key: tuple[object, ...], *, replace_running: bool
    ) -> None:
        law = self._plus
        if law is None or not law.obstacles:
            return  # nothing to route around: mapof_plus flies straight at the goal
        if self._route_job is not None and not self._route_job.done():
            if not replace_running:
                return
            self._route_job.cancel()
        yielded = law.yield_discs
        job = asyncio.get_running_loop().run_in_executor(
            None, plan_route_yielding, start, goal, law.obstacles, yielded, law.params, law.plus
        )
        self._route_job = job
        self.executor.count("route_plan")
        job.add_done_callback(lambda done: self._install_route(done, key, yielded))

    def _install_route(
        self,
        job: asyncio.Future[tuple[Route | None, bool]],
        key: tuple[object, ...],
        yielded: tuple[Obstacle, ...],
    ) -> None:
        if job.cancelled():
            return
        error = job.exception()
        if error is not None:
            self.executor.count("route_plan_error")
            log_event(_log, "route_plan_failed", logging.ERROR, error=repr(error))
            return
        route, yield_dropped = job.result()
        if self._plus is None or key != self._plus_key:
            return  # planned for a goal or obstacle set that has changed since
        if yield_dropped:  # the yielded-to peers shut every way: route around the statics
            self._plus.drop_yield_discs(yielded)
            self.executor.count("route_yield_dropped")
        self._plus.set_route(route)
        log_event(
            _log,
            "route_planned",
            points=len(route.points) if route else 0,
            length_m=round(route.length_m, 2) if route else None,
        )

    # ------------------------------------------------------------------ output

    def _publish(self, telemetry: Telemetry) -> None:
        if self._bus is None:
            return
        if not records.publishable(telemetry):
            self.executor.count("publish_skipped_no_fix")
            skipped = self.counters["publish_skipped_no_fix"]
            if skipped == 1 or skipped % 200 == 0:
                log_event(_log, "publish_skipped_no_fix", logging.WARNING, skipped=skipped,
                          state=self.state.value)
            return
        self._seq += 1
        encoder = self._state_encoder
        if encoder is None:
            control = self.config.control
            encoder = self._state_encoder = self._bus.state_encoder(
                boot_id=self._boot_id,
                radius_m=control.vehicle_radius_m,
                max_speed_m_s=control.max_speed_m_s,
            )
        # UavState's document without a model per tick (a bad value still raises pydantic's
        # ValidationError here, as the model does).
        payload = records.uav_state_json(
            encoder,
            telemetry,
            self.state,
            seq=self._seq,
            stamp_s=self._clock(),
            tick_rate_hz=self._published_rate_hz,
            period_error_p99_ms=self._published_p99_ms,
        )
        try:
            self._bus.publish_state_json(payload, encoder, self.state)
        except Exception as exc:
            self.executor.count("publish_error")
            log_event(_log, "publish_failed", logging.WARNING, error=str(exc))

    def _publish_status(
        self, law: LawResult | None, plus: PlusCommand | None, position: Vec2 | None
    ) -> None:
        """The display-only status (<= 2 Hz, the bus adds its counters and alerts)."""
        assert self._bus is not None
        target: tuple[float, float] | None = None
        region = law.region if law is not None else None
        waypoint_index = waypoint_count = None
        if plus is not None:  # mapof_plus: its carrot / tangent point and the route flown
            region = plus.region
            target = (plus.temporary_target.x, plus.temporary_target.y)
            if plus.route:
                waypoint_count = len(plus.route)
                waypoint_index = min(
                    range(waypoint_count),
                    key=lambda i: math.hypot(plus.route[i].x - plus.temporary_target.x,
                                             plus.route[i].y - plus.temporary_target.y),
                )
        elif law is not None and law.region in (2, 3):
            partition = law.partition
            if partition is not None:  # region 2 steers to g1*, region 3 to g2*
                point = partition.g1 if law.region == 2 else partition.g2
                target = (point.x, point.y)
        goal = self.goal
        distance = (
            math.hypot(goal.x - position.x, goal.y - position.y)
            if goal is not None and position is not None
            else None
        )
        try:
            self._bus.publish_status(
                region=region,
                temporary_target=target,
                waypoint_index=waypoint_index,
                waypoint_count=waypoint_count,
                goal_distance_m=distance,
                display=self._status_display(goal, plus.route if plus is not None else ()),
            )
        except Exception as exc:  # display only: never let it disturb the loop
            self.executor.count("status_error")
            log_event(_log, "status_failed", logging.WARNING, error=str(exc))

    def _status_display(self, goal: Vec2 | None, route: Sequence[Vec2] = ()) -> dict[str, Any]:
        """The status fields a map needs: origin, r_m / r_d, goal, route, mission k/n and points.

        The route's and the mission's points are built as ``LocalPoint`` models once per route
        and per mission, not per status: pydantic takes model instances as they are, and a
        256-waypoint mission cost ~0.5 ms of dicts and their validation per status (2 Hz).
        """
        origin = self.config.origin
        progress = self.machine.mission_progress
        return {
            "route": self._status_route(route),
            "origin_lat_deg": origin.lat_deg, "origin_lon_deg": origin.lon_deg,
            "origin_alt_amsl_m": origin.alt_amsl_m,
            "r_m_m": self.config.mapof.r_m, "r_d_m": self.config.mapof.r_d,
            "goal": None if goal is None else {"x_m": goal.x, "y_m": goal.y},
            "mission_reached": progress[0] if progress is not None else None,
            "mission_count": progress[1] if progress is not None else None,
            "mission_waypoints": self._status_waypoints(),
        }

    def _status_route(self, route: Sequence[Vec2]) -> list[LocalPoint]:
        """At most 64 of the route's points (the last one kept), built once per route."""
        if route is not self._status_route_key:
            step = max(1, math.ceil(len(route) / 64))
            points = list(route[::step])[:63]
            if route and points[-1] != route[-1]:
                points.append(route[-1])
            self._status_route_points = [LocalPoint(x_m=p.x, y_m=p.y) for p in points]
            self._status_route_key = route
        return self._status_route_points

    def _status_waypoints(self) -> list[LocalPoint]:
        """The mission's waypoints for the display, built once per mission."""
        waypoints = self.machine.waypoints
        if waypoints is not self._status_waypoints_key:
            # Millimetres are plenty for a display and keep 256 points at ~10 KB.
            self._status_waypoint_points = [
                LocalPoint(x_m=round(w.goal.x, 3), y_m=round(w.goal.y, 3)) for w in waypoints
            ]
            self._status_waypoints_key = waypoints
        return self._status_waypoint_points

    def _periodic(self, now_s: float) -> None:
        if self._hooks is not None:
            try:
                self._hooks.on_tick(self.state.value, self._tick_count)
            except Exception:
                self.executor.count("hook_error")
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

    def _mission_header(self, effect: OpenMission, path: str) -> dict[str, Any]:
        return records.mission_header(
            self.config, effect, path=path, t_s=self._clock(), wall_s=self._wall_clock()
        )
