"""``MavsdkVehicle``: the ``Vehicle`` protocol on mavsdk >= 4.1 (native binding) for ArduCopter.

Follows the measured notes (shared notes ``mavsdk-ardupilot.md``; summary in
``docs/vehicle-adapter.md``):

* Telemetry arrives through MAVSDK subscriptions (async generators, always closed with
  ``aclosing``) read by background tasks this object owns; ``telemetry()`` returns a cached
  snapshot and never waits. The exact ArduCopter mode comes from HEARTBEAT ``custom_mode`` via
  MavlinkDirect, because MAVSDK reports LOITER and BRAKE both as ``HOLD``.
* Every call that waits for a round trip (Action, Param, offboard start/stop, SET_MESSAGE_INTERVAL,
  DO_SET_MODE) runs the *synchronous* plugin method in a dedicated ``ThreadPoolExecutor`` owned by
  this object, under our own timeout, so pending commands can neither starve the loop's default
  executor nor hang the caller. Non-blocking calls (offboard ``set_*``, ``is_active``, cached
  getters) are made directly: they only queue a message or read a cache (17 µs measured).
* MAVSDK's ``arm()`` is never called in LAND/RTL/AUTO/BRAKE (its pre-arm BRAKE switch can abort
  the process); the adapter never takes GUIDED back on its own after a mode change it did not make.
* Every MAVSDK error becomes a ``VehicleError`` subclass carrying the action name and the
  MAVSDK result name.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import ctypes
import enum
import functools
import logging
import math
import os
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from concurrent.futures import Executor, ThreadPoolExecutor
from contextlib import aclosing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from mavsdk import MavsdkError
from mavsdk.plugins.mavlink_direct import MavlinkMessage
from mavsdk.plugins.offboard import PositionGlobalYaw, VelocityNedYaw

from mapof_service.core.copter import CopterLimits
from mapof_service.vehicle import mavsdk_modes
from mapof_service.vehicle.autopilot_params import (
    ACCEL_PARAMS,
    GUIDED_TIMEOUT_PARAMS,
    JERK_PARAMS,
    RTL_ALTITUDE_PARAMS,
    SPEED_PARAMS,
    ParamName,
    pick_listed,
)
from mapof_service.vehicle.deadman import (
    DEFAULT_SETPOINT_VALID_FOR_S,
    SetpointDeadman,
    check_valid_for_s,
)
from mapof_service.vehicle.ekf_status import (
    MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    EkfStatusParseError,
    describe_ekf_flags,
    ekf_position_ok,
    parse_ekf_flags,
)
from mapof_service.vehicle.mavsdk_logging import install_mavsdk_log_bridge
from mapof_service.vehicle.param_backup import OriginalParams, OriginalParamsError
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
    VehicleTimeout,
    VelocitySetpoint,
)

_log = logging.getLogger(__name__)

_T = TypeVar("_T")

#: MAV_COMP_ID_ONBOARD_COMPUTER, the companion computer's component id.
COMPANION_COMPONENT_ID = 191
#: MAV_COMP_ID_AUTOPILOT1: the flight controller's component id.
AUTOPILOT_COMPONENT_ID = 1

#: MAVSDK result names that mean "no answer" / "no link".
_TIMEOUT_RESULTS = frozenset({"TIMEOUT"})
_LINK_RESULTS = frozenset({"NO_SYSTEM", "CONNECTION_ERROR"})
#: STATUSTEXT severities (MAVSDK StatusTextType names) to logging levels.
_STATUS_TEXT_LEVELS = {
    "DEBUG": logging.DEBUG,
    "INFO": logging.INFO,
    "NOTICE": logging.INFO,
    "WARNING": logging.WARNING,
    "ERROR": logging.ERROR,
    "CRITICAL": logging.ERROR,
    "ALERT": logging.CRITICAL,
    "EMERGENCY": logging.CRITICAL,
}
#: Results of a command the autopilot refused (it usually explains why in a STATUSTEXT).
_REFUSAL_RESULTS = frozenset({"COMMAND_DENIED", "FAILED", "DENIED", "TEMPORARILY_REJECTED"})
#: How long a refused command waits for the autopilot's STATUSTEXT explaining it.
_REASON_WAIT_S = 0.3
#: How long the deadman waits for a HEARTBEAT (1 Hz on ArduPilot) before it stops the stream, s.
DEADMAN_MODE_WAIT_S = 1.5
#: Param results after which the next (older-generation) name is tried.
_PARAM_ABSENT_RESULTS = frozenset({"DOES_NOT_EXIST", "TIMEOUT"})
#: An EKF_STATUS_REPORT older than this no longer counts (it is requested at 2 Hz), s.
_EKF_MAX_AGE_S = 5.0
#: Time allowed to write the original parameters back in ``close()``, s.
_RESTORE_BUDGET_S = 3.0
#: Our DO_SET_MODE is sent at most this many times (MAVSDK's own retry count)...
_MODE_SENDS = 4
#: ... and re-sent only after a HEARTBEAT received this long after the send still shows the mode
#: from before (no ack meanwhile): MAVSDK's re-send interval, s.
_MODE_RESEND_S = 0.5
#: A GUIDED seen this long after our last GUIDED request went out counts as caused by it: a
#: command can sit in a radio's queue, and MAVSDK's last retry (offboard.start, takeoff) goes out
#: 1.5 s after its first send; plus a HEARTBEAT period (1 s) to show it, s.
LATE_GUIDED_WINDOW_S = 5.0
_GUIDED_NUMBER = mavsdk_modes.COPTER_MODE_NUMBERS[FlightMode.GUIDED]
_BRAKE_NUMBER = mavsdk_modes.COPTER_MODE_NUMBERS[FlightMode.BRAKE]


_thread_state_kept = threading.local()
#: ``comm`` names (what top -H, /proc and benchmarks/bench_loop.py show) of MAVSDK's C++ threads.
MAVSDK_THREAD_NAME = "mavsdk-core"
MAVSDK_CALLBACK_THREAD_NAME = "mavsdk-callback"


def _thread_ids() -> set[int]:
    """The thread ids of this process (Linux /proc; empty elsewhere)."""
    try:
        return {int(tid) for tid in os.listdir("/proc/self/task")}
    except OSError:
        return set()


def _name_thread(tid: int, name: str) -> None:
    """Set a thread's ``comm`` name (15 characters; best effort, Linux only)."""
    with contextlib.suppress(OSError):
        Path(f"/proc/self/task/{tid}/comm").write_text(name[:15])


def _comm(tid: int) -> str | None:
    try:
        return Path(f"/proc/self/task/{tid}/comm").read_text().strip()
    except OSError:
        return None


def name_foreign_threads(before: set[int]) -> int:
    """Name the threads started since ``before`` that Python did not start: MAVSDK's.

    They inherit the process name (``python``), so per-thread CPU cannot tell them from the
    interpreter's. Threads that named themselves (Zenoh's ``rx-0`` …, started meanwhile by a peer
    connecting) keep their names. Returns how many were named.
    """
    python = {t.native_id for t in threading.enumerate()}
    inherited = _comm(os.getpid())
    named = 0
    for tid in _thread_ids() - before - python:
        if inherited is not None and _comm(tid) == inherited:
            _name_thread(tid, MAVSDK_THREAD_NAME)
            named += 1
    return named


def keep_thread_state() -> bool:
    """Keep the calling foreign thread's Python thread state alive between ctypes callbacks.

    A ctypes callback from a thread Python did not start (MAVSDK's callback thread) runs inside
    ``PyGILState_Ensure``/``Release``: a thread without a Python thread state of its own gets a
    fresh one for each callback and loses it after (allocation, an mmap'ed frame stack, page
    faults, ~30 times a second here). One extra ``PyGILState_Ensure``, never released, keeps the
    count above zero, so later callbacks on that thread only take the GIL. Call it from the
    callback (GIL held); True the first time on a foreign thread (a ``threading.local`` flag: it
    lives exactly as long as the kept thread state), False on threads Python started (tests'
    fakes call back from those). The state goes with the thread or the interpreter.
    """
    if getattr(_thread_state_kept, "done", False):
        return False
    _thread_state_kept.done = True
    native_id = threading.get_native_id()
    started_by_python = any(
        t.native_id == native_id and not isinstance(t, threading._DummyThread)
        for t in threading.enumerate()
    )
    if started_by_python:  # its thread state lives as long as it does already
        return False
    ctypes.pythonapi.PyGILState_Ensure()
    _name_thread(native_id, MAVSDK_CALLBACK_THREAD_NAME)
    return True


@dataclass(frozen=True, slots=True)
class ListedParam:
    """One entry of the autopilot's parameter list."""

    value: float
    """Value in the autopilot's units."""
    is_int: bool
    """An integer parameter (written with ``set_param_int``)."""


def _result_name(exc: BaseException) -> str:
    """Return the MAVSDK result name of an error (``.result`` IntEnum), else the class name."""
    result = getattr(exc, "result", None)
    if isinstance(result, enum.Enum):
        return result.name
    if result is not None:
        return str(result)
    return type(exc).__name__


def map_mavsdk_error(action: str, exc: BaseException) -> VehicleError:
    """Return our exception for a MAVSDK error raised by ``action``.

    TIMEOUT → ``VehicleTimeout``; NO_SYSTEM/CONNECTION_ERROR → ``LinkLost``; anything else →
    ``VehicleError``. The result name is kept in ``.result``, MAVSDK's text in ``.detail``.
    """
    name = _result_name(exc)
    cls: type[VehicleError]
    if name in _TIMEOUT_RESULTS:
        cls = VehicleTimeout
    elif name in _LINK_RESULTS:
        cls = LinkLost
    else:
        cls = VehicleError
    return cls(action, name, str(exc))


class ExecutorPort:
    """Async facade over a synchronous MAVSDK plugin: each method runs in ``executor``.

    ``await port.arm()`` runs ``plugin.arm()`` on one of the executor's threads. The asyncio
    plugins of mavsdk would use the loop's *default* executor instead (notes §4).
    """

    def __init__(self, plugin: Any, executor: Executor) -> None:
        self._plugin = plugin
        self._executor = executor

    def __getattr__(self, name: str) -> Callable[..., Awaitable[Any]]:
        method = getattr(self._plugin, name)

        async def call(*args: Any) -> Any:
            loop = asyncio.get_running_loop()
            return await loop.run_in_executor(self._executor, functools.partial(method, *args))

        return call


@dataclass
class MavsdkLink:
    """The MAVSDK objects ``MavsdkVehicle`` uses, gathered so unit tests can supply fakes.

    ``*_streams`` objects provide async-generator subscriptions; ``*_sync`` objects are the
    synchronous plugins (non-blocking calls and the emergency path); the others are async ports
    whose calls wait for a round trip (``ExecutorPort`` in production).
    """

    system_id: int
    """The autopilot's MAVLink system id."""
    telemetry_streams: Any
    """``TelemetryAsync``: ``subscribe_position()`` … async generators."""
    mavlink_streams: Any
    """``MavlinkDirectAsync``: ``subscribe_message(name)``."""
    connection_states: Callable[[], AsyncIterator[bool]]
    """``System.is_connected_state``: yields on every connect/disconnect."""
    is_connected: Callable[[], bool]
    """Synchronous connection flag."""
    telemetry_sync: Any
    """Synchronous Telemetry plugin: cached getters ``home()``, ``flight_mode()``."""
    offboard_sync: Any
    """Synchronous Offboard plugin: ``set_*``, ``is_active``, ``stop`` (emergency path)."""
    action_sync: Any
    """Synchronous Action plugin: ``hold`` (emergency path)."""
    action: Any
    """Async port: Action round trips."""
    offboard: Any
    """Async port: ``start``/``stop``."""
    param: Any
    """Async port: Param get/set."""
    mavlink_direct: Any
    """Async port: ``send_command``."""
    telemetry_rates: Any
    """Async port: ``set_rate_*``."""
    destroy: Callable[[], None]
    """Release the MAVSDK instance (and every plugin with it)."""
    keepalive: tuple[Any, ...] = ()
    """Objects that must live as long as the link: mavsdk's asyncio plugin wrappers destroy
    their synchronous plugin in ``__del__``, so dropping one kills the plugin we still use."""
    mavlink_callbacks: Any = None
    """The synchronous MavlinkDirect plugin: ``subscribe_message(name, cb)`` on MAVSDK's thread
    (HEARTBEAT, EKF_STATUS_REPORT). ``None`` (test fakes): through ``mavlink_streams``."""
    kinematics_callbacks: Any = None
    """The synchronous Telemetry plugin, whose ``subscribe_position(cb)`` calls back on MAVSDK's
    thread (velocity and heading read there with its ``velocity_ned()``/``heading()`` getters):
    the 20 Hz kinematics then update the cache without waking the event loop (an async stream
    costs one loop wake-up per GLOBAL_POSITION_INT). ``None`` (test fakes): they come through
    ``telemetry_streams`` like the other streams."""


LinkOpener = Callable[[str, int, int, float, Executor], Awaitable[MavsdkLink]]


async def open_mavsdk_link(
    url: str, system_id: int, component_id: int, timeout_s: float, executor: Executor
) -> MavsdkLink:
    """Connect with the real mavsdk library and return the plugins bound to the autopilot.

    Raises ``VehicleError`` (CONNECTION_ERROR) for a bad URL or device, ``VehicleTimeout``
    (NO_AUTOPILOT) when no autopilot heartbeat arrives within ``timeout_s``.
    """
    from mavsdk.asyncio import Configuration, Mavsdk, MavsdkConnectionError
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    # Our own MAVLink system id is the vehicle's (a companion shares its autopilot's sysid).
    sdk = Mavsdk(Configuration.create_manual(system_id, component_id, True))
    try:
        try:
            await sdk.add_any_connection(url)
        except MavsdkConnectionError as exc:
            raise VehicleError("connect", "CONNECTION_ERROR", f"url={url!r}: {exc}") from exc
        system = await sdk.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise VehicleTimeout(
                "connect", "NO_AUTOPILOT", f"no autopilot heartbeat on {url!r} in {timeout_s} s"
            )
        found_id = await system.get_system_id()
        if found_id != system_id:
            raise VehicleError(
                "connect",
                "WRONG_SYSTEM_ID",
                f"autopilot has system_id={found_id}, expected {system_id}",
            )
        telemetry = TelemetryAsync(system)
        action = ActionAsync(system)
        offboard = OffboardAsync(system)
        param = ParamAsync(system)
        mavlink = MavlinkDirectAsync(system)
    except BaseException:
        sdk.destroy()
        raise
    raw_system = system._system
    return MavsdkLink(
        system_id=found_id,
        telemetry_streams=telemetry,
        mavlink_streams=mavlink,
        connection_states=system.is_connected_state,
        is_connected=raw_system.is_connected,
        telemetry_sync=telemetry._plugin,
        offboard_sync=offboard._plugin,
        action_sync=action._plugin,
        action=ExecutorPort(action._plugin, executor),
        offboard=ExecutorPort(offboard._plugin, executor),
        param=ExecutorPort(param._plugin, executor),
        mavlink_direct=ExecutorPort(mavlink._plugin, executor),
        telemetry_rates=ExecutorPort(telemetry._plugin, executor),
        destroy=sdk.destroy,
        keepalive=(sdk, system, telemetry, action, offboard, param, mavlink),
        kinematics_callbacks=telemetry._plugin,
        mavlink_callbacks=mavlink._plugin,
    )


@dataclass
class MavsdkVehicleCounters:
    """Things the adapter noticed and did not act on, exposed for logs and the state message."""

    offboard_restarts: int = 0
    """Offboard streams started: the first setpoint after each ``set_guided()`` (MAVSDK's
    watchdog dropping a running stream is not restarted: ``stream_drops_refused``)."""
    rate_request_failures: int = 0
    """``set_rate_*`` requests that failed (treated as warnings)."""
    stream_errors: int = 0
    """Telemetry subscriptions that raised and were restarted."""
    bad_heartbeats: int = 0
    """Autopilot HEARTBEATs whose fields could not be read (dropped)."""
    foreign_heartbeats: int = 0
    """HEARTBEATs from other systems/components (ignored by design)."""
    bad_unix_times: int = 0
    """SYSTEM_TIME values (``subscribe_unix_epoch_time``) that were not a number (dropped)."""
    bad_ekf_reports: int = 0
    """EKF_STATUS_REPORTs whose flags could not be read (dropped)."""
    setpoint_expiries: int = 0
    """Setpoints whose validity lapsed: the deadman zeroed and stopped the stream (BRAKE)."""
    setpoints_refused_expired: int = 0
    """Setpoints refused because an expiry latched and ``set_guided()`` was not called since."""
    stream_drops_refused: int = 0
    """Setpoints refused because MAVSDK dropped our running offboard stream (it saw a mode other
    than GUIDED before our HEARTBEAT handler did): no restart over a pilot's mode."""
    callback_thread_states_kept: int = 0
    """MAVSDK callback threads whose Python thread state is kept between callbacks (1 after the
    first callback: ``keep_thread_state``)."""
    mode_requests_abandoned: int = 0
    """Our DO_SET_MODE not re-sent because a newer HEARTBEAT showed another mode (a pilot's)."""
    guided_while_stood_down: int = 0
    """HEARTBEATs entering GUIDED after a mode the service did not command (a pilot's, an
    autopilot failsafe's) with no ``set_guided()`` since: a late command, or someone else's."""
    pilot_mode_restores: int = 0
    """Times the adapter put back the pilot's mode after a GUIDED it caused (once a stand-down)."""
    bad_command_acks: int = 0
    """Autopilot COMMAND_ACKs whose fields could not be read (dropped)."""


@dataclass
class _State:
    """Mutable telemetry cache written by the stream tasks (one writer per field)."""

    position_stamp_s: float = math.nan
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_amsl_m: float = math.nan
    alt_rel_m: float = math.nan
    velocity_north_m_s: float = math.nan
    velocity_east_m_s: float = math.nan
    velocity_down_m_s: float = math.nan
    heading_deg: float = math.nan
    heartbeat_mode: FlightMode | None = None
    heartbeat_custom_mode: int | None = None
    mavsdk_mode: FlightMode = FlightMode.UNKNOWN
    mavsdk_mode_name: str = "UNKNOWN"
    armed: bool = False
    in_air: bool = False
    battery_percent: float | None = None
    connected: bool = False
    heartbeat_stamp_s: float = math.nan
    heartbeat_count: int = 0
    global_position_ok: bool = False
    home_position_ok: bool = False
    armable: bool = False
    ekf_flags: int | None = None
    ekf_stamp_s: float = math.nan
    home: tuple[float, float, float] | None = None
    # (FCU UNIX time s, monotonic stamp s) in one attribute: a reader on another thread (the
    # bus's wall clock) never sees a new time with an old stamp.
    fcu_time: tuple[float, float] | None = None
    status_texts: collections.deque[tuple[float, str]] = field(
        default_factory=lambda: collections.deque(maxlen=8)
    )
    status_text_count: int = 0
    changed: asyncio.Event = field(default_factory=asyncio.Event)


@dataclass
class _StandDown:
    """A mode the service did not command, seen since the caller's last ``set_guided()``."""

    mode: FlightMode
    custom_mode: int
    """ArduCopter's mode number (restorable even when ``mode`` is ``OTHER``)."""
    restored: bool = False
    """The adapter already put this mode back once after a GUIDED it caused."""


def _finite(value: Any) -> bool:
    return isinstance(value, float | int) and math.isfinite(value)


class MavsdkVehicle:
    """ArduCopter through mavsdk >= 4.1 (``Vehicle`` protocol implementation).

    Lifetime: ``await connect()`` … ``await close()`` on one event loop. ``emergency_hold_sync``
    may be called from any thread while connected.
    """

    def __init__(
        self,
        url: str,
        *,
        system_id: int = 1,
        companion_component_id: int = COMPANION_COMPONENT_ID,
        command_timeout_s: float = 5.0,
        param_timeout_s: float = 10.0,
        mode_confirm_timeout_s: float = 3.0,
        heartbeat_timeout_s: float = 3.0,
        telemetry_timeout_s: float = 1.0,
        position_rate_hz: float = 20.0,
        executor_workers: int = 32,
        setpoint_valid_for_s: float = DEFAULT_SETPOINT_VALID_FOR_S,
        link_opener: LinkOpener | None = None,
        clock: Callable[[], float] = time.monotonic,
        original_params_path: Path | None = None,
        param_list_timeout_s: float = 10.0,
    ) -> None:
        """Configure the adapter; nothing is opened until ``connect``.

        ``url``: MAVSDK connection URL (``serial:///dev/ttyAMA0:921600``, ``udpin://…``).
        ``system_id``: the vehicle's MAVLink system id (also used as ours).
        ``command_timeout_s``: our bound on one command round trip (MAVSDK's own no-ack timeout
        is 2 s, so ours only catches hangs). ``param_timeout_s``: the same for one parameter
        read or write (MAVSDK's is 3 s plus retries). ``mode_confirm_timeout_s``: how long a
        mode change or arm waits to be seen in a HEARTBEAT. ``heartbeat_timeout_s`` /
        ``telemetry_timeout_s``: older autopilot heartbeats / positions mean the link is down.
        ``position_rate_hz``: GLOBAL_POSITION_INT rate requested at start-up.
        ``executor_workers``: threads for waiting calls. ``setpoint_valid_for_s``: the validity
        of a setpoint sent without its own ``valid_for_s`` (the deadman). ``link_opener``: replaces
        ``open_mavsdk_link`` (unit tests). ``clock``: monotonic seconds for stamps and ages.
        ``original_params_path``: JSON file persisting the parameters' values from before the
        service changed them (``None`` = memory only). ``param_list_timeout_s``: our bound on
        reading the whole parameter list (ArduCopter has ~1300 parameters).
        """
        checks = {
            "command_timeout_s": command_timeout_s,
            "param_timeout_s": param_timeout_s,
            "mode_confirm_timeout_s": mode_confirm_timeout_s,
            "heartbeat_timeout_s": heartbeat_timeout_s,
            "telemetry_timeout_s": telemetry_timeout_s,
            "position_rate_hz": position_rate_hz,
            "param_list_timeout_s": param_list_timeout_s,
        }
        for name, value in checks.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}={value!r} must be a positive number")
        if not 1 <= system_id <= 255:
            raise ValueError(f"system_id={system_id!r} must be in 1..255")
        if not 1 <= companion_component_id <= 255:
            raise ValueError(f"companion_component_id={companion_component_id!r} must be in 1..255")
        if executor_workers < 2:
            raise ValueError(f"executor_workers={executor_workers!r} must be >= 2")
        self.setpoint_valid_for_s = check_valid_for_s(setpoint_valid_for_s)
        self.url = url
        self.system_id = system_id
        self.companion_component_id = companion_component_id
        self.command_timeout_s = command_timeout_s
        self.param_timeout_s = param_timeout_s
        self.mode_confirm_timeout_s = mode_confirm_timeout_s
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.telemetry_timeout_s = telemetry_timeout_s
        self.position_rate_hz = position_rate_hz
        self.original_params_path = original_params_path
        self.param_list_timeout_s = param_list_timeout_s
        self.param_list_duration_s: float | None = None
        """How long the last parameter-list read took, s (``None`` before one succeeded)."""
        self._param_list: dict[str, ListedParam] | None = None
        self._originals: OriginalParams | None = None
        self.counters = MavsdkVehicleCounters()
        self._executor_workers = executor_workers
        self._link_opener: LinkOpener = link_opener or open_mavsdk_link
        self._clock = clock
        self._executor: ThreadPoolExecutor | None = None
        self._link: MavsdkLink | None = None
        self._state = _State()
        self._tasks: set[asyncio.Task[Any]] = set()
        self._closing = False
        self._rates_ok = False
        # Serialises the emergency path (any thread) against teardown.
        self._sync_lock = threading.Lock()
        self._kinematics_lock = threading.Lock()
        self._kinematics_subscriptions: list[tuple[Any, str, Any]] = []
        # The loop the adapter runs on, and how many _wait_for calls wait on it now: MAVSDK's
        # thread wakes them (call_soon_threadsafe) only while there are any.
        self._loop: asyncio.AbstractEventLoop | None = None
        self._waiters = 0
        # Below the event loop: ends a setpoint whose validity lapsed (its own thread).
        self._deadman = SetpointDeadman(
            self._on_setpoint_expired, clock=clock, name="mavsdk-deadman"
        )
        # HEARTBEAT count when we last commanded a mode (hold, land, rtl, stop, set_mode): a
        # HEARTBEAT not newer than that may show the mode from before the command.
        self._mode_command_hb = 0
        # Clear while the deadman acts: its stop can block MAVSDK's command queue (no ack on a
        # dead link) and a resume must not race it.
        self._deadman_idle = threading.Event()
        self._deadman_idle.set()
        # Set by an expiry: setpoints are refused until set_guided() (the caller noticed).
        self._setpoint_expired = False
        # Our offboard stream has run since the caller's last set_guided(): if MAVSDK reports it
        # inactive now, MAVSDK saw a HEARTBEAT outside GUIDED (its offboard watchdog) before our
        # own HEARTBEAT handler did, and a restart (DO_SET_MODE GUIDED) would override the pilot.
        self._stream_running = False
        # Bumped by every action of the caller that decides the mode (set_guided, hold, land,
        # rtl, emergency hold, close): a deadman stop decided before one of them is stale.
        self._command_generation = 0
        # COMMAND_ACKs from the autopilot: command id -> (how many so far, last MAV_RESULT, the
        # HEARTBEAT count when it came).
        self._acks: dict[int, tuple[int, int, int]] = {}
        # The pilot-wins watch (docs/service.md, Failsafes): the mode number of our last mode
        # command, the mode a request of ours started from (while it runs), the caller's first
        # set_guided() seen, when our last GUIDED request went out, and the mode the service
        # did not command seen since the last set_guided().
        self._commanded_custom: int | None = None
        self._request_start_custom: int | None = None
        self._guided_requested = False
        self._guided_sent_s = -math.inf
        self._stand_down: _StandDown | None = None
        self._restore_task: asyncio.Task[None] | None = None

    # ------------------------------------------------------------------ lifecycle

    async def connect(self, timeout_s: float) -> None:
        """Open the link, wait for the autopilot, start telemetry and request stream rates.

        Already connected: returns at once (a caller retrying connect + wait_ready keeps the
        link; MAVSDK reconnects by itself after a link loss).
        """
        if self._link is not None:
            return
        install_mavsdk_log_bridge()
        self._closing = False
        self._loop = asyncio.get_running_loop()
        self._executor = ThreadPoolExecutor(
            max_workers=self._executor_workers, thread_name_prefix="mavsdk-cmd"
        )
        threads_before = _thread_ids()
        try:
            async with asyncio.timeout(timeout_s + self.command_timeout_s):
                link = await self._link_opener(
                    self.url, self.system_id, self.companion_component_id, timeout_s, self._executor
                )
        except TimeoutError:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None
            raise VehicleTimeout("connect", "TIMEOUT", f"url={self.url!r}") from None
        except BaseException:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None
            raise
        name_foreign_threads(threads_before)
        self._link = link
        self._state = _State(connected=bool(link.is_connected()))
        self._setpoint_expired = False
        self._mode_command_hb = 0
        self._acks = {}
        self._stand_down = None
        self._guided_requested = False
        self._deadman.start()
        self._start_streams(link)
        _log.info("connected to autopilot system_id=%d on %s", link.system_id, self.url)
        await self._request_rates()

    def _start_streams(self, link: MavsdkLink) -> None:
        tel = link.telemetry_streams
        kinematics = (
            ("position", self._on_position),
            ("velocity_ned", self._on_velocity),
            ("heading", self._on_heading),
        )
        slow: tuple[tuple[str, Callable[[Any], None]], ...] = (
            ("armed", self._on_armed),
            ("in_air", self._on_in_air),
            ("battery", self._on_battery),
            ("health", self._on_health),
            ("home", self._on_home),
            ("flight_mode", self._on_mavsdk_mode),
            ("unix_epoch_time", self._on_unix_epoch_time),
        )
        messages: tuple[tuple[str, str, Callable[[Any], None]], ...] = (
            ("heartbeat", "HEARTBEAT", self._on_heartbeat),
            ("ekf_status", "EKF_STATUS_REPORT", self._on_ekf_status),
            ("command_ack", "COMMAND_ACK", self._on_command_ack),
        )
        if link.kinematics_callbacks is not None:
            # One callback per GLOBAL_POSITION_INT, not three: MAVSDK stores the message's
            # position, velocity and heading before it queues their callbacks, so the position
            # callback reads the other two from the plugin's cache (a plain getter). Each
            # callback from MAVSDK's C++ thread takes the GIL with a fresh thread state.
            plugin = link.kinematics_callbacks
            handle_all = functools.partial(self._on_global_position, plugin)
            subscription = plugin.subscribe_position(self._on_mavsdk_thread(handle_all))
            self._kinematics_subscriptions.append((plugin, "position", subscription))
            # The 1-2 Hz streams likewise write the cache on MAVSDK's thread: an async stream
            # wakes the event loop per message (~10 a second between the ticks); waiters are
            # woken only while there are any (``_wait_for``).
            for name, handle in slow:
                subscription = getattr(plugin, f"subscribe_{name}")(
                    self._on_mavsdk_thread(handle, notify=True)
                )
                self._kinematics_subscriptions.append((plugin, name, subscription))
        else:
            for name, handle in kinematics + slow:
                self._spawn(name, getattr(tel, f"subscribe_{name}"), handle)
        direct = link.mavlink_callbacks
        for name, message, handle in messages:
            if direct is not None:
                subscription = direct.subscribe_message(
                    message, self._on_mavsdk_thread(handle, notify=True)
                )
                self._kinematics_subscriptions.append((direct, "message", subscription))
            else:
                self._spawn(
                    name,
                    functools.partial(link.mavlink_streams.subscribe_message, message),
                    handle,
                )
        self._spawn("status_text", tel.subscribe_status_text, self._on_status_text)
        self._spawn("connection", link.connection_states, self._on_connection)

    def _on_mavsdk_thread(
        self, handle: Callable[[Any], None], *, notify: bool = False
    ) -> Callable[[Any, Any], None]:
        """A MAVSDK callback (its own thread) feeding ``handle``.

        Kinematics (``notify`` False) run under the kinematics lock (one consistent sample for
        ``telemetry()``); the slow streams (``notify`` True) write fields of their own and may
        log, so they take no lock. It does not wake the event loop, except with ``notify``
        while a ``_wait_for`` waits (which also re-checks the cache at 5 Hz).
        """
        lock = contextlib.nullcontext() if notify else self._kinematics_lock

        def callback(item: Any, user_data: Any) -> None:
            del user_data
            if keep_thread_state():
                self.counters.callback_thread_states_kept += 1
            if self._closing:
                return
            try:
                with lock:
                    handle(item)
            except Exception:
                self.counters.stream_errors += 1
                _log.exception("telemetry callback failed")
                return
            loop = self._loop
            if notify and self._waiters and loop is not None:
                with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
                    loop.call_soon_threadsafe(self._state.changed.set)

        return callback

    def _unsubscribe_kinematics(self) -> None:
        subscriptions, self._kinematics_subscriptions = self._kinematics_subscriptions, []
        for plugin, name, subscription in subscriptions:
            try:
                getattr(plugin, f"unsubscribe_{name}")(subscription)
            except Exception as exc:
                _log.warning("unsubscribing %s failed: %s", name, exc)

    def _spawn(
        self, name: str, subscribe: Callable[[], AsyncIterator[Any]], handle: Callable[[Any], None]
    ) -> None:
        task = asyncio.create_task(self._run_stream(name, subscribe, handle), name=f"mavsdk-{name}")
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _run_stream(
        self, name: str, subscribe: Callable[[], AsyncIterator[Any]], handle: Callable[[Any], None]
    ) -> None:
        """Feed one subscription into the cache; restart it (after 1 s) if it raises."""
        while not self._closing:
            try:
                async with aclosing(subscribe()) as stream:  # type: ignore[type-var]
                    async for item in stream:
                        handle(item)
                        self._state.changed.set()
                return  # the stream ended normally (the library is shutting down)
            except asyncio.CancelledError:
                raise
            except Exception:
                self.counters.stream_errors += 1
                _log.exception("telemetry stream %s failed; restarting in 1 s", name)
                await asyncio.sleep(1.0)

    async def _request_rates(self) -> bool:
        """Ask the autopilot for the streams we use (ArduPilot streams little unless asked).

        Failures are warnings (counted). After a timeout the rest is skipped — the link is bad
        and each further request would cost another timeout; ``wait_ready`` and a reconnect ask
        again. Returns True when every request was accepted.
        """
        link = self._link
        if link is None:
            return False
        rates = link.telemetry_rates

        def sys_status_interval() -> Awaitable[None]:
            # Health/armable come from SYS_STATUS; mavsdk 4.1's set_rate_health answers UNKNOWN
            # without sending anything (measured), so ask with our own SET_MESSAGE_INTERVAL.
            return self._send_command_long(
                "set_message_interval(SYS_STATUS)",
                mavsdk_modes.message_interval_command_fields(
                    mavsdk_modes.MAVLINK_MSG_ID_SYS_STATUS,
                    1.0,
                    target_system=link.system_id,
                    target_component=AUTOPILOT_COMPONENT_ID,
                ),
            )

        requests: list[tuple[str, Callable[[], Awaitable[Any]]]] = [
            (
                f"set_rate_{name}({rate_hz:g} Hz)",
                functools.partial(
                    self._call,
                    f"telemetry.set_rate_{name}",
                    getattr(rates, f"set_rate_{name}"),
                    rate_hz,
                ),
            )
            for name, rate_hz in (
                ("position", self.position_rate_hz),
                ("in_air", 2.0),
                ("battery", 1.0),
                ("home", 0.5),
            )
        ]
        requests.append(("SYS_STATUS(1 Hz)", sys_status_interval))
        # EKF_STATUS_REPORT: the readiness signal (vehicle.ekf_status); ArduPilot streams none
        # on a fresh link.
        requests.append(
            (
                "EKF_STATUS_REPORT(2 Hz)",
                functools.partial(
                    self._send_command_long,
                    "set_message_interval(EKF_STATUS_REPORT)",
                    mavsdk_modes.message_interval_command_fields(
                        MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                        2.0,
                        target_system=link.system_id,
                        target_component=AUTOPILOT_COMPONENT_ID,
                    ),
                ),
            )
        )
        # SYSTEM_TIME (the FCU's GPS clock, vehicle.clock): last, as the least important.
        requests.append(
            (
                "set_rate_unix_epoch_time(1 Hz)",
                functools.partial(
                    self._call,
                    "telemetry.set_rate_unix_epoch_time",
                    rates.set_rate_unix_epoch_time,
                    1.0,
                ),
            )
        )
        all_ok = True
        for what, request in requests:
            try:
                await request()
            except VehicleError as exc:
                all_ok = False
                self.counters.rate_request_failures += 1
                _log.warning("rate request %s failed: %s", what, exc)
                if isinstance(exc, VehicleTimeout | LinkLost):
                    _log.warning("skipping the remaining rate requests until the link answers")
                    break
        self._rates_ok = all_ok
        return all_ok

    async def close(self) -> None:
        """Zero any streamed velocity, stop the telemetry tasks and release MAVSDK.

        Does not change the flight mode: the caller commands its final action (hold/land)
        first. After close, ArduCopter's GUID_TIMEOUT stops a velocity target; a position
        target is held (see docs/vehicle-adapter.md).
        """
        link = self._link
        if link is None:
            return
        self._deadman.disarm()
        try:
            if link.offboard_sync.is_active():
                self._zero_velocity(link)
        except Exception as exc:
            _log.warning("close: zeroing the streamed setpoint failed: %s", exc)
        await self._restore_at_close()
        self._closing = True
        self._param_list = None
        await asyncio.to_thread(self._deadman.stop, self.command_timeout_s)
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        executor = self._executor
        self._executor = None
        self._link = None

        def teardown() -> None:
            if executor is not None:
                executor.shutdown(wait=True, cancel_futures=True)
            with self._sync_lock:
                self._unsubscribe_kinematics()
                link.destroy()

        try:
            async with asyncio.timeout(self.param_timeout_s + self.command_timeout_s):
                await asyncio.to_thread(teardown)
        except TimeoutError:
            # A MAVSDK call is still blocked: destroying under it could crash the process.
            _log.error("close: MAVSDK calls still pending; the MAVSDK instance is left alive")
        _log.info("closed link to %s", self.url)

    async def _restore_at_close(self) -> None:
        """Restore the changed parameters on the ground; in the air keep them (and say so)."""
        originals = self._originals
        if originals is None or not originals.all():
            return
        names = ", ".join(p.name for p in originals.all())
        if self._state.armed:
            _log.warning(
                "close: armed, so the service's FCU parameters stay (%s); their originals stay "
                "in %s for the next clean shutdown",
                names,
                self.original_params_path,
            )
            return
        try:
            async with asyncio.timeout(_RESTORE_BUDGET_S):
                await self.restore_autopilot()
        except (VehicleError, TimeoutError) as exc:
            _log.error("close: FCU parameters not restored (%s): %s stay changed", exc, names)

    # ------------------------------------------------------------------ telemetry handlers

    def _on_position(self, p: Any) -> None:
        s = self._state
        lat, lon = float(p.latitude_deg), float(p.longitude_deg)
        # (0, 0) is what ArduPilot sends before its EKF has an origin: not a position (notes §6).
        if not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0.0 and lon == 0.0):
            return
        s.lat_deg, s.lon_deg = lat, lon
        s.alt_amsl_m = float(p.absolute_altitude_m)
        s.alt_rel_m = float(p.relative_altitude_m)
        s.position_stamp_s = self._clock()

    def _on_global_position(self, plugin: Any, p: Any) -> None:
        """MAVSDK's thread: one GLOBAL_POSITION_INT (position here, the rest from the cache)."""
        self._on_position(p)
        self._on_velocity(plugin.velocity_ned())
        self._on_heading(plugin.heading())

    def _on_velocity(self, v: Any) -> None:
        s = self._state
        s.velocity_north_m_s = float(v.north_m_s)
        s.velocity_east_m_s = float(v.east_m_s)
        s.velocity_down_m_s = float(v.down_m_s)

    def _on_heading(self, h: Any) -> None:
        heading = float(h.heading_deg)
        if math.isfinite(heading):
            self._state.heading_deg = heading % 360.0

    def _on_armed(self, armed: Any) -> None:
        self._state.armed = bool(armed)

    def _on_in_air(self, in_air: Any) -> None:
        self._state.in_air = bool(in_air)

    def _on_battery(self, b: Any) -> None:
        remaining = float(b.remaining_percent)
        self._state.battery_percent = remaining if math.isfinite(remaining) else None

    def _on_health(self, h: Any) -> None:
        s = self._state
        s.global_position_ok = bool(h.is_global_position_ok)
        s.home_position_ok = bool(h.is_home_position_ok)
        s.armable = bool(h.is_armable)

    def _on_home(self, h: Any) -> None:
        lat, lon, alt = (
            float(h.latitude_deg),
            float(h.longitude_deg),
            float(h.absolute_altitude_m),
        )
        if all(math.isfinite(x) for x in (lat, lon, alt)) and not (lat == 0.0 and lon == 0.0):
            self._state.home = (lat, lon, alt)

    def _on_unix_epoch_time(self, time_us: Any) -> None:
        """Cache SYSTEM_TIME.time_unix_usec (µs; 0 before GPS lock) as seconds, with its stamp."""
        if isinstance(time_us, bool) or not _finite(time_us):
            self.counters.bad_unix_times += 1
            _log.warning(
                "dropped SYSTEM_TIME value %r (%d so far)", time_us, self.counters.bad_unix_times
            )
            return
        self._state.fcu_time = (float(time_us) / 1e6, self._clock())

    def _on_status_text(self, status: Any) -> None:
        """Log the autopilot's STATUSTEXT ("PreArm: Need Position Estimate" …) and keep it."""
        severity = getattr(getattr(status, "type", None), "name", "INFO")
        text = str(getattr(status, "text", ""))
        level = _STATUS_TEXT_LEVELS.get(severity, logging.WARNING)
        _log.log(level, "autopilot: %s", text, extra={"autopilot_severity": severity})
        self._state.status_texts.append((self._clock(), text))
        self._state.status_text_count += 1

    def recent_status_texts(self, max_age_s: float = 3.0) -> list[str]:
        """Return the autopilot STATUSTEXTs of the last ``max_age_s`` seconds, oldest first."""
        now = self._clock()
        return [text for stamp, text in self._state.status_texts if now - stamp <= max_age_s]

    def _on_mavsdk_mode(self, mode: Any) -> None:
        name = getattr(mode, "name", str(mode))
        self._state.mavsdk_mode_name = name
        self._state.mavsdk_mode = mavsdk_modes.mode_from_mavsdk_name(name)

    def _on_heartbeat(self, message: Any) -> None:
        if message.system_id != self.system_id or message.component_id != AUTOPILOT_COMPONENT_ID:
            self.counters.foreign_heartbeats += 1
            return
        try:
            mav_type, autopilot, _base_mode, custom_mode = mavsdk_modes.parse_heartbeat(
                message.fields_json
            )
        except mavsdk_modes.HeartbeatParseError as exc:
            self.counters.bad_heartbeats += 1
            _log.warning(
                "dropped autopilot HEARTBEAT (%d so far): %s", self.counters.bad_heartbeats, exc
            )
            return
        if autopilot == mavsdk_modes.MAV_AUTOPILOT_INVALID or mav_type == mavsdk_modes.MAV_TYPE_GCS:
            self.counters.foreign_heartbeats += 1
            return
        s = self._state
        s.heartbeat_stamp_s = self._clock()
        s.heartbeat_count += 1
        mode = mavsdk_modes.mode_from_custom_mode(custom_mode)
        if mode is not s.heartbeat_mode:
            _log.info("flight mode %s -> %s (custom_mode %d)", s.heartbeat_mode, mode, custom_mode)
        previous = s.heartbeat_custom_mode
        s.heartbeat_mode = mode
        s.heartbeat_custom_mode = custom_mode
        self._watch_mode(mode, custom_mode, previous)

    def _watch_mode(self, mode: FlightMode, custom_mode: int, previous: int | None) -> None:
        """The last guard of "a pilot's mode switch always wins" (runs on every HEARTBEAT).

        After the caller's first ``set_guided()``, a mode we did not command (not our last mode
        command, not the mode a request of ours started from, not GUIDED) is a stand-down: a
        pilot's switch or an autopilot failsafe. GUIDED entered after one with no
        ``set_guided()`` since is counted and logged; if our last GUIDED request went out within
        ``LATE_GUIDED_WINDOW_S`` (a command of ours that landed late), the mode the HEARTBEAT
        before showed (the pilot's, or a hold/land/rtl the service was told to command since) is
        put back, once per stand-down.
        """
        if not self._guided_requested:
            return
        stand_down = self._stand_down
        if custom_mode == _GUIDED_NUMBER:
            if stand_down is None or previous == _GUIDED_NUMBER:
                return
            self.counters.guided_while_stood_down += 1
            since_s = self._clock() - self._guided_sent_s
            ours = since_s <= LATE_GUIDED_WINDOW_S
            restore = ours and not stand_down.restored
            back = stand_down.custom_mode if previous is None else previous
            back_mode = mavsdk_modes.mode_from_custom_mode(back)
            _log.warning(
                "event=guided_while_stood_down count=%d stood_down_mode=%s: GUIDED with no "
                "set_guided() since; %s",
                self.counters.guided_while_stood_down,
                stand_down.mode,
                (
                    f"our GUIDED request went out {since_s:.1f} s ago (late): restoring "
                    f"{back_mode} (custom_mode {back})"
                    if restore
                    else (
                        "ours, but the pilot's mode was restored once already: left alone"
                        if ours
                        else "no request of ours in flight: someone else's, left alone"
                    )
                ),
            )
            if restore:
                stand_down.restored = True
                self._schedule_restore(stand_down, back_mode, back)
            return
        if custom_mode in (self._commanded_custom, self._request_start_custom):
            return
        if stand_down is None or stand_down.custom_mode != custom_mode:
            _log.warning(
                "event=stand_down_seen mode=%s custom_mode=%d: not commanded by the service; "
                "no GUIDED of ours from now until set_guided()",
                mode,
                custom_mode,
            )
            self._stand_down = _StandDown(
                mode, custom_mode, restored=stand_down.restored if stand_down else False
            )

    def _schedule_restore(self, stand_down: _StandDown, mode: FlightMode, custom_mode: int) -> None:
        """Put ``custom_mode`` back from the event loop (called on MAVSDK's thread)."""
        loop = self._loop
        if loop is None:
            return

        def spawn() -> None:
            if self._closing or self._link is None or self._stand_down is not stand_down:
                return  # closed, or the caller's set_guided() came first
            task = asyncio.create_task(
                self._restore_pilot_mode(mode, custom_mode), name="mavsdk-restore-mode"
            )
            self._restore_task = task
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            loop.call_soon_threadsafe(spawn)

    async def _restore_pilot_mode(self, mode: FlightMode, custom_mode: int) -> None:
        link = self._link
        if link is None:
            return
        self.counters.pilot_mode_restores += 1
        _log.warning(
            "event=pilot_mode_restored mode=%s custom_mode=%d restores=%d",
            mode,
            custom_mode,
            self.counters.pilot_mode_restores,
        )
        try:
            await self._set_mode(link, mode, custom_mode=custom_mode)
        except VehicleError as exc:
            _log.error("restoring the pilot's mode %s failed: %s", mode, exc)

    def _on_command_ack(self, message: Any) -> None:
        """Count the autopilot's COMMAND_ACKs per command (our own DO_SET_MODE waits on them)."""
        if message.system_id != self.system_id or message.component_id != AUTOPILOT_COMPONENT_ID:
            return
        parsed = mavsdk_modes.ack_command_result(message.fields_json)
        if parsed is None:
            self.counters.bad_command_acks += 1
            _log.warning(
                "dropped COMMAND_ACK (%d so far): %r",
                self.counters.bad_command_acks,
                message.fields_json,
            )
            return
        command, result = parsed
        count = self._ack_count(command)
        self._acks[command] = (count + 1, result, self._state.heartbeat_count)

    def _on_ekf_status(self, message: Any) -> None:
        """Cache the autopilot's EKF_STATUS_REPORT flags (the readiness signal) with a stamp."""
        if message.system_id != self.system_id or message.component_id != AUTOPILOT_COMPONENT_ID:
            return
        try:
            flags = parse_ekf_flags(message.fields_json)
        except EkfStatusParseError as exc:
            self.counters.bad_ekf_reports += 1
            _log.warning(
                "dropped EKF_STATUS_REPORT (%d so far): %s", self.counters.bad_ekf_reports, exc
            )
            return
        s = self._state
        was_ok = s.ekf_flags is not None and ekf_position_ok(s.ekf_flags)
        if ekf_position_ok(flags) != was_ok:
            _log.info(
                "EKF %s (flags 0x%04x)",
                "has an absolute position: GUIDED arming possible"
                if ekf_position_ok(flags)
                else f"not ready to arm in GUIDED: {describe_ekf_flags(flags)}",
                flags,
            )
        s.ekf_flags = flags
        s.ekf_stamp_s = self._clock()

    def _on_connection(self, connected: Any) -> None:
        was = self._state.connected
        self._state.connected = bool(connected)
        if was and not connected:
            _log.warning("MAVSDK reports the autopilot disconnected")
        elif connected and not was:
            _log.info("MAVSDK reports the autopilot connected; re-requesting stream rates")
            # A rebooted FCU forgets SET_MESSAGE_INTERVAL: ask again.
            task = asyncio.create_task(self._request_rates(), name="mavsdk-rates")
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    # ------------------------------------------------------------------ reading state

    def _mode(self) -> FlightMode:
        s = self._state
        if s.heartbeat_mode is not None:
            return s.heartbeat_mode
        return s.mavsdk_mode

    def _link_alive(self, now_s: float | None = None) -> bool:
        s = self._state
        if self._link is None or not s.connected:
            return False
        now = self._clock() if now_s is None else now_s
        if (
            math.isfinite(s.heartbeat_stamp_s)
            and now - s.heartbeat_stamp_s > self.heartbeat_timeout_s
        ):
            return False
        return not (
            math.isfinite(s.position_stamp_s)
            and now - s.position_stamp_s > self.telemetry_timeout_s
        )

    def telemetry(self) -> Telemetry:
        """Return the latest cached telemetry without waiting."""
        s = self._state
        home = s.home
        fcu_time = s.fcu_time
        with self._kinematics_lock:  # written by MAVSDK's thread: one consistent sample
            stamp_s, lat, lon = s.position_stamp_s, s.lat_deg, s.lon_deg
            alt_amsl, alt_rel, heading = s.alt_amsl_m, s.alt_rel_m, s.heading_deg
            north, east, down = s.velocity_north_m_s, s.velocity_east_m_s, s.velocity_down_m_s
        return Telemetry(
            position_stamp_s=stamp_s,
            lat_deg=lat,
            lon_deg=lon,
            alt_amsl_m=alt_amsl,
            alt_rel_m=alt_rel,
            velocity_north_m_s=north,
            velocity_east_m_s=east,
            velocity_down_m_s=down,
            heading_deg=heading,
            mode=self._mode(),
            armed=s.armed,
            in_air=s.in_air,
            battery_percent=s.battery_percent,
            link_alive=self._link_alive(),
            home_lat_deg=home[0] if home else None,
            home_lon_deg=home[1] if home else None,
            home_alt_amsl_m=home[2] if home else None,
            fcu_unix_time_s=fcu_time[0] if fcu_time else None,
            fcu_unix_time_stamp_s=fcu_time[1] if fcu_time else None,
            arm_blocker=self._arm_blocker(),
            setpoint_expiries=self.counters.setpoint_expiries,
            mode_stamp_s=s.heartbeat_stamp_s if s.heartbeat_mode is not None else math.nan,
        )

    def _ekf_blocker(self) -> str | None:
        """Why the EKF does not allow arming in GUIDED (``None`` = it does)."""
        s = self._state
        if s.ekf_flags is None:
            return "no EKF_STATUS_REPORT from the autopilot yet"
        age_s = self._clock() - s.ekf_stamp_s
        if age_s > _EKF_MAX_AGE_S:
            return f"the last EKF_STATUS_REPORT is {age_s:.0f} s old"
        if not ekf_position_ok(s.ekf_flags):
            return f"EKF: {describe_ekf_flags(s.ekf_flags)} (flags 0x{s.ekf_flags:04x})"
        return None

    def _arm_blocker(self) -> str | None:
        """Why arming in GUIDED would be refused now, as far as the telemetry shows."""
        if not self._state.armable:
            return "the autopilot's pre-arm checks do not pass (SYS_STATUS)"
        return self._ekf_blocker()

    def _ready_missing(self) -> list[str]:
        s = self._state
        missing = []
        if not s.global_position_ok:
            missing.append("global position")
        if not s.home_position_ok or s.home is None:
            missing.append("home")
        if not s.armable:
            missing.append("armable")
        if not math.isfinite(s.lat_deg):
            missing.append("position estimate")
        ekf = self._ekf_blocker()
        if ekf is not None:
            missing.append(f"EKF position for GUIDED arming ({ekf})")
        return missing

    async def _wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Wait until ``predicate()`` holds (re-checked on every telemetry update and at 5 Hz)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not predicate():
            remaining = deadline - loop.time()
            if remaining <= 0.0:
                return False
            self._state.changed.clear()
            self._waiters += 1
            try:
                async with asyncio.timeout(min(remaining, 0.2)):
                    await self._state.changed.wait()
            except TimeoutError:
                pass
            finally:
                self._waiters -= 1
        return True

    async def wait_ready(self, timeout_s: float) -> None:
        """Wait until the FCU can really arm in GUIDED.

        Global position, home and the armable flag (SYS_STATUS, MAVSDK's health) and the EKF's
        absolute horizontal position (EKF_STATUS_REPORT: ``horiz_pos_abs`` set,
        ``const_pos_mode`` clear), which ArduCopter needs to arm in GUIDED and comes seconds
        after the health flags.
        """
        link = self._require_link("wait_ready")

        def ready() -> bool:
            if self._state.home is None:
                self._poll_home(link)  # subscribe_home may never fire (notes §1): read the cache
            return not self._ready_missing()

        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        if not self._rates_ok:  # the start-up requests failed: ask again (bounded by our timeout)
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(timeout_s):
                    await self._request_rates()
        if not await self._wait_for(ready, max(0.0, deadline - loop.time())):
            missing = ", ".join(self._ready_missing())
            raise VehicleTimeout(
                "wait_ready", "TIMEOUT", f"after {timeout_s} s still missing: {missing}"
            )

    def _poll_home(self, link: MavsdkLink) -> None:
        try:
            self._on_home(link.telemetry_sync.home())
        except Exception as exc:  # a cached read; failure only means "not yet"
            _log.debug("home() getter failed: %s", exc)

    # ------------------------------------------------------------------ helpers

    def _require_link(self, action: str) -> MavsdkLink:
        link = self._link
        if link is None:
            raise LinkLost(action, "NOT_CONNECTED", "connect() first")
        return link

    def _require_alive(self, action: str) -> MavsdkLink:
        link = self._require_link(action)
        if not self._link_alive():
            raise LinkLost(action, "LINK_DOWN", "no recent heartbeat/telemetry from the autopilot")
        return link

    async def _call(
        self,
        action: str,
        method: Callable[..., Awaitable[_T]],
        *args: Any,
        timeout_s: float | None = None,
    ) -> _T:
        """Await one round-trip call under our timeout; map every failure to ``VehicleError``."""
        timeout = self.command_timeout_s if timeout_s is None else timeout_s
        texts_before = self._state.status_text_count
        try:
            async with asyncio.timeout(timeout):
                return await method(*args)
        except TimeoutError:
            raise VehicleTimeout(action, "TIMEOUT", f"no answer within {timeout:.1f} s") from None
        except MavsdkError as exc:
            cause: MavsdkError = exc
            error = map_mavsdk_error(action, exc)
        if error.result in _REFUSAL_RESULTS:
            # A refusal: ArduPilot says why in a STATUSTEXT that may arrive just after the ack.
            await self._wait_for(
                lambda: self._state.status_text_count > texts_before, _REASON_WAIT_S
            )
        said = self.recent_status_texts()
        if said:  # the autopilot's own reason, e.g. "PreArm: Need Position Estimate"
            detail = f"{error.detail}; autopilot: " + " | ".join(said)
            error = type(error)(error.action, error.result, detail)
        raise error from cause

    def _note_mode_command(self, custom_mode: int) -> None:
        """A mode command of ours (ArduCopter number ``custom_mode``) is about to go out."""
        self._mode_command_hb = self._state.heartbeat_count
        self._commanded_custom = custom_mode

    def _heading_or_zero(self) -> float:
        heading = self._state.heading_deg
        return heading if math.isfinite(heading) else 0.0

    def _zero_velocity(self, link: MavsdkLink) -> None:
        """Make the setpoint MAVSDK re-sends a zero velocity at the current heading."""
        try:
            link.offboard_sync.set_velocity_ned(
                VelocityNedYaw(0.0, 0.0, 0.0, self._heading_or_zero())
            )
        except MavsdkError as exc:
            raise map_mavsdk_error("offboard.set_velocity_ned", exc) from exc

    # ------------------------------------------------------------------ modes and arming

    async def set_guided(self) -> None:
        """Switch to GUIDED with DO_SET_MODE (allowed while disarmed) and wait to see it.

        Also the caller's acknowledgement of a setpoint expiry: setpoints flow again after it,
        and of a stand-down: GUIDED is the caller's again. The request is re-sent only while no
        newer HEARTBEAT shows another mode (``_set_mode``); cancelling the caller stops it.
        """
        link = self._require_alive("set_guided")
        self._command_generation += 1
        self._stand_down = None  # the caller takes GUIDED back: a pilot's mode seen before is over
        self._guided_requested = True
        restore = self._restore_task
        if restore is not None and not restore.done():
            restore.cancel()  # a pilot's mode being restored: the caller's resume comes after
        if not self._deadman_idle.is_set():
            # The deadman's stop is still in MAVSDK's queue: let it land before GUIDED, or
            # offboard.start would wait behind it on the tick path.
            await asyncio.to_thread(self._deadman_idle.wait, 2 * self.command_timeout_s)
        self._setpoint_expired = False
        self._stream_running = False  # the caller takes GUIDED: a new stream may start
        s = self._state
        if s.heartbeat_mode is FlightMode.GUIDED and s.heartbeat_count > self._mode_command_hb + 1:
            # GUIDED, shown by the second HEARTBEAT (1 Hz) after our last mode command: that
            # command (hold, land … possibly cancelled before its ack) has landed by then.
            self._commanded_custom = _GUIDED_NUMBER
            return
        await self._set_mode(link, FlightMode.GUIDED)

    async def _set_mode(
        self,
        link: MavsdkLink,
        mode: FlightMode,
        *,
        custom_mode: int | None = None,
        confirm: bool = True,
        action: str | None = None,
    ) -> None:
        """Send DO_SET_MODE ourselves (MavlinkDirect, no MAVSDK retry) and wait for its answer.

        ``custom_mode``: the ArduCopter number (default: ``mode``'s). Re-sent (at most
        ``_MODE_SENDS`` sends) only when no COMMAND_ACK came and a HEARTBEAT received at least
        ``_MODE_RESEND_S`` after the send still shows the mode from before: a HEARTBEAT showing
        another mode (a pilot's switch) ends the request with ``VehicleRefused`` MODE_CHANGED,
        no HEARTBEAT at all with ``VehicleTimeout`` (never re-sent blind), and cancelling the
        caller ends it at once. MAVSDK's own ``send_command`` would re-send every 0.5 s, 4 sends,
        whatever the mode meanwhile. ``confirm``: after the ACCEPTED ack, wait for a HEARTBEAT
        showing the mode. A GUIDED request also ends (``VehicleRefused`` PILOT_MODE) once a mode
        we did not command was seen meanwhile (``_watch_mode``), also MODE_CHANGED. ``action``:
        the name errors carry (default ``set_mode(MODE)``).
        """
        number = mavsdk_modes.COPTER_MODE_NUMBERS[mode] if custom_mode is None else custom_mode
        if action is None:
            action = f"set_mode({mode})" if custom_mode is None else f"set_mode({mode}={number})"
        s = self._state
        start = s.heartbeat_custom_mode
        before_us = self._commanded_custom  # our previous mode command: its HEARTBEAT is ours
        self._note_mode_command(number)
        self._request_start_custom = start
        try:
            for attempt in range(_MODE_SENDS):
                acks_before = self._ack_count(mavsdk_modes.MAV_CMD_DO_SET_MODE)
                heartbeats_before = s.heartbeat_count
                sent_s = self._clock()
                if number == _GUIDED_NUMBER:
                    self._guided_sent_s = sent_s
                fields = mavsdk_modes.custom_mode_command_fields(
                    number,
                    armed=s.armed,
                    target_system=link.system_id,
                    target_component=AUTOPILOT_COMPONENT_ID,
                    confirmation=attempt,
                )
                await self._send_message(action, "COMMAND_LONG", fields)

                def answered(acks: int = acks_before, heartbeats: int = heartbeats_before,
                             resend_s: float = sent_s + _MODE_RESEND_S) -> bool:
                    if self._ack_count(mavsdk_modes.MAV_CMD_DO_SET_MODE) > acks:
                        return True
                    if s.heartbeat_count <= heartbeats:
                        return False
                    changed = s.heartbeat_custom_mode != self._request_start_custom
                    return changed or s.heartbeat_stamp_s >= resend_s

                if not await self._wait_for(answered, self.mode_confirm_timeout_s):
                    raise VehicleTimeout(
                        action,
                        "NO_ANSWER",
                        f"no COMMAND_ACK and no HEARTBEAT within {self.mode_confirm_timeout_s} s "
                        f"of send {attempt + 1}: not re-sent blind",
                    )
                self._refuse_after_stand_down(action, number)
                if self._ack_count(mavsdk_modes.MAV_CMD_DO_SET_MODE) > acks_before:
                    _, result, acked_at = self._acks[mavsdk_modes.MAV_CMD_DO_SET_MODE]
                    if result != 0:
                        name = mavsdk_modes.MAV_RESULT_NAMES.get(result, f"MAV_RESULT_{result}")
                        raise VehicleError(action, name, "COMMAND_ACK not ACCEPTED")
                    break
                current = s.heartbeat_custom_mode
                if current == number:
                    return  # it landed; its ack was lost
                if start is None:  # no HEARTBEAT before the request: this one shows "before"
                    start = self._request_start_custom = current
                elif current not in (start, before_us):
                    self.counters.mode_requests_abandoned += 1
                    shown = mavsdk_modes.mode_from_custom_mode(-1 if current is None else current)
                    _log.warning(
                        "event=mode_request_abandoned action=%s: a newer HEARTBEAT shows %s "
                        "(not ours): not re-sent",
                        action,
                        shown,
                    )
                    raise VehicleRefused(
                        action, "MODE_CHANGED", f"a newer HEARTBEAT shows {shown}: not re-sent"
                    )
                _log.info("%s: no ack, the HEARTBEAT still shows the mode before: re-sending",
                          action)
            else:
                raise VehicleTimeout(action, "NO_ACK", f"no COMMAND_ACK after {_MODE_SENDS} sends")
            if not confirm:
                return
            # A HEARTBEAT after the ack: an older one may still show the mode from before.
            confirmed = await self._wait_for(
                lambda: (
                    (s.heartbeat_count > acked_at and s.heartbeat_custom_mode == number)
                    or (number == _GUIDED_NUMBER and self._stand_down is not None)
                ),
                self.mode_confirm_timeout_s,
            )
            self._refuse_after_stand_down(action, number)
            if not confirmed:
                raise VehicleTimeout(
                    action, "NOT_CONFIRMED", f"accepted, but heartbeats still show {self._mode()}"
                )
        finally:
            self._request_start_custom = None

    def _refuse_after_stand_down(self, action: str, number: int) -> None:
        """A GUIDED request ends once a mode we did not command was seen (the pilot wins)."""
        stand_down = self._stand_down
        if number == _GUIDED_NUMBER and stand_down is not None:
            self.counters.mode_requests_abandoned += 1
            _log.warning(
                "event=mode_request_abandoned action=%s: %s (not ours) seen meanwhile",
                action,
                stand_down.mode,
            )
            raise VehicleRefused(
                action,
                "MODE_CHANGED",
                f"{stand_down.mode} (not commanded by the service) was seen meanwhile",
            )

    def _ack_count(self, command: int) -> int:
        return self._acks.get(command, (0, -1, 0))[0]

    async def _send_message(self, action: str, message_name: str, fields_json: str) -> None:
        """Put one message on the link (MavlinkDirect ``send_message``: no ack, no re-send)."""
        link = self._require_link(action)
        message = MavlinkMessage(
            message_name, 0, 0, link.system_id, AUTOPILOT_COMPONENT_ID, fields_json
        )
        await self._call(action, link.mavlink_direct.send_message, message)

    async def _send_command_long(self, action: str, fields_json: str) -> None:
        """Send a COMMAND_LONG through MavlinkDirect; raise unless the ack says ACCEPTED."""
        await self._send_command(action, "COMMAND_LONG", fields_json)

    async def _send_command(self, action: str, message_name: str, fields_json: str) -> None:
        """Send a COMMAND_LONG/INT through MavlinkDirect; raise unless the ack says ACCEPTED.

        MAVSDK waits for the ack and re-sends the command (0.5 s × 4): only for commands that are
        harmless to repeat whatever the mode meanwhile.
        """
        link = self._require_link(action)
        command = MavlinkMessage(
            message_name, 0, 0, link.system_id, AUTOPILOT_COMPONENT_ID, fields_json
        )
        ack = await self._call(action, link.mavlink_direct.send_command, command)
        result, result_name = mavsdk_modes.ack_result(getattr(ack, "fields_json", ""))
        if result != 0:
            raise VehicleError(action, result_name, "COMMAND_ACK not ACCEPTED")

    async def arm(self) -> None:
        """Arm in GUIDED; refuses (``VehicleRefused``) in LAND/RTL/AUTO/BRAKE, not calling MAVSDK.

        From another armable mode (STABILIZE, LOITER …) it switches to GUIDED first. Returns
        once a heartbeat shows the vehicle armed.
        """
        link = self._require_alive("arm")
        if self._state.armed:
            return
        mode = self._mode()
        if mode in NO_ARM_MODES or mode is FlightMode.UNKNOWN:
            raise VehicleRefused("arm", f"MODE_{mode}", "arming is unsafe here; set_guided() first")
        ekf = self._ekf_blocker()
        if ekf is not None:  # ArduCopter would answer "PreArm: Need Position Estimate"
            raise VehicleRefused("arm", "EKF_NOT_READY", ekf)
        if mode is not FlightMode.GUIDED:
            await self._set_mode(link, FlightMode.GUIDED)
        # MAVSDK's own mode view decides its pre-arm BRAKE switch (the abort path): it must have
        # caught up with GUIDED too.
        if not await self._wait_for(
            lambda: self._state.mavsdk_mode_name not in mavsdk_modes.MAVSDK_PRE_ARM_SWITCH_MODES,
            self.mode_confirm_timeout_s,
        ):
            raise VehicleRefused(
                "arm", f"MAVSDK_MODE_{self._state.mavsdk_mode_name}", "MAVSDK still sees that mode"
            )
        await self._call("arm", link.action.arm)
        if not await self._wait_for(lambda: self._state.armed, self.mode_confirm_timeout_s):
            raise VehicleTimeout("arm", "NOT_CONFIRMED", "accepted, but heartbeats show disarmed")

    async def takeoff(self, altitude_rel_m: float) -> None:
        """Take off to ``altitude_rel_m`` above home (armed, GUIDED, landed); returns on the ack.

        ``set_takeoff_altitude`` is sent every time: MAVSDK keeps it client-side only.
        """
        if not (math.isfinite(altitude_rel_m) and altitude_rel_m > 0.0):
            raise ValueError(
                f"altitude_rel_m={altitude_rel_m!r} must be a positive number of metres"
            )
        link = self._require_alive("takeoff")
        s = self._state
        if not s.armed:
            raise VehicleRefused("takeoff", "NOT_ARMED", "arm() first")
        if self._mode() is not FlightMode.GUIDED:
            raise VehicleRefused("takeoff", f"MODE_{self._mode()}", "takeoff needs GUIDED")
        if s.in_air:
            raise VehicleRefused("takeoff", "IN_AIR", "already flying")
        # MAVSDK's takeoff() first sends its own DO_SET_MODE GUIDED (re-sent 0.5 s × 4, whatever
        # the mode meanwhile) when *its* mode view is not GUIDED yet: wait for it to catch up.
        if not await self._wait_for(
            lambda: self._state.mavsdk_mode_name == "OFFBOARD", self.mode_confirm_timeout_s
        ):
            raise VehicleRefused(
                "takeoff",
                f"MAVSDK_MODE_{self._state.mavsdk_mode_name}",
                "MAVSDK does not see GUIDED yet: its takeoff() would send its own mode change",
            )
        await self._call("set_takeoff_altitude", link.action.set_takeoff_altitude, altitude_rel_m)
        await self._call("takeoff", link.action.takeoff)

    # ------------------------------------------------------------------ setpoints

    async def send_setpoint(self, setpoint: Setpoint, *, valid_for_s: float | None = None) -> None:
        """Send one setpoint valid for ``valid_for_s`` s (GUIDED only; never takes GUIDED back).

        Velocity and position setpoints go into MAVSDK's offboard stream (no round trip);
        offboard is (re)started when MAVSDK's watchdog dropped it. A goto costs one ack. The
        deadman ends the setpoint when ``valid_for_s`` (default ``setpoint_valid_for_s``) lapses
        without a newer one; after that, setpoints are refused until ``set_guided()``.
        """
        valid = self.setpoint_valid_for_s if valid_for_s is None else check_valid_for_s(valid_for_s)
        if self._setpoint_expired:
            self.counters.setpoints_refused_expired += 1
            raise VehicleRefused(
                "send_setpoint",
                "SETPOINT_EXPIRED",
                "the last setpoint expired and the stream was stopped; set_guided() first",
            )
        link = self._require_alive("send_setpoint")
        mode = self._mode()
        if mode is not FlightMode.GUIDED:
            raise VehicleRefused(
                "send_setpoint", f"MODE_{mode}", "setpoints are only sent in GUIDED"
            )
        if isinstance(setpoint, GotoSetpoint):
            await self._goto(link, setpoint, valid)
            return
        values = [getattr(setpoint, f) for f in setpoint.__dataclass_fields__]
        if not all(_finite(v) for v in values):
            raise ValueError(f"setpoint has a non-finite field: {setpoint!r}")
        if isinstance(setpoint, VelocitySetpoint):
            action = "offboard.set_velocity_ned"
            message: Any = VelocityNedYaw(
                setpoint.north_m_s, setpoint.east_m_s, setpoint.down_m_s, setpoint.yaw_deg
            )
            send = link.offboard_sync.set_velocity_ned
        elif isinstance(setpoint, PositionSetpoint):
            action = "offboard.set_position_global"
            message = PositionGlobalYaw(
                setpoint.lat_deg,
                setpoint.lon_deg,
                setpoint.alt_rel_m,
                setpoint.yaw_deg,
                PositionGlobalYaw.AltitudeType.REL_HOME,
            )
            send = link.offboard_sync.set_position_global
        else:
            raise TypeError(f"unknown setpoint type {type(setpoint).__name__}")
        # is_active() means "MAVSDK is streaming": any set_* turns it on (measured), so it is
        # read *before* the set. Inactive = the first setpoint since set_guided(): start() right
        # after the set (within 3 s); or MAVSDK's offboard watchdog dropped our running stream.
        was_streaming = bool(link.offboard_sync.is_active())
        if not was_streaming and self._stream_running:
            # MAVSDK dropped our running stream: its offboard watchdog saw a HEARTBEAT outside
            # GUIDED (a pilot's switch, an autopilot failsafe) that ours has not shown yet (MAVSDK
            # runs its watchdog on receipt; our callback follows, later under load). start() would
            # send DO_SET_MODE GUIDED over that mode: refuse; the HEARTBEAT makes the caller stand
            # down (or, if none comes, the setpoint lapses and the caller holds).
            self.counters.stream_drops_refused += 1
            _log.warning(
                "MAVSDK dropped the offboard stream (%d): a mode other than GUIDED; not restarted",
                self.counters.stream_drops_refused,
            )
            raise VehicleRefused(
                "send_setpoint",
                "STREAM_DROPPED",
                "MAVSDK stopped the offboard stream (a mode other than GUIDED): not restarting "
                "it; set_guided() first",
            )
        try:
            send(message)  # queues the message; no round trip
        except MavsdkError as exc:
            raise map_mavsdk_error(action, exc) from exc
        if was_streaming:
            self._stream_running = True
            self._deadman.arm(valid)
            return
        self.counters.offboard_restarts += 1
        _log.info("offboard stream (re)started (%d)", self.counters.offboard_restarts)
        if self._state.heartbeat_mode is FlightMode.GUIDED:
            # A HEARTBEAT shows GUIDED: ArduCopter follows the stream as it is; start() would only
            # add a DO_SET_MODE GUIDED that MAVSDK re-sends unacked (0.5 s × 4) and that could
            # land after a pilot's switch.
            self._stream_running = True
            self._deadman.arm(valid)
            return
        self._guided_sent_s = self._clock()  # start() sends DO_SET_MODE GUIDED
        # A (re)starting setpoint takes effect with GUIDED, i.e. with start()'s round trip (which
        # can wait behind another mode command): valid from the ack; the backstop bounds a start
        # that hangs.
        self._deadman.arm(valid + self.command_timeout_s)
        try:
            await self._call("offboard.start", link.offboard.start)
        except BaseException:
            self._deadman.expire_now()  # not started: do not leave the setpoint streaming
            raise
        self._stream_running = True
        if not self._setpoint_expired:
            self._deadman.arm(valid)

    async def _goto(self, link: MavsdkLink, setpoint: GotoSetpoint, valid_for_s: float) -> None:
        if not all(_finite(v) for v in (setpoint.lat_deg, setpoint.lon_deg, setpoint.alt_amsl_m)):
            raise ValueError(f"goto setpoint has a non-finite field: {setpoint!r}")
        home = self._state.home
        if home is not None and setpoint.alt_amsl_m < home[2] - 1.0:
            # Almost surely a relative altitude passed as AMSL: it would fly into the ground.
            raise VehicleRefused(
                "goto_location",
                "BELOW_HOME",
                f"alt_amsl_m={setpoint.alt_amsl_m} is below home ({home[2]:.1f} m AMSL)",
            )
        if link.offboard_sync.is_active():
            # A streamed setpoint would fight DO_REPOSITION: stop it (BRAKE, our guarded request:
            # MAVSDK drops its stream on the HEARTBEAT showing it), then take GUIDED back with
            # our own guarded request (the DO_REPOSITION below cannot take it).
            self._stream_running = False
            await self._set_mode(link, FlightMode.BRAKE, action="goto_location")
            await self._wait_stream_dropped(link, "goto_location")
            await self._set_mode(link, FlightMode.GUIDED, confirm=False)
        # A DO_REPOSITION target is not streamed: ArduPilot holds it like a position target, no
        # re-sending to stop (bounded by the service's clamp, as after a kill). The deadman
        # guards streams only; a goto replaces the stream, so nothing is left to expire.
        del valid_for_s
        self._deadman.disarm()
        # Our own DO_REPOSITION without CHANGE_MODE (MAVSDK's goto_location sets the flag, which
        # ArduCopter obeys from any mode): outside GUIDED it is DENIED, so this command, and
        # every re-send of it MAVSDK makes, can never take GUIDED from a pilot.
        await self._send_command(
            "goto_location",
            "COMMAND_INT",
            mavsdk_modes.reposition_command_fields(
                setpoint.lat_deg,
                setpoint.lon_deg,
                setpoint.alt_amsl_m,
                setpoint.yaw_deg if math.isfinite(setpoint.yaw_deg) else self._heading_or_zero(),
                target_system=link.system_id,
                target_component=AUTOPILOT_COMPONENT_ID,
            ),
        )

    # ------------------------------------------------------------------ stopping

    async def hold(self) -> None:
        """Zero the streamed setpoint, then BRAKE with our own guarded DO_SET_MODE.

        As ``_set_mode``: re-sent only while the HEARTBEAT still shows the mode from before, so
        a late send never replaces a pilot's mode; MAVSDK drops its setpoint stream itself on
        the first HEARTBEAT outside GUIDED (what ``offboard.stop`` did, without its re-sent
        DO_SET_MODE). Returns on the ACCEPTED ack (or a HEARTBEAT showing BRAKE).
        """
        link = self._require_link("hold")
        self._deadman.disarm()
        self._command_generation += 1
        try:
            self._zero_velocity(link)
        except VehicleError as exc:
            _log.warning("hold: zeroing the streamed setpoint failed: %s", exc)
        self._stream_running = False
        await self._set_mode(link, FlightMode.BRAKE, confirm=False, action="hold")

    async def land(self) -> None:
        """Land at the current position: our own guarded DO_SET_MODE LAND.

        ArduCopter handles MAV_CMD_NAV_LAND (what MAVSDK's ``land()`` sends, re-sent unacked)
        as ``set_mode(LAND, GCS_COMMAND)``: the same as DO_SET_MODE LAND. The copter disarms
        itself after touchdown.
        """
        link = self._require_link("land")
        self._deadman.disarm()
        self._command_generation += 1
        self._zero_stream_if_active(link, "land")
        self._stream_running = False
        await self._set_mode(link, FlightMode.LAND, confirm=False, action="land")

    async def rtl(self) -> None:
        """Return to launch at the configured RTL altitude: our own guarded DO_SET_MODE RTL.

        MAVSDK's ``return_to_launch()`` sends DO_SET_MODE RTL too, but re-sent unacked whatever
        the mode meanwhile.
        """
        link = self._require_link("rtl")
        self._deadman.disarm()
        self._command_generation += 1
        self._zero_stream_if_active(link, "rtl")
        self._stream_running = False
        await self._set_mode(link, FlightMode.RTL, confirm=False, action="rtl")

    async def _wait_stream_dropped(self, link: MavsdkLink, action: str) -> None:
        """Wait until MAVSDK stopped its setpoint stream (it does on a HEARTBEAT outside GUIDED)."""
        if not await self._wait_for(
            lambda: not link.offboard_sync.is_active(), self.mode_confirm_timeout_s
        ):
            raise VehicleTimeout(
                action, "STREAM_NOT_STOPPED", "MAVSDK still streams setpoints after BRAKE"
            )

    def _zero_stream_if_active(self, link: MavsdkLink, action: str) -> None:
        try:
            if link.offboard_sync.is_active():
                self._zero_velocity(link)
        except VehicleError as exc:
            _log.warning("%s: zeroing the streamed setpoint failed: %s", action, exc)

    def expire_setpoint(self) -> None:
        """End the streamed setpoint now (the deadman thread zeroes and stops it; no gate)."""
        if self._deadman.expire_now():
            _log.warning("setpoint expired on request: the deadman zeroes and stops the stream")

    def _on_setpoint_expired(self, age_s: float) -> None:
        """Deadman thread: the setpoint in force lapsed. Zero it now, then stop the stream.

        The zero goes out at once, with no liveness gate (MAVSDK then re-sends zeros, so the
        copter decelerates to a hover even if nothing else gets through). The stop (BRAKE)
        follows after ``DEADMAN_MODE_WAIT_S`` unless, by then, the caller decided the mode
        itself (hold, land, rtl, set_guided: a live service reacts to ``setpoint_expiries``) or
        the last HEARTBEAT shows a mode other than GUIDED, whenever it came: before the expiry
        (a pilot's switch the service has already stood down for) or during the wait (a switch
        just before: ArduPilot reports modes at 1 Hz). A mode we did not command is never
        overridden. No HEARTBEAT newer than the GUIDED one (a dead downlink) and no caller:
        BRAKE, blind.
        """
        self._deadman_idle.clear()
        try:
            self._expire_and_stop(age_s)
        finally:
            self._deadman_idle.set()

    def _expire_and_stop(self, age_s: float) -> None:
        self._setpoint_expired = True
        generation = self._command_generation
        self.counters.setpoint_expiries += 1
        _log.warning(
            "event=setpoint_expired age_s=%.3f expiries=%d: zeroing and stopping the stream",
            age_s,
            self.counters.setpoint_expiries,
        )
        link = self._link
        if link is None:
            return
        try:
            link.offboard_sync.set_velocity_ned(
                VelocityNedYaw(0.0, 0.0, 0.0, self._heading_or_zero())
            )
        except MavsdkError as exc:
            _log.error("setpoint expiry: zero velocity failed: %s", exc)
        deadline = time.monotonic() + DEADMAN_MODE_WAIT_S
        while True:
            if self._closing or generation != self._command_generation:
                return  # closed, or the caller already decided the mode itself
            foreign = self._foreign_mode()
            if foreign is not None:
                # Checked before any wait too: the pilot's switch may have come (and the service
                # stood down) before the setpoint lapsed, and the next HEARTBEAT may be late.
                _log.warning(
                    "setpoint expiry: zeroed; mode %s left alone (not ours to change)", foreign
                )
                return
            if time.monotonic() >= deadline:
                break
            time.sleep(0.02)
        _log.warning("setpoint expiry: nobody took over within %.1f s: BRAKE", DEADMAN_MODE_WAIT_S)
        try:
            self._zero_and_stop_sync()
        except VehicleError as exc:
            _log.error("setpoint expiry: the stop could not be commanded: %s", exc)

    def _foreign_mode(self) -> FlightMode | None:
        """The last HEARTBEAT's mode if it is not GUIDED (not ours to change), else ``None``.

        ``None`` too when no HEARTBEAT came yet (nothing known: the stop paths act blind).
        """
        mode = self._state.heartbeat_mode
        return mode if mode is not None and mode is not FlightMode.GUIDED else None

    def emergency_hold_sync(self) -> None:
        """Zero the streamed setpoint and command BRAKE, from any thread, without the event loop.

        Uses the synchronous plugins (blocks the calling thread for up to one MAVSDK command
        timeout, ~2 s per attempt). Raises ``VehicleError`` if the hold could not be commanded.
        The BRAKE is sent only from GUIDED (or an unknown mode): a mode the last HEARTBEAT shows
        that the service did not command (a pilot's LOITER, the autopilot's RTL) is left alone.
        """
        self._deadman.disarm()
        self._command_generation += 1
        self._zero_and_stop_sync()

    def _zero_and_stop_sync(self) -> None:
        """The sync stop path of the deadman and the stall watchdog: no event loop, no gate."""
        with self._sync_lock:
            link = self._link
            if link is None:
                raise LinkLost("emergency_hold", "NOT_CONNECTED", "connect() first")
            zero = VelocityNedYaw(0.0, 0.0, 0.0, self._heading_or_zero())
            try:
                link.offboard_sync.set_velocity_ned(zero)
            except MavsdkError as exc:
                _log.error("emergency hold: zero velocity failed: %s", exc)
            foreign = self._foreign_mode()
            if foreign is not None:
                _log.warning("emergency hold: zeroed; mode %s left alone (not ours)", foreign)
                return
            try:
                if link.offboard_sync.is_active():
                    try:
                        self._note_mode_command(_BRAKE_NUMBER)
                        link.offboard_sync.stop()
                        _log.warning("emergency hold: offboard stopped (BRAKE)")
                        return
                    except MavsdkError as exc:
                        _log.error("emergency hold: offboard.stop failed (%s); trying hold", exc)
                self._note_mode_command(_BRAKE_NUMBER)
                link.action_sync.hold()
                _log.warning("emergency hold: BRAKE commanded")
            except MavsdkError as exc:
                raise map_mavsdk_error("emergency_hold", exc) from exc

    # ------------------------------------------------------------------ parameters

    async def configure_autopilot(
        self,
        *,
        max_speed_m_s: float,
        guided_timeout_s: float,
        rtl_altitude_m: float,
        motion_limits: MotionLimits | None = None,
    ) -> MotionLimits:
        """Set the autopilot-side limits that keep the copter safe if this service dies.

        Reads the parameter list once (one PARAM_REQUEST_LIST) and writes, under the names the
        list has, the horizontal speed limit (``WP_SPD``/``WPNAV_SPEED``), the GUIDED
        velocity-target timeout (``GUID_TIMEOUT``), the RTL altitude (``RTL_ALT_M``/``RTL_ALT``)
        and, when ``motion_limits`` is given, the acceleration and jerk limits; every value is
        read back. Each parameter's value from before the first change is persisted first
        (``original_params_path``) and restored by ``close()`` on the ground. Returns the
        acceleration and jerk limits the FCU holds. Without a parameter list (it failed) every
        name is tried in turn, the 4.7 one first.
        """
        settings: list[tuple[str, tuple[ParamName, ...], float]] = [
            ("max_speed_m_s", SPEED_PARAMS, max_speed_m_s),
            ("guided_timeout_s", GUIDED_TIMEOUT_PARAMS, guided_timeout_s),
            ("rtl_altitude_m", RTL_ALTITUDE_PARAMS, rtl_altitude_m),
        ]
        if motion_limits is not None:
            if motion_limits.accel_m_s2 is not None:
                settings.append(("max_accel_m_s2", ACCEL_PARAMS, motion_limits.accel_m_s2))
            if motion_limits.jerk_m_s3 is not None:
                settings.append(("max_jerk_m_s3", JERK_PARAMS, motion_limits.jerk_m_s3))
        for name, _names, value in settings:
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}={value!r} must be a positive number")
        self._require_alive("configure_autopilot")
        self._load_originals()
        await self.read_param_list()
        for setting, names, value in settings:
            used = await self.set_param_any_generation(setting, names, value)
            _log.info("configured %s=%g via %s", setting, value, used)
        return await self._read_motion_limits()

    def _load_originals(self) -> OriginalParams:
        if self._originals is None:
            try:
                self._originals = OriginalParams(self.original_params_path, self.system_id)
            except OriginalParamsError as exc:
                raise VehicleError("configure_autopilot", "ORIGINALS_UNREADABLE", str(exc)) from exc
            if self._originals.recovered:
                _log.warning(
                    "FCU parameters changed by an earlier run were not restored (a crash?): "
                    "keeping their originals from %s: %s",
                    self.original_params_path,
                    ", ".join(f"{p.name}={p.value:g}" for p in self._originals.all()),
                )
        return self._originals

    async def read_param_list(self) -> dict[str, ListedParam] | None:
        """Read every parameter once (MAVSDK ``get_all_params``: one PARAM_REQUEST_LIST).

        Returns name → value (``None`` when the list could not be read or came back empty; the
        callers then ask for names one by one). The list is cached until ``close()``.
        """
        if self._param_list is not None:
            return self._param_list
        link = self._require_link("get_all_params")
        started = time.monotonic()
        try:
            result = await self._call(
                "get_all_params", link.param.get_all_params, timeout_s=self.param_list_timeout_s
            )
        except VehicleError as exc:
            _log.warning("parameter list not read (%s): asking for each name instead", exc)
            return None
        listed = {
            str(p.name): ListedParam(float(p.value), is_int=True)
            for p in getattr(result, "int_params", ())
        }
        listed.update(
            {
                str(p.name): ListedParam(float(p.value), is_int=False)
                for p in getattr(result, "float_params", ())
            }
        )
        self.param_list_duration_s = time.monotonic() - started
        if not listed:
            _log.warning("parameter list came back empty: asking for each name instead")
            return None
        _log.info(
            "parameter list: %d parameters in %.2f s", len(listed), self.param_list_duration_s
        )
        self._param_list = listed
        return listed

    async def set_param_any_generation(
        self, setting: str, names: tuple[ParamName, ...], si_value: float
    ) -> str:
        """Write ``si_value`` to the name of ``names`` the autopilot has; return the name used.

        With the parameter list the name is picked from it (no request for an absent name);
        without, each name is tried in turn. Raises ``VehicleError`` (``action`` names the
        setting and parameter) when none exists or a write does not read back.
        """
        listed = self._param_list
        if listed is not None:
            param = pick_listed(names, listed)
            if param is None:
                raise VehicleError(
                    f"configure_autopilot({setting})",
                    "DOES_NOT_EXIST",
                    "the FCU's parameter list has none of " + ", ".join(n.name for n in names),
                )
            await self._write_param(param.name, param.to_autopilot(si_value), listed[param.name])
            return param.name
        absent: list[str] = []
        for param in names:
            try:
                await self._write_param(param.name, param.to_autopilot(si_value))
                return param.name
            except VehicleError as exc:
                if exc.result not in _PARAM_ABSENT_RESULTS:
                    raise
                _log.info(
                    "parameter %s not available (%s); trying the next name", param.name, exc.result
                )
                absent.append(f"{param.name}: {exc.result}")
        raise VehicleError(f"configure_autopilot({setting})", "DOES_NOT_EXIST", "; ".join(absent))

    async def _read_motion_limits(self) -> MotionLimits:
        """The FCU's acceleration and jerk limits in SI units, from the parameter list.

        Mapped by the copter model (``CopterLimits.from_fcu_params``: either generation, a zero
        ``WPNAV_ACCEL`` means the default, the jerk capped by the attitude limits as
        ``AC_PosControl`` caps it).
        """
        listed = self._param_list
        if listed is None:
            return MotionLimits()
        values = {name: entry.value for name, entry in listed.items()}
        try:
            limits = CopterLimits.from_fcu_params(values)
        except ValueError as exc:
            _log.warning("the FCU's motion limits are unusable: %s", exc)
            return MotionLimits()
        sources: list[str] = []
        for names in (ACCEL_PARAMS, JERK_PARAMS):
            param = pick_listed(names, listed)
            if param is None:
                _log.warning("the FCU has none of %s", ", ".join(n.name for n in names))
                continue
            sources.append(f"{param.name}={listed[param.name].value:g}")
        return MotionLimits(
            accel_m_s2=limits.accel_limit_m_s2 if pick_listed(ACCEL_PARAMS, listed) else None,
            jerk_m_s3=limits.jerk_limit_m_s3 if pick_listed(JERK_PARAMS, listed) else None,
            source=", ".join(sources),
        )

    async def _write_param(self, name: str, value: float, known: ListedParam | None = None) -> None:
        """Write a parameter (as int for an integer parameter) and read it back.

        ``known``: its type and current value from the parameter list; without, the type and
        value are learnt with a read (``get_param_float`` answers WRONG_TYPE for an int). The
        current value is persisted as the original before the first write.
        """
        link = self._require_link(f"set_param({name})")
        t = self.param_timeout_s
        if known is None:
            try:
                current = float(
                    await self._call(
                        f"get_param_float({name})", link.param.get_param_float, name, timeout_s=t
                    )
                )
                known = ListedParam(current, is_int=False)
            except VehicleError as exc:
                if exc.result != "WRONG_TYPE":
                    raise
                current = float(
                    await self._call(
                        f"get_param_int({name})", link.param.get_param_int, name, timeout_s=t
                    )
                )
                known = ListedParam(current, is_int=True)
        originals = self._load_originals()
        original = originals.remember(name, known.value, is_int=known.is_int)
        if original.value != known.value:
            _log.info(
                "%s: the FCU holds %g, its original (kept) is %g", name, known.value, original.value
            )
        await self._set_and_verify(link, name, value, is_int=known.is_int)
        if self._param_list is not None:
            self._param_list[name] = ListedParam(
                float(round(value)) if known.is_int else value, known.is_int
            )

    async def _set_and_verify(
        self, link: MavsdkLink, name: str, value: float, *, is_int: bool
    ) -> None:
        t = self.param_timeout_s
        if is_int:
            wanted_int = round(value)
            await self._call(
                f"set_param_int({name})", link.param.set_param_int, name, wanted_int, timeout_s=t
            )
            read_int = await self._call(
                f"get_param_int({name})", link.param.get_param_int, name, timeout_s=t
            )
            ok = int(read_int) == wanted_int
            read: float = float(read_int)
            wanted = float(wanted_int)
        else:
            await self._call(
                f"set_param_float({name})", link.param.set_param_float, name, value, timeout_s=t
            )
            read = float(
                await self._call(
                    f"get_param_float({name})", link.param.get_param_float, name, timeout_s=t
                )
            )
            wanted = value
            ok = math.isclose(read, value, rel_tol=1e-5, abs_tol=1e-4)  # float32 on the wire
        if not ok:
            raise VehicleError(
                f"set_param({name})", "READBACK_MISMATCH", f"wrote {wanted}, read {read}"
            )

    async def restore_autopilot(self) -> list[str]:
        """Write back every persisted original (on the ground only); return the names restored.

        A parameter whose write fails stays in the originals file for the next clean shutdown.
        """
        originals = self._originals
        if originals is None or not originals.all():
            return []
        link = self._require_alive("restore_autopilot")
        if self._state.armed:
            raise VehicleRefused(
                "restore_autopilot", "ARMED", "the service's limits stay while the copter flies"
            )
        restored: list[str] = []
        for original in originals.all():
            try:
                await self._set_and_verify(
                    link, original.name, original.value, is_int=original.is_int
                )
            except VehicleError as exc:
                _log.error("restoring %s=%g failed: %s", original.name, original.value, exc)
                continue
            originals.forget(original.name)
            restored.append(f"{original.name}={original.value:g}")
        _log.info("restored FCU parameters: %s", ", ".join(restored) or "none")
        return restored
