"""The mission state machine as a pure function: ``step(state, event, now_s) -> (state, effects)``.

Everything the service *decides* happens here; nothing here *does* anything. The module imports no
asyncio, no vehicle adapter and no bus (``tests/mission/test_machine.py`` checks it, transitively
for our own modules): the inputs are data (a tick's telemetry sample and obstacles, a command,
an action's outcome) and so are the outputs (``Effect`` values that ``mission/executor.py``
performs on the vehicle, the bus, the recorder and the log).

- ``MachineState`` is one immutable value: the mission state, the reason, the action in flight
  (with its epoch: an outcome of an older action is ignored), the modes tolerated right after an
  action, the link, goal, static obstacles, the law's previous result, the progress (stuck)
  tracker and the once-per-mission failsafe flags.
- ``Tick`` is the per-tick input. Its detectors turn it into discrete events (``LinkLost``,
  ``DownlinkSilent``, ``LinkBack``, ``Stall``, ``ModeChanged``, ``TakeoffReached``, ...) in a
  fixed order; each event, and every other input, goes through one ``Rule`` of ``TABLE``.
- ``TABLE`` is the transition table: which events each state handles and which states each rule
  may enter. The GCS verbs a state accepts, the docs' state diagram
  (``scripts/state_diagram.py`` writes it into docs/service.md) and the tests' expectations all
  come from it; ``step`` refuses to enter a state its rule does not list.

Adding a rule: a new event class (a frozen dataclass with a ``key``), a handler and one ``Rule``
row; a detector in ``_detect`` if a ``Tick`` should raise it. Then regenerate the diagram.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, fields, replace
from enum import StrEnum
from typing import ClassVar, Final

from mapof_service.core.frames import LocalFrame, is_valid_fix
from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.core.goals import check_goal
from mapof_service.core.law import REGION_ATTRACT, LawResult, MapofParams, mapof_law
from mapof_service.core.law_plus import PlusCommand
from mapof_service.core.progress import excused
from mapof_service.mission.monitors import Progress, geofence_breach
from mapof_service.mission.shaping import ShapingLimits, shape_setpoint
from mapof_service.mission.states import COMMANDING_STATES, EXPECTED_MODES
from mapof_service.vehicle.protocol import FlightMode, Setpoint, Telemetry
from peers.wire import CommandVerb, MissionCommand, MissionState

S = MissionState
V = CommandVerb

#: Log levels of ``Log`` effects (the ``logging`` module's numbers, without importing it).
DEBUG: Final = 10
INFO: Final = 20
WARNING: Final = 30
ERROR: Final = 40


class ActionKind(StrEnum):
    """The vehicle actions the executor runs (one at a time; a new one cancels the previous)."""

    TAKEOFF = "takeoff"
    """GUIDED, arm, takeoff to ``RunAction.altitude_m``."""
    GUIDED = "guided"
    """Switch to GUIDED (a resume)."""
    HOLD = "hold"
    LAND = "land"
    RTL = "rtl"


class OnFailure(StrEnum):
    """What a failed or timed-out action leads to."""

    FALLBACK_HOLD = "fallback_hold"
    """Hold (in HOLDING already, with this hold failing: FAILSAFE)."""
    TAKEOFF = "takeoff"
    """In the air: fall back to hold; on the ground: READY ("start failed")."""
    FAILSAFE = "failsafe"
    """The fallback hold itself failed: FAILSAFE."""


# ---------------------------------------------------------------------------------------- config


@dataclass(frozen=True, slots=True)
class MachineConfig:
    """What the decisions depend on (built from ``ServiceConfig`` by ``machine_config``)."""

    frame: LocalFrame
    mapof: MapofParams
    limits: ShapingLimits
    home_alt_amsl_m: float
    """Origin altitude, used when the autopilot has not reported home."""
    telemetry_max_age_s: float
    setpoint_lifetime_s: float
    """How long a setpoint stays valid after the tick that computed it, s."""
    start_timeout_s: float
    arrival_tolerance_m: float
    arrived_action: str
    takeoff_altitude_tolerance_m: float
    takeoff_timeout_s: float
    stuck_time_s: float
    stuck_min_progress_m: float
    gcs_lost_grace_s: float
    gcs_lost_action: str
    geofence_max_distance_m: float
    geofence_max_altitude_m: float
    geofence_action: str
    low_battery_percent: float
    shutdown_action: str
    action_timeout_s: float = 15.0
    """Upper bound on any single vehicle action, s."""
    vehicle_radius_m: float = 0.0
    """Our own radius, added to the obstacles' when a goal is checked, m."""
    mode_confirm_grace_s: float = 3.0
    """After an action, the mode from before it may still show this long (1 Hz heartbeats), s."""
    orphan_hold_after_s: float = 10.0
    """An airborne orphan silent this long makes a drone within ``orphan_hold_distance_m``
    hold, s."""
    orphan_hold_distance_m: float = 20.0
    """Horizontal distance to an orphan's last position within which to hold, m (0: never)."""
    stuck_crowd_time_s: float = math.inf
    """No progress for this long is stuck even when excused (``core.progress``), s."""


# ----------------------------------------------------------------------------------------- state


@dataclass(frozen=True, slots=True)
class PendingAction:
    """The one vehicle action in flight."""

    kind: ActionKind
    epoch: int
    on_failure: OnFailure
    fallback_reason: str = ""
    """For ``OnFailure.FAILSAFE``: why the hold was commanded."""


@dataclass(frozen=True, slots=True)
class MissionPoint:
    """One mission waypoint in the local frame."""

    goal: Vec2
    altitude_m: float
    """Flight altitude to it, above home, m."""
    hold_s: float = 0.0
    """Hover time at it, s."""


@dataclass(frozen=True, slots=True)
class MachineState:
    """The whole decision state of one drone's service (immutable; ``step`` returns a new one)."""

    config: MachineConfig
    mission: MissionState = S.CONNECTING
    reason: str = "starting"
    epoch: int = 0
    """Incremented by every action start or cancel: outcomes of older actions are ignored."""
    action: PendingAction | None = None
    stale_mode: FlightMode | None = None
    """The mode from before the last action, tolerated until ``stale_mode_until_s``."""
    stale_mode_until_s: float = 0.0
    link_ok: bool = False
    link_back_at_s: float | None = None
    """The FCU link came back at this time in ``failsafe`` in the air; the decision (hold, or
    stand down for a mode we did not command) waits for a HEARTBEAT received since, at most
    ``LINK_BACK_MODE_WAIT_S``."""
    autopilot_configured: bool = False
    goal: Vec2 | None = None
    altitude_m: float = 0.0
    """Flight altitude above home, m."""
    static_obstacles: tuple[Obstacle, ...] = ()
    previous_law: LawResult | None = None
    progress: Progress = field(default_factory=Progress)
    takeoff_started_s: float = 0.0
    gcs_lost_since_s: float | None = None
    gcs_action_done: bool = False
    battery_rtl_done: bool = False
    stale_peers: frozenset[str] = frozenset()
    setpoint_expiries_seen: int = 0
    """``Telemetry.setpoint_expiries`` at the last tick (a rise is a ``SetpointExpired``)."""
    orphan_holds_done: frozenset[str] = frozenset()
    """Orphans this drone already held for (once each while they stay orphans)."""
    waypoints: tuple[MissionPoint, ...] = ()
    """The mission's waypoints (local); ``goal`` is ``waypoints[reached]`` while it lasts."""
    reached: int = 0
    """Mission progress: waypoints reached (``reached/len(waypoints)``)."""
    mission_end: str = "hold"
    """After the last waypoint: hold, land or rtl."""
    waypoint_hold_until_s: float | None = None
    """While hovering at a waypoint with a hold time: until when, monotonic s."""
    fence_obstacles: tuple[Obstacle, ...] = ()
    """The mission's exclusion zones, avoided besides ``static_obstacles``."""

    @property
    def all_static_obstacles(self) -> tuple[Obstacle, ...]:
        """The static obstacles and the mission's exclusion zones (own radius not added)."""
        return self.static_obstacles + self.fence_obstacles

    @property
    def mission_progress(self) -> tuple[int, int] | None:
        """``(k, n)``: waypoints reached of the mission's ``n`` (``None``: no mission)."""
        return (self.reached, len(self.waypoints)) if self.waypoints else None

    @property
    def expected_modes(self) -> frozenset[FlightMode] | None:
        """Modes the vehicle must be in now (``None``: not checked, e.g. an action is running)."""
        if self.action is not None:
            return None
        return EXPECTED_MODES.get(self.mission)


#: ``MachineState``'s field names, in order (the slots ``with_control`` copies).
_STATE_FIELDS: Final = tuple(f.name for f in fields(MachineState))


def with_control(m: MachineState, previous_law: LawResult, progress: Progress) -> MachineState:
    """``replace(m, previous_law=previous_law, progress=progress)``: the tick's one state copy.

    Sets the slots directly: ``dataclasses.replace`` also walks the 30 ``Field`` objects, builds
    a keyword dict and calls ``__init__``, and on the 20 Hz tick, where every call runs cold,
    that copy cost ~33 µs on the test VM (cold in isolation ~85 µs, this ~50 µs).
    ``MachineState`` has no ``__post_init__`` and no init-only fields, so the value is the same
    (tests/mission/test_machine.py pins it).
    """
    new = object.__new__(MachineState)
    for name in _STATE_FIELDS:
        object.__setattr__(new, name, getattr(m, name))
    object.__setattr__(new, "previous_law", previous_law)
    object.__setattr__(new, "progress", progress)
    return new


def initial_state(
    config: MachineConfig,
    *,
    goal: Vec2 | None,
    altitude_m: float,
    static_obstacles: Iterable[Obstacle] = (),
) -> MachineState:
    """The state at start-up: CONNECTING, with the configured goal and obstacles."""
    return MachineState(
        config=config, goal=goal, altitude_m=altitude_m, static_obstacles=tuple(static_obstacles)
    )


# ---------------------------------------------------------------------------------------- events


@dataclass(frozen=True, slots=True)
class Event:
    """An input of ``step``; ``key`` names it in the table."""

    key: ClassVar[str] = ""


@dataclass(frozen=True, slots=True)
class Orphan:
    """A peer whose service went silent while airborne (the peer table keeps it an obstacle)."""

    peer_id: str
    position: Vec2
    """Its last known local position, m."""
    silent_for_s: float
    """Time since its last state, s."""


@dataclass(frozen=True, slots=True)
class Tick(Event):
    """One control tick: the cached telemetry and what the shell gathered for the law."""

    key: ClassVar[str] = "tick"
    telemetry: Telemetry
    position: Vec2 | None
    """Local position, m (``None`` without a valid fix)."""
    obstacles: tuple[Obstacle, ...] = ()
    """Static obstacles and peers, radii already grown by this drone's radius."""
    gcs_present: bool | None = None
    """``None``: no GCS ever seen (or no bus)."""
    stall_fired: bool = False
    """The stall watchdog fired since the last tick."""
    stale_peers: frozenset[str] = frozenset()
    orphans: tuple[Orphan, ...] = ()
    """Airborne orphans (peers lost in the air), from the peer table."""
    plus: PlusCommand | None = None
    """mapof_plus's command for this tick (the shell owns that law's route and memory and
    evaluates it while avoiding); ``None``: the paper's law is evaluated here."""


@dataclass(frozen=True, slots=True)
class Connected(Event):
    """Start-up is done: the FCU link is up (and the autopilot configured, or not)."""

    key: ClassVar[str] = "connected"
    in_air: bool
    autopilot_configured: bool


@dataclass(frozen=True, slots=True)
class AutopilotConfigured(Event):
    """The service-death cover was written after ``Connected`` (an adoption in the air).

    In the air the service holds first and configures after, so the adoption does not wait on
    the parameter round trips.
    """

    key: ClassVar[str] = "autopilot_configured"


@dataclass(frozen=True, slots=True)
class ConnectFailed(Event):
    """One connection attempt failed (start-up retries)."""

    key: ClassVar[str] = "connect_failed"
    error: str


@dataclass(frozen=True, slots=True)
class Command(Event):
    """A verified GCS command, with the telemetry and FCU wall time at its arrival."""

    key: ClassVar[str] = "command"
    """Table rules are keyed by the verb instead (``event_key``)."""
    command: MissionCommand
    telemetry: Telemetry
    wall_s: float


@dataclass(frozen=True, slots=True)
class ActionDone(Event):
    """The action of ``epoch`` completed; ``mode_before`` is the mode when it started."""

    key: ClassVar[str] = "action_done"
    epoch: int
    mode_before: FlightMode


@dataclass(frozen=True, slots=True)
class ActionFailed(Event):
    """The action of ``epoch`` failed (the autopilot refused, the link was down, ...)."""

    key: ClassVar[str] = "action_failed"
    epoch: int
    error: str
    in_air: bool
    mode_changed: bool = False
    """The adapter ended it because a HEARTBEAT showed a mode the service did not command
    (``VehicleRefused`` MODE_CHANGED): a pilot or an autopilot failsafe took over."""


@dataclass(frozen=True, slots=True)
class ActionTimedOut(Event):
    """The action of ``epoch`` did not finish within its timeout."""

    key: ClassVar[str] = "action_timed_out"
    epoch: int
    timeout_s: float
    in_air: bool


@dataclass(frozen=True, slots=True)
class Shutdown(Event):
    """The service is stopping (SIGTERM/SIGINT)."""

    key: ClassVar[str] = "shutdown"
    in_air: bool


@dataclass(frozen=True, slots=True)
class InternalError(Event):
    """A tick raised: a bug; the service must still end in a defined state."""

    key: ClassVar[str] = "internal_error"
    detail: str = ""


# Discrete events a Tick's detectors raise (tests also feed them directly).


@dataclass(frozen=True, slots=True)
class LinkLost(Event):
    """No heartbeat from the FCU (``link_alive`` false)."""

    key: ClassVar[str] = "link_lost"
    age_s: float = math.nan


@dataclass(frozen=True, slots=True)
class DownlinkSilent(Event):
    """Heartbeats still arrive but the position is older than ``telemetry_max_age_s``."""

    key: ClassVar[str] = "downlink_silent"
    age_s: float = math.nan


@dataclass(frozen=True, slots=True)
class LinkBack(Event):
    """Fresh telemetry after a loss (in the air: once the mode is known, or after the wait)."""

    key: ClassVar[str] = "link_back"
    in_air: bool = True
    mode: FlightMode | None = None
    """The mode the vehicle reports then (``None``: not given, taken as ours)."""
    mode_seen: bool = True
    """``mode`` comes from a report received after the link came back (False: the wait for one
    ran out and ``mode`` is the last one from before)."""


@dataclass(frozen=True, slots=True)
class Stall(Event):
    """The stall watchdog fired (it already commanded the hold from its own thread)."""

    key: ClassVar[str] = "stall"


@dataclass(frozen=True, slots=True)
class SetpointExpired(Event):
    """The adapter's deadman ended a setpoint: no newer one arrived within its validity.

    The deadman (its own thread) has zeroed the stream and stops it (BRAKE); the adapter refuses
    setpoints until the next GUIDED switch. Seen as a rise of ``Telemetry.setpoint_expiries``.
    """

    key: ClassVar[str] = "setpoint_expired"
    expiries: int = 1


@dataclass(frozen=True, slots=True)
class ModeChanged(Event):
    """A known mode outside the state's expected set: a pilot or an autopilot failsafe."""

    key: ClassVar[str] = "mode_changed"
    mode: FlightMode = FlightMode.LOITER


@dataclass(frozen=True, slots=True)
class TakeoffReached(Event):
    """The takeoff altitude is reached."""

    key: ClassVar[str] = "takeoff_reached"
    alt_rel_m: float = 0.0


@dataclass(frozen=True, slots=True)
class TakeoffTimedOut(Event):
    """The takeoff altitude was not reached within ``takeoff_timeout_s``."""

    key: ClassVar[str] = "takeoff_timeout"
    alt_rel_m: float = 0.0


@dataclass(frozen=True, slots=True)
class Touchdown(Event):
    """On the ground after LAND or RTL."""

    key: ClassVar[str] = "touchdown"


@dataclass(frozen=True, slots=True)
class LowBattery(Event):
    """Battery at or below ``low_battery_percent``."""

    key: ClassVar[str] = "low_battery"
    percent: float = 0.0


@dataclass(frozen=True, slots=True)
class GcsLost(Event):
    """The GCS presence is gone for longer than ``gcs_lost_grace_s``."""

    key: ClassVar[str] = "gcs_lost"
    lost_for_s: float = 0.0


@dataclass(frozen=True, slots=True)
class PeerStale(Event):
    """A peer's state became stale (it stays an obstacle with a grown radius)."""

    key: ClassVar[str] = "peer_stale"
    peer_id: str = ""


@dataclass(frozen=True, slots=True)
class OrphanNear(Event):
    """An airborne orphan silent for ``orphan_hold_after_s`` is within the hold distance."""

    key: ClassVar[str] = "orphan_near"
    peer_id: str = ""
    distance_m: float = 0.0
    silent_for_s: float = 0.0


@dataclass(frozen=True, slots=True)
class Geofence(Event):
    """The position is outside the fence."""

    key: ClassVar[str] = "geofence"
    breach: str = ""


@dataclass(frozen=True, slots=True)
class Arrived(Event):
    """Within ``arrival_tolerance_m`` of the goal."""

    key: ClassVar[str] = "arrived"
    distance_m: float = 0.0


@dataclass(frozen=True, slots=True)
class Stuck(Event):
    """No progress toward the goal (see ``core.progress``).

    For ``stuck_time_s`` not counting the excused time (giving way to moving peers, flying the
    planned route unobstructed), or for ``stuck_crowd_time_s`` at all.
    """

    key: ClassVar[str] = "stuck"
    distance_m: float = 0.0
    no_progress_s: float = 0.0
    """Time since the last real progress, s."""
    excused_s: float = 0.0
    """Of that, the time excused (giving way to moving peers, flying the route freely), s."""


# --------------------------------------------------------------------------------------- effects


@dataclass(frozen=True, slots=True)
class Effect:
    """An output of ``step``: something for the executor to do."""


@dataclass(frozen=True, slots=True)
class Transitioned(Effect):
    """The state changed: log it, record it, tell the hooks, publish the state now."""

    from_state: MissionState
    to_state: MissionState
    reason: str


@dataclass(frozen=True, slots=True)
class ReasonChanged(Effect):
    """Same state, new reason (re-entered): logged only."""

    state: MissionState
    reason: str


@dataclass(frozen=True, slots=True)
class SetWatchdog(Effect):
    """Arm (the loop streams setpoints) or disarm the stall watchdog."""

    armed: bool


@dataclass(frozen=True, slots=True)
class SendSetpoint(Effect):
    """Send this setpoint (off the tick path); drop it if still unsent at ``expires_s``."""

    setpoint: Setpoint
    expires_s: float
    epoch: int


@dataclass(frozen=True, slots=True)
class ZeroSetpoint(Effect):
    """End the streamed setpoint now: the adapter's deadman zeroes it and stops the stream.

    No liveness gate (``Vehicle.expire_setpoint``): it is sent because the link looks lost.
    """


@dataclass(frozen=True, slots=True)
class ForgetPeer(Effect):
    """Remove ``peer_id`` from the peer table (a signed ``forget_peer``: it is down)."""

    peer_id: str


@dataclass(frozen=True, slots=True)
class CancelSetpoints(Effect):
    """Drop any setpoint not yet sent (the loop stopped commanding)."""


@dataclass(frozen=True, slots=True)
class RunAction(Effect):
    """Run ``kind`` as the one action in flight (cancelling any other), within ``timeout_s``.

    The executor reports ``ActionDone`` / ``ActionFailed`` / ``ActionTimedOut`` with ``epoch``.
    """

    kind: ActionKind
    epoch: int
    timeout_s: float
    altitude_m: float = 0.0


@dataclass(frozen=True, slots=True)
class CancelAction(Effect):
    """Cancel the action in flight (its outcome will be ignored anyway: the epoch moved on)."""


@dataclass(frozen=True, slots=True)
class FinalAction(Effect):
    """At shutdown: run ``kind`` (hold/land) and wait, bounded (emergency hold if it fails)."""

    kind: ActionKind
    timeout_s: float


@dataclass(frozen=True, slots=True)
class OpenMission(Effect):
    """Open a new flight-recorder file and write its mission header."""

    goal: Vec2 | None
    static_obstacles: tuple[Obstacle, ...]


@dataclass(frozen=True, slots=True)
class CloseMission(Effect):
    """Close the flight-recorder file (the mission is over)."""


@dataclass(frozen=True, slots=True)
class Count(Effect):
    """Increment a service counter."""

    name: str


@dataclass(frozen=True, slots=True)
class Log(Effect):
    """One structured log line (``event=<event> key=value ...``)."""

    event: str
    level: int = INFO
    fields: tuple[tuple[str, object], ...] = ()


@dataclass(frozen=True, slots=True)
class Ack(Effect):
    """The answer to the command being handled."""

    accepted: bool
    reason: str


@dataclass(frozen=True, slots=True)
class LawEvaluated(Effect):
    """The law result of this tick (for the recorder and ``last_tick``)."""

    law: LawResult


def _log(event: str, level: int = INFO, **fields: object) -> Log:
    return Log(event, level, tuple(fields.items()))


# ------------------------------------------------------------------------------------ the table

Outcome = tuple[MachineState, tuple[Effect, ...]]
Handler = Callable[[MachineState, Event, float], Outcome]

_ALL_BUT_STOPPED: Final = frozenset(S) - {S.STOPPED}
_FLYING: Final = frozenset({S.TAKEOFF, S.AVOIDING})
"""States in which the service commands motion (takeoff climb, streamed setpoints)."""
_WITH_ACTIONS: Final = frozenset(
    {S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.HOLDING, S.LANDING, S.RETURNING}
)
"""States that may have an action in flight (entering any other cancels it)."""
_AIRBORNE_VERBS_STATES: Final = frozenset(
    {S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.HOLDING, S.STOOD_DOWN, S.FAILSAFE}
)
_TERMINAL_ACTION_STATES: Final = frozenset({S.HOLDING, S.LANDING, S.RETURNING})
_ACTION_STATE: Final = {"hold": S.HOLDING, "land": S.LANDING, "rtl": S.RETURNING}


@dataclass(frozen=True, slots=True)
class Rule:
    """One row of the transition table: ``key`` handled in ``sources``, may enter ``targets``."""

    key: str
    sources: frozenset[MissionState]
    targets: frozenset[MissionState]
    handler: Handler = field(compare=False)
    note: str = ""
    """What the rule does (for the docs)."""


# ------------------------------------------------------------------------------------- helpers


def _enter(m: MachineState, new: MissionState, reason: str) -> Outcome:
    """Change state (or re-state the reason) without touching the action."""
    old = m.mission
    m = replace(m, mission=new, reason=reason)
    if old == new:
        return m, (ReasonChanged(new, reason),)
    return m, (
        Transitioned(old, new, reason),
        SetWatchdog(armed=new == S.AVOIDING),
    )


def _begin(
    m: MachineState,
    new: MissionState,
    reason: str,
    action: ActionKind | None,
    *,
    on_failure: OnFailure = OnFailure.FALLBACK_HOLD,
    fallback_reason: str = "",
) -> Outcome:
    """Enter ``new`` now and start ``action`` as the one action in flight (``None``: no action)."""
    epoch = m.epoch + 1
    pending = (
        PendingAction(action, epoch, on_failure, fallback_reason) if action is not None else None
    )
    m = replace(m, epoch=epoch, action=pending)
    effects: list[Effect] = [CancelSetpoints(), CancelAction()]
    m, entered = _enter(m, new, reason)
    effects.extend(entered)
    if action is not None:
        effects.append(
            RunAction(action, epoch, m.config.action_timeout_s, altitude_m=m.altitude_m)
        )
    return m, tuple(effects)


def _do(m: MachineState, action: str, reason: str) -> Outcome:
    """A terminal failsafe/GCS action: hold, land or rtl (``continue``: nothing)."""
    if action == "hold":
        return _begin(m, S.HOLDING, reason, ActionKind.HOLD)
    if action == "land":
        return _begin(m, S.LANDING, reason, ActionKind.LAND)
    if action == "rtl":
        return _begin(m, S.RETURNING, reason, ActionKind.RTL)
    return m, ()


def _fallback_hold(m: MachineState, reason: str) -> Outcome:
    if m.mission == S.HOLDING and m.action is not None:
        # The failing action is this state's own hold.
        m = replace(m, action=None)
        return _enter(m, S.FAILSAFE, f"hold failed: {reason}")
    return _begin(
        m,
        S.HOLDING,
        reason,
        ActionKind.HOLD,
        on_failure=OnFailure.FAILSAFE,
        fallback_reason=reason,
    )


def _reset_progress(m: MachineState, now_s: float) -> MachineState:
    return replace(m, previous_law=None, progress=Progress.reset(now_s))


def _resume_avoiding(m: MachineState, reason: str, now_s: float) -> Outcome:
    return _begin(_reset_progress(m, now_s), S.AVOIDING, reason, ActionKind.GUIDED)


def _stop_commanding(m: MachineState, new: MissionState, reason: str) -> Outcome:
    """Cancel the action, stop streaming and enter ``new`` (FAILSAFE, STOOD_DOWN, LANDED)."""
    return _begin(m, new, reason, None)


def telemetry_fresh(config: MachineConfig, telemetry: Telemetry, now_s: float) -> bool:
    """The link is up and the position is at most ``telemetry_max_age_s`` old."""
    age_s = now_s - telemetry.position_stamp_s
    return telemetry.link_alive and age_s <= config.telemetry_max_age_s


# ------------------------------------------------------------------------------------ handlers


def _on_connected(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, Connected)
    m = replace(m, autopilot_configured=e.autopilot_configured)
    if e.in_air:
        # The adopted leg is a mission too: recorded from adoption on.
        m, effects = _begin(
            m, S.HOLDING, "adopted in the air after a restart: holding for the GCS", ActionKind.HOLD
        )
        return m, (OpenMission(m.goal, m.all_static_obstacles), *effects)
    reason = (
        "connected"
        if e.autopilot_configured
        else "connected, autopilot NOT configured (start refused)"
    )
    return _enter(m, S.READY, reason)


def _on_autopilot_configured(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, AutopilotConfigured)
    return replace(m, autopilot_configured=True), ()


def _on_connect_failed(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, ConnectFailed)
    return replace(m, reason=f"connect failed: {e.error}"), ()


def _on_link_lost(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, LinkLost | DownlinkSilent)
    what = "fcu link lost" if isinstance(e, LinkLost) else "fcu link lost (downlink silent)"
    m, effects = _stop_commanding(m, S.FAILSAFE, f"{what}: setpoint zeroed, not commanding")
    return m, (ZeroSetpoint(), *effects)


#: Modes the service may hold over at link-back: its own GUIDED, the deadman's BRAKE (a pilot's
#: BRAKE is not changed by BRAKE), and no report at all.
_LINK_BACK_OURS: Final = frozenset({FlightMode.GUIDED, FlightMode.BRAKE, FlightMode.UNKNOWN})
#: How long a link-back in the air waits for the first HEARTBEAT after it (ArduPilot: 1 Hz), s.
LINK_BACK_MODE_WAIT_S: Final = 1.5


def _on_link_back(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, LinkBack)
    if not e.in_air:
        return _enter(m, S.READY, "fcu link restored on the ground: a new start is needed")
    seen = "seen since" if e.mode_seen else f"last seen (none within {LINK_BACK_MODE_WAIT_S:g} s)"
    if e.mode is not None and e.mode not in _LINK_BACK_OURS:
        # A pilot or an autopilot failsafe chose a mode during the loss: a hold would replace it.
        m, effects = _stop_commanding(
            m,
            S.STOOD_DOWN,
            f"fcu link restored in {e.mode.value} ({seen}), not commanded by the service: "
            "standing down, not holding over it",
        )
        return m, (Count("stood_down"), *effects)
    return _do(m, "hold", "fcu link restored: holding for the GCS (never resumes on its own)")


def _on_stall(m: MachineState, e: Event, now_s: float) -> Outcome:
    # The watchdog thread already commanded the hold; the state follows it, no action.
    m, effects = _begin(m, S.HOLDING, "loop stall: the watchdog commanded hold", None)
    return m, (Count("loop_stall"), *effects)


def _on_setpoint_expired(m: MachineState, e: Event, now_s: float) -> Outcome:
    # The deadman stopped the copter already; hold makes it ours again (and says why).
    m, effects = _do(
        m,
        "hold",
        "setpoint expired: no newer one in time, the adapter's deadman stopped the copter",
    )
    return m, (Count("setpoint_expired"), *effects)


def _on_mode_changed(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, ModeChanged)
    reason = (
        f"mode changed to {e.mode.value} by the pilot or an "
        f"autopilot failsafe in {m.mission.value}: standing down"
    )
    m, effects = _stop_commanding(m, S.STOOD_DOWN, reason)
    return m, (Count("stood_down"), *effects)


def _on_takeoff_reached(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, TakeoffReached)
    if m.reached < len(m.waypoints):  # a mission's takeoff altitude: on to its waypoint's
        m = replace(m, altitude_m=m.waypoints[m.reached].altitude_m)
    return _resume_avoiding(m, f"takeoff done at {e.alt_rel_m:.1f} m", now_s)


def _on_takeoff_timeout(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, TakeoffTimedOut)
    return _do(
        m,
        "hold",
        f"takeoff timeout: {e.alt_rel_m:.1f} m after {m.config.takeoff_timeout_s:g} s",
    )


def _on_touchdown(m: MachineState, e: Event, now_s: float) -> Outcome:
    m, effects = _stop_commanding(m, S.LANDED, "on the ground")
    return m, (*effects, CloseMission())


def _on_low_battery(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, LowBattery)
    m = replace(m, battery_rtl_done=True)
    m, effects = _do(
        m, "rtl", f"low battery: {e.percent:.0f} % <= {m.config.low_battery_percent:g} %"
    )
    return m, (Count("low_battery"), *effects)


def _on_gcs_lost(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, GcsLost)
    action = m.config.gcs_lost_action
    if action not in _ACTION_STATE:
        return m, ()
    m = replace(m, gcs_action_done=True)
    m, effects = _do(m, action, f"gcs presence lost for {e.lost_for_s:.1f} s: {action}")
    return m, (Count("gcs_lost_action"), *effects)


def _on_peer_stale(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, PeerStale)
    return m, (
        _log("peer_stale", INFO, peer=e.peer_id, state=m.mission.value, action="avoid_grown"),
    )


def _on_orphan_near(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, OrphanNear)
    m = replace(m, orphan_holds_done=m.orphan_holds_done | {e.peer_id})
    m, effects = _do(
        m,
        "hold",
        f"airborne orphan {e.peer_id} silent for {e.silent_for_s:.0f} s, {e.distance_m:.1f} m "
        f"away (<= {m.config.orphan_hold_distance_m:g} m): hold",
    )
    return m, (Count("orphan_hold"), *effects)


def _on_geofence(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, Geofence)
    action = m.config.geofence_action
    if m.mission == S.HOLDING and action == "hold":
        return m, ()
    m, effects = _do(m, action, f"geofence: {e.breach}")
    return m, (Count("geofence"), *effects)


def _on_arrived(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, Arrived)
    reason = f"arrived within {e.distance_m:.2f} m of the goal"
    if m.waypoints:
        reason = (
            f"mission done ({m.reached}/{len(m.waypoints)}): arrived within "
            f"{e.distance_m:.2f} m of the last waypoint, then {m.mission_end}"
        )
        if m.mission_end == "land":
            return _begin(m, S.LANDING, reason, ActionKind.LAND)
        if m.mission_end == "rtl":
            return _begin(m, S.RETURNING, reason, ActionKind.RTL)
        return _begin(m, S.ARRIVED, reason, ActionKind.HOLD)
    if m.config.arrived_action == "land":
        return _begin(m, S.LANDING, reason, ActionKind.LAND)
    return _begin(m, S.ARRIVED, reason, ActionKind.HOLD)


def _on_stuck(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, Stuck)
    cfg = m.config
    if e.no_progress_s > 0.0 and e.no_progress_s - e.excused_s <= cfg.stuck_time_s:
        why = (f"for {e.no_progress_s:.1f} s, {e.excused_s:.1f} s of it giving way to moving "
               f"peers or on the route (the crowd limit {cfg.stuck_crowd_time_s:g} s)")
    elif e.excused_s > 0.0:
        why = (f"for {cfg.stuck_time_s:g} s besides {e.excused_s:.1f} s giving way to moving "
               "peers or on the route")
    else:
        why = f"for {cfg.stuck_time_s:g} s"
    m, effects = _do(
        m,
        "hold",
        f"stuck: no progress of {cfg.stuck_min_progress_m:g} m toward the goal {why} "
        f"({e.distance_m:.1f} m to go)",
    )
    return m, (Count("stuck"), *effects)


def _on_internal_error(m: MachineState, e: Event, now_s: float) -> Outcome:
    return _fallback_hold(m, "internal error in the control loop")


def _on_action_done(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, ActionDone)
    if m.action is None or e.epoch != m.epoch:
        return m, ()
    # The ack can arrive before a HEARTBEAT shows the new mode (1 Hz on ArduPilot): the mode
    # from before the action is not a pilot's switch for a short while.
    return replace(
        m,
        action=None,
        stale_mode=e.mode_before,
        stale_mode_until_s=now_s + m.config.mode_confirm_grace_s,
    ), ()


def _on_action_failed(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, ActionFailed | ActionTimedOut)
    pending = m.action
    if pending is None or e.epoch != m.epoch:
        return m, ()
    error = e.error if isinstance(e, ActionFailed) else f"timed out after {e.timeout_s:g} s"
    logged = _log("action_failed", ERROR, state=m.mission.value, error=error)
    if isinstance(e, ActionFailed) and e.mode_changed and e.in_air:
        # Someone else took the switch while our command was out: a fallback hold would
        # replace their mode with BRAKE. Stand down, as for a mode change seen by a tick.
        m, effects = _stop_commanding(
            replace(m, action=None),
            S.STOOD_DOWN,
            f"{pending.kind.value} ended: a mode not commanded by the service was seen "
            f"({error}): standing down, no fallback hold over it",
        )
        return m, (logged, Count("stood_down"), *effects)
    if pending.on_failure is OnFailure.TAKEOFF:
        if e.in_air:
            m, effects = _fallback_hold(m, f"takeoff failed in the air: {error}")
        else:
            m, effects = _enter(replace(m, action=None), S.READY, f"start failed: {error}")
    elif pending.on_failure is OnFailure.FAILSAFE:
        m = replace(m, action=None)
        m, effects = _enter(m, S.FAILSAFE, f"{pending.fallback_reason}; hold failed too: {error}")
    else:
        m, effects = _fallback_hold(m, f"{m.mission.value} action failed: {error}")
    return m, (logged, *effects)


def _on_shutdown(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, Shutdown)
    cfg = m.config
    effects: list[Effect] = [CancelSetpoints(), CancelAction(), SetWatchdog(armed=False)]
    if e.in_air and m.mission in COMMANDING_STATES | {S.FAILSAFE}:
        action = cfg.shutdown_action
        effects.append(_log("shutdown_action", INFO, action=action, state=m.mission.value))
        kind = ActionKind.HOLD if action == "hold" else ActionKind.LAND
        effects.append(FinalAction(kind, cfg.action_timeout_s))
    m = replace(m, epoch=m.epoch + 1, action=None)
    m, entered = _enter(m, S.STOPPED, f"service stopped (final action: {cfg.shutdown_action})")
    return m, (*effects, *entered)


# ------------------------------------------------------------------------------------- commands


def _refuse(m: MachineState, reason: str) -> Outcome:
    return m, (Ack(False, reason),)


def _set_goal(m: MachineState, command: MissionCommand, now_s: float) -> MachineState:
    assert command.goal_lat_deg is not None and command.goal_lon_deg is not None
    goal = m.config.frame.to_local(command.goal_lat_deg, command.goal_lon_deg)
    altitude = m.altitude_m
    if command.goal_alt_rel_m is not None and command.goal_alt_rel_m > 0.5:
        altitude = min(command.goal_alt_rel_m, m.config.geofence_max_altitude_m)
    m = replace(m, goal=goal, altitude_m=altitude, waypoints=(), reached=0,
                waypoint_hold_until_s=None, fence_obstacles=())
    return _reset_progress(m, now_s)


def _goal_problem(m: MachineState, goal: Vec2) -> str | None:
    """Why ``goal`` cannot be flown to (core.goals.check_goal), or None."""
    cfg = m.config
    own = cfg.vehicle_radius_m
    verdict = check_goal(
        goal,
        [(o.x_m, o.y_m, o.radius_m + own) for o in m.all_static_obstacles],
        cfg.mapof.r_m,
        cfg.geofence_max_distance_m,
    )
    return None if verdict.valid else f"unreachable_goal: {verdict.reason}"


def _on_set_goal(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, Command)
    new = _set_goal(m, e.command, now_s)
    assert new.goal is not None
    problem = _goal_problem(new, new.goal)
    if problem is not None:
        return _refuse(m, problem)
    return new, (Ack(True, f"goal set to ({new.goal.x:.1f}, {new.goal.y:.1f}) m"),)


def _on_set_obstacles(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, Command) and e.command.obstacles is not None
    frame = m.config.frame
    obstacles = tuple(
        Obstacle(*frame.to_local(o.lat_deg, o.lon_deg), o.radius_m) for o in e.command.obstacles
    )
    m = replace(m, static_obstacles=obstacles, previous_law=None)
    return m, (Ack(True, f"{len(obstacles)} static obstacles"),)


def _on_forget_peer(m: MachineState, e: Event, now_s: float) -> Outcome:
    assert isinstance(e, Command) and e.command.peer_id is not None
    peer_id = e.command.peer_id
    return m, (
        ForgetPeer(peer_id),
        Count("forget_peer"),
        _log("peer_forgotten_by_command", WARNING, peer=peer_id, issuer=e.command.issuer),
        Ack(True, f"peer {peer_id} forgotten (no longer avoided until it publishes again)"),
    )


_GROUND_STATES: Final = frozenset({S.READY, S.LANDED})


def _on_mission(m: MachineState, e: Event, now_s: float) -> Outcome:
    """A new mission: every waypoint through check_goal (refused by index), then flown."""
    assert isinstance(e, Command)
    command = e.command
    assert command.waypoints is not None and command.mission_end is not None
    frame = m.config.frame
    fences = tuple(
        Obstacle(*frame.to_local(o.lat_deg, o.lon_deg), o.radius_m)
        for o in command.obstacles or ()
    )
    ceiling = m.config.geofence_max_altitude_m
    points: list[MissionPoint] = []
    for w in command.waypoints:
        goal = (
            frame.to_local(w.lat_deg, w.lon_deg)
            if w.lat_deg is not None and w.lon_deg is not None
            else Vec2(float(w.x_m or 0.0), float(w.y_m or 0.0))
        )
        points.append(MissionPoint(goal, min(w.alt_rel_m, ceiling), w.hold_s))
    trial = replace(m, fence_obstacles=fences)
    problems = []
    for index, point in enumerate(points):
        problem = _goal_problem(trial, point.goal)
        if problem is not None:
            problems.append(f"waypoint {index}: {problem.removeprefix('unreachable_goal: ')}")
    if problems:
        return _refuse(m, "unreachable_goal: " + "; ".join(problems))
    first = points[0]
    altitude = first.altitude_m
    if m.mission in _GROUND_STATES and command.takeoff_alt_rel_m is not None:
        altitude = min(command.takeoff_alt_rel_m, ceiling)
    m = replace(
        m, waypoints=tuple(points), reached=0, mission_end=command.mission_end.value,
        waypoint_hold_until_s=None, fence_obstacles=fences, goal=first.goal,
        altitude_m=m.altitude_m if m.mission == S.TAKEOFF else altitude,
    )
    m = _reset_progress(m, now_s)
    flying = "flying it" if m.mission == S.AVOIDING else (
        "start flies it" if m.mission in _GROUND_STATES else "resume flies it"
    )
    return m, (
        Count("mission_accepted"),
        _log("mission_accepted", INFO, waypoints=len(points), end=m.mission_end,
             fences=len(fences), state=m.mission.value),
        Ack(True, f"mission of {len(points)} waypoints, then {m.mission_end}: {flying}"),
    )


def _vehicle_command(
    body: Callable[[MachineState, Command, float], Outcome],
) -> Handler:
    """A vehicle verb: refused without fresh telemetry, else ``body``."""

    def handler(m: MachineState, e: Event, now_s: float) -> Outcome:
        assert isinstance(e, Command)
        if not telemetry_fresh(m.config, e.telemetry, now_s):
            return _refuse(m, "link_lost: no fresh FCU telemetry")
        return body(m, e, now_s)

    return handler


def _start(m: MachineState, e: Command, now_s: float) -> Outcome:
    command, telemetry, cfg = e.command, e.telemetry, m.config
    age_s = e.wall_s - command.issued_at_s
    if age_s > cfg.start_timeout_s:
        return _refuse(m, f"stale_start: issued {age_s:.1f} s ago (> {cfg.start_timeout_s:g} s)")
    if not m.autopilot_configured:
        return _refuse(m, "autopilot_not_configured: speed/timeout/RTL parameters not set")
    if telemetry.in_air:
        return _refuse(m, "in_air: start needs a landed vehicle")
    if not is_valid_fix(telemetry.lat_deg, telemetry.lon_deg):
        return _refuse(m, "no_position: no valid GPS fix")
    if telemetry.arm_blocker is not None:  # refused now, not "accepted" then failing to arm
        return _refuse(m, f"cannot_arm: {telemetry.arm_blocker}")
    before = m
    if command.goal_lat_deg is not None:
        m = _set_goal(m, command, now_s)
    if m.goal is None:
        return _refuse(m, "no_goal: neither the config nor the command gives a goal")
    goal = m.goal
    problem = _goal_problem(m, goal)
    if problem is not None:
        return _refuse(before, problem)
    m = replace(m, takeoff_started_s=now_s, battery_rtl_done=False, gcs_action_done=False)
    m, effects = _begin(
        m,
        S.TAKEOFF,
        f"start by the GCS ({command.issuer})",
        ActionKind.TAKEOFF,
        on_failure=OnFailure.TAKEOFF,
    )
    return m, (OpenMission(goal, m.all_static_obstacles), *effects, Ack(True, "taking off"))


def _resume(m: MachineState, e: Command, now_s: float) -> Outcome:
    if not e.telemetry.in_air:
        return _refuse(m, "not_in_air: resume needs an airborne vehicle")
    if m.goal is None:
        return _refuse(m, "no_goal: set a goal first")
    m, effects = _resume_avoiding(m, "resumed by the GCS", now_s)
    return m, (*effects, Ack(True, "resuming"))


def _terminal_verb(action: str, answer: str) -> Callable[[MachineState, Command, float], Outcome]:
    def body(m: MachineState, e: Command, now_s: float) -> Outcome:
        verb = e.command.verb.value
        m, effects = _do(m, action, f"{verb} by the GCS ({e.command.issuer})")
        return m, (*effects, Ack(True, answer))

    return body


# --------------------------------------------------------------------------------------- TABLE

TABLE: Final[tuple[Rule, ...]] = (
    Rule("connected", frozenset({S.CONNECTING}), frozenset({S.READY, S.HOLDING}), _on_connected,
         "start-up done: on the ground READY, in the air adopted in HOLDING (hold)"),
    Rule("connect_failed", frozenset({S.CONNECTING}), frozenset(), _on_connect_failed,
         "retried; the reason says why"),
    Rule("autopilot_configured", _ALL_BUT_STOPPED, frozenset(), _on_autopilot_configured,
         "written after an adoption in the air: start accepted again once landed"),
    Rule(V.START.value, frozenset({S.READY, S.LANDED}), frozenset({S.TAKEOFF}),
         _vehicle_command(_start), "configured, landed, GPS fix, a goal: GUIDED, arm, takeoff"),
    Rule(V.RESUME.value, frozenset({S.ARRIVED, S.HOLDING, S.STOOD_DOWN, S.FAILSAFE}),
         frozenset({S.AVOIDING}), _vehicle_command(_resume), "airborne with a goal: GUIDED"),
    Rule(V.HOLD.value, _AIRBORNE_VERBS_STATES | {S.LANDING, S.RETURNING}, frozenset({S.HOLDING}),
         _vehicle_command(_terminal_verb("hold", "holding")), "BRAKE"),
    Rule(V.ABORT.value, _AIRBORNE_VERBS_STATES | {S.RETURNING}, frozenset({S.HOLDING}),
         _vehicle_command(_terminal_verb("hold", "holding")), "the mission ends: BRAKE"),
    Rule(V.LAND.value, _AIRBORNE_VERBS_STATES | {S.RETURNING}, frozenset({S.LANDING}),
         _vehicle_command(_terminal_verb("land", "landing")), "LAND"),
    Rule(V.RTL.value, _AIRBORNE_VERBS_STATES | {S.LANDING}, frozenset({S.RETURNING}),
         _vehicle_command(_terminal_verb("rtl", "returning")), "RTL"),
    Rule(V.SET_GOAL.value, _ALL_BUT_STOPPED, frozenset(), _on_set_goal, "new goal, progress reset"),
    Rule(V.SET_OBSTACLES.value, _ALL_BUT_STOPPED, frozenset(), _on_set_obstacles,
         "static obstacles replaced"),
    Rule(V.MISSION.value, _GROUND_STATES | {S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.HOLDING},
         frozenset(), _on_mission,
         "waypoints checked, replace what remains (on the ground: start flies it; arrived, "
         "holding: resume does)"),
    Rule(V.FORGET_PEER.value, _ALL_BUT_STOPPED, frozenset(), _on_forget_peer,
         "the named peer leaves the peer table (an orphan known to be down)"),
    Rule("orphan_near", frozenset({S.TAKEOFF, S.AVOIDING}), frozenset({S.HOLDING}),
         _on_orphan_near, "an airborne orphan near, silent for orphan_hold_after_s: hold"),
    Rule("link_lost", _FLYING, frozenset({S.FAILSAFE}), _on_link_lost,
         "zero setpoint, stop commanding (the autopilot's GUID_TIMEOUT stops the copter)"),
    Rule("downlink_silent", _FLYING, frozenset({S.FAILSAFE}), _on_link_lost,
         "as link_lost: no flying blind"),
    Rule("link_back", frozenset({S.FAILSAFE}), frozenset({S.HOLDING, S.READY, S.STOOD_DOWN}),
         _on_link_back,
         "in the air, once a HEARTBEAT since shows the mode (<= 1.5 s): hold (never resumes by "
         "itself), or stand down for a mode we did not command; on the ground READY"),
    Rule("stall", _FLYING, frozenset({S.HOLDING}), _on_stall,
         "the watchdog thread already commanded BRAKE"),
    Rule("setpoint_expired", frozenset({S.AVOIDING}), frozenset({S.HOLDING}),
         _on_setpoint_expired, "the adapter's deadman stopped the copter: hold"),
    Rule("mode_changed", frozenset(EXPECTED_MODES), frozenset({S.STOOD_DOWN}), _on_mode_changed,
         "a pilot or the autopilot took over: never takes GUIDED back itself"),
    Rule("takeoff_reached", frozenset({S.TAKEOFF}), frozenset({S.AVOIDING}), _on_takeoff_reached,
         "GUIDED, then setpoints"),
    Rule("takeoff_timeout", frozenset({S.TAKEOFF}), frozenset({S.HOLDING}), _on_takeoff_timeout,
         "hold"),
    Rule("touchdown", frozenset({S.LANDING, S.RETURNING}), frozenset({S.LANDED}), _on_touchdown,
         "mission over, recorder file closed"),
    Rule("low_battery", COMMANDING_STATES, frozenset({S.RETURNING}), _on_low_battery,
         "RTL once per mission"),
    Rule("gcs_lost", COMMANDING_STATES, frozenset(_TERMINAL_ACTION_STATES), _on_gcs_lost,
         "gcs_lost_action (continue: nothing)"),
    Rule("peer_stale", _ALL_BUT_STOPPED, frozenset(), _on_peer_stale,
         "avoided at its last position with a grown radius"),
    Rule("geofence", frozenset({S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.HOLDING}),
         frozenset(_TERMINAL_ACTION_STATES), _on_geofence, "geofence_action (holding: not hold)"),
    Rule("arrived", frozenset({S.AVOIDING}), frozenset({S.ARRIVED, S.LANDING, S.RETURNING}),
         _on_arrived, "hold (arrived_action land: LAND; a mission's end: hold/LAND/RTL)"),
    Rule("stuck", frozenset({S.AVOIDING}), frozenset({S.HOLDING}), _on_stuck, "hold"),
    Rule("internal_error", frozenset({S.AVOIDING}), frozenset({S.HOLDING}),
         _on_internal_error, "a tick raised: hold"),
    Rule("action_done", _WITH_ACTIONS, frozenset(), _on_action_done,
         "the state's modes are checked from now on"),
    # A failed or timed-out action (of the current epoch; older ones are ignored):
    Rule("action_failed", frozenset({S.TAKEOFF}),
         frozenset({S.READY, S.HOLDING, S.STOOD_DOWN}), _on_action_failed,
         "on the ground READY (start failed), in the air hold; a pilot's mode seen: stand down"),
    Rule("action_failed", _WITH_ACTIONS - {S.TAKEOFF, S.HOLDING},
         frozenset({S.HOLDING, S.STOOD_DOWN}), _on_action_failed,
         "hold; a pilot's mode seen (MODE_CHANGED): stand down"),
    Rule("action_failed", frozenset({S.HOLDING}), frozenset({S.FAILSAFE, S.STOOD_DOWN}),
         _on_action_failed, "the hold itself failed; a pilot's mode seen: stand down"),
    Rule("action_timed_out", frozenset({S.TAKEOFF}), frozenset({S.READY, S.HOLDING}),
         _on_action_failed, "as action_failed"),
    Rule("action_timed_out", _WITH_ACTIONS - {S.TAKEOFF, S.HOLDING}, frozenset({S.HOLDING}),
         _on_action_failed, "as action_failed"),
    Rule("action_timed_out", frozenset({S.HOLDING}), frozenset({S.FAILSAFE}), _on_action_failed,
         "as action_failed"),
    Rule("shutdown", _ALL_BUT_STOPPED, frozenset({S.STOPPED}), _on_shutdown,
         "airborne and ours: shutdown_action (hold/land)"),
)

_RULES: Final[dict[tuple[MissionState, str], Rule]] = {
    (source, rule.key): rule for rule in TABLE for source in rule.sources
}
if len(_RULES) != sum(len(rule.sources) for rule in TABLE):  # pragma: no cover - table bug
    raise RuntimeError("two rules of TABLE handle the same (state, event)")

#: Every event key of the table, in table order.
EVENT_KEYS: Final[tuple[str, ...]] = tuple(dict.fromkeys(rule.key for rule in TABLE))

#: GCS verbs accepted in each state (from the table: everything else is refused).
ACCEPTED_VERBS: Final[dict[MissionState, frozenset[CommandVerb]]] = {
    state: frozenset(v for v in CommandVerb if (state, v.value) in _RULES) for state in S
}


def rule_for(state: MissionState, key: str) -> Rule | None:
    """The rule handling event ``key`` in ``state`` (``None``: the event changes nothing)."""
    return _RULES.get((state, key))


def refusal_reason(state: MissionState, verb: CommandVerb) -> str | None:
    """``None`` if ``verb`` is accepted in ``state``, else the reason to put in the ack."""
    if verb in ACCEPTED_VERBS[state]:
        return None
    accepted = ", ".join(sorted(v.value for v in ACCEPTED_VERBS[state])) or "none"
    return (
        f"state_refused: '{verb.value}' not accepted in state '{state.value}' (accepts: {accepted})"
    )


def edges() -> dict[tuple[MissionState, MissionState], tuple[str, ...]]:
    """Every state change the table allows, with the event keys that cause it."""
    out: dict[tuple[MissionState, MissionState], list[str]] = {}
    for rule in TABLE:
        for source in sorted(rule.sources, key=list(S).index):
            for target in sorted(rule.targets, key=list(S).index):
                if source != target:
                    out.setdefault((source, target), []).append(rule.key)
    return {edge: tuple(keys) for edge, keys in out.items()}


def mermaid_diagram() -> str:
    """The state diagram of ``TABLE`` as a mermaid ``stateDiagram-v2`` (docs/service.md)."""
    lines = ["stateDiagram-v2", f"    [*] --> {S.CONNECTING.value}"]
    for (source, target), keys in edges().items():
        lines.append(f"    {source.value} --> {target.value}: {', '.join(keys)}")
    lines.append(f"    {S.STOPPED.value} --> [*]")
    return "\n".join(lines) + "\n"


class TableViolation(RuntimeError):
    """A handler entered a state its rule does not list (a bug in this module)."""


# ---------------------------------------------------------------------------------------- step


def event_key(event: Event) -> str:
    """The table key of ``event``: its ``key``, or a command's verb."""
    return event.command.verb.value if isinstance(event, Command) else event.key


def dispatch(m: MachineState, event: Event, now_s: float) -> Outcome:
    """One discrete event through its rule (no rule: nothing changes)."""
    if isinstance(event, Command):
        refused = refusal_reason(m.mission, event.command.verb)
        if refused is not None:
            return _refuse(m, refused)
    rule = _RULES.get((m.mission, event_key(event)))
    if rule is None:
        return m, ()
    new, effects = rule.handler(m, event, now_s)
    if new.mission != m.mission and new.mission not in rule.targets:
        raise TableViolation(
            f"rule {rule.key!r} entered {new.mission.value} from {m.mission.value}; "
            f"the table allows {sorted(t.value for t in rule.targets)}"
        )
    return new, effects


def step(state: MachineState, event: Event, now_s: float) -> Outcome:
    """Decide: the new state and the effects of ``event`` at monotonic time ``now_s``."""
    if isinstance(event, Tick):
        return _tick(state, event, now_s)
    return dispatch(state, event, now_s)


class _Run:
    """Accumulates a tick's dispatches (local to one ``_tick`` call)."""

    __slots__ = ("effects", "m", "now_s")

    def __init__(self, m: MachineState, now_s: float) -> None:
        self.m = m
        self.now_s = now_s
        self.effects: list[Effect] = []

    def emit(self, *effects: Effect) -> None:
        self.effects.extend(effects)

    def dispatch(self, event: Event) -> bool:
        """Run ``event``; whether the mission state changed."""
        before = self.m.mission
        self.m, effects = dispatch(self.m, event, self.now_s)
        self.effects.extend(effects)
        return self.m.mission != before


def _tick(m: MachineState, tick: Tick, now_s: float) -> Outcome:
    run = _Run(m, now_s)
    telemetry = tick.telemetry
    fresh = telemetry_fresh(m.config, telemetry, now_s)
    _detect_link(run, fresh, telemetry)
    if tick.stall_fired:
        if run.m.mission in _FLYING:
            run.dispatch(Stall())
        else:
            run.emit(Count("loop_stall"),
                     _log("loop_stall_seen", WARNING, state=run.m.mission.value))
    _detect_setpoint_expiry(run, telemetry)
    if fresh:
        _detect_mode(run, telemetry)
        _detect_progress(run, telemetry)
        _detect_battery(run, telemetry)
        _detect_gcs(run, tick.gcs_present)
    _detect_peers(run, tick.stale_peers)
    if tick.position is not None and fresh:
        _detect_orphans(run, tick.orphans, tick.position)
    if tick.position is not None and fresh:
        if run.m.mission == S.AVOIDING and run.m.goal is not None:
            _control(run, tick, tick.position)
        elif run.m.mission in COMMANDING_STATES:
            _detect_geofence(run, telemetry, tick.position)
    return run.m, tuple(run.effects)


def _detect_link(run: _Run, fresh: bool, telemetry: Telemetry) -> None:
    m = run.m
    if fresh == m.link_ok:
        if fresh and m.link_back_at_s is not None:
            _decide_link_back(run, telemetry)
        return
    run.m = replace(m, link_ok=fresh, link_back_at_s=None)
    if fresh:
        run.emit(_log("fcu_link_up", INFO, state=m.mission.value))
        if m.mission == S.FAILSAFE and telemetry.in_air:
            run.m = replace(run.m, link_back_at_s=run.now_s)
            _decide_link_back(run, telemetry)
            return
        run.dispatch(LinkBack(in_air=telemetry.in_air))
        return
    age_s = run.now_s - telemetry.position_stamp_s
    run.emit(
        Count("link_lost"),
        _log("fcu_link_lost", ERROR, state=m.mission.value, age_s=age_s,
             heartbeats=telemetry.link_alive),
    )
    run.dispatch(DownlinkSilent(age_s) if telemetry.link_alive else LinkLost(age_s))


def _decide_link_back(run: _Run, telemetry: Telemetry) -> None:
    """Link back in the air: act once the mode is known from a HEARTBEAT received since.

    The HEARTBEAT from before (1 Hz) may still show GUIDED while the pilot has switched during
    the loss: a hold then would replace the pilot's mode with BRAKE. So the decision waits for a
    report received after the link came back (``Telemetry.mode_stamp_s``; a vehicle without a
    separate mode report: at once), at most ``LINK_BACK_MODE_WAIT_S``, staying in ``failsafe``
    (commanding nothing, the GCS verbs still accepted) meanwhile.
    """
    m = run.m
    since_s = m.link_back_at_s
    assert since_s is not None
    if m.mission != S.FAILSAFE:  # a GCS verb decided meanwhile
        run.m = replace(m, link_back_at_s=None)
        return
    stamp_s = telemetry.mode_stamp_s
    seen = not math.isfinite(stamp_s) or stamp_s >= since_s
    if not seen and run.now_s - since_s < LINK_BACK_MODE_WAIT_S:
        if run.now_s == since_s:
            run.emit(_log("link_back_waiting_for_mode", INFO, state=m.mission.value,
                          last_mode=telemetry.mode.value))
        return
    run.m = replace(m, link_back_at_s=None)
    run.dispatch(LinkBack(in_air=True, mode=telemetry.mode, mode_seen=seen))


def _detect_setpoint_expiry(run: _Run, telemetry: Telemetry) -> None:
    m = run.m
    expiries = telemetry.setpoint_expiries
    if expiries == m.setpoint_expiries_seen:
        return
    run.m = replace(m, setpoint_expiries_seen=expiries)
    run.emit(_log("setpoint_expired", WARNING, state=m.mission.value, expiries=expiries))
    run.dispatch(SetpointExpired(expiries))


def _detect_mode(run: _Run, telemetry: Telemetry) -> None:
    m = run.m
    expected = m.expected_modes
    if expected is None:
        return
    mode = telemetry.mode
    if mode in expected or mode == FlightMode.UNKNOWN:
        if m.stale_mode is not None:
            run.m = replace(m, stale_mode=None)
        return
    if mode == m.stale_mode and run.now_s < m.stale_mode_until_s:
        return
    run.dispatch(ModeChanged(mode))


def _detect_progress(run: _Run, telemetry: Telemetry) -> None:
    m, cfg = run.m, run.m.config
    if m.mission == S.TAKEOFF and m.action is None:
        if telemetry.alt_rel_m >= m.altitude_m - cfg.takeoff_altitude_tolerance_m:
            run.dispatch(TakeoffReached(telemetry.alt_rel_m))
        elif run.now_s - m.takeoff_started_s > cfg.takeoff_timeout_s:
            run.dispatch(TakeoffTimedOut(telemetry.alt_rel_m))
    elif m.mission in (S.LANDING, S.RETURNING) and not telemetry.in_air:
        run.dispatch(Touchdown())


def _detect_battery(run: _Run, telemetry: Telemetry) -> None:
    battery = telemetry.battery_percent
    m = run.m
    if battery is None or m.battery_rtl_done or m.mission not in COMMANDING_STATES:
        return
    if battery <= m.config.low_battery_percent:
        run.dispatch(LowBattery(battery))


def _detect_gcs(run: _Run, present: bool | None) -> None:
    m, cfg, now_s = run.m, run.m.config, run.now_s
    if present is not False:
        if m.gcs_lost_since_s is not None:
            run.emit(_log("gcs_presence_restored"))
        if m.gcs_lost_since_s is not None or m.gcs_action_done:
            run.m = replace(m, gcs_lost_since_s=None, gcs_action_done=False)
        return
    if m.gcs_lost_since_s is None:
        m = run.m = replace(m, gcs_lost_since_s=now_s)
        run.emit(_log("gcs_presence_lost", WARNING, grace_s=cfg.gcs_lost_grace_s,
                      action=cfg.gcs_lost_action))
    assert m.gcs_lost_since_s is not None
    lost_for_s = now_s - m.gcs_lost_since_s
    if (
        not m.gcs_action_done
        and cfg.gcs_lost_action != "continue"
        and lost_for_s >= cfg.gcs_lost_grace_s
        and m.mission in COMMANDING_STATES
    ):
        run.dispatch(GcsLost(lost_for_s))


def _detect_peers(run: _Run, stale: frozenset[str]) -> None:
    m = run.m
    if stale == m.stale_peers:
        return
    run.m = replace(m, stale_peers=stale)
    for peer_id in sorted(stale - m.stale_peers):
        run.dispatch(PeerStale(peer_id))


def _detect_orphans(run: _Run, orphans: tuple[Orphan, ...], position: Vec2) -> None:
    m, cfg = run.m, run.m.config
    current = frozenset(orphan.peer_id for orphan in orphans)
    if not m.orphan_holds_done <= current:  # an orphan that landed or was forgotten: reset
        m = run.m = replace(m, orphan_holds_done=m.orphan_holds_done & current)
    if m.mission not in (S.TAKEOFF, S.AVOIDING) or cfg.orphan_hold_distance_m <= 0.0:
        return
    for orphan in sorted(orphans, key=lambda o: o.peer_id):
        if orphan.peer_id in run.m.orphan_holds_done:
            continue
        distance = math.hypot(orphan.position.x - position.x, orphan.position.y - position.y)
        near = distance <= cfg.orphan_hold_distance_m
        if near and orphan.silent_for_s >= cfg.orphan_hold_after_s:
            run.dispatch(OrphanNear(orphan.peer_id, distance, orphan.silent_for_s))
            return


def _detect_geofence(run: _Run, telemetry: Telemetry, position: Vec2) -> bool:
    cfg = run.m.config
    breach = geofence_breach(
        x_m=position.x,
        y_m=position.y,
        alt_rel_m=telemetry.alt_rel_m,
        max_distance_m=cfg.geofence_max_distance_m,
        max_altitude_m=cfg.geofence_max_altitude_m,
    )
    if breach is None:
        return False
    return run.dispatch(Geofence(breach))


def _control(run: _Run, tick: Tick, position: Vec2) -> None:
    """AVOIDING with a goal: geofence, the law, arrival, stuck, then the setpoint."""
    if _detect_geofence(run, tick.telemetry, position):
        return
    m, cfg, now_s = run.m, run.m.config, run.now_s
    goal = m.goal
    assert goal is not None
    previous = m.previous_law
    plus = tick.plus
    if plus is None:
        law = mapof_law(position, goal, tick.obstacles, cfg.mapof, previous)
        force, shaping_region = law.force, law.region
    else:
        law, force, shaping_region = _plus_as_law(plus, goal, cfg)
    run.emit(LawEvaluated(law))
    if previous is not None and law.region != previous.region:
        run.emit(
            Count("region_switch"),
            _log("region_switch", DEBUG, from_region=previous.region, to_region=law.region,
                 obstacle=law.obstacle_index),
        )
    distance = math.hypot(goal.x - position.x, goal.y - position.y)
    progress = m.progress.update(now_s, distance, cfg.stuck_min_progress_m, excused(plus))
    run.m = m = with_control(m, law, progress)
    if distance <= cfg.arrival_tolerance_m:
        if not _waypoint_reached(run, distance):
            return
        m = run.m
        if m.goal != goal:
            return  # on to the next waypoint from the next tick
    elif m.waypoint_hold_until_s is not None:  # pushed off the waypoint while holding there
        run.m = m = replace(m, waypoint_hold_until_s=None)
    if m.progress.stuck(now_s, cfg.stuck_time_s, cfg.stuck_crowd_time_s):
        run.dispatch(
            Stuck(distance, m.progress.no_progress_s(now_s), m.progress.excused_s)
        )
        return
    if m.action is not None:
        return  # the GUIDED switch of a resume is still in flight
    telemetry = tick.telemetry
    shaped = shape_setpoint(
        limits=cfg.limits,
        position=position,
        goal=goal,
        force=force,
        region=shaping_region,
        heading_deg=telemetry.heading_deg,
        altitude_rel_m=telemetry.alt_rel_m,
        target_altitude_rel_m=m.altitude_m,
        home_alt_amsl_m=telemetry.home_alt_amsl_m
        if telemetry.home_alt_amsl_m is not None
        else cfg.home_alt_amsl_m,
        frame=cfg.frame,
    )
    run.emit(SendSetpoint(shaped.setpoint, now_s + cfg.setpoint_lifetime_s, m.epoch))


def _waypoint_reached(run: _Run, distance_m: float) -> bool:
    """At the goal: a mission's hold, then its next waypoint. False: the Arrived was dispatched.

    True: keep flying (hovering at the waypoint for its hold time, or a new goal was set).
    """
    m, now_s = run.m, run.now_s
    if m.reached >= len(m.waypoints):  # no mission, or one already done (a resume after it)
        run.dispatch(Arrived(distance_m))
        return False
    point = m.waypoints[m.reached]
    if point.hold_s > 0.0 and m.waypoint_hold_until_s is None:
        run.m = replace(m, waypoint_hold_until_s=now_s + point.hold_s)
        run.emit(_log("waypoint_hold", INFO, index=m.reached, hold_s=point.hold_s))
        return True
    if m.waypoint_hold_until_s is not None and now_s < m.waypoint_hold_until_s:
        run.m = replace(m, progress=Progress.reset(now_s))  # hovering is not being stuck
        return True
    reached = m.reached + 1
    run.emit(Count("waypoint_reached"),
             _log("waypoint_reached", INFO, reached=reached, count=len(m.waypoints),
                  distance_m=round(distance_m, 2)))
    if reached >= len(m.waypoints):
        run.m = replace(m, reached=reached, waypoint_hold_until_s=None)
        run.dispatch(Arrived(distance_m))
        return False
    following = m.waypoints[reached]
    run.m = _reset_progress(
        replace(m, reached=reached, goal=following.goal, altitude_m=following.altitude_m,
                waypoint_hold_until_s=None),
        now_s,
    )
    return True


def _plus_as_law(plus: PlusCommand, goal: Vec2, cfg: MachineConfig) -> tuple[LawResult, Vec2, int]:
    """mapof_plus's velocity as the shaping's input: the record, the 'force', the region.

    Velocity mode sends ``F / k_d``, so ``F = k_d · v``; the position modes aim at ``ξ + F``, so
    ``F = v · position_lookahead_s``. Region 1 (the goal hand-over and the least approach speed)
    only when nothing shaped the command; otherwise the law's own σ (2-4), or 2.
    """
    limits = cfg.limits
    v = plus.velocity
    scale = limits.k_d if limits.output_mode == "velocity" else limits.position_lookahead_s
    free = plus.mode in ("goal", "route") and not plus.filter_active
    region = REGION_ATTRACT if free else (plus.region if plus.region != REGION_ATTRACT else 2)
    record = LawResult(
        Vec2(limits.k_d * v.x, limits.k_d * v.y), plus.region, None, False, None, goal, None,
        cfg.mapof,
    )
    return record, Vec2(v.x * scale, v.y * scale), region


__all__ = [
    "ACCEPTED_VERBS",
    "EVENT_KEYS",
    "TABLE",
    "ActionKind",
    "MachineConfig",
    "MachineState",
    "Rule",
    "edges",
    "event_key",
    "initial_state",
    "mermaid_diagram",
    "plus_as_law",
    "refusal_reason",
    "rule_for",
    "step",
]

plus_as_law = _plus_as_law
"""Public name of :func:`_plus_as_law`: what the tick hands the shaping for a mapof_plus command
(benchmarks/bench_kill_distance.py flies the service's own setpoint pipeline with it)."""
