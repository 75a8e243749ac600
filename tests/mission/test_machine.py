"""The pure state machine (mission/machine.py), without asyncio: imports, the failsafe matrix
(every state x every event), random event sequences, and the docs' diagram from the one table."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from functools import cache
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapof_service.core.frames import LocalFrame
from mapof_service.core.geometry import Vec2
from mapof_service.mission import machine
from mapof_service.mission.machine import (
    Ack,
    ActionDone,
    ActionFailed,
    ActionKind,
    ActionTimedOut,
    Arrived,
    AutopilotConfigured,
    CloseMission,
    Command,
    Connected,
    ConnectFailed,
    DownlinkSilent,
    Effect,
    Event,
    FinalAction,
    GcsLost,
    Geofence,
    InternalError,
    LinkBack,
    LinkLost,
    LowBattery,
    MachineState,
    ModeChanged,
    OpenMission,
    OrphanNear,
    PeerStale,
    RunAction,
    SendSetpoint,
    SetpointExpired,
    Shutdown,
    Stall,
    Stuck,
    TakeoffReached,
    TakeoffTimedOut,
    Tick,
    Touchdown,
    Transitioned,
    ZeroSetpoint,
)
from mapof_service.mission.service import machine_config
from mapof_service.mission.states import AIRBORNE_STATES
from mapof_service.vehicle.protocol import FlightMode, Telemetry
from peers.wire import (
    CommandVerb,
    GeoObstacle,
    MissionCommand,
    MissionEnd,
    MissionState,
    MissionWaypoint,
)
from tests.mission.conftest import ORIGIN as ORIGIN_DICT
from tests.mission.conftest import base_config

S = MissionState
V = CommandVerb
ROOT = Path(__file__).resolve().parents[2]
ORIGIN = (ORIGIN_DICT["lat_deg"], ORIGIN_DICT["lon_deg"], ORIGIN_DICT["alt_amsl_m"])
FRAME = LocalFrame(*ORIGIN)
WALL_S = 1_800_000_000.0
ALL = frozenset(S)


def _config(**failsafe: Any) -> machine.MachineConfig:
    config = base_config(
        "uav1", Path("/nonexistent"), listen_port=7447, connect_ports=[],
        public_key=Path("/nonexistent/gcs.pub"),
        failsafe={"geofence_max_distance_m": 25.0, "gcs_lost_grace_s": 0.5, **failsafe},
    )
    return machine_config(config, FRAME)


CONFIG = _config(gcs_lost_action="land")


def telemetry(
    now_s: float,
    *,
    in_air: bool = True,
    x_m: float = 1.0,
    y_m: float = 0.0,
    alt_m: float = 2.0,
    mode: FlightMode = FlightMode.GUIDED,
    fresh: bool = True,
    link_alive: bool = True,
    battery: float | None = 80.0,
) -> Telemetry:
    """A telemetry sample at local (x, y)."""
    lat, lon = _geodetic(round(x_m, 1), round(y_m, 1))
    return Telemetry(
        position_stamp_s=now_s if fresh else now_s - 5.0,
        lat_deg=lat,
        lon_deg=lon,
        alt_amsl_m=ORIGIN[2] + alt_m,
        alt_rel_m=alt_m if in_air else 0.0,
        velocity_north_m_s=0.0,
        velocity_east_m_s=0.0,
        velocity_down_m_s=0.0,
        heading_deg=90.0,
        mode=mode,
        armed=in_air,
        in_air=in_air,
        battery_percent=battery,
        link_alive=link_alive,
        home_alt_amsl_m=ORIGIN[2],
    )


@cache
def _geodetic(x_m: float, y_m: float) -> tuple[float, float]:
    return FRAME.to_geodetic(x_m, y_m)


def command(verb: CommandVerb, **fields: Any) -> MissionCommand:
    """An (unsigned: the bus has checked signatures before the machine) GCS command."""
    return MissionCommand(
        command_id=f"c-{verb.value}", issued_at_s=WALL_S, issuer="gcs", counter=1,
        targets=["uav1"], verb=verb, **fields,
    )


GOAL_LAT, GOAL_LON = FRAME.to_geodetic(5.0, 5.0)
COMMANDS = {
    V.START: command(V.START),
    V.RESUME: command(V.RESUME),
    V.HOLD: command(V.HOLD),
    V.ABORT: command(V.ABORT),
    V.LAND: command(V.LAND),
    V.RTL: command(V.RTL),
    V.SET_GOAL: command(V.SET_GOAL, goal_lat_deg=GOAL_LAT, goal_lon_deg=GOAL_LON,
                        goal_alt_rel_m=2.0),
    V.SET_OBSTACLES: command(
        V.SET_OBSTACLES, obstacles=[GeoObstacle(lat_deg=GOAL_LAT, lon_deg=GOAL_LON, radius_m=1)]
    ),
    V.FORGET_PEER: command(V.FORGET_PEER, peer_id="uav2"),
    V.MISSION: command(
        V.MISSION, waypoints=[MissionWaypoint(lat_deg=GOAL_LAT, lon_deg=GOAL_LON, alt_rel_m=2.0),
                              MissionWaypoint(x_m=8.0, y_m=0.0, alt_rel_m=3.0)],
        mission_end=MissionEnd.LAND,
    ),
}


def cmd(verb: CommandVerb, now_s: float, *, in_air: bool = True) -> Command:
    """``verb`` arriving at ``now_s`` with fresh telemetry."""
    return Command(COMMANDS[verb], telemetry(now_s, in_air=in_air), WALL_S)


# ------------------------------------------------------------------------- reaching each state

T0 = 100.0


def _run(m: MachineState, *events: Event, now_s: float = T0) -> MachineState:
    for event in events:
        m, _ = machine.step(m, event, now_s)
    return m


def _ready(config: machine.MachineConfig = CONFIG) -> MachineState:
    m = machine.initial_state(config, goal=Vec2(10.0, 0.0), altitude_m=2.0)
    m = _run(m, Connected(in_air=False, autopilot_configured=True))
    return replace(m, link_ok=True)


def reach(state: MissionState, config: machine.MachineConfig = CONFIG) -> MachineState:
    """A machine in ``state``, got there by real events (the action of its entry in flight)."""
    m = _ready(config)
    if state == S.CONNECTING:
        return machine.initial_state(config, goal=Vec2(10.0, 0.0), altitude_m=2.0)
    if state == S.READY:
        return m
    if state == S.STOPPED:
        return _run(m, Shutdown(in_air=False))
    m = _run(m, cmd(V.START, T0, in_air=False))
    if state == S.TAKEOFF:
        return m
    m = _run(m, ActionDone(m.epoch, FlightMode.STABILIZE), TakeoffReached(2.0))
    if state == S.AVOIDING:
        return m
    events: dict[MissionState, list[Event]] = {
        S.ARRIVED: [Arrived(0.3)],
        S.HOLDING: [cmd(V.HOLD, T0)],
        S.LANDING: [cmd(V.LAND, T0)],
        S.RETURNING: [cmd(V.RTL, T0)],
        S.LANDED: [cmd(V.LAND, T0), Touchdown()],
        S.STOOD_DOWN: [ActionDone(m.epoch, FlightMode.GUIDED), ModeChanged(FlightMode.LOITER)],
        S.FAILSAFE: [LinkLost(0.5)],
    }
    m = _run(m, *events[state])
    assert m.mission == state, (state, m.mission, m.reason)
    return m


def event_for(key: str, m: MachineState, now_s: float = T0) -> Event:
    """The matrix's instance of event ``key`` for ``m`` (action outcomes for its epoch)."""
    verbs = {v.value: v for v in CommandVerb}
    if key in verbs:
        return cmd(verbs[key], now_s, in_air=key != "start")
    factories: dict[str, Callable[[], Event]] = {
        "connected": lambda: Connected(in_air=False, autopilot_configured=True),
        "connect_failed": lambda: ConnectFailed("no heartbeat"),
        "autopilot_configured": AutopilotConfigured,
        "link_lost": lambda: LinkLost(0.5),
        "downlink_silent": lambda: DownlinkSilent(0.5),
        "link_back": lambda: LinkBack(in_air=True),
        "stall": Stall,
        "setpoint_expired": lambda: SetpointExpired(1),
        "mode_changed": lambda: ModeChanged(FlightMode.LOITER),
        "takeoff_reached": lambda: TakeoffReached(2.0),
        "takeoff_timeout": lambda: TakeoffTimedOut(0.4),
        "touchdown": Touchdown,
        "low_battery": lambda: LowBattery(20.0),
        "gcs_lost": lambda: GcsLost(5.0),
        "peer_stale": lambda: PeerStale("uav2"),
        "orphan_near": lambda: OrphanNear("uav2", 5.0, 12.0),
        "geofence": lambda: Geofence("distance 26.0 m from origin > 25 m"),
        "arrived": lambda: Arrived(0.3),
        "stuck": lambda: Stuck(5.0),
        "internal_error": lambda: InternalError("test"),
        "action_done": lambda: ActionDone(m.epoch, FlightMode.GUIDED),
        "action_failed": lambda: ActionFailed(m.epoch, "COMMAND_DENIED", in_air=True),
        "action_timed_out": lambda: ActionTimedOut(m.epoch, 15.0, in_air=True),
        "shutdown": lambda: Shutdown(in_air=True),
    }
    return factories[key]()


def tokens(effects: tuple[Effect, ...]) -> tuple[str, ...]:
    """The effects that act on the world, as short sorted tokens."""
    out: list[str] = []
    for effect in effects:
        if isinstance(effect, RunAction):
            out.append(f"run:{effect.kind.value}")
        elif isinstance(effect, FinalAction):
            out.append(f"final:{effect.kind.value}")
        elif isinstance(effect, ZeroSetpoint):
            out.append("zero")
        elif isinstance(effect, SendSetpoint):
            out.append("setpoint")
        elif isinstance(effect, Ack):
            out.append("ack:yes" if effect.accepted else "ack:no")
        elif isinstance(effect, OpenMission):
            out.append("open")
        elif isinstance(effect, CloseMission):
            out.append("close")
    return tuple(sorted(out))


# ------------------------------------------------------------------------------ the matrix

AIR_VERB_STATES = {S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.HOLDING, S.STOOD_DOWN, S.FAILSAFE}
COMMANDING = {S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.HOLDING}
Outcome = tuple[MissionState, tuple[str, ...]]


def _each(states: set[MissionState] | frozenset[MissionState], outcome: Outcome) -> dict[
    MissionState, Outcome
]:
    return dict.fromkeys(states, outcome)


def _stays(states: set[MissionState] | frozenset[MissionState], *toks: str) -> dict[
    MissionState, Outcome
]:
    return {s: (s, tuple(sorted(toks))) for s in states}


HOLD = ("run:hold",)
#: For every event: the states that handle it -> (next state, world-facing effects). Every other
#: state: unchanged, no effect (a refused ack for a command). Written out by hand from
#: docs/service.md, not derived from machine.TABLE. Config: gcs_lost_action land,
#: geofence_action rtl, arrived_action hold, shutdown_action hold; action outcomes in the air.
EXPECTED: dict[str, dict[MissionState, Outcome]] = {
    "connected": {S.CONNECTING: (S.READY, ())},
    "connect_failed": _stays({S.CONNECTING}),
    "autopilot_configured": _stays(ALL - {S.STOPPED}),
    "start": _each({S.READY, S.LANDED}, (S.TAKEOFF, ("ack:yes", "open", "run:takeoff"))),
    "resume": _each({S.ARRIVED, S.HOLDING, S.STOOD_DOWN, S.FAILSAFE},
                    (S.AVOIDING, ("ack:yes", "run:guided"))),
    "hold": _each(AIR_VERB_STATES | {S.LANDING, S.RETURNING}, (S.HOLDING, ("ack:yes", *HOLD))),
    "abort": _each(AIR_VERB_STATES | {S.RETURNING}, (S.HOLDING, ("ack:yes", *HOLD))),
    "land": _each(AIR_VERB_STATES | {S.RETURNING}, (S.LANDING, ("ack:yes", "run:land"))),
    "rtl": _each(AIR_VERB_STATES | {S.LANDING}, (S.RETURNING, ("ack:yes", "run:rtl"))),
    "set_goal": _stays(ALL - {S.STOPPED}, "ack:yes"),
    "set_obstacles": _stays(ALL - {S.STOPPED}, "ack:yes"),
    "link_lost": _each({S.TAKEOFF, S.AVOIDING}, (S.FAILSAFE, ("zero",))),
    "downlink_silent": _each({S.TAKEOFF, S.AVOIDING}, (S.FAILSAFE, ("zero",))),
    "link_back": {S.FAILSAFE: (S.HOLDING, HOLD)},
    "stall": _each({S.TAKEOFF, S.AVOIDING}, (S.HOLDING, ())),  # the watchdog held already
    "setpoint_expired": {S.AVOIDING: (S.HOLDING, HOLD)},  # the deadman stopped it; hold
    "mode_changed": _each({S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.HOLDING, S.LANDING, S.RETURNING},
                          (S.STOOD_DOWN, ())),
    "takeoff_reached": {S.TAKEOFF: (S.AVOIDING, ("run:guided",))},
    "takeoff_timeout": {S.TAKEOFF: (S.HOLDING, HOLD)},
    "touchdown": _each({S.LANDING, S.RETURNING}, (S.LANDED, ("close",))),
    "low_battery": _each(COMMANDING, (S.RETURNING, ("run:rtl",))),
    "gcs_lost": _each(COMMANDING, (S.LANDING, ("run:land",))),
    "peer_stale": _stays(ALL - {S.STOPPED}),
    "forget_peer": _stays(ALL - {S.STOPPED}, "ack:yes"),
    "mission": _stays({S.READY, S.LANDED, S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.HOLDING},
                      "ack:yes"),
    "orphan_near": _each({S.TAKEOFF, S.AVOIDING}, (S.HOLDING, HOLD)),
    "geofence": _each(COMMANDING, (S.RETURNING, ("run:rtl",))),
    "arrived": {S.AVOIDING: (S.ARRIVED, HOLD)},
    "stuck": {S.AVOIDING: (S.HOLDING, HOLD)},
    "internal_error": {S.AVOIDING: (S.HOLDING, HOLD)},
    "action_done": {},
    "action_failed": {**_each({S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.LANDING, S.RETURNING},
                              (S.HOLDING, HOLD)),
                      S.HOLDING: (S.FAILSAFE, ())},
    "action_timed_out": {**_each({S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.LANDING, S.RETURNING},
                                 (S.HOLDING, HOLD)),
                         S.HOLDING: (S.FAILSAFE, ())},
    "shutdown": {**_each(ALL - {S.STOPPED}, (S.STOPPED, ())),
                 **_each(COMMANDING | {S.FAILSAFE}, (S.STOPPED, ("final:hold",)))},
}


def test_the_matrix_covers_every_event_of_the_table() -> None:
    """The hand-written matrix lists exactly the table's events."""
    assert set(EXPECTED) == set(machine.EVENT_KEYS)


@pytest.mark.parametrize("key", sorted(EXPECTED))
@pytest.mark.parametrize("state", list(S), ids=[s.value for s in S])
def test_failsafe_matrix(state: MissionState, key: str) -> None:
    """Every state x every event: the documented next state and world-facing effects."""
    m = reach(state)
    event = event_for(key, m)
    refused = isinstance(event, Command) and key not in {v.value for v in
                                                         machine.ACCEPTED_VERBS[state]}
    default: Outcome = (state, ("ack:no",) if isinstance(event, Command) else ())
    expected = EXPECTED[key].get(state, default)
    new, effects = machine.step(m, event, T0 + 0.05)
    assert (new.mission, tokens(effects)) == expected, new.reason
    assert refused == (isinstance(event, Command) and tokens(effects) == ("ack:no",))
    changed = [e for e in effects if isinstance(e, Transitioned)]
    assert len(changed) == (new.mission != state)
    if changed:
        assert changed[0].from_state == state and changed[0].to_state == new.mission


# ------------------------------------------------------------------------ variants by hand


def test_failed_takeoff_on_the_ground_returns_to_ready() -> None:
    """The takeoff action failing on the ground: READY, 'start failed', nothing else run."""
    m = reach(S.TAKEOFF)
    new, effects = machine.step(m, ActionFailed(m.epoch, "arm denied", in_air=False), T0)
    assert new.mission == S.READY and new.reason.startswith("start failed")
    assert tokens(effects) == ()


def test_outcome_of_an_older_action_is_ignored() -> None:
    """An action cancelled by a newer one cannot fail the newer state (epochs)."""
    m = reach(S.AVOIDING)
    old_epoch = m.epoch
    m = _run(m, cmd(V.HOLD, T0))
    new, effects = machine.step(m, ActionFailed(old_epoch, "late", in_air=True), T0)
    assert (new, effects) == (m, ())


def test_fallback_hold_failing_too_is_failsafe() -> None:
    """A failed resume falls back to hold; if that hold fails too: FAILSAFE, reason says both."""
    m = reach(S.HOLDING)
    m = _run(m, ActionDone(m.epoch, FlightMode.BRAKE), cmd(V.RESUME, T0))
    m = _run(m, ActionFailed(m.epoch, "mode denied", in_air=True))
    assert m.mission == S.HOLDING
    m = _run(m, ActionFailed(m.epoch, "no link", in_air=True))
    assert m.mission == S.FAILSAFE and "hold failed too" in m.reason


def test_gcs_lost_continue_and_geofence_hold_in_holding_do_nothing() -> None:
    """gcs_lost_action continue: nothing; geofence_action hold while holding: nothing."""
    cont = _config(gcs_lost_action="continue", geofence_action="hold")
    m = reach(S.AVOIDING, cont)
    assert machine.step(m, GcsLost(9.0), T0) == (m, ())
    m = reach(S.HOLDING, cont)
    assert machine.step(m, Geofence("x"), T0) == (m, ())


def test_link_back_on_the_ground_is_ready_and_arrival_can_land() -> None:
    """Link back on the ground: READY (a new start needed); arrived_action land: LANDING."""
    m = reach(S.FAILSAFE)
    new, _ = machine.step(m, LinkBack(in_air=False), T0)
    assert new.mission == S.READY
    config = replace(CONFIG, arrived_action="land")
    new, effects = machine.step(reach(S.AVOIDING, config), Arrived(0.2), T0)
    assert new.mission == S.LANDING and tokens(effects) == ("run:land",)


def test_start_refusals() -> None:
    """start: stale, unconfigured, in the air, no fix, no goal, no fresh telemetry: refused."""
    m = _ready()
    stale = Command(COMMANDS[V.START], telemetry(T0, in_air=False), WALL_S + 60.0)
    in_air = cmd(V.START, T0, in_air=True)
    no_link = Command(COMMANDS[V.START], telemetry(T0, in_air=False, fresh=False), WALL_S)
    cases = [
        (m, stale, "stale_start"),
        (replace(m, autopilot_configured=False), cmd(V.START, T0, in_air=False),
         "autopilot_not_configured"),
        (m, in_air, "in_air"),
        (replace(m, goal=None), cmd(V.START, T0, in_air=False), "no_goal"),
        (m, no_link, "link_lost"),
    ]
    for state, event, code in cases:
        new, effects = machine.step(state, event, T0)
        assert new.mission == S.READY
        (ack,) = effects
        assert isinstance(ack, Ack) and not ack.accepted and ack.reason.startswith(code), ack


# ------------------------------------------------------------------------------ the ticks


def _tick(m: MachineState, now_s: float, **kw: Any) -> tuple[MachineState, tuple[Effect, ...]]:
    gcs = kw.pop("gcs_present", True)
    stall = kw.pop("stall_fired", False)
    tel = telemetry(now_s, **kw)
    position = FRAME.to_local(tel.lat_deg, tel.lon_deg)
    return machine.step(m, Tick(tel, position, (), gcs_present=gcs, stall_fired=stall), now_s)


def _avoiding_streaming() -> MachineState:
    m = reach(S.AVOIDING)
    return _run(m, ActionDone(m.epoch, FlightMode.GUIDED))


def test_tick_streams_setpoints_only_when_the_guided_switch_is_done() -> None:
    """AVOIDING: a setpoint per tick once the GUIDED switch completed, none before."""
    m = reach(S.AVOIDING)
    m, effects = _tick(m, T0)
    assert "setpoint" not in tokens(effects)
    m = _run(m, ActionDone(m.epoch, FlightMode.GUIDED))
    m, effects = _tick(m, T0 + 0.05)
    (send,) = [e for e in effects if isinstance(e, SendSetpoint)]
    assert send.epoch == m.epoch and send.expires_s == pytest.approx(
        T0 + 0.05 + CONFIG.setpoint_lifetime_s)


def test_tick_detects_link_loss_and_downlink_silence() -> None:
    """No heartbeat: link_lost; heartbeats but an old position: downlink silent; both FAILSAFE."""
    for link_alive, reason in ((False, "fcu link lost:"), (True, "downlink silent")):
        m, _ = _tick(_avoiding_streaming(), T0)
        m, effects = _tick(m, T0 + 0.05, fresh=False, link_alive=link_alive)
        assert m.mission == S.FAILSAFE and reason in m.reason
        assert tokens(effects) == ("zero",)
        m, effects = _tick(m, T0 + 0.1)
        assert m.mission == S.HOLDING and tokens(effects) == HOLD


def _tick_tel(
    m: MachineState, now_s: float, tel: Telemetry
) -> tuple[MachineState, tuple[Effect, ...]]:
    position = FRAME.to_local(tel.lat_deg, tel.lon_deg)
    return machine.step(m, Tick(tel, position, (), gcs_present=True), now_s)


def _failsafe_in_flight() -> MachineState:
    m, _ = _tick(_avoiding_streaming(), T0)
    m, _ = _tick(m, T0 + 0.05, fresh=False, link_alive=True)
    assert m.mission == S.FAILSAFE
    return m


def test_link_back_waits_for_a_heartbeat_and_stands_down_for_the_pilots_mode() -> None:
    """Link back, the old HEARTBEAT shows GUIDED: no hold; the next shows LOITER: stood down."""
    m = _failsafe_in_flight()
    old = replace(telemetry(T0 + 0.1), mode_stamp_s=T0 - 0.5)
    m, effects = _tick_tel(m, T0 + 0.1, old)
    assert m.mission == S.FAILSAFE and "run:hold" not in tokens(effects)
    m, effects = _tick_tel(m, T0 + 0.6, replace(old, position_stamp_s=T0 + 0.6))
    assert m.mission == S.FAILSAFE and "run:hold" not in tokens(effects)
    seen = replace(telemetry(T0 + 0.7, mode=FlightMode.LOITER), mode_stamp_s=T0 + 0.65)
    m, effects = _tick_tel(m, T0 + 0.7, seen)
    assert m.mission == S.STOOD_DOWN and "LOITER" in m.reason
    assert not any(t.startswith("run:") for t in tokens(effects))


def test_link_back_holds_once_a_heartbeat_since_shows_guided() -> None:
    """Link back, a HEARTBEAT received since shows GUIDED (ours): hold."""
    m = _failsafe_in_flight()
    m, _ = _tick_tel(m, T0 + 0.1, replace(telemetry(T0 + 0.1), mode_stamp_s=T0 - 0.5))
    m, effects = _tick_tel(m, T0 + 0.5, replace(telemetry(T0 + 0.5), mode_stamp_s=T0 + 0.45))
    assert m.mission == S.HOLDING and tokens(effects) == HOLD


def test_link_back_without_a_heartbeat_decides_after_the_bounded_wait() -> None:
    """No HEARTBEAT within LINK_BACK_MODE_WAIT_S of the link's return: hold on the last mode."""
    m = _failsafe_in_flight()
    wait_s = machine.LINK_BACK_MODE_WAIT_S
    for t in (T0 + 0.1, T0 + 0.1 + wait_s - 0.05):
        m, effects = _tick_tel(m, t, replace(telemetry(t), mode_stamp_s=T0 - 0.5))
        assert m.mission == S.FAILSAFE and "run:hold" not in tokens(effects)
    t = T0 + 0.1 + wait_s
    m, effects = _tick_tel(m, t, replace(telemetry(t), mode_stamp_s=T0 - 0.5))
    assert m.mission == S.HOLDING and tokens(effects) == HOLD


@pytest.mark.parametrize("state", [S.HOLDING, S.LANDING, S.RETURNING, S.AVOIDING, S.TAKEOFF])
def test_an_action_ended_by_a_pilots_mode_stands_down_without_a_fallback_hold(
    state: MissionState,
) -> None:
    """An action ended MODE_CHANGED (a pilot's mode seen) in the air: stood down, no hold sent."""
    m = reach(state)
    assert m.action is not None
    m, effects = machine.step(
        m, ActionFailed(m.epoch, "MODE_CHANGED", in_air=True, mode_changed=True), T0
    )
    assert m.mission == S.STOOD_DOWN and m.action is None
    assert not any(t.startswith("run:") for t in tokens(effects))


def test_tick_detects_pilot_mode_change_after_the_grace() -> None:
    """The mode from before the action is tolerated for the grace; any other mode stands down."""
    m = reach(S.AVOIDING)
    m = _run(m, ActionDone(m.epoch, FlightMode.STABILIZE))
    m, _ = _tick(m, T0 + 0.05, mode=FlightMode.STABILIZE)
    assert m.mission == S.AVOIDING
    m, _ = _tick(m, T0 + 0.1, mode=FlightMode.LOITER)
    assert m.mission == S.STOOD_DOWN and "LOITER" in m.reason


def test_tick_sees_a_deadman_expiry() -> None:
    """A rise of the adapter's expiry count: in avoiding hold; in failsafe (our own) only a log."""
    m, _ = _tick(_avoiding_streaming(), T0)
    tel = replace(telemetry(T0 + 0.05), setpoint_expiries=1)
    m, effects = machine.step(m, Tick(tel, FRAME.to_local(tel.lat_deg, tel.lon_deg), ()),
                              T0 + 0.05)
    assert m.mission == S.HOLDING and m.reason.startswith("setpoint expired")
    assert tokens(effects) == HOLD
    m = reach(S.FAILSAFE)
    tel = replace(telemetry(T0, fresh=False), setpoint_expiries=1)
    new, effects = machine.step(m, Tick(tel, None, ()), T0)
    assert new.mission == S.FAILSAFE and tokens(effects) == ()
    assert any(isinstance(e, machine.Log) and e.event == "setpoint_expired" for e in effects)


def test_tick_stall_gcs_battery_takeoff_and_touchdown() -> None:
    """A tick raises stall, GCS loss after its grace, low battery, takeoff done and touchdown."""
    m, _ = _tick(_avoiding_streaming(), T0, stall_fired=True)
    assert m.mission == S.HOLDING and m.reason.startswith("loop stall")
    m, _ = _tick(_avoiding_streaming(), T0, gcs_present=False)
    assert m.mission == S.AVOIDING
    m, effects = _tick(m, T0 + CONFIG.gcs_lost_grace_s + 0.1, gcs_present=False)
    assert m.mission == S.LANDING and tokens(effects) == ("run:land",)
    m, _ = _tick(_avoiding_streaming(), T0, battery=5.0)
    assert m.mission == S.RETURNING and m.battery_rtl_done
    m = reach(S.TAKEOFF)
    m = _run(m, ActionDone(m.epoch, FlightMode.STABILIZE))
    m, _ = _tick(m, T0 + 1.0, alt_m=2.0)
    assert m.mission == S.AVOIDING
    m = reach(S.LANDING)
    m, effects = _tick(m, T0 + 1.0, in_air=False)
    assert m.mission == S.LANDED and "close" in tokens(effects)


def test_tick_arrival_stuck_and_geofence() -> None:
    """At the goal: ARRIVED; no progress for stuck_time: hold; outside the fence: RTL."""
    m, _ = _tick(_avoiding_streaming(), T0, x_m=10.0)
    assert m.mission == S.ARRIVED
    m, _ = _tick(_avoiding_streaming(), T0, x_m=2.0)
    m, _ = _tick(m, T0 + CONFIG.stuck_time_s + 0.1, x_m=2.0)
    assert m.mission == S.HOLDING and m.reason.startswith("stuck")
    m, _ = _tick(_avoiding_streaming(), T0, x_m=30.0)
    assert m.mission == S.RETURNING and "geofence" in m.reason


def _plus(mode: str = "avoid_peer", *, giving_way: bool = False, filtered: bool = True) -> Any:
    from mapof_service.core.law_plus import PlusCommand

    still = Vec2(0.0, 0.0)
    return PlusCommand(still, still, mode, 2, Vec2(10.0, 0.0), (), filtered, False, "uav2",
                       None, giving_way)  # type: ignore[arg-type]


def _tick_plus(m: MachineState, now_s: float, plus: Any) -> MachineState:
    tel = telemetry(now_s, x_m=2.0)
    position = FRAME.to_local(tel.lat_deg, tel.lon_deg)
    m, _ = machine.step(m, Tick(tel, position, (), gcs_present=True, plus=plus), now_s)
    return m


def test_giving_way_to_moving_peers_is_not_stuck_but_a_crowd_that_never_clears_is() -> None:
    """Issue 10: waiting for moving peers (mapof_plus giving way) does not count toward
    stuck_time_s; a standoff does; no progress for stuck_crowd_time_s holds even so."""
    config = replace(CONFIG, stuck_crowd_time_s=10.0 * CONFIG.stuck_time_s)
    horizon = 3.0 * CONFIG.stuck_time_s
    # Giving way for three stuck times (demo.yaml's uav1 waits ~20 s with 15 s): still flying.
    m = _ready(config)
    m = _run(m, cmd(V.START, T0, in_air=False))
    m = _run(m, ActionDone(m.epoch, FlightMode.GUIDED))
    m, _ = _tick(m, T0, alt_m=2.0)
    m = _run(m, ActionDone(m.epoch, FlightMode.GUIDED))
    assert m.mission == S.AVOIDING
    start = m
    t = T0
    while t < T0 + horizon:
        t += 0.5
        m = _tick_plus(m, t, _plus(giving_way=True))
    assert m.mission == S.AVOIDING, m.reason
    # Flying the planned route unobstructed (a detour: the straight distance does not shrink).
    while t < T0 + 2.0 * horizon:
        t += 0.5
        m = _tick_plus(m, t, _plus("route", filtered=False))
    assert m.mission == S.AVOIDING, m.reason
    # ... but not forever: the crowd limit.
    while m.mission == S.AVOIDING:
        t += 0.5
        m = _tick_plus(m, t, _plus(giving_way=True))
    assert t - T0 == pytest.approx(config.stuck_crowd_time_s, abs=1.1)
    assert m.mission == S.HOLDING and m.reason.startswith("stuck") and "crowd" in m.reason
    # A standoff (the peer shaping the command is not moving): held after stuck_time_s.
    m, t = start, T0
    while m.mission == S.AVOIDING:
        t += 0.5
        m = _tick_plus(m, t, _plus(giving_way=False))
    assert t - T0 == pytest.approx(CONFIG.stuck_time_s, abs=1.1)
    assert m.reason.startswith("stuck") and "crowd" not in m.reason


# ------------------------------------------------------------- random sequences (hypothesis)

FAULTS = {"link_lost", "downlink_silent", "stall", "setpoint_expired", "mode_changed",
          "takeoff_timeout", "low_battery", "gcs_lost", "geofence", "stuck", "internal_error",
          "action_failed", "action_timed_out"}
DISCRETE = sorted(set(machine.EVENT_KEYS) - {"shutdown"})
MOTION = {S.TAKEOFF, S.AVOIDING}
#: Where each fault may leave a drone that was commanding motion, and the command that gets
#: it there (None: nothing to command -- the watchdog held, the pilot flies, on the ground).
SAFE_END: dict[MissionState, str | None] = {
    S.HOLDING: "run:hold", S.LANDING: "run:land", S.RETURNING: "run:rtl", S.FAILSAFE: "zero",
    S.STOOD_DOWN: None, S.READY: None,
}

tick_inputs = st.fixed_dictionaries(
    {
        "in_air": st.booleans(),
        "x_m": st.floats(-30.0, 30.0),
        "y_m": st.floats(-30.0, 30.0),
        "alt_m": st.floats(0.0, 3.0),
        "mode": st.sampled_from([FlightMode.GUIDED] * 4 + list(FlightMode)),
        "fresh": st.sampled_from([True, True, True, False]),
        "link_alive": st.sampled_from([True, True, True, False]),
        "battery": st.none() | st.floats(0.0, 100.0),
        "gcs_present": st.sampled_from([None, True, False]),
        "stall_fired": st.sampled_from([False] * 5 + [True]),
    }
)
ops = st.one_of(
    st.tuples(st.just("event"), st.sampled_from(DISCRETE), st.booleans()),
    st.tuples(st.just("tick"), tick_inputs, st.booleans()),
)


def _diagram_from_docs() -> tuple[set[str], set[tuple[str, str]]]:
    block = _doc_block()
    edges = set(re.findall(r"^\s*(\w+) --> (\w+)", block, re.MULTILINE))
    states = {s for edge in edges for s in edge}
    return states, edges


@settings(max_examples=200, deadline=None)
@given(sequence=st.lists(st.tuples(ops, st.floats(0.0, 2.0)), max_size=40),
       start=st.sampled_from([*S, S.TAKEOFF, S.AVOIDING, S.AVOIDING, S.AVOIDING]))
def test_random_sequences_keep_the_invariants(
    sequence: list[tuple[tuple[str, Any, bool], float]], start: MissionState
) -> None:
    """Random events: motion only while commanding, faults end safe, only the docs' diagram."""
    doc_states, doc_edges = _diagram_from_docs()
    m = reach(start)
    now_s = T0
    for (kind, payload, variant), dt in sequence:
        now_s += dt
        before = m
        if kind == "tick":
            m, effects = _tick(m, now_s, **payload)
            key = "tick"
        else:
            event = event_for(payload, m, now_s)
            if variant and isinstance(event, ActionDone | ActionFailed | ActionTimedOut):
                event = replace(event, epoch=m.epoch - 1)  # an older action's outcome
            m, effects = machine.step(m, event, now_s)
            key = payload
        for effect in effects:
            if isinstance(effect, SendSetpoint):
                assert m.mission == S.AVOIDING and m.action is None and effect.epoch == m.epoch
            if isinstance(effect, RunAction) and effect.kind is ActionKind.TAKEOFF:
                assert m.mission == S.TAKEOFF
            if isinstance(effect, RunAction) and effect.kind is ActionKind.GUIDED:
                assert m.mission == S.AVOIDING
            if isinstance(effect, Transitioned):
                assert effect.to_state.value in doc_states
                assert (effect.from_state.value, effect.to_state.value) in doc_edges, effect
                if effect.from_state in MOTION and effect.to_state in SAFE_END:
                    needed = SAFE_END[effect.to_state]
                    watchdog = effect.reason.startswith("loop stall")
                    assert needed is None or watchdog or needed in tokens(effects), effect
        handled = machine.rule_for(before.mission, key) is not None
        if key in FAULTS and handled and before.mission in MOTION and m.epoch != before.epoch:
            assert m.mission in SAFE_END, (key, before.mission, m.mission)
        assert m.mission.value in doc_states
    if m.mission in AIRBORNE_STATES:
        m, effects = machine.step(m, Shutdown(in_air=True), now_s)
        assert m.mission == S.STOPPED


# --------------------------------------------------------------------------- one table


def _doc_block() -> str:
    text = (ROOT / "docs" / "service.md").read_text(encoding="utf-8")
    match = re.search(r"```mermaid\n(stateDiagram-v2\n.*?)```", text, re.DOTALL)
    assert match, "docs/service.md has no mermaid stateDiagram-v2 block"
    return match.group(1)


def test_docs_diagram_is_the_generated_one() -> None:
    """docs/service.md's state diagram equals the one generated from machine.TABLE."""
    assert _doc_block() == machine.mermaid_diagram(), (
        "regenerate it: python scripts/state_diagram.py --write"
    )


def test_accepted_verbs_come_from_the_table() -> None:
    """The verbs each state accepts are the table's command rules (as docs/service.md lists)."""
    table = {
        S.CONNECTING: set(),
        S.READY: {V.START, V.MISSION}, S.LANDED: {V.START, V.MISSION},
        S.TAKEOFF: {V.ABORT, V.HOLD, V.LAND, V.RTL, V.MISSION},
        S.AVOIDING: {V.ABORT, V.HOLD, V.LAND, V.RTL, V.MISSION},
        S.LANDING: {V.HOLD, V.RTL}, S.RETURNING: {V.ABORT, V.HOLD, V.LAND},
        S.STOPPED: set(),
        **{s: {V.ABORT, V.HOLD, V.LAND, V.RTL, V.RESUME, V.MISSION}
           for s in (S.ARRIVED, S.HOLDING)},
        **{s: {V.ABORT, V.HOLD, V.LAND, V.RTL, V.RESUME} for s in (S.STOOD_DOWN, S.FAILSAFE)},
    }
    for state, verbs in table.items():
        extra = {V.SET_GOAL, V.SET_OBSTACLES, V.FORGET_PEER} if state != S.STOPPED else set()
        assert machine.ACCEPTED_VERBS[state] == verbs | extra, state


# ------------------------------------------------------------------------------ purity

FORBIDDEN_STDLIB = {"asyncio", "threading", "socket", "selectors", "concurrent", "subprocess",
                    "time", "logging", "multiprocessing"}
FORBIDDEN_OURS = ("mapof_service.vehicle.mavsdk_vehicle", "mapof_service.vehicle.simulated",
                  "mapof_service.vehicle.sim", "mapof_service.vehicle.deadman",
                  "mapof_service.mission.service", "mapof_service.mission.executor",
                  "mapof_service.mission.runner", "mapof_service.mission.recorder",
                  "mapof_service.mission.watchdog", "peers.bus", "peers.session", "peers.gcs")


def _module_file(name: str) -> Path | None:
    parts = name.split(".")
    base = ROOT.joinpath(*parts)
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.exists():
            return candidate
    return None


def _imports(path: Path) -> set[str]:
    """Modules ``path`` imports at run time (``if TYPE_CHECKING:`` blocks excluded)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            return
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{alias.name}" for alias in node.names)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return out


def test_machine_imports_no_asyncio_vehicle_or_bus() -> None:
    """machine.py and our modules it pulls in import no asyncio, threads, clock, adapter, bus."""
    seen: set[str] = set()
    todo = ["mapof_service.mission.machine"]
    offenders: list[str] = []
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        parts = name.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))  # parent packages
        path = _module_file(name)
        if path is None:
            continue
        for imported in _imports(path):
            root = imported.split(".")[0]
            if root in FORBIDDEN_STDLIB or root in {"zenoh", "mavsdk", "pymavlink"}:
                offenders.append(f"{name} imports {imported}")
            if imported.startswith(FORBIDDEN_OURS):
                offenders.append(f"{name} imports {imported}")
            if root in {"mapof_service", "peers"}:
                todo.append(imported)
    assert "mapof_service.core.law" in seen and "peers.wire" in seen  # the walk works
    assert offenders == []


def test_importing_the_machine_loads_no_asyncio() -> None:
    """In a fresh interpreter, importing the machine loads no asyncio, Zenoh, MAVSDK or adapter."""
    code = (
        "import sys, mapof_service.mission.machine\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('asyncio', 'zenoh', 'mavsdk',"
        f" 'pymavlink') or m.startswith({FORBIDDEN_OURS!r})]\n"
        "print(','.join(bad))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True, timeout=60, cwd=ROOT)
    assert result.stdout.strip() == ""


def test_with_control_is_replace_of_previous_law_and_progress() -> None:
    """The tick's slot copy equals dataclasses.replace, every other field carried over."""
    from mapof_service.core.law import mapof_law
    from mapof_service.mission.monitors import Progress

    state = MachineState(CONFIG)
    # A distinct non-default value in every field, so a field the copy missed shows.
    for index, name in enumerate(machine._STATE_FIELDS):
        default = getattr(state, name)
        if name == "config":
            continue
        value: object = (
            not default if isinstance(default, bool)
            else default + index + 1 if isinstance(default, int | float)
            else f"{name}-{index}" if isinstance(default, str)
            else (name,) if isinstance(default, tuple | frozenset)
            else object()
        )
        state = replace(state, **{name: value})
    law = mapof_law(Vec2(0.0, 0.0), Vec2(10.0, 0.0), (), CONFIG.mapof, None)
    progress = Progress.reset(5.0)
    copied = machine.with_control(state, law, progress)
    expected = replace(state, previous_law=law, progress=progress)
    assert copied == expected and copied is not state
    assert all(getattr(copied, name) is getattr(expected, name) for name in machine._STATE_FIELDS)
