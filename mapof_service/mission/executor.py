"""The effect executor: performs what ``machine.step`` decided, on the vehicle, bus, recorder, log.

``perform(effects)`` never waits: vehicle actions run as one task at a time under the service's
TaskGroup (a new one cancels the previous) and report their outcome back as machine events;
setpoints go through a one-slot mailbox to a sender task (a newer setpoint replaces an unsent one,
an expired one is dropped). So a slow round trip (``offboard.start`` when the stream (re)starts, a
goto's DO_REPOSITION ack) delays the vehicle's setpoints, never the control loop's tick.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import types
from collections.abc import Callable, Coroutine, Generator
from typing import Any

from mapof_service.core.law import LawResult
from mapof_service.logs import log_event
from mapof_service.mission.machine import (
    Ack,
    ActionDone,
    ActionFailed,
    ActionKind,
    ActionTimedOut,
    CancelAction,
    CancelSetpoints,
    CloseMission,
    Count,
    Effect,
    Event,
    FinalAction,
    ForgetPeer,
    LawEvaluated,
    Log,
    OpenMission,
    ReasonChanged,
    RunAction,
    SendSetpoint,
    SetWatchdog,
    Transitioned,
    ZeroSetpoint,
)
from mapof_service.mission.recorder import FlightRecorder
from mapof_service.mission.watchdog import StallWatchdog
from mapof_service.vehicle.protocol import GotoSetpoint, Setpoint, Vehicle, VehicleError
from peers.wire import MissionState

_log = logging.getLogger(__name__)

S = MissionState

#: Bound on one setpoint send (a goto's ack, an offboard (re)start), s.
SETPOINT_SEND_TIMEOUT_S = 5.0


async def _bounded(send: Coroutine[Any, Any, None]) -> None:
    """``await send`` within :data:`SETPOINT_SEND_TIMEOUT_S`, the timer only if it has to wait.

    A streamed setpoint (velocity, position) completes without suspending; only a round trip
    (a goto's ack, an offboard (re)start) waits. So the first step runs at once, and only a
    send that suspends gets its ``asyncio.timeout`` (a ``Timeout``, a timer handle, a heap push
    and cancel per setpoint cost ~40 µs cold on the test VM, on every tick).
    """
    try:
        awaiting = send.send(None)
    except StopIteration:
        return
    async with asyncio.timeout(SETPOINT_SEND_TIMEOUT_S):
        await _resume(send, awaiting)


@types.coroutine
def _resume(coro: Coroutine[Any, Any, None], awaiting: Any) -> Generator[Any, Any, None]:
    """Drive the started ``coro`` on from the future it yielded (what ``await`` would do)."""
    while True:
        try:
            value = yield awaiting
        except BaseException as exc:  # CancelledError (the timeout), GeneratorExit: pass it in
            try:
                awaiting = coro.throw(exc)
            except StopIteration:
                return
        else:
            try:
                awaiting = coro.send(value)
            except StopIteration:
                return


class SetpointSender:
    """Sends setpoints in order of arrival, the newest replacing an unsent one.

    One send at a time, except that a velocity/position setpoint goes out beside a send still
    waiting on a round trip (an ``offboard.start``): the stream needs no ack, so it stays current
    while the start's ack is slow. Gotos (one DO_REPOSITION ack each) stay strictly serial.

    The sender is one long-lived task that waits on a future between setpoints: a tick wakes it
    with ``set_result`` instead of creating a task (a task per tick, with its coroutine, context
    and done-callback round through the TaskGroup, cost ~35 µs of the tick on the test VM).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        clock: Callable[[], float],
        count: Callable[[str], None],
    ) -> None:
        self._vehicle = vehicle
        self._clock = clock
        self._count = count
        self._next: SendSetpoint | None = None
        self._task: asyncio.Task[None] | None = None
        self._idle: asyncio.Future[None] | None = None
        """What the sender task awaits while it has nothing to send."""
        self._sending = False
        """The sender task is in a send (maybe waiting on a round trip)."""
        self._beside: asyncio.Task[None] | None = None
        self._tg: asyncio.TaskGroup | None = None
        self.sent = 0
        """Setpoints handed to the vehicle."""

    def attach(self, tg: asyncio.TaskGroup | None) -> None:
        """Run send tasks in ``tg`` (``None``: stop sending)."""
        self._tg = tg
        if tg is None:
            self.cancel()
            self._stop_sender()

    def submit(self, effect: SendSetpoint) -> None:
        """Queue ``effect``; it replaces a setpoint still waiting."""
        if self._next is not None:
            self._count("setpoint_superseded")
        self._next = effect
        if self._tg is None:
            return
        if self._task is None or self._task.done():
            self._task = self._tg.create_task(self._serve(), name="setpoint-sender")
        elif self._sending:
            # The sender has been waiting on a round trip since an earlier tick.
            if not isinstance(effect.setpoint, GotoSetpoint) and (
                self._beside is None or self._beside.done()
            ):
                self._beside = self._tg.create_task(self._drain(), name="setpoint-sender-beside")
        elif self._idle is not None and not self._idle.done():
            self._idle.set_result(None)
        # else: the sender is scheduled to run and takes ``_next`` then.

    def cancel(self) -> None:
        """Drop the waiting setpoint and abandon those in flight."""
        self._next = None
        if self._sending:
            self._stop_sender()
        if self._beside is not None and not self._beside.done():
            self._beside.cancel()
        self._beside = None

    def _stop_sender(self) -> None:
        if self._task is not None and not self._task.done():
            self._task.cancel()
        self._task = None
        self._sending = False

    async def _serve(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            if self._next is None:
                idle = self._idle = loop.create_future()
                try:
                    await idle  # no timeout: woken by submit, or cancelled by attach(None)
                finally:
                    self._idle = None
            self._sending = True
            try:
                await self._drain()
            finally:
                self._sending = False

    async def _drain(self) -> None:
        while (item := self._next) is not None:
            self._next = None
            now_s = self._clock()
            if now_s >= item.expires_s:
                self._count("setpoint_expired_unsent")
                continue
            try:
                # The same expiry binds the vehicle: its deadman stops the copter unless a
                # newer setpoint arrives before ``expires_s`` (issue 9).
                await _bounded(
                    self._vehicle.send_setpoint(item.setpoint, valid_for_s=item.expires_s - now_s)
                )
                self.sent += 1
            except (VehicleError, TimeoutError) as exc:
                self._count("setpoint_error")
                log_event(
                    _log,
                    "setpoint_failed",
                    logging.WARNING,
                    error=str(exc) or type(exc).__name__,
                )


class EffectExecutor:
    """Performs ``machine`` effects; action outcomes come back through ``feed``."""

    def __init__(
        self,
        vehicle: Vehicle,
        *,
        feed: Callable[[Event], object],
        clock: Callable[[], float],
        watchdog: StallWatchdog,
        recorder: FlightRecorder | None,
        publish: Callable[[], None],
        on_transition: Callable[[str, str], None] | None,
        mission_header: Callable[[OpenMission, str], dict[str, Any]],
        forget_peer: Callable[[str], bool] | None = None,
    ) -> None:
        self.vehicle = vehicle
        self._feed = feed
        self._clock = clock
        self.watchdog = watchdog
        self.recorder = recorder
        self._publish = publish
        self._on_transition = on_transition
        self._mission_header = mission_header
        self._forget_peer = forget_peer
        self.counters: dict[str, int] = {}
        self.transitions: list[tuple[MissionState, MissionState, str]] = []
        self.setpoints = SetpointSender(vehicle, clock, self.count)
        self._tg: asyncio.TaskGroup | None = None
        self._action: asyncio.Task[None] | None = None
        self.last_law: LawResult | None = None
        """The law result of the last performed tick (``None`` when none was evaluated)."""
        self.last_setpoint: Setpoint | None = None
        """The setpoint the last performed tick queued (``None``: none)."""

    def count(self, name: str) -> None:
        """Increment counter ``name``."""
        self.counters[name] = self.counters.get(name, 0) + 1

    def attach(self, tg: asyncio.TaskGroup | None) -> None:
        """Run actions and sends in ``tg`` (``None``: detach and cancel them)."""
        self._tg = tg
        self.setpoints.attach(tg)
        if tg is None:
            self._cancel_action()

    # ------------------------------------------------------------------ the synchronous path

    def perform(self, effects: tuple[Effect, ...]) -> Ack | None:
        """Perform ``effects`` in order without waiting; return the command's ack, if any."""
        ack: Ack | None = None
        self.last_law = None
        self.last_setpoint = None
        for effect in effects:
            if isinstance(effect, SendSetpoint):
                self.setpoints.submit(effect)
                self.last_setpoint = effect.setpoint
            elif isinstance(effect, LawEvaluated):
                self.last_law = effect.law
            elif isinstance(effect, Ack):
                ack = effect
            elif isinstance(effect, FinalAction):
                raise RuntimeError("FinalAction needs perform_final (the shutdown path)")
            else:
                self._perform_one(effect)
        return ack

    async def perform_final(self, effects: tuple[Effect, ...]) -> None:
        """The shutdown path: as ``perform``, but waits for the final action (bounded)."""
        for effect in effects:
            if isinstance(effect, FinalAction):
                await self._final_action(effect)
            else:
                self.perform((effect,))

    def _perform_one(self, effect: Effect) -> None:
        if isinstance(effect, Transitioned):
            self._transitioned(effect)
        elif isinstance(effect, Count):
            self.count(effect.name)
        elif isinstance(effect, Log):
            log_event(_log, effect.event, effect.level, **dict(effect.fields))
        elif isinstance(effect, SetWatchdog):
            if effect.armed:
                self.watchdog.arm()
            else:
                self.watchdog.disarm()
        elif isinstance(effect, CancelSetpoints):
            self.setpoints.cancel()
        elif isinstance(effect, CancelAction):
            self._cancel_action()
        elif isinstance(effect, RunAction):
            self._run_action(effect)
        elif isinstance(effect, ZeroSetpoint):
            self._zero_setpoint(effect)
        elif isinstance(effect, ReasonChanged):
            log_event(_log, "state_reason", state=effect.state.value, reason=effect.reason)
        elif isinstance(effect, OpenMission):
            if self.recorder is not None:
                path = self.recorder.open_mission()
                self.recorder.record(self._mission_header(effect, str(path)))
        elif isinstance(effect, CloseMission):
            if self.recorder is not None:
                self.recorder.close()
        elif isinstance(effect, ForgetPeer):
            if self._forget_peer is not None and not self._forget_peer(effect.peer_id):
                log_event(_log, "forget_peer_unknown", peer=effect.peer_id)
        else:  # pragma: no cover - a new effect without an executor branch
            raise TypeError(f"no executor for {type(effect).__name__}")

    def _transitioned(self, effect: Transitioned) -> None:
        old, new, reason = effect.from_state, effect.to_state, effect.reason
        self.transitions.append((old, new, reason))
        if self._on_transition is not None:
            try:
                self._on_transition(new.value, reason)
            except Exception:
                self.count("hook_error")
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
        self._publish()

    # ------------------------------------------------------------------ vehicle actions

    def _cancel_action(self) -> None:
        if self._action is not None and not self._action.done():
            self._action.cancel()
        self._action = None

    def _run_action(self, effect: RunAction) -> None:
        self._cancel_action()
        if self._tg is None:
            raise RuntimeError("service is not running")
        vehicle = self.vehicle

        async def runner() -> None:
            mode_before = vehicle.telemetry().mode
            try:
                async with asyncio.timeout(effect.timeout_s):
                    await self._action_call(effect)
            except TimeoutError:
                outcome: Event = ActionTimedOut(
                    effect.epoch, effect.timeout_s, in_air=vehicle.telemetry().in_air
                )
            except Exception as exc:  # VehicleError, or anything the adapter let through
                error = str(exc) or type(exc).__name__
                outcome = ActionFailed(
                    effect.epoch,
                    error,
                    in_air=vehicle.telemetry().in_air,
                    mode_changed=isinstance(exc, VehicleError) and exc.result == "MODE_CHANGED",
                )
            else:
                outcome = ActionDone(effect.epoch, mode_before)
            self._feed(outcome)

        self._action = self._tg.create_task(runner(), name=f"action-{effect.kind.value}")

    async def _action_call(self, effect: RunAction) -> None:
        vehicle, kind = self.vehicle, effect.kind
        if kind is ActionKind.TAKEOFF:
            await vehicle.set_guided()
            await vehicle.arm()
            await vehicle.takeoff(effect.altitude_m)
        elif kind is ActionKind.GUIDED:
            await vehicle.set_guided()
        elif kind is ActionKind.HOLD:
            await vehicle.hold()
        elif kind is ActionKind.LAND:
            await vehicle.land()
        else:
            await vehicle.rtl()

    def _zero_setpoint(self, effect: ZeroSetpoint) -> None:
        # MAVSDK re-sends the last setpoint: end it through the vehicle's deadman (zero at once,
        # BRAKE later, on its own thread). Unlike send_setpoint(zero) it has no liveness gate,
        # which failed with LINK_DOWN under the very rule that declared the loss (issue 9).
        del effect
        self.setpoints.cancel()
        self.vehicle.expire_setpoint()

    async def _final_action(self, effect: FinalAction) -> None:
        call = self.vehicle.hold if effect.kind is ActionKind.HOLD else self.vehicle.land
        try:
            async with asyncio.timeout(effect.timeout_s):
                await call()
        except (VehicleError, TimeoutError) as exc:
            log_event(_log, "shutdown_action_failed", logging.ERROR, error=str(exc))
            with contextlib.suppress(Exception):
                await asyncio.to_thread(self.vehicle.emergency_hold_sync)
