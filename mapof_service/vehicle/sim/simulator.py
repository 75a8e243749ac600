"""The wire side of the simulated ArduCopter: MAVLink 2 over UDP on loopback, in its own thread.

:class:`CopterSimulator` owns one UDP socket that sends to ``127.0.0.1:<udp_port>`` (MAVSDK
listens there with ``udpin://``; MAVSDK answers to the socket's own address, as it does for
a real autopilot on ``udpout``). A single thread reads incoming messages, steps the
:class:`~mapof_service.vehicle.sim.autopilot.SimulatedAutopilot` at a fixed rate in real time and
streams telemetry. Public methods are thread-safe (one lock) and never block on the network.
"""

from __future__ import annotations

import contextlib
import logging
import math
import random
import select
import socket
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Literal

import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mapof_service.vehicle.sim.autopilot import (
    ARM_FORCE_MAGIC,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    SEVERITY_WARNING,
    CopterMode,
    GuidedTarget,
    SimEvent,
    SimulatedAutopilot,
    parse_mode,
)
from mapof_service.vehicle.sim.config import SimulatorConfig

_LOG = logging.getLogger(__name__)

# Message ids the simulator can stream or send on request.
MSG_HEARTBEAT = 0
MSG_SYS_STATUS = 1
MSG_SYSTEM_TIME = 2
MSG_GPS_RAW_INT = 24
MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_GLOBAL_POSITION_INT = 33
MSG_GPS_GLOBAL_ORIGIN = 49
MSG_BATTERY_STATUS = 147
MSG_AUTOPILOT_VERSION = 148
MSG_EKF_STATUS_REPORT = 193
MSG_HOME_POSITION = 242
MSG_EXTENDED_SYS_STATE = 245

STREAMABLE = frozenset(
    {
        MSG_HEARTBEAT,
        MSG_SYS_STATUS,
        MSG_SYSTEM_TIME,
        MSG_GPS_RAW_INT,
        MSG_ATTITUDE,
        MSG_LOCAL_POSITION_NED,
        MSG_GLOBAL_POSITION_INT,
        MSG_GPS_GLOBAL_ORIGIN,
        MSG_BATTERY_STATUS,
        MSG_AUTOPILOT_VERSION,
        MSG_EKF_STATUS_REPORT,
        MSG_HOME_POSITION,
        MSG_EXTENDED_SYS_STATE,
    }
)

# SYS_STATUS sensor bits.
_SENSOR_GYRO = 1 << 0
_SENSOR_ACCEL = 1 << 1
_SENSOR_MAG = 1 << 2
_SENSOR_BARO = 1 << 3
_SENSOR_GPS = 1 << 5
_SENSOR_MOTORS = 1 << 15
_SENSOR_RC = 1 << 16
_SENSOR_AHRS = 1 << 21
_SENSOR_BATTERY = 1 << 25
_SENSOR_PREARM = 1 << 28
_SENSORS_ALWAYS = (
    _SENSOR_GYRO
    | _SENSOR_ACCEL
    | _SENSOR_MAG
    | _SENSOR_BARO
    | _SENSOR_MOTORS
    | _SENSOR_RC
    | _SENSOR_BATTERY
)
_SENSORS_POSITION = _SENSOR_GPS | _SENSOR_AHRS | _SENSOR_PREARM

# type_mask bits of SET_POSITION_TARGET_*.
_IGNORE_POSITION = 0b111
_IGNORE_VELOCITY = 0b111 << 3
_IGNORE_ACCEL = 0b111 << 6
_IGNORE_YAW = 1 << 10

_FRAMES_LOCAL = {1: "local", 7: "local_offset", 8: "body", 9: "body_offset"}
_FRAMES_GLOBAL_AMSL = frozenset({0, 5})
_FRAMES_GLOBAL_RELATIVE = frozenset({3, 6, 10, 11})

_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST  # as ArduPilot: 50 is sent as 50.0
)
_FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 0  # "4.7.0-dev"


@dataclass(frozen=True, slots=True)
class SimulatorSnapshot:
    """A consistent copy of the simulated copter's state (simulator frame: east/north/up, m)."""

    time_s: float
    """Simulation time since start, s."""
    east_m: float
    """True position east of the reference point, m."""
    north_m: float
    """True position north of the reference point, m."""
    up_m: float
    """True height above ground, m."""
    velocity_east_m_s: float
    """Velocity east, m/s."""
    velocity_north_m_s: float
    """Velocity north, m/s."""
    velocity_up_m_s: float
    """Velocity up, m/s."""
    heading_deg: float
    """Heading, degrees clockwise from north."""
    estimate_east_m: float
    """Where the autopilot believes it is, east, m (true + GPS error + glitch)."""
    estimate_north_m: float
    """Where the autopilot believes it is, north, m."""
    mode: str
    """ArduCopter mode name (``"GUIDED"``, ``"BRAKE"``, …)."""
    mode_number: int
    """ArduCopter mode number (HEARTBEAT ``custom_mode``)."""
    armed: bool
    """Motors armed."""
    landed: bool
    """On the ground."""
    ready: bool
    """Armable: the position estimate is good enough to arm (``ready_after_s`` passed)."""
    has_position: bool
    """Position reported, home and EKF origin set (``position_after_s`` passed)."""
    battery_percent: float
    """Remaining charge, %."""
    guided_target: GuidedTarget | None
    """The GUIDED target being followed (simulator frame), or ``None``."""
    home_east_m: float | None
    """Home east of the reference, m (``None`` before readiness)."""
    home_north_m: float | None
    """Home north of the reference, m."""
    link_silenced: bool
    """A link-silence fault is active."""
    gps_glitch_active: bool
    """A GPS glitch is active."""
    counters: dict[str, int]
    """Event counters (commands, acks, ignored setpoints, refusals, …), a copy."""
    active_faults: tuple[str, ...] = ()
    """Link and sensor faults in force now (``downlink_silent``, ``uplink_silent``, ``loss``,
    ``latency``, ``rebooting``, ``gps_lost``)."""

    @property
    def horizontal_speed_m_s(self) -> float:
        """Horizontal ground speed, m/s."""
        return math.hypot(self.velocity_east_m_s, self.velocity_north_m_s)


class _SocketWriter:
    """The ``file`` pymavlink writes packed messages to: one datagram per message."""

    def __init__(self, owner: CopterSimulator) -> None:
        self._owner = owner

    def write(self, data: bytes) -> None:
        self._owner._send_datagram(data)


class CopterSimulator:
    """One simulated ArduCopter on a UDP port of 127.0.0.1 (see :class:`SimulatorConfig`).

    ``start()`` opens the socket and runs the simulation thread; ``stop()`` joins it (idempotent).
    Fault injection methods take effect at the next simulation step.
    """

    def __init__(self, config: SimulatorConfig | None = None, **overrides: Any) -> None:
        if config is None:
            config = SimulatorConfig(**overrides)
        elif overrides:
            config = config.model_copy(update=overrides)
            config = SimulatorConfig.model_validate(config.model_dump())
        self.config = config
        self._lock = threading.RLock()
        self._autopilot = SimulatedAutopilot(config)
        self._mav = mavlink.MAVLink(_SocketWriter(self), config.system_id, config.component_id)
        self._mav.robust_parsing = True
        self._parser = self._new_parser()
        self._socket: socket.socket | None = None
        """UDP: the socket connected to the MAVSDK port. TCP: the listening socket."""
        self._client: socket.socket | None = None
        """TCP only: the connected client (one at a time; a new one replaces it)."""
        self._tx_buffer = bytearray()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._intervals_s: dict[int, float] = {}
        self._next_due_s: dict[int, float] = {}
        self._reset_intervals()
        self._silent_until_s = -math.inf
        self._ack_delay_s = config.ack_delay_s
        self._downlink_silent_until_s = -math.inf
        self._uplink_silent_until_s = -math.inf
        self._loss_until_s = -math.inf
        self._loss_down = 0.0
        self._loss_up = 0.0
        self._loss_rng = random.Random(config.seed)
        self._latency_until_s = -math.inf
        self._latency_s = 0.0
        self._delayed_tx: list[tuple[float, bytes]] = []
        self._delayed_rx: list[tuple[float, bytes]] = []
        self._rebooting_until_s = -math.inf
        self._drop_acks = False
        self._refused_modes: frozenset[CopterMode] = frozenset()
        self._refuse_all_modes = False
        self._pending_acks: list[tuple[float, Any]] = []
        self._pending_once: set[int] = set()
        self._previous_velocity = (0.0, 0.0, 0.0)
        self._attitude = (0.0, 0.0)

    # ================================================================= lifecycle
    @property
    def mavsdk_url(self) -> str:
        """The MAVSDK URL for this simulator: ``udpin://127.0.0.1:P`` or ``tcpout://127.0.0.1:P``."""
        return self.config.mavsdk_url

    def _new_parser(self) -> Any:
        parser = mavlink.MAVLink(None, self.config.system_id, self.config.component_id)
        parser.robust_parsing = True
        return parser

    def start(self) -> None:
        """Open the socket and start the simulation thread (RuntimeError if already started).

        UDP: sends to ``127.0.0.1:udp_port``. TCP: listens on ``127.0.0.1:udp_port`` (OSError if
        the port is taken) and serves one client at a time.
        """
        with self._lock:
            if self._thread is not None:
                raise RuntimeError("CopterSimulator.start() called twice")
            if self.config.transport == "tcp":
                sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind((self.config.udp_host, self.config.udp_port))
                sock.listen(1)
            else:
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sock.bind(("127.0.0.1", 0))
                sock.connect((self.config.udp_host, self.config.udp_port))
            sock.setblocking(False)
            self._socket = sock
            self._thread = threading.Thread(
                target=self._run, name=f"sim-copter-{self.config.system_id}", daemon=True
            )
            self._thread.start()
        _LOG.info(
            "simulated copter sysid %d on %s 127.0.0.1:%d (MAVSDK: %s)",
            self.config.system_id,
            self.config.transport,
            self.config.udp_port,
            self.mavsdk_url,
        )

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the simulation thread and close the socket; safe to call more than once."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout_s)
            if thread.is_alive():
                _LOG.error("simulator thread did not stop within %.1f s", timeout_s)
        with self._lock:
            for sock in (self._client, self._socket):
                if sock is not None:
                    sock.close()
            self._client = None
            self._socket = None

    def __enter__(self) -> CopterSimulator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        """The simulation thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    # ================================================================= observation
    def snapshot(self) -> SimulatorSnapshot:
        """A consistent copy of the vehicle state."""
        with self._lock:
            ap = self._autopilot
            state = ap.state
            estimate = ap.estimate
            return SimulatorSnapshot(
                time_s=ap.time_s,
                east_m=state.east_m,
                north_m=state.north_m,
                up_m=state.up_m,
                velocity_east_m_s=state.velocity_east_m_s,
                velocity_north_m_s=state.velocity_north_m_s,
                velocity_up_m_s=state.velocity_up_m_s,
                heading_deg=state.heading_deg,
                estimate_east_m=estimate.east_m,
                estimate_north_m=estimate.north_m,
                mode=ap.mode.name,
                mode_number=int(ap.mode),
                armed=ap.armed,
                landed=ap.landed,
                ready=ap.ready,
                has_position=ap.has_position,
                battery_percent=ap.battery_percent,
                guided_target=ap.guided,
                home_east_m=ap.home.east_m if ap.home else None,
                home_north_m=ap.home.north_m if ap.home else None,
                link_silenced=ap.time_s < self._silent_until_s,
                gps_glitch_active=ap.glitch_active,
                counters=dict(ap.counters),
                active_faults=self._active_faults(),
            )

    def _active_faults(self) -> tuple[str, ...]:
        now = self._autopilot.time_s
        faults = (
            ("downlink_silent", now < self._downlink_silent_until_s),
            ("uplink_silent", now < self._uplink_silent_until_s),
            ("loss", now < self._loss_until_s),
            ("latency", now < self._latency_until_s),
            ("rebooting", now < self._rebooting_until_s),
            ("gps_lost", self._autopilot.gps_lost),
        )
        return tuple(name for name, active in faults if active)

    def events(self, since_tick: int = 0) -> list[SimEvent]:
        """The autopilot's own log (received setpoints, mode changes) from ``since_tick`` on."""
        with self._lock:
            return [e for e in self._autopilot.events if e.tick >= since_tick]

    @property
    def tick(self) -> int:
        """Simulation steps done so far (``1 / rate_hz`` s each)."""
        with self._lock:
            return self._autopilot.tick

    def stream_rates_hz(self) -> dict[str, float]:
        """Current telemetry stream rates, Hz, by MAVLink message name (streamed ones only)."""
        with self._lock:
            return {
                mavlink.mavlink_map[message_id].msgname: 1.0 / interval
                for message_id, interval in sorted(self._intervals_s.items())
            }

    def param(self, name: str) -> float | None:
        """Current wire value of parameter ``name`` (``None`` if this firmware lacks it)."""
        with self._lock:
            value = self._autopilot.params.read(name)
            return None if value is None else value.value

    # ================================================================= fault injection
    def silence_link(self, duration_s: float) -> None:
        """Send nothing and ignore every input for ``duration_s`` seconds (from now)."""
        _require_non_negative("duration_s", duration_s)
        with self._lock:
            self._silent_until_s = self._autopilot.time_s + duration_s
            self._autopilot.count("link_silences")
        _LOG.warning("sim %d: link silenced for %.1f s", self.config.system_id, duration_s)

    def silence_downlink(self, duration_s: float) -> None:
        """Vehicle→companion only: send nothing for ``duration_s`` s; input still arrives."""
        _require_non_negative("duration_s", duration_s)
        with self._lock:
            self._downlink_silent_until_s = self._autopilot.time_s + duration_s
            self._autopilot.count("downlink_silences")
        _LOG.warning("sim %d: downlink silenced for %.1f s", self.config.system_id, duration_s)

    def silence_uplink(self, duration_s: float) -> None:
        """Companion→vehicle only: drop all input for ``duration_s`` s; telemetry still flows."""
        _require_non_negative("duration_s", duration_s)
        with self._lock:
            self._uplink_silent_until_s = self._autopilot.time_s + duration_s
            self._autopilot.count("uplink_silences")
        _LOG.warning("sim %d: uplink silenced for %.1f s", self.config.system_id, duration_s)

    def set_loss(
        self, duration_s: float, *, downlink: float = 0.3, uplink: float = 0.3, seed: int = 0
    ) -> None:
        """Drop each message at random (probability per direction) for ``duration_s`` s.

        The draws come from ``random.Random(seed)``: the same seed drops the same messages of
        the same sequence.
        """
        _require_non_negative("duration_s", duration_s)
        for name, p in (("downlink", downlink), ("uplink", uplink)):
            if not (math.isfinite(p) and 0.0 <= p <= 1.0):
                raise ValueError(f"{name} loss must be a probability in [0, 1], got {p!r}")
        with self._lock:
            self._loss_until_s = self._autopilot.time_s + duration_s
            self._loss_down, self._loss_up = downlink, uplink
            self._loss_rng = random.Random(seed)
            self._autopilot.count("loss_faults")
        _LOG.warning(
            "sim %d: %.0f %% / %.0f %% loss (down/up) for %.1f s",
            self.config.system_id,
            downlink * 100,
            uplink * 100,
            duration_s,
        )

    def latency_spike(self, duration_s: float, latency_s: float = 0.5) -> None:
        """Delay every message both ways by ``latency_s`` for ``duration_s`` s (order kept)."""
        _require_non_negative("duration_s", duration_s)
        _require_non_negative("latency_s", latency_s)
        with self._lock:
            self._latency_until_s = self._autopilot.time_s + duration_s
            self._latency_s = latency_s
            self._autopilot.count("latency_spikes")
        _LOG.warning(
            "sim %d: %.0f ms latency for %.1f s",
            self.config.system_id,
            latency_s * 1e3,
            duration_s,
        )

    def reboot(self, down_s: float = 3.0, *, airborne: bool = False) -> None:
        """Reboot the FCU now: the link is dead for ``down_s`` s, then it boots again.

        ``airborne=False``: it comes back disarmed on the ground where it was (it fell);
        ``airborne=True``: still flying, armed, in STABILIZE (the boot mode). Either way the
        stream rates are back to their defaults (SET_MESSAGE_INTERVAL is forgotten), GUIDED
        targets are gone and the position estimate needs ``ready_after_s`` again.
        """
        _require_non_negative("down_s", down_s)
        with self._lock:
            ap = self._autopilot
            self._silent_until_s = ap.time_s + down_s
            self._rebooting_until_s = ap.time_s + down_s
            ap.reboot(airborne=airborne)
            self._reset_intervals()
            self._pending_acks.clear()
            self._pending_once.clear()
            self._delayed_tx.clear()
            self._delayed_rx.clear()
            self._parser = self._new_parser()
        _LOG.warning(
            "sim %d: FCU reboot (%s), link down for %.1f s",
            self.config.system_id,
            "airborne" if airborne else "disarmed on the ground",
            down_s,
        )

    def gps_loss(self, duration_s: float) -> None:
        """Lose GPS for ``duration_s`` s: the EKF failsafe follows as on ArduCopter."""
        with self._lock:
            self._autopilot.lose_gps(duration_s)
        _LOG.warning("sim %d: GPS lost for %.1f s", self.config.system_id, duration_s)

    def set_ack_delay(self, seconds: float) -> None:
        """Send every COMMAND_ACK ``seconds`` late (the command itself acts at once)."""
        _require_non_negative("seconds", seconds)
        with self._lock:
            self._ack_delay_s = seconds

    def drop_acks(self, enabled: bool) -> None:
        """Drop (True) or send again (False) every COMMAND_ACK; commands still execute."""
        with self._lock:
            self._drop_acks = bool(enabled)

    def refuse_mode_changes(
        self, modes: Iterable[str | int] | Literal["all"] | None = "all"
    ) -> None:
        """Refuse DO_SET_MODE (and mode-changing commands) into ``modes``; ``None``/empty clears.

        A refusal is acked MAV_RESULT_FAILED with STATUSTEXT "Flight mode change failed", as
        ArduCopter does. :meth:`force_mode` is not affected.
        """
        with self._lock:
            if modes == "all":
                self._refuse_all_modes = True
                self._refused_modes = frozenset()
                return
            self._refuse_all_modes = False
            self._refused_modes = frozenset(parse_mode(m) for m in (modes or ()))

    def force_mode(self, mode: str | int, reason: str | None = None) -> None:
        """Switch mode from outside the link, as a pilot's switch or a failsafe would.

        ``reason`` (e.g. ``"Battery failsafe"``) is sent as a critical STATUSTEXT. Raises
        ValueError for an unknown or unsimulated mode, or one that needs a position too early.
        """
        target = parse_mode(mode)
        with self._lock:
            result = self._autopilot.set_mode(target, reason=reason, source="forced")
            if result != MAV_RESULT_ACCEPTED:
                raise ValueError(f"cannot force mode {target.name}: result {result}")
            self._autopilot.count("forced_mode_changes")

    def gps_glitch(self, offset_east_m: float, offset_north_m: float, duration_s: float) -> None:
        """Shift the reported (and controlled) position by the offset for ``duration_s``."""
        with self._lock:
            self._autopilot.gps_glitch(offset_east_m, offset_north_m, duration_s)

    # ================================================================= the thread
    def _run(self) -> None:
        dt_s = 1.0 / self.config.rate_hz
        next_step = time.monotonic()
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now >= next_step:
                    steps = 0
                    with self._lock:
                        while now >= next_step and steps < 20:
                            self._autopilot.step(dt_s)
                            next_step += dt_s
                            steps += 1
                        if steps == 20 and now >= next_step:
                            self._autopilot.count("real_time_overruns")
                            next_step = now + dt_s
                        self._after_steps(steps * dt_s)
                        self._send_due()
                self._receive(max(0.0, next_step - time.monotonic()))
        except Exception:  # the thread must log, not die silently
            _LOG.exception("simulator thread %d crashed", self.config.system_id)
            raise

    def _receive(self, timeout_s: float) -> None:
        sock = self._socket
        if sock is None:
            time.sleep(timeout_s)
            return
        watched = [sock] if self._client is None else [sock, self._client]
        try:
            readable, _, _ = select.select(watched, [], [], timeout_s)
        except (OSError, ValueError):
            return
        for ready in readable:
            if ready is self._client:
                self._read_stream(ready)
            elif self.config.transport == "tcp":
                self._accept(sock)
            else:
                self._read_datagrams(sock)

    def _read_datagrams(self, sock: socket.socket) -> None:
        while True:
            try:
                data = sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ECONNREFUSED: nobody listens on the port (yet)
                return
            self._parse(data)

    def _accept(self, server: socket.socket) -> None:
        try:
            client, address = server.accept()
        except (BlockingIOError, InterruptedError):
            return
        client.setblocking(False)
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with self._lock:
            if self._client is not None:
                _LOG.info("sim %d: new TCP client replaces the old one", self.config.system_id)
                self._client.close()
            self._client = client
            self._tx_buffer.clear()
            self._parser = self._new_parser()
            self._autopilot.count("tcp_connections")
        _LOG.info("sim %d: TCP client %s:%d connected", self.config.system_id, *address[:2])

    def _read_stream(self, client: socket.socket) -> None:
        try:
            data = client.recv(65535)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            with self._lock:
                if self._client is client:
                    self._client = None
                    self._tx_buffer.clear()
            client.close()
            _LOG.info("sim %d: TCP client disconnected", self.config.system_id)
            return
        self._parse(data)

    def _parse(self, data: bytes) -> None:
        with self._lock:
            now = self._autopilot.time_s
            if now < self._silent_until_s or now < self._uplink_silent_until_s:
                self._autopilot.count("rx_dropped_silenced")
                return
            if now < self._latency_until_s:
                self._delayed_rx.append((now + self._latency_s, data))
                return
            if self._delayed_rx:  # after a spike: behind the held-back ones, no extra delay
                self._delayed_rx.append((now, data))
                return
            self._parse_now(data)

    def _parse_now(self, data: bytes) -> None:
        now = self._autopilot.time_s
        for message in self._parser.parse_buffer(data) or []:
            if now < self._loss_until_s and self._loss_rng.random() < self._loss_up:
                self._autopilot.count("rx_dropped_loss")
                continue
            try:
                self._handle(message)
            except Exception:  # a malformed message must never stop the vehicle
                self._autopilot.count("rx_handler_errors")
                _LOG.exception("sim %d: error handling %s", self.config.system_id, message)

    def _send_datagram(self, data: bytes) -> None:
        now = self._autopilot.time_s
        if now < self._silent_until_s:
            return
        if now < self._downlink_silent_until_s:
            self._autopilot.count("tx_dropped_silenced")
            return
        if now < self._loss_until_s and self._loss_rng.random() < self._loss_down:
            self._autopilot.count("tx_dropped_loss")
            return
        if now < self._latency_until_s:
            self._delayed_tx.append((now + self._latency_s, data))
            return
        if self._delayed_tx:  # after a spike: behind the held-back ones, no extra delay
            self._delayed_tx.append((now, data))
            return
        self._transmit(data)

    def _transmit(self, data: bytes) -> None:
        if self.config.transport == "tcp":
            self._send_stream(data)
            return
        sock = self._socket
        if sock is None:
            return
        with contextlib.suppress(OSError):  # nothing listening: UDP is fire and forget
            sock.send(data)

    def _send_stream(self, data: bytes) -> None:
        client = self._client
        if client is None:
            return
        if len(self._tx_buffer) > 256_000:  # a client that does not read: drop, count
            self._autopilot.count("tx_dropped_tcp_backlog")
            return
        self._tx_buffer += data
        try:
            sent = client.send(self._tx_buffer)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._tx_buffer.clear()
            return
        del self._tx_buffer[:sent]

    def _send(self, message: Any) -> None:
        if self._autopilot.time_s < self._silent_until_s:
            return
        self._mav.send(message)

    def _after_steps(self, elapsed_s: float) -> None:
        ap = self._autopilot
        state = ap.state
        if elapsed_s > 0:
            accel_east = (state.velocity_east_m_s - self._previous_velocity[0]) / elapsed_s
            accel_north = (state.velocity_north_m_s - self._previous_velocity[1]) / elapsed_s
            heading = math.radians(state.heading_deg)
            forward = accel_north * math.cos(heading) + accel_east * math.sin(heading)
            right = -accel_north * math.sin(heading) + accel_east * math.cos(heading)
            g = 9.80665
            self._attitude = (math.atan2(right, g), -math.atan2(forward, g))
            self._previous_velocity = (
                state.velocity_east_m_s,
                state.velocity_north_m_s,
                state.velocity_up_m_s,
            )
        silenced = ap.time_s < self._silent_until_s
        if ap.home_changed and not silenced:
            ap.home_changed = False
            self._pending_once.add(MSG_HOME_POSITION)
        if not silenced:
            for severity, text in ap.statustexts:
                self._send(self._mav.statustext_encode(severity, text.encode()))
        ap.statustexts.clear()

    def _reset_intervals(self) -> None:
        position = self.config.position_rate_hz
        status = self.config.status_rate_hz
        rates = {
            MSG_HEARTBEAT: 1.0,
            MSG_SYSTEM_TIME: 1.0,
            MSG_SYS_STATUS: status,
            MSG_GPS_RAW_INT: status,
            MSG_ATTITUDE: status,
            MSG_EXTENDED_SYS_STATE: status,
            MSG_BATTERY_STATUS: status,
            # Like SITL on a fresh link: streamed only once asked (SET_MESSAGE_INTERVAL). MAVSDK
            # derives is_global_position_ok from it when it comes, so without it MAVSDK's health
            # looks ready seconds before GUIDED arming is possible (the gap of issue 8).
            MSG_EKF_STATUS_REPORT: 0.0,
            MSG_GLOBAL_POSITION_INT: position,
            MSG_LOCAL_POSITION_NED: position,
        }
        self._default_rates_hz = rates
        self._intervals_s = {k: 1.0 / v for k, v in rates.items() if v > 0}
        self._next_due_s = dict.fromkeys(self._intervals_s, 0.0)

    def _send_due(self) -> None:
        now = self._autopilot.time_s
        for message_id in sorted(self._pending_once):
            self._send_message(message_id)
        self._pending_once.clear()
        for message_id, interval in self._intervals_s.items():
            if now >= self._next_due_s.get(message_id, 0.0):
                self._next_due_s[message_id] = max(
                    now, self._next_due_s.get(message_id, 0.0) + interval
                )
                self._send_message(message_id)
        due = [entry for entry in self._pending_acks if entry[0] <= now]
        if due:
            self._pending_acks = [entry for entry in self._pending_acks if entry[0] > now]
            for _, ack in due:
                self._send(ack)
        self._release_delayed(now)

    def _release_delayed(self, now: float) -> None:
        """Deliver the messages a latency spike held back, in order, once they are due."""
        while self._delayed_tx and self._delayed_tx[0][0] <= now:
            self._transmit(self._delayed_tx.pop(0)[1])
        while self._delayed_rx and self._delayed_rx[0][0] <= now:
            self._parse_now(self._delayed_rx.pop(0)[1])

    # ================================================================= telemetry
    def _geodetic(self, east_m: float, north_m: float, up_m: float) -> tuple[float, float, float]:
        config = self.config
        lat, lon, alt = pymap3d.enu2geodetic(
            east_m, north_m, up_m, config.home_lat_deg, config.home_lon_deg, config.home_alt_amsl_m
        )
        return float(lat), float(lon), float(alt)

    def _enu(
        self, lat_deg: float, lon_deg: float, alt_amsl_m: float
    ) -> tuple[float, float, float] | None:
        """Simulator-frame ENU of a geodetic point; ``None`` when lat/lon are not valid."""
        if not (
            math.isfinite(lat_deg)
            and math.isfinite(lon_deg)
            and abs(lat_deg) <= 90.0
            and abs(lon_deg) <= 180.0
        ):
            return None
        config = self.config
        east, north, up = pymap3d.geodetic2enu(
            lat_deg,
            lon_deg,
            alt_amsl_m,
            config.home_lat_deg,
            config.home_lon_deg,
            config.home_alt_amsl_m,
        )
        return float(east), float(north), float(up)

    def _time_boot_ms(self) -> int:
        return int(self._autopilot.time_since_boot_s * 1000.0) & 0xFFFFFFFF

    def _time_unix_usec(self) -> int:
        """SYSTEM_TIME.time_unix_usec: host time + ``fcu_clock_offset_s``; 0 until ready.

        ArduPilot learns UNIX time from GPS and sends 0 before it has a lock.
        """
        if not self._autopilot.ready:
            return 0
        return max(0, round((time.time() + self.config.fcu_clock_offset_s) * 1e6))

    def _send_message(self, message_id: int) -> None:
        ap = self._autopilot
        mav = self._mav
        estimate = ap.estimate
        if message_id == MSG_HEARTBEAT:
            base_mode = (
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            )
            if ap.mode in (CopterMode.GUIDED, CopterMode.AUTO, CopterMode.RTL, CopterMode.LAND):
                base_mode |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
            if ap.armed:
                base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            self._send(
                mav.heartbeat_encode(
                    mavlink.MAV_TYPE_QUADROTOR,
                    mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    base_mode,
                    int(ap.mode),
                    mavlink.MAV_STATE_ACTIVE if ap.armed else mavlink.MAV_STATE_STANDBY,
                )
            )
        elif message_id == MSG_SYS_STATUS:
            present = _SENSORS_ALWAYS | _SENSORS_POSITION
            health = _SENSORS_ALWAYS
            if ap.has_position and not ap.gps_lost:
                health |= _SENSOR_GPS
            if ap.has_position and ap.ekf_position_ok:
                health |= _SENSOR_AHRS
            if ap.prearm_reported:
                health |= _SENSOR_PREARM
            self._send(
                mav.sys_status_encode(
                    present,
                    present,
                    health,
                    200,
                    int(ap.voltage_v * 1000),
                    int(ap.current_a * 100),
                    round(ap.battery_percent),
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
        elif message_id == MSG_EKF_STATUS_REPORT:
            position_variance = 0.05 if ap.ready and ap.ekf_position_ok else 1.0
            self._send(
                mav.ekf_status_report_encode(
                    ap.ekf_status_flags, 0.02, position_variance, 0.02, 0.02, 0.0
                )
            )
        elif message_id == MSG_SYSTEM_TIME:
            self._send(mav.system_time_encode(self._time_unix_usec(), self._time_boot_ms()))
        elif message_id == MSG_GLOBAL_POSITION_INT:
            if ap.has_position:
                lat, lon, alt = self._geodetic(estimate.east_m, estimate.north_m, estimate.up_m)
                home_alt = ap.home.alt_amsl_m if ap.home else self.config.home_alt_amsl_m
                lat_e7, lon_e7 = round(lat * 1e7), round(lon * 1e7)
                alt_mm, rel_mm = round(alt * 1000), round((alt - home_alt) * 1000)
            else:
                lat_e7 = lon_e7 = alt_mm = rel_mm = 0
            self._send(
                mav.global_position_int_encode(
                    self._time_boot_ms(),
                    lat_e7,
                    lon_e7,
                    alt_mm,
                    rel_mm,
                    round(estimate.velocity_north_m_s * 100),
                    round(estimate.velocity_east_m_s * 100),
                    round(-estimate.velocity_up_m_s * 100),
                    round(estimate.heading_deg * 100) % 36000,
                )
            )
        elif message_id == MSG_LOCAL_POSITION_NED:
            if ap.origin is None:
                return
            self._send(
                mav.local_position_ned_encode(
                    self._time_boot_ms(),
                    estimate.north_m - ap.origin.north_m,
                    estimate.east_m - ap.origin.east_m,
                    -estimate.up_m,
                    estimate.velocity_north_m_s,
                    estimate.velocity_east_m_s,
                    -estimate.velocity_up_m_s,
                )
            )
        elif message_id == MSG_GPS_RAW_INT:
            if ap.has_position and not ap.gps_lost:
                lat, lon, alt = self._geodetic(estimate.east_m, estimate.north_m, estimate.up_m)
                fix, sats = 3, 14
                lat_e7, lon_e7, alt_mm = round(lat * 1e7), round(lon * 1e7), round(alt * 1000)
            else:
                fix, sats, lat_e7, lon_e7, alt_mm = 1, 3, 0, 0, 0
            speed = estimate.horizontal_speed_m_s
            course = math.degrees(
                math.atan2(estimate.velocity_east_m_s, estimate.velocity_north_m_s)
            )
            self._send(
                mav.gps_raw_int_encode(
                    int(ap.time_s * 1e6),
                    fix,
                    lat_e7,
                    lon_e7,
                    alt_mm,
                    max(70, round(self.config.gps_cep_m * 100)),
                    120,
                    round(speed * 100),
                    round(course * 100) % 36000 if speed > 0.1 else 0,
                    sats,
                )
            )
        elif message_id == MSG_ATTITUDE:
            roll, pitch = self._attitude
            yaw = math.radians(estimate.heading_deg)
            if yaw > math.pi:
                yaw -= 2 * math.pi
            self._send(mav.attitude_encode(self._time_boot_ms(), roll, pitch, yaw, 0.0, 0.0, 0.0))
        elif message_id == MSG_EXTENDED_SYS_STATE:
            self._send(
                mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, ap.landed_state)
            )
        elif message_id == MSG_BATTERY_STATUS:
            voltages = [round(ap.voltage_v * 1000)] + [0xFFFF] * 9
            self._send(
                mav.battery_status_encode(
                    0,
                    mavlink.MAV_BATTERY_FUNCTION_ALL,
                    mavlink.MAV_BATTERY_TYPE_LIPO,
                    2500,
                    voltages,
                    round(ap.current_a * 100),
                    round(ap.consumed_mah),
                    -1,
                    round(ap.battery_percent),
                )
            )
        elif message_id == MSG_HOME_POSITION:
            if ap.home is None:
                return
            lat, lon, alt = self._geodetic(ap.home.east_m, ap.home.north_m, 0.0)
            origin = ap.origin or ap.home
            self._send(
                mav.home_position_encode(
                    round(lat * 1e7),
                    round(lon * 1e7),
                    round(alt * 1000),
                    ap.home.north_m - origin.north_m,
                    ap.home.east_m - origin.east_m,
                    0.0,
                    [1.0, 0.0, 0.0, 0.0],
                    0.0,
                    0.0,
                    0.0,
                    int(ap.time_s * 1e6),
                )
            )
        elif message_id == MSG_GPS_GLOBAL_ORIGIN:
            if ap.origin is None:
                return
            lat, lon, alt = self._geodetic(ap.origin.east_m, ap.origin.north_m, 0.0)
            self._send(
                mav.gps_global_origin_encode(
                    round(lat * 1e7), round(lon * 1e7), round(alt * 1000), int(ap.time_s * 1e6)
                )
            )
        elif message_id == MSG_AUTOPILOT_VERSION:
            self._send(
                mav.autopilot_version_encode(
                    _CAPABILITIES,
                    _FLIGHT_SW_VERSION,
                    0,
                    0,
                    0,
                    [0] * 8,
                    [0] * 8,
                    [0] * 8,
                    0x1209,
                    0x5740,
                    self.config.system_id,
                )
            )

    # ================================================================= incoming
    def _handle(self, message: Any) -> None:
        ap = self._autopilot
        kind = message.get_type()
        if kind == "BAD_DATA":
            ap.count("rx_bad_data")
            return
        target_system = getattr(message, "target_system", 0)
        if target_system not in (0, self.config.system_id):
            ap.count("rx_other_system")
            return
        if kind == "HEARTBEAT":
            ap.count("rx_heartbeat")
            if message.get_srcSystem() == round(ap.params.value("gcs_system_id")):
                ap.note_gcs_heartbeat()
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._handle_command(message, kind == "COMMAND_INT")
        elif kind == "PARAM_REQUEST_READ":
            self._handle_param_read(message)
        elif kind == "PARAM_REQUEST_LIST":
            # Every parameter once, in index order, each PARAM_VALUE carrying index and count
            # (MAVSDK's get_all_params re-requests any index it missed by PARAM_REQUEST_READ).
            ap.count("param_lists")
            for index in range(ap.params.count):
                self._send_param(ap.params.read_index(index))
        elif kind == "PARAM_SET":
            self._handle_param_set(message)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._handle_target_local(message)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            self._handle_target_global(message)
        else:
            ap.count(f"rx_unhandled_{kind}")

    # ---------------------------------------------------------------- parameters
    def _send_param(self, value: Any) -> None:
        if value is None:
            return
        self._send(
            self._mav.param_value_encode(
                value.name.encode(), value.value, value.param_type, value.count, value.index
            )
        )

    def _handle_param_read(self, message: Any) -> None:
        ap = self._autopilot
        name = _param_name(message.param_id)
        if message.param_index >= 0:
            value = ap.params.read_index(message.param_index)
        else:
            value = ap.params.read(name)
        if value is None:
            ap.count("param_unknown")
            _LOG.debug("sim %d: unknown parameter %r", self.config.system_id, name)
            return
        self._send_param(value)

    def _handle_param_set(self, message: Any) -> None:
        ap = self._autopilot
        name = _param_name(message.param_id)
        value = ap.params.write(name, float(message.param_value))
        if value is None:
            ap.count("param_unknown")
            _LOG.info("sim %d: PARAM_SET of unknown %r ignored", self.config.system_id, name)
            return
        ap.count("param_sets")
        self._send_param(value)

    # ---------------------------------------------------------------- commands
    def _ack(self, message: Any, command: int, result: int) -> None:
        ap = self._autopilot
        ap.count("commands")
        if result != MAV_RESULT_ACCEPTED:
            ap.count("commands_refused")
        if self._drop_acks:
            ap.count("acks_dropped")
            return
        ack = self._mav.command_ack_encode(
            command, result, 0, 0, message.get_srcSystem(), message.get_srcComponent()
        )
        if self._ack_delay_s > 0.0:
            self._pending_acks.append((ap.time_s + self._ack_delay_s, ack))
        else:
            self._send(ack)
        ap.count("acks_sent")

    def _mode_allowed(self, mode: CopterMode) -> bool:
        if self._refuse_all_modes or mode in self._refused_modes:
            self._autopilot.say(SEVERITY_WARNING, "Flight mode change failed")
            self._autopilot.count("mode_changes_refused")
            return False
        return True

    def _change_mode(self, mode: CopterMode) -> int:
        if mode == self._autopilot.mode:
            return MAV_RESULT_ACCEPTED
        if not self._mode_allowed(mode):
            return MAV_RESULT_FAILED
        return self._autopilot.set_mode(mode)

    def _handle_command(self, message: Any, is_int: bool) -> None:
        ap = self._autopilot
        command = int(message.command)
        if message.target_component not in (0, self.config.component_id):
            ap.count("rx_other_component")
            return
        p1, p2, p3, p4 = message.param1, message.param2, message.param3, message.param4
        if is_int:
            p5, p6, p7 = float(message.x), float(message.y), float(message.z)
        else:
            p5, p6, p7 = message.param5, message.param6, message.param7
        result = MAV_RESULT_UNSUPPORTED
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            message_id = _as_int(p1)
            result = MAV_RESULT_FAILED if message_id is None else self._set_interval(message_id, p2)
        elif command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            message_id = _as_int(p1)
            if message_id in STREAMABLE:
                self._pending_once.add(message_id)
                result = MAV_RESULT_ACCEPTED
            else:
                result = MAV_RESULT_FAILED
        elif command == mavlink.MAV_CMD_GET_HOME_POSITION:
            self._pending_once.add(MSG_HOME_POSITION)
            result = MAV_RESULT_ACCEPTED
        elif command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._pending_once.add(MSG_AUTOPILOT_VERSION)
            result = MAV_RESULT_ACCEPTED
        elif command == mavlink.MAV_CMD_DO_SET_MODE:
            number = _as_int(p2)
            try:
                mode = parse_mode(-1 if number is None else number)
            except ValueError:
                result = MAV_RESULT_FAILED
            else:
                result = self._change_mode(mode)
        elif command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            force = abs(p2 - ARM_FORCE_MAGIC) < 0.5
            if p1 == 1.0:
                result = ap.arm(force)
            elif p1 == 0.0:
                result = ap.disarm(force)
            else:
                result = MAV_RESULT_DENIED
        elif command == mavlink.MAV_CMD_NAV_TAKEOFF:
            result = ap.takeoff(p7)
        elif command == mavlink.MAV_CMD_NAV_LAND:
            result = self._change_mode(CopterMode.LAND)
        elif command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = self._change_mode(CopterMode.RTL)
        elif command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            result = ap.set_speed(p2)
        elif command == mavlink.MAV_CMD_CONDITION_YAW:
            heading = p1 if p4 < 0.5 else ap.state.heading_deg + (p1 if p3 >= 0 else -p1)
            result = ap.set_heading(heading)
        elif command == mavlink.MAV_CMD_DO_SET_HOME:
            result = self._set_home(p1, p5, p6, p7, is_int)
        elif command == mavlink.MAV_CMD_DO_REPOSITION:
            result = self._reposition(message, p2, p5, p6, p7) if is_int else MAV_RESULT_UNSUPPORTED
        else:
            ap.count(f"command_unsupported_{command}")
        self._ack(message, command, result)

    def _set_interval(self, message_id: int, interval_us: float) -> int:
        if message_id not in STREAMABLE:
            return MAV_RESULT_FAILED
        if interval_us < 0:
            self._intervals_s.pop(message_id, None)
        elif interval_us == 0:
            default_hz = self._default_rates_hz.get(message_id, 0.0)
            if default_hz > 0:
                self._intervals_s[message_id] = 1.0 / default_hz
            else:
                self._intervals_s.pop(message_id, None)
        else:
            self._intervals_s[message_id] = max(interval_us / 1e6, 0.005)
        self._next_due_s[message_id] = self._autopilot.time_s
        return MAV_RESULT_ACCEPTED

    def _set_home(
        self, use_current: float, lat: float, lon: float, alt: float, is_int: bool
    ) -> int:
        ap = self._autopilot
        if not ap.has_position:
            return MAV_RESULT_FAILED
        if use_current > 0.5:
            ap.set_home_here()
            return MAV_RESULT_ACCEPTED
        if is_int:
            lat, lon = lat / 1e7, lon / 1e7
        if not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0.0 and lon == 0.0):
            return MAV_RESULT_DENIED
        local = self._enu(lat, lon, self.config.home_alt_amsl_m)
        if local is None:
            return MAV_RESULT_DENIED
        east, north, _ = local
        home = ap.home
        if home is not None:
            home.east_m, home.north_m = east, north
        ap.home_changed = True
        return MAV_RESULT_ACCEPTED

    def _reposition(self, message: Any, flags: float, x: float, y: float, z: float) -> int:
        ap = self._autopilot
        if not ap.has_position:
            return MAV_RESULT_DENIED
        estimate = ap.estimate
        if x == 0.0 and y == 0.0:
            east, north = estimate.east_m, estimate.north_m
        else:
            local = self._enu(x / 1e7, y / 1e7, self.config.home_alt_amsl_m)
            if local is None:
                ap.count("reposition_bad_latlon")
                return MAV_RESULT_DENIED
            east, north, _ = local
        up = self._height_from_frame(int(message.frame), z)
        if up is None or math.isinf(up):
            return MAV_RESULT_DENIED
        if math.isnan(up):
            up = estimate.up_m
        if ap.mode != CopterMode.GUIDED:
            if not (_as_int(flags) or 0) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
                return MAV_RESULT_DENIED
            result = self._change_mode(CopterMode.GUIDED)
            if result != MAV_RESULT_ACCEPTED:
                return result
        accepted = ap.set_guided_target(
            GuidedTarget(kind="position", east_m=east, north_m=north, up_m=up)
        )
        return MAV_RESULT_ACCEPTED if accepted else MAV_RESULT_FAILED

    def _height_from_frame(self, frame: int, z: float) -> float | None:
        """Height above ground for a global frame's altitude; nan = keep; None = bad frame."""
        if math.isnan(z):
            return math.nan
        home = self._autopilot.home
        home_alt = home.alt_amsl_m if home else self.config.home_alt_amsl_m
        if frame in _FRAMES_GLOBAL_AMSL:
            return z - self.config.home_alt_amsl_m
        if frame in _FRAMES_GLOBAL_RELATIVE:
            return z + home_alt - self.config.home_alt_amsl_m
        self._autopilot.count(f"frame_unsupported_{frame}")
        return None

    # ---------------------------------------------------------------- setpoints
    def _handle_target_local(self, message: Any) -> None:
        ap = self._autopilot
        frame = _FRAMES_LOCAL.get(int(message.coordinate_frame))
        if frame is None:
            ap.count("setpoints_bad_frame")
            _LOG.info("sim: LOCAL_NED setpoint frame %d ignored", message.coordinate_frame)
            return
        estimate = ap.estimate
        heading = math.radians(estimate.heading_deg)
        north, east, down = float(message.x), float(message.y), float(message.z)
        vn, ve, vd = float(message.vx), float(message.vy), float(message.vz)
        if frame in ("body", "body_offset"):
            # Body frame: x forward, y right; rotate by heading into north/east.
            north, east = (
                north * math.cos(heading) - east * math.sin(heading),
                north * math.sin(heading) + east * math.cos(heading),
            )
            vn, ve = (
                vn * math.cos(heading) - ve * math.sin(heading),
                vn * math.sin(heading) + ve * math.cos(heading),
            )
        if frame == "local":
            origin = ap.origin
            if origin is None:
                ap.count("setpoints_no_origin")
                return
            target_east, target_north = origin.east_m + east, origin.north_m + north
            target_up = -down
        else:
            target_east, target_north = estimate.east_m + east, estimate.north_m + north
            target_up = estimate.up_m - down
        self._apply_target(
            int(message.type_mask),
            target_east,
            target_north,
            target_up,
            ve,
            vn,
            -vd,
            float(message.yaw),
        )

    def _handle_target_global(self, message: Any) -> None:
        ap = self._autopilot
        frame = int(message.coordinate_frame)
        mask = int(message.type_mask)
        up = east = north = math.nan
        if mask & _IGNORE_POSITION != _IGNORE_POSITION:
            height = self._height_from_frame(frame, float(message.alt))
            if height is None:
                ap.count("setpoints_bad_frame")
                return
            up = height
            local = self._enu(
                message.lat_int / 1e7, message.lon_int / 1e7, self.config.home_alt_amsl_m
            )
            if local is None:
                ap.count("setpoints_bad_latlon")
                _LOG.info("sim %d: setpoint with invalid lat/lon ignored", self.config.system_id)
                return
            east, north, _ = local
        self._apply_target(
            mask,
            east,
            north,
            up,
            float(message.vy),
            float(message.vx),
            -float(message.vz),
            float(message.yaw),
        )

    def _apply_target(
        self,
        mask: int,
        east: float,
        north: float,
        up: float,
        velocity_east: float,
        velocity_north: float,
        velocity_up: float,
        yaw_rad: float,
    ) -> None:
        ap = self._autopilot
        use_position = mask & _IGNORE_POSITION != _IGNORE_POSITION
        use_velocity = mask & _IGNORE_VELOCITY != _IGNORE_VELOCITY
        heading = None if mask & _IGNORE_YAW else math.degrees(yaw_rad) % 360.0
        values: list[float] = [east, north, up] if use_position else []
        if use_velocity:
            values += [velocity_east, velocity_north, velocity_up]
        if not all(math.isfinite(v) for v in values):
            ap.count("setpoints_non_finite")
            _LOG.info("sim %d: non-finite setpoint ignored", self.config.system_id)
            return
        if heading is not None and not math.isfinite(heading):
            heading = None
        if use_position and use_velocity:
            kind: Literal["position", "velocity", "position_velocity"] = "position_velocity"
        elif use_position:
            kind = "position"
        elif use_velocity:
            kind = "velocity"
        else:
            ap.count("setpoints_unsupported_mask")
            _LOG.info("sim %d: setpoint type_mask %#x not supported", self.config.system_id, mask)
            return
        if mask & _IGNORE_ACCEL != _IGNORE_ACCEL:
            ap.count("setpoints_accel_ignored")
        ap.set_guided_target(
            GuidedTarget(
                kind=kind,
                east_m=east,
                north_m=north,
                up_m=up,
                velocity_east_m_s=velocity_east if use_velocity else 0.0,
                velocity_north_m_s=velocity_north if use_velocity else 0.0,
                velocity_up_m_s=velocity_up if use_velocity else 0.0,
                heading_deg=heading,
            )
        )


def _as_int(value: float) -> int | None:
    """``int(value)`` for a finite float, ``None`` for NaN/inf (a malformed command field)."""
    if not math.isfinite(value):
        return None
    return int(value)


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).rstrip("\x00").strip()


def _require_non_negative(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
