"""The ground station side: :class:`GcsClient` and the ``mapof-gcs`` command line.

``GcsClient`` opens its own Zenoh session, follows every drone's state, status and presence, and
sends signed commands, waiting for each target's ack with a timeout. A *supervising* client
(``mapof-gcs status`` without ``--once``, the demo, a web view) holds the GCS liveliness token
that arms the drones' GCS-loss failsafe; one-shot commands (``mapof-gcs start``, ``hold``, ...,
``status --once``) hold none, so they neither arm nor trip it (docs/service.md).

Command line (see ``mapof-gcs --help``)::

    mapof-gcs [--config gcs.yaml | --fleet F --connect tcp/10.0.0.1:7447 --key gcs.key ...] VERB
    VERB: status | start [--goal LAT LON ALT] | abort | hold | resume | land | rtl
          | goal LAT LON ALT | obstacles FILE | forget-peer ID
          | make-certs DIR --gcs ID --drones ID,ID

Every command prints who accepted, who refused (with the reason) and who did not answer, and
exits 0 only if every target accepted. A one-shot command first waits for the drones it
addresses (``--targets``, or ``expect`` / ``--expect``; else it listens ``discovery_s``): in the
documented topology the GCS listens and the drones reconnect to it (docs/gcs.md).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import enum
import logging
import math
import signal
import sys
import time
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, Self

import zenoh as zn
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from peers import keys
from peers.config import ZenohConfig
from peers.peer_table import PeerEntry, PeerTable
from peers.session import DropOldestInbox, close_session, link_summary, open_session
from peers.signing import CommandSigner, load_private_key
from peers.wire import (
    CommandAck,
    CommandVerb,
    GeoObstacle,
    MissionCommand,
    MissionEnd,
    MissionState,
    MissionWaypoint,
    ObstacleMap,
    UavState,
    UavStatus,
)

_log = logging.getLogger(__name__)


class GeoGoal(BaseModel):
    """A goal position for ``start`` / ``set_goal``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    lat_deg: float = Field(ge=-90.0, le=90.0, description="WGS-84 latitude, degrees.")
    lon_deg: float = Field(ge=-180.0, le=180.0, description="WGS-84 longitude, degrees.")
    alt_rel_m: float = Field(ge=0.0, le=1000.0, description="Altitude relative to home, m.")


class CommandOutcome(enum.StrEnum):
    """What happened to a command at one target."""

    ACCEPTED = "accepted"
    REFUSED = "refused"
    NO_ANSWER = "no_answer"


@dataclass(frozen=True, slots=True)
class CommandResult:
    """One target's answer to a command."""

    uav_id: str
    outcome: CommandOutcome
    reason: str
    state: MissionState | None
    ack: CommandAck | None

    @property
    def accepted(self) -> bool:
        """Whether this target accepted."""
        return self.outcome is CommandOutcome.ACCEPTED


#: Largest state / status payload the GCS decodes, bytes (checked before any copy).
MAX_STATE_BYTES = 4096
MAX_STATUS_BYTES = 65536


class GcsClient:
    """A GCS session: fleet states, presence, signed commands (async context manager).

    ``signer=None`` sends unsigned commands (only drones in insecure mode accept them).
    ``supervising`` (default) holds the GCS liveliness token the drones' GCS-loss failsafe keys
    on; one-shot tools pass ``False``.
    """

    def __init__(
        self,
        zenoh: ZenohConfig,
        *,
        fleet: str,
        gcs_id: str,
        signer: CommandSigner | None,
        wall_clock: Callable[[], float] = time.time,
        stale_after_s: float = 1.0,
        forget_after_s: float = 30.0,
        open_timeout_s: float = 30.0,
        close_timeout_s: float = 3.0,
        supervising: bool = True,
    ) -> None:
        self.fleet = keys.validate_id("fleet", fleet)
        self.gcs_id = keys.validate_id("gcs_id", gcs_id)
        self.supervising = supervising
        self.zenoh_config = zenoh
        self.signer = signer
        self._wall_clock = wall_clock
        self.peer_table = PeerTable(
            fleet, None, stale_after_s=stale_after_s, forget_after_s=forget_after_s
        )
        self._open_timeout_s = open_timeout_s
        self._close_timeout_s = close_timeout_s
        self._session: zn.Session | None = None
        self._declared: list[Any] = []
        self._task: asyncio.Task[None] | None = None
        self._inbox: DropOldestInbox[tuple[str, bytes, float]] | None = None
        self.alive_uavs: set[str] = set()
        """Drones whose liveliness token is currently present."""
        self._alive_changed: asyncio.Event | None = None
        self.counters: dict[str, int] = {
            "state_invalid": 0, "state_oversized": 0, "ack_invalid": 0, "ack_valid": 0,
            "status_valid": 0, "status_invalid": 0, "status_oversized": 0,
        }
        self.statuses: dict[str, UavStatus] = {}
        """The latest display-only status of each drone."""
        self.status_received_at_s: dict[str, float] = {}
        """Monotonic time each drone's latest status arrived, s."""
        self._alarmed: set[str] = set()

    @property
    def session(self) -> zn.Session:
        """The open session (raises if not open)."""
        if self._session is None:
            raise RuntimeError("GcsClient is not open")
        return self._session

    async def __aenter__(self) -> Self:
        loop = asyncio.get_running_loop()
        inbox: DropOldestInbox[tuple[str, bytes, float]] = DropOldestInbox(
            loop, 1024, name="gcs-state"
        )
        self._inbox = inbox
        self._alive_changed = asyncio.Event()
        self._session = session = await open_session(
            self.zenoh_config.to_zenoh_config(), timeout_s=self._open_timeout_s
        )

        def on_state(sample: zn.Sample) -> None:  # Zenoh thread
            if len(sample.payload) > MAX_STATE_BYTES:  # before any copy or decoding
                self.counters["state_oversized"] += 1
                return
            inbox.push((str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))

        def on_status(sample: zn.Sample) -> None:  # Zenoh thread; <= 2 Hz per drone
            if len(sample.payload) > MAX_STATUS_BYTES:
                self.counters["status_oversized"] += 1
                return
            item = (str(sample.key_expr), sample.payload.to_bytes())
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self.handle_status, *item)

        def on_alive(sample: zn.Sample) -> None:  # Zenoh thread
            item = (str(sample.key_expr), sample.kind == zn.SampleKind.PUT)
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._on_alive, *item)

        try:
            self._declared = [
                session.declare_subscriber(keys.all_uav_states(self.fleet), on_state),
                session.declare_subscriber(keys.all_uav_statuses(self.fleet), on_status),
                session.liveliness().declare_subscriber(
                    keys.all_uavs_alive(self.fleet), on_alive, history=True
                ),
            ]
            if self.supervising:
                self._declared.append(
                    session.liveliness().declare_token(keys.gcs_alive(self.fleet, self.gcs_id))
                )
        except BaseException:
            await close_session(session, timeout_s=self._close_timeout_s)
            raise
        self._task = asyncio.create_task(self._consume(), name="gcs-states")
        _log.info("GCS %s/%s open: %s", self.fleet, self.gcs_id, link_summary(session))
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        session, self._session = self._session, None
        if session is not None:
            for declared in reversed(self._declared):
                with contextlib.suppress(Exception):
                    declared.undeclare()
            self._declared = []
            await close_session(session, timeout_s=self._close_timeout_s)

    def _on_alive(self, key: str, present: bool) -> None:
        parsed = keys.parse_alive(self.fleet, key)
        if parsed is None or parsed.kind != "uav":
            return
        if present:
            self.alive_uavs.add(parsed.id)
            self.peer_table.mark_alive(parsed.id)
        else:
            self.alive_uavs.discard(parsed.id)
            self.peer_table.mark_lost(parsed.id, time.monotonic())
        if self._alive_changed is not None:
            self._alive_changed.set()

    async def wait_for_drones(
        self, expected: Iterable[str], timeout_s: float, *, with_state: bool = False
    ) -> set[str]:
        """Wait until every ``expected`` drone holds its liveliness token; the missing ones.

        Returns as soon as all are present (an empty set), or after ``timeout_s`` with the ids
        still missing. With ``with_state`` a drone counts only once its state was received too
        (what ``status`` shows). A one-shot GCS that listens needs this: the drones connect to
        it, each after its own reconnect period.
        """
        wanted = set(expected)
        deadline = time.monotonic() + timeout_s

        def missing() -> set[str]:
            known = {e.uav_id for e in self.entries()} if with_state else wanted
            return {u for u in wanted if u not in self.alive_uavs or u not in known}

        while missing() and (left_s := deadline - time.monotonic()) > 0:
            event = self._alive_changed
            if event is None:
                raise RuntimeError("GcsClient is not open")
            event.clear()
            # States arrive at the control rate; re-check at least every 50 ms for them.
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(event.wait(), min(left_s, 0.05 if with_state else 1.0))
        return missing()

    async def _consume(self) -> None:
        assert self._inbox is not None
        while True:
            for key, payload, received_at_s in await self._inbox.get_batch():
                self.handle_state(key, payload, received_at_s)

    def handle_state(self, key: str, payload: bytes, received_at_s: float) -> bool:
        """Decode one state sample into the peer table; ``False`` (counted) if dropped."""
        try:
            state = UavState.model_validate_json(payload)
        except Exception as exc:  # ValidationError, or anything a hostile payload triggers
            self.counters["state_invalid"] += 1
            _log.debug("invalid state on %s: %s", key, exc)
            uav_id = keys.parse_uav_key(self.fleet, key, "state")
            if uav_id is not None:  # shown as UNPARSABLE, kept at its last position
                self.peer_table.mark_unparsable(uav_id, received_at_s)
            return False
        if keys.parse_uav_key(self.fleet, key, "state") != state.uav_id:
            self.counters["state_invalid"] += 1
            _log.debug("state of %r on %s dropped", state.uav_id, key)
            return False
        return self.peer_table.update(state, received_at_s)

    def handle_status(self, key: str, payload: bytes) -> bool:
        """Decode one status sample (loop thread); ``False`` (counted) if dropped."""
        try:
            status = UavStatus.model_validate_json(payload)
        except Exception as exc:  # ValidationError, or anything a hostile payload triggers
            self.counters["status_invalid"] += 1
            _log.debug("invalid status on %s: %s", key, exc)
            return False
        if keys.parse_uav_key(self.fleet, key, "status") != status.uav_id:
            self.counters["status_invalid"] += 1
            return False
        self.counters["status_valid"] += 1
        self.statuses[status.uav_id] = status
        self.status_received_at_s[status.uav_id] = time.monotonic()
        return True

    def orphan_alarms(self) -> list[str]:
        """One alarm line per airborne orphan (a drone whose service went silent in the air).

        Each new orphan is also logged once as an error.
        """
        alarms = []
        orphans = set()
        for entry in self.entries():
            if not entry.orphan:
                continue
            orphans.add(entry.uav_id)
            alarm = (
                f"ALARM: {entry.uav_id} is an airborne orphan: last state "
                f"{entry.state.state.value} {entry.age_s:.0f} s ago "
                f"({'token lost' if entry.lost else 'silent'}); the drones keep avoiding it "
                f"(mapof-gcs forget-peer {entry.uav_id} once it is down)"
            )
            alarms.append(alarm)
            if entry.uav_id not in self._alarmed:
                _log.error("%s", alarm)
        self._alarmed = orphans
        return alarms

    # ------------------------------------------------------------------ reading

    async def states(self) -> list[UavState]:
        """Snapshot of the latest state of every known drone, sorted by id."""
        return [entry.state for entry in self.peer_table.entries(time.monotonic())]

    def status_ages_s(self) -> dict[str, float]:
        """How old each drone's latest status is now, s."""
        now = time.monotonic()
        return {uav_id: now - at for uav_id, at in self.status_received_at_s.items()}

    def entries(self) -> list[PeerEntry]:
        """Snapshot of the peer table (with ages and staleness) now."""
        return self.peer_table.entries(time.monotonic())

    async def alive_snapshot(self, timeout_s: float = 1.0) -> set[str]:
        """Ids of drones holding a liveliness token, queried now (not just the subscription)."""
        session = self.session

        def query() -> set[str]:
            found = set()
            pattern = keys.all_uavs_alive(self.fleet)
            for reply in session.liveliness().get(pattern, timeout=timeout_s):
                if reply.ok is not None:
                    parsed = keys.parse_alive(self.fleet, str(reply.ok.key_expr))
                    if parsed is not None and parsed.kind == "uav":
                        found.add(parsed.id)
            return found

        found = await asyncio.wait_for(asyncio.to_thread(query), timeout_s + 2.0)
        self.alive_uavs |= found
        return found

    # ------------------------------------------------------------------ commands

    def build_command(
        self,
        verb: CommandVerb,
        targets: Literal["all"] | Sequence[str],
        *,
        goal: GeoGoal | None = None,
        obstacles: Sequence[GeoObstacle] | None = None,
        peer_id: str | None = None,
        mission: MissionArguments | None = None,
    ) -> MissionCommand:
        """A new command (unique id, next counter, signed when a signer is set)."""
        target_list: Literal["all"] | list[str] = (
            "all" if targets == "all" else [keys.validate_uav_id(t, "targets") for t in targets]
        )
        counter = (
            self.signer.next_counter() if self.signer is not None else time.time_ns() // 1000
        )
        command = MissionCommand(
            command_id=uuid.uuid4().hex,
            fleet=self.fleet,
            issued_at_s=self._wall_clock(),
            # The drones check it against the key's identity (its fingerprint).
            issuer=self.signer.fingerprint if self.signer is not None else self.gcs_id,
            counter=counter,
            targets=target_list,
            verb=verb,
            goal_lat_deg=goal.lat_deg if goal else None,
            goal_lon_deg=goal.lon_deg if goal else None,
            goal_alt_rel_m=goal.alt_rel_m if goal else None,
            obstacles=list(obstacles) if obstacles is not None else None,
            peer_id=peer_id,
            waypoints=list(mission.waypoints) if mission is not None else None,
            mission_end=mission.mission_end if mission is not None else None,
            takeoff_alt_rel_m=mission.takeoff_alt_rel_m if mission is not None else None,
        )
        return self.signer.sign(command) if self.signer is not None else command

    async def send(
        self,
        verb: CommandVerb,
        targets: Literal["all"] | Sequence[str],
        *,
        goal: GeoGoal | None = None,
        obstacles: Sequence[GeoObstacle] | None = None,
        peer_id: str | None = None,
        mission: MissionArguments | None = None,
        timeout_s: float = 3.0,
        expected: Iterable[str] = (),
    ) -> list[CommandResult]:
        """Build, sign and send a command; one result per target (sorted by id).

        ``expected``: drones that must answer a command to ``"all"`` (reported as no answer
        when they do not), besides those alive now.
        """
        command = self.build_command(
            verb, targets, goal=goal, obstacles=obstacles, peer_id=peer_id, mission=mission
        )
        results = await self.send_command(command, timeout_s=timeout_s, expected=expected)
        if verb is CommandVerb.FORGET_PEER and peer_id is not None and any(
            result.accepted for result in results
        ):
            self.peer_table.forget(peer_id)  # the alarm ends here too
        if verb is CommandVerb.SET_OBSTACLES and obstacles is not None and any(
            result.accepted for result in results
        ):
            obstacle_map = ObstacleMap(
                fleet=self.fleet,
                issuer=self.gcs_id,
                command_id=command.command_id,
                obstacles=list(obstacles),
            )
            self.session.put(keys.obstacles(self.fleet), obstacle_map.model_dump_json().encode())
        return results

    async def send_command(
        self, command: MissionCommand, *, timeout_s: float = 3.0, expected: Iterable[str] = ()
    ) -> list[CommandResult]:
        """Send a prepared command and collect the acks.

        Targets ``"all"``: one query to every command queryable; the expected answerers are the
        drones alive now (liveliness snapshot), the ``expected`` ones and every drone that
        answers.
        """
        payload = command.model_dump_json().encode()
        if command.targets == "all":
            answerers = await self.alive_snapshot(timeout_s=min(1.0, timeout_s)) | set(expected)
            replies = await self.query(keys.all_uav_cmds(self.fleet), payload, timeout_s)
        else:
            answerers = set(command.targets)
            per_target = await asyncio.gather(
                *(
                    self.query(keys.uav_cmd(self.fleet, uav_id), payload, timeout_s)
                    for uav_id in command.targets
                )
            )
            replies = [reply for answers in per_target for reply in answers]
        acks: dict[str, CommandAck] = {}
        for key, data in replies:
            ack = self.parse_ack(key, data, command.command_id)
            if ack is not None:
                acks[ack.uav_id] = ack
        results = []
        for uav_id in sorted(answerers | set(acks)):
            found = acks.get(uav_id)
            if found is None:
                results.append(
                    CommandResult(uav_id, CommandOutcome.NO_ANSWER, "no answer", None, None)
                )
            else:
                outcome = CommandOutcome.ACCEPTED if found.accepted else CommandOutcome.REFUSED
                results.append(CommandResult(uav_id, outcome, found.reason, found.state, found))
        return results

    def parse_ack(self, key: str, data: bytes, command_id: str) -> CommandAck | None:
        """Decode one reply; ``None`` (counted, logged) unless it is a matching CommandAck."""
        uav_id = keys.parse_uav_key(self.fleet, key, "cmd")
        try:
            ack = CommandAck.model_validate_json(data)
        except Exception:
            self.counters["ack_invalid"] += 1
            _log.warning("invalid ack on %s", key)
            return None
        if uav_id is None or ack.uav_id != uav_id or ack.command_id not in (command_id, ""):
            self.counters["ack_invalid"] += 1
            _log.warning("ack on %s does not match (uav %s, id %s)", key, ack.uav_id,
                         ack.command_id)
            return None
        self.counters["ack_valid"] += 1
        return ack

    async def query(
        self, key: str, payload: bytes, timeout_s: float
    ) -> list[tuple[str, bytes]]:
        """One Zenoh query; the (key, payload) of every OK reply, once the query is finalised.

        Non-blocking: Zenoh calls back on its threads, which only hand the copied bytes to the
        loop; the query's drop (end) resolves the future.
        """
        loop = asyncio.get_running_loop()
        replies: list[tuple[str, bytes]] = []
        done: asyncio.Future[None] = loop.create_future()

        def collect(item: tuple[str, bytes] | None, error: bytes | None) -> None:
            if item is not None:
                replies.append(item)
            elif error is not None:
                _log.warning("error reply on %s: %r", key, error[:200])

        def on_reply(reply: zn.Reply) -> None:  # Zenoh thread
            ok = reply.ok
            args: tuple[tuple[str, bytes] | None, bytes | None]
            if ok is not None:
                args = ((str(ok.key_expr), ok.payload.to_bytes()), None)
            else:
                err = reply.err
                args = (None, err.payload.to_bytes() if err is not None else b"")
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(collect, *args)

        def finish() -> None:
            if not done.done():
                done.set_result(None)

        def on_done() -> None:  # Zenoh thread, after the last reply
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(finish)

        self.session.get(
            key,
            zn.handlers.Callback(on_reply, on_done),
            payload=payload,
            encoding=zn.Encoding.APPLICATION_JSON,
            timeout=timeout_s,
            target=zn.QueryTarget.ALL,
            consolidation=zn.ConsolidationMode.NONE,
            congestion_control=zn.CongestionControl.BLOCK,
            priority=zn.Priority.INTERACTIVE_HIGH,
        )
        try:
            await asyncio.wait_for(done, timeout_s + 5.0)
        except TimeoutError:
            _log.error("query on %s was not finalised within %.1f s", key, timeout_s + 5.0)
        return replies


# ---------------------------------------------------------------------- command line


class GcsOrigin(BaseModel):
    """The fleet's mission origin (the drones' ``origin``): the map's local frame."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    lat_deg: float = Field(ge=-90.0, le=90.0, allow_inf_nan=False, description="Latitude, deg.")
    lon_deg: float = Field(ge=-180.0, le=180.0, allow_inf_nan=False,
                           description="Longitude, degrees.")
    alt_amsl_m: float = Field(default=0.0, allow_inf_nan=False,
                              description="Altitude above mean sea level, m.")


class GcsSettings(BaseModel):
    """The ``mapof-gcs --config`` file (YAML or JSON)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    fleet: str = Field(default="default", description="Fleet namespace.")
    gcs_id: str = Field(default="gcs", description="This GCS's id (its liveliness token).")
    zenoh: ZenohConfig = Field(default_factory=ZenohConfig, description="Session settings.")
    signing_key_path: Path | None = Field(
        default=None, description="PEM Ed25519 private key that signs commands."
    )
    counter_path: Path | None = Field(
        default=None, description="File persisting this key's command counter."
    )
    insecure: bool = Field(default=False, description="Send unsigned commands (bench only).")
    expect: list[str] = Field(
        default_factory=list,
        description="Drone ids this GCS expects. A one-shot command waits until each holds its "
        "liveliness token (at most expect_timeout_s) and reports a missing one as not answering.",
    )
    expect_timeout_s: float = Field(
        default=5.0,
        ge=0.0,
        le=120.0,
        description="Longest wait for the expected drones (or the --targets), s.",
    )
    discovery_s: float = Field(
        default=1.5,
        ge=0.0,
        le=60.0,
        description="Without expect or --targets: how long a one-shot command listens for drones "
        "before it sends, s. Keep it above the drones' zenoh.reconnect_period_max_ms.",
    )

    origin: GcsOrigin | None = Field(
        default=None,
        description="The fleet's origin (the drones' origin) for the web map; each drone's "
        "reported origin is checked against it. Unset: the first drone's is adopted.",
    )
    tile_url_template: str | None = Field(
        default=None, max_length=500, pattern=r"^https?://[^\s\"'<>]+$",
        description="Optional map tile layer under the web map, e.g. "
        "http://127.0.0.1:8080/{z}/{x}/{y}.png (a tile server the operator runs); off by default.",
    )

    @field_validator("expect")
    @classmethod
    def _check_expect(cls, value: list[str]) -> list[str]:
        return [keys.validate_uav_id(uav_id, "expect") for uav_id in value]


_VERBS: dict[str, CommandVerb] = {
    "start": CommandVerb.START,
    "abort": CommandVerb.ABORT,
    "hold": CommandVerb.HOLD,
    "resume": CommandVerb.RESUME,
    "land": CommandVerb.LAND,
    "rtl": CommandVerb.RTL,
    "goal": CommandVerb.SET_GOAL,
    "obstacles": CommandVerb.SET_OBSTACLES,
    "forget-peer": CommandVerb.FORGET_PEER,
    "mission": CommandVerb.MISSION,
}


@dataclass(frozen=True)
class MissionArguments:
    """What a ``mission`` command carries besides the exclusion zones (``obstacles``)."""

    waypoints: Sequence[MissionWaypoint]
    mission_end: MissionEnd
    takeoff_alt_rel_m: float | None = None


def build_parser() -> argparse.ArgumentParser:
    """The ``mapof-gcs`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="mapof-gcs", description="Ground station for a mapof-service fleet (Zenoh)."
    )
    parser.add_argument("--config", type=Path, help="YAML/JSON GcsSettings file")
    parser.add_argument("--fleet", help="fleet namespace (overrides the config)")
    parser.add_argument("--gcs-id", help="this GCS's id (overrides the config)")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint to connect to, e.g. tcp/10.0.0.1:7447 (repeatable)")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint to listen on (repeatable)")
    parser.add_argument("--mode", choices=["peer", "client"], help="Zenoh mode")
    parser.add_argument("--key", type=Path, help="PEM Ed25519 private key that signs commands")
    parser.add_argument("--counter-file", type=Path, help="file persisting the command counter")
    parser.add_argument("--insecure", action="store_true",
                        help="send UNSIGNED commands (drones in insecure bench mode only)")
    parser.add_argument("--insecure-transport", action="store_true",
                        help="allow plain tcp/udp to other hosts (bench networks only)")
    parser.add_argument("--targets", default="all",
                        help='comma-separated drone ids, or "all" (default)')
    parser.add_argument("--timeout-s", type=float, default=3.0,
                        help="how long to wait for acks, s (default 3)")
    parser.add_argument("--expect", metavar="IDS",
                        help="comma-separated drone ids to wait for before sending "
                             "(overrides the config's expect)")
    parser.add_argument("--expect-timeout-s", type=float, metavar="S",
                        help="longest wait for the expected drones, s (default 5)")
    parser.add_argument("--discovery-s", type=float, metavar="S",
                        help="without --expect/--targets: listen this long for drones before "
                             "sending, s (default 1.5)")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    status = sub.add_parser("status", help="live table of the fleet (refreshes in place)")
    status.add_argument("--once", action="store_true", help="print one table and exit")
    status.add_argument("--wait-s", type=float, default=None,
                        help="with --once and nothing to expect: how long to listen first, s "
                             "(default: the discovery time)")
    status.add_argument("--period-s", type=float, default=0.5, help="refresh period, s")
    start = sub.add_parser("start", help="start the mission")
    start.add_argument("--goal", nargs=3, type=float, metavar=("LAT", "LON", "ALT_REL"),
                       help="goal (degrees, degrees, metres above home)")
    for name in ("abort", "hold", "resume", "land", "rtl"):
        sub.add_parser(name, help=f"send {name}")
    goal = sub.add_parser("goal", help="set a new goal")
    goal.add_argument("lat_deg", type=float)
    goal.add_argument("lon_deg", type=float)
    goal.add_argument("alt_rel_m", type=float)
    obstacles = sub.add_parser("obstacles", help="set the static obstacles from a YAML/JSON file")
    obstacles.add_argument("file", type=Path,
                           help="list of {lat_deg, lon_deg, radius_m} (or {obstacles: [...]})")
    mission = sub.add_parser(
        "mission", help="send a mission (waypoints) from a YAML or QGroundControl .plan file"
    )
    mission.add_argument("file", type=Path, help="mission YAML, or a QGC .plan (JSON)")
    mission.add_argument("--check", action="store_true",
                         help="only validate the file (exit 0, or 2 listing each fault)")
    forget = sub.add_parser(
        "forget-peer",
        help="tell every drone to stop avoiding an orphan (a drone known to be on the ground)",
    )
    forget.add_argument("peer_id", help="the orphan drone's id")
    web_parser = sub.add_parser(
        "web", help="live fleet map in a browser (the gcs extra: pip install 'mapof-service[gcs]')"
    )
    web_parser.add_argument("--host", default="127.0.0.1",
                            help="address to serve on (default 127.0.0.1; others need "
                                 "--allow-remote and TLS)")
    web_parser.add_argument("--port", type=int, default=8765,
                            help="TCP port (default 8765; 0 picks a free one)")
    web_parser.add_argument("--allow-remote", action="store_true",
                            help="allow a non-loopback --host (requires --tls-cert/--tls-key)")
    web_parser.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                            help="another Host name the browser uses (repeatable)")
    web_parser.add_argument("--tls-cert", type=Path, help="PEM certificate (make-certs' gcs.pem)")
    web_parser.add_argument("--tls-key", type=Path, help="PEM key (make-certs' gcs.key)")
    web_parser.add_argument("--origin", nargs=3, type=float, metavar=("LAT", "LON", "ALT_AMSL"),
                            help="the fleet origin (overrides the config's origin)")
    web_parser.add_argument("--tiles", metavar="URL_TEMPLATE",
                            help="tile layer, e.g. http://127.0.0.1:8080/{z}/{x}/{y}.png")
    certs = sub.add_parser("make-certs", help="generate a fleet CA, certificates and keys")
    from peers import certs as certs_module

    certs_module.configure(certs)
    return parser


def _load_settings(args: argparse.Namespace) -> GcsSettings:
    data: dict[str, Any] = {}
    if args.config is not None:
        from mapof_service.validation import read_yaml_mapping

        data = read_yaml_mapping(args.config)  # InputFileError (a ValueError) names the file
    if args.fleet:
        data["fleet"] = args.fleet
    if args.gcs_id:
        data["gcs_id"] = args.gcs_id
    zenoh_data = dict(data.get("zenoh") or {})
    if args.connect:
        zenoh_data["connect_endpoints"] = args.connect
        # A one-shot tool must fail loudly rather than report an empty fleet.
        zenoh_data.setdefault("exit_on_failure", True)
        zenoh_data.setdefault("connect_timeout_ms", 3000)
    if args.listen:
        zenoh_data["listen_endpoints"] = args.listen
    if args.mode:
        zenoh_data["mode"] = args.mode
    if args.insecure_transport:
        zenoh_data["insecure"] = True
    data["zenoh"] = zenoh_data
    if args.key:
        data["signing_key_path"] = args.key
    if args.counter_file:
        data["counter_path"] = args.counter_file
    if args.insecure:
        data["insecure"] = True
    if args.expect is not None:
        data["expect"] = [uav_id for uav_id in args.expect.split(",") if uav_id]
    if args.expect_timeout_s is not None:
        data["expect_timeout_s"] = args.expect_timeout_s
    if args.discovery_s is not None:
        data["discovery_s"] = args.discovery_s
    if getattr(args, "origin", None):
        data["origin"] = dict(zip(("lat_deg", "lon_deg", "alt_amsl_m"), args.origin, strict=True))
    if getattr(args, "tiles", None):
        data["tile_url_template"] = args.tiles
    return GcsSettings.model_validate(data)


def _make_client(
    settings: GcsSettings, *, needs_signer: bool, supervising: bool = False
) -> GcsClient:
    signer = None
    if not needs_signer:
        pass
    elif settings.insecure:
        _log.warning("--insecure: sending UNSIGNED commands")
    else:
        if settings.signing_key_path is None:
            raise ValueError("signing_key_path (--key) is required unless --insecure")
        counter_path = settings.counter_path or settings.signing_key_path.with_suffix(".counter")
        signer = CommandSigner(load_private_key(settings.signing_key_path),
                               counter_path=counter_path)
    return GcsClient(
        settings.zenoh, fleet=settings.fleet, gcs_id=settings.gcs_id, signer=signer,
        supervising=supervising,
    )


def _load_obstacles(path: Path) -> list[GeoObstacle]:
    from mapof_service.validation import read_yaml_document

    loaded = read_yaml_document(path)  # InputFileError (a ValueError) names the file
    if isinstance(loaded, dict) and "obstacles" in loaded:
        loaded = loaded["obstacles"]
    if not isinstance(loaded, list):
        raise ValueError(f"obstacles file {str(path)!r}: expected a list of obstacles")
    out = []
    for index, item in enumerate(loaded):
        try:
            out.append(GeoObstacle.model_validate(item))
        except ValidationError as exc:
            raise ValueError(f"obstacles file {str(path)!r}, item {index}: {exc}") from exc
    return out


def nearest_neighbour_m(entries: Sequence[PeerEntry]) -> dict[str, float]:
    """Distance from each drone to its nearest other drone, m (3-D, WGS-84 via pymap3d)."""
    import pymap3d

    out: dict[str, float] = {}
    for entry in entries:
        best = math.inf
        for other in entries:
            if other is entry:
                continue
            east, north, up = pymap3d.geodetic2enu(
                other.state.lat_deg, other.state.lon_deg, other.state.alt_amsl_m,
                entry.state.lat_deg, entry.state.lon_deg, entry.state.alt_amsl_m,
            )
            best = min(best, math.sqrt(east * east + north * north + up * up))
        out[entry.uav_id] = best
    return out


#: Bus counters shown per drone by ``mapof-gcs status`` (the rest are in the health file).
_SHOWN_COUNTERS = (
    ("state_received", "rx"), ("table_accepted", "ok"), ("state_invalid", "invalid"),
    ("state_oversized", "oversized"), ("state_key_mismatch", "key_mismatch"),
    ("table_boot_unproven", "boot_unproven"), ("state_queue_dropped", "queue_dropped"),
    ("cmd_received", "cmd_rx"), ("cmd_accepted", "cmd_ok"), ("cmd_rejected", "cmd_rejected"),
)


def format_counters(statuses: dict[str, UavStatus]) -> list[str]:
    """One line of bus counters (received, accepted, each refusal) per drone with a status."""
    lines = []
    for uav_id in sorted(statuses):
        status = statuses[uav_id]
        shown = " ".join(
            f"{label}={status.counters[name]}"
            for name, label in _SHOWN_COUNTERS
            if status.counters.get(name) or name in ("state_received", "table_accepted")
        )
        refusals = sum(
            value for name, value in status.counters.items() if name.startswith("cmd_rejected_")
        )
        lines.append(f"{uav_id:<12}bus {shown}" + (f" (cmd refusals {refusals})" if refusals
                                                     else ""))
        lines += [f"{uav_id:<12}alert: {alert}" for alert in status.alerts]
    return lines


def _status_columns(status: UavStatus | None, age_s: float | None) -> str:
    """The status key's columns of one row: rx, ok, refused, peer_age_s, status_age_s."""
    if status is None:
        return f"{'-':>8}{'-':>8}{'-':>8}{'-':>11}{'-':>13}"
    counters = status.counters
    refused = sum(v for name, v in counters.items() if name.startswith("cmd_rejected_"))
    peer_age = f"{max(status.peer_ages_s.values()):.2f}" if status.peer_ages_s else "-"
    return (
        f"{counters.get('state_received', 0):>8}{counters.get('table_accepted', 0):>8}"
        f"{refused:>8}{peer_age:>11}{(f'{age_s:.2f}' if age_s is not None else '-'):>13}"
    )


def format_status(
    entries: Sequence[PeerEntry],
    alive: set[str],
    statuses: dict[str, UavStatus] | None = None,
    alarms: Sequence[str] = (),
    status_ages_s: dict[str, float] | None = None,
) -> str:
    """The status table as text (then the alarms and each drone's bus counters).

    From the status key: ``rx`` / ``ok`` (peer states received / accepted by the drone),
    ``refused`` (commands it refused, every reason), ``peer_age_s`` (the oldest peer state it
    holds), ``status_age_s`` (how old its last status is here); after the link, a mission's
    progress ``mission k/n``.
    """
    nearest = nearest_neighbour_m(entries)
    statuses = statuses or {}
    ages = status_ages_s or {}
    header = (
        f"{'id':<12}{'state':<12}{'lat_deg':>12}{'lon_deg':>12}{'alt_rel_m':>10}"
        f"{'age_s':>8}{'batt_%':>8}{'nearest_m':>11}{'rx':>8}{'ok':>8}{'refused':>8}"
        f"{'peer_age_s':>11}{'status_age_s':>13}  link"
    )
    lines = [header]
    for entry in entries:
        state = entry.state
        battery = f"{state.battery_percent:.0f}" if state.battery_percent is not None else "-"
        near = nearest[entry.uav_id]
        link = "lost" if entry.lost else ("stale" if entry.stale else "ok")
        if entry.uav_id not in alive and not entry.lost:
            link += " (no token)"
        if entry.orphan:
            link += " ORPHAN"
        if entry.unparsable:
            link += " UNPARSABLE"
        status = statuses.get(entry.uav_id)
        if status is not None and status.mission_count:
            link += f" mission {status.mission_reached or 0}/{status.mission_count}"
        lines.append(
            f"{entry.uav_id:<12}{state.state.value:<12}{state.lat_deg:>12.6f}"
            f"{state.lon_deg:>12.6f}{state.alt_rel_m:>10.1f}{entry.age_s:>8.2f}{battery:>8}"
            f"{(f'{near:.1f}' if math.isfinite(near) else '-'):>11}"
            f"{_status_columns(statuses.get(entry.uav_id), ages.get(entry.uav_id))}  {link}"
        )
    known = {entry.uav_id for entry in entries}
    for uav_id in sorted(alive - known):
        lines.append(f"{uav_id:<12}{'(alive, no state yet)'}")
    if len(lines) == 1:
        lines.append("(no drones seen)")
    lines += list(alarms)
    lines += format_counters(statuses or {})
    return "\n".join(lines)


def format_results(verb: str, results: Sequence[CommandResult]) -> str:
    """Who accepted, who refused (with reason), who did not answer."""
    if not results:
        return f"{verb}: no drone found to command"
    lines = []
    for result in results:
        state = f" [{result.state.value}]" if result.state is not None else ""
        reason = f": {result.reason}" if result.reason and not result.accepted else ""
        lines.append(f"{result.uav_id:<12}{result.outcome.value}{state}{reason}")
    accepted = sum(result.accepted for result in results)
    lines.append(f"{verb}: {accepted}/{len(results)} accepted")
    return "\n".join(lines)


async def wait_for_fleet(
    client: GcsClient,
    settings: GcsSettings,
    targets: Literal["all"] | Sequence[str],
    *,
    with_state: bool = False,
    discovery_s: float | None = None,
) -> set[str]:
    """Before a one-shot command: wait for the drones it addresses; the ids still missing.

    Explicit ``targets`` or the configured ``expect`` list: until each is present (liveliness
    token, and a state with ``with_state``), at most ``expect_timeout_s``. Neither: listen
    ``discovery_s`` (default the settings'), the time the drones need to (re)connect to a
    listening GCS.
    """
    expected = list(targets) if targets != "all" else settings.expect
    if expected:
        return await client.wait_for_drones(
            expected, settings.expect_timeout_s, with_state=with_state
        )
    await asyncio.sleep(settings.discovery_s if discovery_s is None else discovery_s)
    return set()


async def _run_status(
    client: GcsClient, settings: GcsSettings, args: argparse.Namespace
) -> int:
    if args.once:
        missing = await wait_for_fleet(
            client, settings, "all", with_state=True, discovery_s=args.wait_s
        )
        await client.alive_snapshot()
        print(format_status(client.entries(), client.alive_uavs, client.statuses,
                            client.orphan_alarms(), client.status_ages_s()), flush=True)
        if missing:
            print(f"not seen: {', '.join(sorted(missing))}", flush=True)
            return 1
        return 0
    while True:
        table = format_status(client.entries(), client.alive_uavs, client.statuses,
                              client.orphan_alarms(), client.status_ages_s())
        stamp = time.strftime("%H:%M:%S")
        sys.stdout.write(f"\x1b[H\x1b[2J{client.fleet} @ {stamp} (Ctrl-C to quit)\n{table}\n")
        sys.stdout.flush()
        await asyncio.sleep(args.period_s)


async def _run_async(args: argparse.Namespace, settings: GcsSettings) -> int:
    loop = asyncio.get_running_loop()
    main_task = asyncio.current_task()
    assert main_task is not None
    with contextlib.suppress(NotImplementedError, RuntimeError):
        loop.add_signal_handler(signal.SIGTERM, main_task.cancel)
    goal = None
    obstacles = None
    mission: MissionArguments | None = None
    if args.verb == "start" and args.goal:
        goal = GeoGoal(lat_deg=args.goal[0], lon_deg=args.goal[1], alt_rel_m=args.goal[2])
    elif args.verb == "goal":
        goal = GeoGoal(lat_deg=args.lat_deg, lon_deg=args.lon_deg, alt_rel_m=args.alt_rel_m)
    elif args.verb == "obstacles":
        obstacles = _load_obstacles(args.file)  # before connecting: bad files fail fast
    elif args.verb == "mission":
        plan = _load_mission(args.file)
        obstacles, mission = plan.obstacles, MissionArguments(
            plan.waypoints, plan.mission_end, plan.takeoff_alt_rel_m
        )
    targets: Literal["all"] | list[str] = (
        "all" if args.targets == "all" else [t for t in args.targets.split(",") if t]
    )
    if args.verb == "web":
        return await _run_web(args, settings)
    # Only a running `status` supervises: one-shot commands hold no GCS token, so they
    # neither arm nor trip the drones' GCS-loss failsafe.
    supervising = args.verb == "status" and not args.once
    async with _make_client(
        settings, needs_signer=args.verb != "status", supervising=supervising
    ) as client:
        if args.verb == "status":
            return await _run_status(client, settings, args)
        await wait_for_fleet(client, settings, targets)
        results = await client.send(
            _VERBS[args.verb],
            targets,
            goal=goal,
            obstacles=obstacles,
            peer_id=getattr(args, "peer_id", None),
            mission=mission,
            timeout_s=args.timeout_s,
            expected=settings.expect,
        )
        print(format_results(args.verb, results), flush=True)
        return 0 if results and all(result.accepted for result in results) else 1


async def _run_web(args: argparse.Namespace, settings: GcsSettings) -> int:
    try:
        from peers import web
    except ImportError as exc:  # aiohttp is in the gcs extra only
        raise ValueError(f"mapof-gcs web needs the gcs extra (pip install "
                         f"'mapof-service[gcs]'): {exc}") from exc
    ssl_context = web.load_tls(args.tls_cert, args.tls_key)
    web.check_bind(args.host, allow_remote=args.allow_remote, tls=ssl_context is not None)
    async with _make_client(settings, needs_signer=True, supervising=True) as client:
        web_map = web.WebMap(
            client, origin=settings.origin, host=args.host, port=args.port,
            allow_remote=args.allow_remote, ssl_context=ssl_context,
            allowed_hosts=tuple(args.allow_host), tile_url_template=settings.tile_url_template,
        )
        await web.serve(web_map)
    return 0


class MissionFileError(ValueError):
    """A mission file with faults (one line each: where and what)."""


def _load_mission(path: Path) -> Any:
    """The mission plan of ``path``; :class:`MissionFileError` listing every fault."""
    from mapof_service.mission.plan import load_mission_file

    plan = load_mission_file(path)
    if plan.faults:
        lines = "\n".join(f"  {fault}" for fault in plan.faults)
        raise MissionFileError(f"mission file {str(path)!r}: {len(plan.faults)} fault(s)\n{lines}")
    return plan


def check_mission_file(path: Path) -> int:
    """``mapof-gcs mission --check FILE``: 0 and a summary, or 2 and each fault."""
    try:
        plan = _load_mission(path)
    except ValueError as exc:
        print(f"mapof-gcs: error: {exc}", file=sys.stderr)
        return 2
    takeoff = (
        f", takeoff to {plan.takeoff_alt_rel_m:g} m" if plan.takeoff_alt_rel_m is not None else ""
    )
    print(f"{path}: {len(plan.waypoints)} waypoints{takeoff}, then {plan.mission_end.value}; "
          f"{len(plan.obstacles)} exclusion zones as obstacles", flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mapof-gcs``; returns the exit code (0 only if every target accepted)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    if args.verb == "make-certs":
        from peers import certs

        return certs.run(args)
    if args.verb == "mission" and args.check:
        return check_mission_file(args.file)  # offline: no settings, no session
    try:
        settings = _load_settings(args)
        return asyncio.run(_run_async(args, settings))
    except (ValueError, ValidationError) as exc:
        print(f"mapof-gcs: error: {exc}", file=sys.stderr)
        return 2
    except zn.ZError as exc:
        print(f"mapof-gcs: zenoh error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # SessionOpenError and friends
        print(f"mapof-gcs: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, asyncio.CancelledError):
        return 130


if __name__ == "__main__":
    sys.exit(main())
