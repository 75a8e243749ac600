"""The drone side of the fleet bus: one Zenoh session per service process.

:class:`FleetBus` publishes this drone's :class:`~peers.wire.UavState`, feeds every other
drone's state into a :class:`~peers.peer_table.PeerTable`, holds this drone's liveliness token,
watches the fleet's tokens (peer loss, GCS presence), and serves the command queryable.

Threads and queues: Zenoh callbacks (Zenoh's threads) only copy bytes and push into a
:class:`~peers.session.DropOldestInbox`; all decoding and state changes happen on the event loop.
Telemetry and commands have separate inboxes, so a telemetry burst cannot delay a command: state
batches are decoded by a plain loop callback straight from their inbox (no task wake-up: the
20 Hz hop is ~0.1 ms shorter), commands by their own task (handlers are async). Commands are
verified (signature, fleet, targets, clock, replay counter, which is persisted) *before* the
handler runs; every rejection is answered with an ack carrying a counted reason, and every query
is dropped (finalised) so the GCS never waits for a timeout.

Size: a state larger than ``max_state_bytes`` is dropped *in the Zenoh callback*, before it is
copied or decoded (``state_oversized``): validating a 10 MB JSON document takes ~0.7 s of the
event loop, and Zenoh's ``rx/max_message_size`` did not stop a 10 MB put in 1.10. Display-only
status (``publish_status``) is rate limited to 2 Hz.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections import Counter
from collections.abc import Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from types import TracebackType
from typing import Any, Self

import zenoh as zn
from pydantic import ValidationError

from peers import keys
from peers.config import SigningConfig, ZenohConfig
from peers.peer_table import PeerTable
from peers.session import (
    DropOldestInbox,
    SessionOpenError,
    close_session,
    link_summary,
    open_session,
)
from peers.signing import (
    CommandRejected,
    CommandVerifier,
    CounterStore,
    RejectReason,
    load_public_key,
)
from peers.wire import (
    MAX_STATUS_COUNTERS,
    CommandAck,
    LocalPoint,
    MissionCommand,
    MissionState,
    UavState,
    UavStateEncoder,
    UavStatus,
)

_log = logging.getLogger(__name__)

#: Largest state payload decoded, bytes: a UavState is ~450 bytes; 4 KiB leaves room for any
#: valid one (ids and boot ids are <= 64 chars) and refuses the rest before decoding.
MAX_STATE_BYTES = 4096
#: Largest command payload read, bytes: 256 obstacles are ~25 KiB of JSON.
MAX_COMMAND_BYTES = 65536
#: Least time between two published statuses, s (<= 2 Hz).
STATUS_MIN_INTERVAL_S = 0.5
#: Peer states are decoded when the service's tick flushes them, or at the latest this long
#: after the last flush, s (no loop wake-up per received state).
STATE_POLL_INTERVAL_S = 0.1

CommandHandler = Callable[[MissionCommand], Awaitable[CommandAck]]

__all__ = ["CommandHandler", "FleetBus", "SessionOpenError"]


def _short(exc: BaseException) -> str:
    return str(exc).replace("\n", "; ")[:300]


def _command_id_of(payload: bytes) -> str:
    """Best-effort command id of an invalid command (so the GCS can match the refusal)."""
    try:
        raw = json.loads(payload)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return ""
    value = raw.get("command_id") if isinstance(raw, dict) else None
    if isinstance(value, str) and 0 < len(value) <= 64 and value.isprintable():
        return value
    return ""


class FleetBus:
    """The drone's Zenoh bus (async context manager; open it inside the running loop).

    Args:
        zenoh: how to open the session.
        fleet: fleet namespace; uav_id: this drone's id.
        signing: command verification settings.
        command_handler: coroutine called with each *verified* command; its ack is replied.
        peer_table: where other drones' states go.
        wall_clock: wall-clock source for command age checks, s since the UNIX epoch. A Pi has
            no RTC and the field may have no NTP: pass GPS time from the FCU when available.
        monotonic: clock for arrival times (must be the clock the peer table is read with).
        telemetry_queue_size / command_queue_size: inbox bounds (drop-oldest, counted).
        handler_timeout_s: longest a command handler may take before ``handler_timeout``.
        open_timeout_s / close_timeout_s: bounds on the blocking session open / close.

    """

    def __init__(
        self,
        zenoh: ZenohConfig,
        *,
        fleet: str,
        uav_id: str,
        signing: SigningConfig,
        command_handler: CommandHandler,
        peer_table: PeerTable,
        wall_clock: Callable[[], float] = time.time,
        monotonic: Callable[[], float] = time.monotonic,
        telemetry_queue_size: int = 256,
        command_queue_size: int = 16,
        handler_timeout_s: float = 2.0,
        open_timeout_s: float = 30.0,
        close_timeout_s: float = 3.0,
        max_state_bytes: int = MAX_STATE_BYTES,
    ) -> None:
        if max_state_bytes < 512:
            raise ValueError(f"max_state_bytes={max_state_bytes!r} must be >= 512")
        self.fleet = keys.validate_id("fleet", fleet)
        self.uav_id = keys.validate_uav_id(uav_id)
        if peer_table.fleet != fleet or peer_table.self_id != uav_id:
            raise ValueError(
                f"peer_table is for fleet={peer_table.fleet!r} self_id={peer_table.self_id!r}, "
                f"not fleet={fleet!r} uav_id={uav_id!r}"
            )
        self.zenoh_config = zenoh
        self.signing = signing
        self.peer_table = peer_table
        self._handler = command_handler
        self._wall_clock = wall_clock
        self._monotonic = monotonic
        self._telemetry_queue_size = telemetry_queue_size
        self._command_queue_size = command_queue_size
        self.handler_timeout_s = handler_timeout_s
        self._open_timeout_s = open_timeout_s
        self._close_timeout_s = close_timeout_s

        self._verifier = self._make_verifier()
        self._io_executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bus-io")
        self._session: zn.Session | None = None
        self._publisher: zn.Publisher | None = None
        self._declared: list[Any] = []
        self._tasks: list[asyncio.Task[None]] = []
        self._telemetry: DropOldestInbox[tuple[str, bytes, float]] | None = None
        self._commands: DropOldestInbox[tuple[zn.Query, bytes | None]] | None = None
        self._counters: Counter[str] = Counter()
        self._last_state: MissionState = MissionState.CONNECTING
        self._seen_gcs: set[str] = set()
        self._gcs_ever_seen = False
        self.gcs_presence_changed_at_s: float | None = None
        """Monotonic time GCS presence last changed (``None`` = never seen a GCS token)."""
        self._last_reject_log_s: dict[str, float] = {}
        self.max_state_bytes = max_state_bytes
        self._oversized = 0  # written only by the state subscriber's (single) callback thread
        self._status_publisher: zn.Publisher | None = None
        self._status_seq = 0
        self._last_status_s: float | None = None
        self._boot_id: str | None = None

    def _make_verifier(self) -> CommandVerifier:
        """Load the GCS key and the replay store now, so bad files fail at construction."""
        public_key = None
        if not self.signing.insecure:
            assert self.signing.gcs_public_key_path is not None  # checked by SigningConfig
            public_key = load_public_key(self.signing.gcs_public_key_path)
        else:
            _log.warning(
                "FleetBus %s/%s: INSECURE command mode, signatures are not checked",
                self.fleet, self.uav_id,
            )
        store = CounterStore(self.signing.counter_store_path if public_key is not None else None)
        return CommandVerifier(
            public_key,
            store,
            clock_skew_tolerance_s=self.signing.clock_skew_tolerance_s,
            max_command_age_s=self.signing.max_command_age_s,
            wall_clock=self._wall_clock,
        )

    # ------------------------------------------------------------------ properties

    @property
    def gcs_present(self) -> bool | None:
        """True while a GCS liveliness token exists; ``None`` if none was ever seen."""
        if not self._gcs_ever_seen:
            return None
        return bool(self._seen_gcs)

    @property
    def counters(self) -> dict[str, int]:
        """Every bus counter, plus the peer table's (prefixed ``table_``) and inbox counts."""
        out = dict(self._counters)
        for name, inbox in (("state", self._telemetry), ("cmd", self._commands)):
            if inbox is not None:
                out[f"{name}_received"] = inbox.received
                out[f"{name}_queue_dropped"] = inbox.dropped
                out[f"{name}_lost_at_shutdown"] = inbox.lost_at_shutdown
                out[f"{name}_deliver_errors"] = inbox.deliver_errors
        if self._telemetry is not None:
            # Dropped in the callback, before the inbox: received counts them too.
            out["state_received"] += self._oversized
            out["state_oversized"] = self._oversized
        for name, value in self.peer_table.counters.items():
            out[f"table_{name}"] = value
        return out

    @property
    def session(self) -> zn.Session:
        """The open Zenoh session (raises if the bus is not open)."""
        if self._session is None:
            raise RuntimeError("FleetBus is not open")
        return self._session

    # ------------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> Self:
        loop = asyncio.get_running_loop()
        self._telemetry = DropOldestInbox(
            loop,
            self._telemetry_queue_size,
            name="state",
            deliver=self._handle_states,
            poll_interval_s=STATE_POLL_INTERVAL_S,
        )
        self._commands = DropOldestInbox(
            loop, self._command_queue_size, name="cmd", on_evicted=self._reject_evicted
        )
        self._session = await open_session(
            self.zenoh_config.to_zenoh_config(), timeout_s=self._open_timeout_s
        )
        try:
            self._declare(self._session)
        except BaseException:
            await close_session(self._session, timeout_s=self._close_timeout_s)
            self._session = None
            raise
        self._tasks = [
            asyncio.create_task(self._consume_commands(), name=f"bus-commands-{self.uav_id}"),
        ]
        _log.info("FleetBus %s/%s open: %s", self.fleet, self.uav_id, link_summary(self._session))
        return self

    def _declare(self, session: zn.Session) -> None:
        telemetry, commands = self._telemetry, self._commands
        assert telemetry is not None and commands is not None
        monotonic = self._monotonic

        max_bytes = self.max_state_bytes

        def on_state(sample: zn.Sample) -> None:  # Zenoh thread: copy out, hand over
            payload = sample.payload
            size = len(payload)
            if size > max_bytes:  # before any copy or decoding
                self._oversized += 1
                self._log_rate_limited(
                    "state_oversized", "state of %d bytes on %s dropped unread (limit %d)",
                    size, sample.key_expr, max_bytes,
                )
                return
            telemetry.push((str(sample.key_expr), payload.to_bytes(), monotonic()))

        def on_query(query: zn.Query) -> None:  # Zenoh thread
            payload = query.payload
            if payload is not None and len(payload) > MAX_COMMAND_BYTES:
                commands.push((query, None))  # refused unread on the loop (no Zenoh call here)
                return
            commands.push((query, payload.to_bytes() if payload is not None else b""))

        loop = asyncio.get_running_loop()

        def on_alive(sample: zn.Sample) -> None:  # Zenoh thread; low volume (one per peer)
            item = (str(sample.key_expr), sample.kind == zn.SampleKind.PUT)
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._on_alive, *item)

        self._publisher = session.declare_publisher(
            keys.uav_state(self.fleet, self.uav_id),
            encoding=zn.Encoding.APPLICATION_JSON,
            congestion_control=zn.CongestionControl.DROP,
            priority=zn.Priority.DATA_HIGH,
        )
        self._status_publisher = session.declare_publisher(
            keys.uav_status(self.fleet, self.uav_id),
            encoding=zn.Encoding.APPLICATION_JSON,
            congestion_control=zn.CongestionControl.DROP,
            priority=zn.Priority.DATA_LOW,
        )
        self._declared = [
            self._publisher,
            self._status_publisher,
            session.declare_subscriber(
                keys.all_uav_states(self.fleet), on_state, allowed_origin=zn.Locality.REMOTE
            ),
            session.declare_queryable(keys.uav_cmd(self.fleet, self.uav_id), on_query),
            session.liveliness().declare_subscriber(
                keys.all_alive(self.fleet), on_alive, history=True
            ),
            session.liveliness().declare_token(keys.uav_alive(self.fleet, self.uav_id)),
        ]

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        """Cancel the bus tasks, finalise pending queries, and close the session (bounded)."""
        if self._telemetry is not None:
            self._telemetry.close()
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks = []
        if self._commands is not None:
            for query, _ in self._commands.drain_nowait():
                self._counters["cmd_dropped_at_shutdown"] += 1
                with contextlib.suppress(Exception):
                    query.drop()  # type: ignore[no-untyped-call]
        session, self._session = self._session, None
        if session is not None:
            # Undeclare the token first so peers see this drone leave even if close stalls.
            for declared in reversed(self._declared):
                with contextlib.suppress(Exception):
                    declared.undeclare()
            self._declared = []
            await close_session(session, timeout_s=self._close_timeout_s)
            self._io_executor.shutdown(wait=False)
            _log.info("FleetBus %s/%s closed; counters %s", self.fleet, self.uav_id, self.counters)

    # ------------------------------------------------------------------ publishing

    def publish_state(self, state: UavState) -> None:
        """Publish this drone's state (non-blocking put; congestion drops are Zenoh's)."""
        if state.fleet != self.fleet or state.uav_id != self.uav_id:
            raise ValueError(
                f"state is for {state.fleet}/{state.uav_id}, this bus is {self.fleet}/{self.uav_id}"
            )
        self._last_state = state.state
        self._boot_id = state.boot_id
        self._put_state(state.model_dump_json().encode())

    def state_encoder(
        self, *, boot_id: str, radius_m: float, max_speed_m_s: float
    ) -> UavStateEncoder:
        """A :class:`~peers.wire.UavStateEncoder` for this bus's fleet and drone."""
        return UavStateEncoder(fleet=self.fleet, uav_id=self.uav_id, boot_id=boot_id,
                               radius_m=radius_m, max_speed_m_s=max_speed_m_s)

    def publish_state_json(self, payload: bytes, encoder: UavStateEncoder,
                           state: MissionState) -> None:
        """Publish a state ``encoder`` (from :meth:`state_encoder`) encoded, in ``state``.

        As :meth:`publish_state`, without building a model: the tick's path.
        """
        if encoder.fleet != self.fleet or encoder.uav_id != self.uav_id:
            raise ValueError(
                f"encoder is for {encoder.fleet}/{encoder.uav_id}, "
                f"this bus is {self.fleet}/{self.uav_id}"
            )
        self._last_state = state
        self._boot_id = encoder.boot_id
        self._put_state(payload)

    def _put_state(self, payload: bytes) -> None:
        if self._publisher is None:
            self._counters["state_publish_not_open"] += 1
            return
        try:
            self._publisher.put(payload)
        except zn.ZError as exc:
            self._counters["state_publish_error"] += 1
            self._log_rate_limited("publish", "state publish failed: %s", exc)
            return
        self._counters["state_published"] += 1

    def alerts(self, now_s: float | None = None) -> list[str]:
        """Current peer alerts: airborne orphans and peers whose states cannot be parsed."""
        out = []
        now = self._monotonic() if now_s is None else now_s
        for entry in self.peer_table.entries(now):
            if entry.orphan:
                out.append(
                    f"orphan {entry.uav_id}: last seen {entry.state.state.value} "
                    f"{entry.age_s:.0f} s ago, kept as an obstacle"
                )
            if entry.unparsable:
                out.append(f"unparsable states from {entry.uav_id}: kept at its last position")
        return out

    def status_due(self) -> bool:
        """Whether :meth:`publish_status` would publish now (compute display data only then)."""
        last = self._last_status_s
        return last is None or self._monotonic() - last >= STATUS_MIN_INTERVAL_S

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
        """Publish the display-only :class:`UavStatus` (with the bus counters and alerts).

        At most one every :data:`STATUS_MIN_INTERVAL_S` (calls in between return ``False``,
        uncounted: the caller may call it every tick); also ``False`` before the first state.
        ``display``: further :class:`UavStatus` fields (origin, r_m/r_d, goal) for displays.
        """
        now_s = self._monotonic()
        if not self.status_due():
            return False
        if self._status_publisher is None or self._boot_id is None:
            return False
        self._last_status_s = now_s
        counters = dict(sorted(self.counters.items())[:MAX_STATUS_COUNTERS])
        entries = self.peer_table.entries(now_s)
        try:
            status = UavStatus(
                fleet=self.fleet,
                uav_id=self.uav_id,
                boot_id=self._boot_id,
                seq=self._status_seq,
                state=self._last_state,
                region=region,
                temporary_target=(
                    None if temporary_target is None
                    else LocalPoint(x_m=temporary_target[0], y_m=temporary_target[1])
                ),
                waypoint_index=waypoint_index,
                waypoint_count=waypoint_count,
                goal_distance_m=goal_distance_m,
                orphans=[entry.uav_id for entry in entries if entry.orphan][:64],
                alerts=[alert[:200] for alert in self.alerts(now_s)][:16],
                counters=counters,
                peer_ages_s={entry.uav_id: round(entry.age_s, 3) for entry in entries[:64]},
                **(display or {}),
            )
            self._status_publisher.put(status.model_dump_json().encode())
        except (ValidationError, zn.ZError) as exc:
            self._counters["status_publish_error"] += 1
            self._log_rate_limited("status", "status publish failed: %s", _short(exc))
            return False
        self._status_seq += 1
        self._counters["status_published"] += 1
        return True

    # ------------------------------------------------------------------ telemetry

    def flush_states(self) -> None:
        """Decode the peer states received so far into the peer table (loop thread).

        States do not wake the loop when they arrive: the service calls this at the start of
        every tick; without calls they are decoded every ``STATE_POLL_INTERVAL_S``.
        """
        if self._telemetry is not None:
            self._telemetry.flush()

    def _handle_states(self, batch: list[tuple[str, bytes, float]]) -> None:
        """Loop thread, straight from the inbox (no task hop): decode a batch of states."""
        for key, payload, received_at_s in batch:
            self._handle_state(key, payload, received_at_s)

    def _handle_state(self, key: str, payload: bytes, received_at_s: float) -> None:
        """Decode one state sample (never raises: every outcome is counted)."""
        try:
            state = UavState.model_validate_json(payload)
        except ValidationError as exc:
            self._counters["state_invalid"] += 1
            self._log_rate_limited("state_invalid", "invalid state on %s: %s", key, _short(exc))
            self._unparsable(key, received_at_s)
            return
        except Exception as exc:  # e.g. RecursionError on pathological JSON
            self._counters["state_invalid"] += 1
            self._log_rate_limited("state_invalid", "undecodable state on %s: %s", key, exc)
            self._unparsable(key, received_at_s)
            return
        if keys.parse_uav_key(self.fleet, key, "state") != state.uav_id:
            self._counters["state_key_mismatch"] += 1
            self._log_rate_limited(
                "state_key_mismatch", "state of %r arrived on %s; dropped", state.uav_id, key
            )
            return
        if not self.peer_table.update(state, received_at_s):
            self._log_rate_limited("table_drop", "peer table dropped a state from %s", key)

    def _unparsable(self, key: str, received_at_s: float) -> None:
        """A state on a drone's key could not be parsed: keep its last position, alert."""
        uav_id = keys.parse_uav_key(self.fleet, key, "state")
        if uav_id is None or uav_id == self.uav_id:
            return
        if self.peer_table.mark_unparsable(uav_id, received_at_s):
            self._log_rate_limited(
                f"unparsable_{uav_id}",
                "ALERT: states from %s cannot be parsed (a newer schema?): its last known "
                "position stays an obstacle",
                uav_id,
            )

    def _on_alive(self, key: str, present: bool) -> None:
        parsed = keys.parse_alive(self.fleet, key)
        if parsed is None:
            self._counters["alive_unknown_key"] += 1
            return
        if parsed.kind == "uav":
            if parsed.id == self.uav_id:
                return
            self._counters["uav_alive_put" if present else "uav_alive_delete"] += 1
            if present:
                self.peer_table.mark_alive(parsed.id)
            else:
                self.peer_table.mark_lost(parsed.id, self._monotonic())
            return
        before = self.gcs_present
        if present:
            self._seen_gcs.add(parsed.id)
            self._gcs_ever_seen = True
        else:
            self._seen_gcs.discard(parsed.id)
        if self.gcs_present != before:
            self.gcs_presence_changed_at_s = self._monotonic()
            if self.gcs_present:
                _log.info("GCS present (%s)", ", ".join(sorted(self._seen_gcs)))
            else:
                _log.warning("GCS lost: no GCS liveliness token left")

    # ------------------------------------------------------------------ commands

    async def _consume_commands(self) -> None:
        inbox = self._commands
        assert inbox is not None
        while True:
            batch = await inbox.get_batch()
            for index, (query, payload) in enumerate(batch):
                try:
                    ack = await self._process_command(payload)
                    self._reply(query, ack)
                except asyncio.CancelledError:
                    for pending, _ in batch[index:]:
                        with contextlib.suppress(Exception):
                            pending.drop()  # type: ignore[no-untyped-call]
                    raise
                except Exception:
                    self._counters["cmd_internal_error"] += 1
                    _log.exception("command handling failed")
                    with contextlib.suppress(Exception):
                        query.drop()  # type: ignore[no-untyped-call]

    def _reply(self, query: zn.Query, ack: CommandAck) -> None:
        try:
            query.reply(keys.uav_cmd(self.fleet, self.uav_id), ack.model_dump_json().encode())
        except zn.ZError as exc:
            self._counters["cmd_reply_error"] += 1
            _log.warning("could not reply to command %s: %s", ack.command_id, exc)
        finally:
            with contextlib.suppress(Exception):
                query.drop()  # type: ignore[no-untyped-call]

    def _ack(self, command_id: str, accepted: bool, reason: str) -> CommandAck:
        return CommandAck(
            command_id=command_id,
            uav_id=self.uav_id,
            accepted=accepted,
            reason=reason[:500],
            state=self._last_state,
        )

    def _reject(self, command_id: str, rejection: CommandRejected) -> CommandAck:
        reason = rejection.reason.value
        self._counters[f"cmd_rejected_{reason}"] += 1
        self._counters["cmd_rejected"] += 1
        self._log_rate_limited(
            f"reject_{reason}", "command %r rejected: %s", command_id, rejection
        )
        return self._ack(command_id, False, str(rejection))

    def _reject_evicted(self, item: tuple[zn.Query, bytes | None]) -> None:
        query, payload = item
        rejection = CommandRejected(
            RejectReason.QUEUE_OVERFLOW, "too many commands queued; oldest refused"
        )
        self._reply(query, self._reject(_command_id_of(payload or b""), rejection))

    async def _process_command(self, payload: bytes | None) -> CommandAck:
        """Verify, then hand to the handler; always returns the ack to reply.

        ``payload`` ``None``: larger than :data:`MAX_COMMAND_BYTES`, refused without reading it.
        """
        if payload is None:
            self._counters["cmd_oversized"] += 1
            return self._reject("", CommandRejected(
                RejectReason.INVALID_PAYLOAD,
                f"command larger than {MAX_COMMAND_BYTES} bytes refused unread",
            ))
        verifier = self._verifier
        try:
            command, raw = verifier.parse(payload)
        except CommandRejected as rejection:
            return self._reject(_command_id_of(payload), rejection)
        try:
            verifier.check_signature(command, raw)
            verifier.check_issuer(command)
            if command.fleet is not None and command.fleet != self.fleet:
                raise CommandRejected(
                    RejectReason.WRONG_FLEET, f"command is for fleet {command.fleet!r}"
                )
            if not command.is_for(self.uav_id):
                raise CommandRejected(
                    RejectReason.NOT_TARGETED, f"{self.uav_id} is not among the targets"
                )
            verifier.check_time(command)
            verifier.check_counter(command)
            # Own single thread: fsync must not wait behind (or starve) the default executor.
            await asyncio.get_running_loop().run_in_executor(
                self._io_executor, verifier.commit_counter, command
            )
        except CommandRejected as rejection:
            return self._reject(command.command_id, rejection)
        if verifier.fingerprint == "insecure":
            _log.warning("accepting UNSIGNED command %s (insecure mode)", command.command_id)
        self._counters["cmd_verified"] += 1
        _log.info(
            "command %s %s from %s verified", command.command_id, command.verb.value, command.issuer
        )
        try:
            ack = await asyncio.wait_for(self._handler(command), self.handler_timeout_s)
        except TimeoutError:
            return self._reject(
                command.command_id,
                CommandRejected(
                    RejectReason.HANDLER_TIMEOUT,
                    f"handler took longer than {self.handler_timeout_s} s",
                ),
            )
        except Exception as exc:
            _log.exception("command handler raised on %s", command.command_id)
            return self._reject(
                command.command_id,
                CommandRejected(RejectReason.HANDLER_ERROR, f"{type(exc).__name__}: {exc}"),
            )
        if not isinstance(ack, CommandAck):
            return self._reject(
                command.command_id,
                CommandRejected(RejectReason.HANDLER_ERROR, "handler returned no CommandAck"),
            )
        if ack.command_id != command.command_id or ack.uav_id != self.uav_id:
            ack = ack.model_copy(update={"command_id": command.command_id, "uav_id": self.uav_id})
        self._last_state = ack.state
        self._counters["cmd_accepted" if ack.accepted else "cmd_refused_by_handler"] += 1
        return ack

    # ------------------------------------------------------------------ logging

    def _log_rate_limited(self, topic: str, message: str, *args: object) -> None:
        """Warn at most once per 5 s per topic (counters keep the exact numbers)."""
        now_s = time.monotonic()
        if now_s - self._last_reject_log_s.get(topic, -1e9) >= 5.0:
            self._last_reject_log_s[topic] = now_s
            _log.warning(message + " (further ones counted, logged every 5 s)", *args)
