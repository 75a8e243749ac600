"""``mapof-gcs web``: the live fleet map in a browser (aiohttp, the ``gcs`` extra).

The server process is the ground station: it holds the :class:`~peers.gcs.GcsClient` (the
supervising GCS token and the signing key); the browser only sees local metres and sends
command *requests* over the websocket, which the server signs and sends. The signing key never
reaches the browser, and a browser disconnecting changes nothing for the drones.

Security (docs/security.md): a per-run random token in the printed URL (then a SameSite=Strict
cookie) on every request and the websocket; ``Host`` checked against the served names on every
request (DNS rebinding) and ``Origin`` on the websocket handshake and any request that carries
one (cross-site websocket hijacking); loopback only unless ``--allow-remote`` with TLS.

Push: a 10 Hz tick marks every client's latest-value slot dirty; each client's sender task
builds the newest frame when it is free to send. A slow or absent browser therefore only drops
frames (counted per client), it never queues them or slows the bus.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import json
import logging
import math
import secrets
import ssl
import time
from collections import deque
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from aiohttp import WSMsgType, web
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from mapof_service.core.frames import LocalFrame
from peers import keys
from peers.gcs import CommandResult, GcsClient, GcsOrigin, GeoGoal
from peers.wire import CommandVerb, GeoObstacle, ObstacleMap, UavStatus

_log = logging.getLogger(__name__)

#: Frames pushed to each browser per second (each carries every drone: <= 10 Hz per drone).
PUSH_RATE_HZ = 10.0
#: Largest websocket message the server reads from a browser, bytes.
MAX_WS_MESSAGE_BYTES = 64 * 1024
#: An origin farther than this from the map's (horizontally or vertically) is a mismatch, m.
ORIGIN_TOLERANCE_M = 1.0
#: Longest a command waits for its acks, s.
COMMAND_TIMEOUT_S = 3.0
#: Log lines kept for the page (acks, refusals, alerts).
LOG_LENGTH = 200
#: Longest one websocket send may take before the client is dropped, s.
SEND_TIMEOUT_S = 5.0

_STATIC = "web_static"
_CONTENT_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css"}


class LocalGoal(BaseModel):
    """A goal clicked on the map: local metres of the map's origin and an altitude."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    x_m: float = Field(allow_inf_nan=False, ge=-1e5, le=1e5, description="East, m.")
    y_m: float = Field(allow_inf_nan=False, ge=-1e5, le=1e5, description="North, m.")
    alt_rel_m: float = Field(ge=0.0, le=1000.0, description="Altitude above home, m.")


class LocalObstacle(BaseModel):
    """A static obstacle drawn in local metres."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    x_m: float = Field(allow_inf_nan=False, ge=-1e5, le=1e5, description="East, m.")
    y_m: float = Field(allow_inf_nan=False, ge=-1e5, le=1e5, description="North, m.")
    radius_m: float = Field(gt=0.0, le=10_000.0, description="Radius, m.")


class PageCommand(BaseModel):
    """A command request from the page (the server signs and sends it)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    type: Literal["command"] = Field(description="Message type.")
    request_id: int = Field(ge=0, description="The page's id, echoed in the result.")
    verb: Literal["start", "hold", "resume", "land", "rtl", "abort", "goal", "obstacles"] = Field(
        description="What to send."
    )
    targets: Literal["all"] | list[str] = Field(description='"all" or drone ids.')
    goal: LocalGoal | None = Field(default=None, description="For goal (required) and start.")
    obstacles: list[LocalObstacle] | None = Field(
        default=None, max_length=256, description="For obstacles (replaces the set)."
    )
    confirmed: bool = Field(default=False, description="The operator confirmed (start, land).")


_PAGE_VERBS = {
    "start": CommandVerb.START, "hold": CommandVerb.HOLD, "resume": CommandVerb.RESUME,
    "land": CommandVerb.LAND, "rtl": CommandVerb.RTL, "abort": CommandVerb.ABORT,
    "goal": CommandVerb.SET_GOAL, "obstacles": CommandVerb.SET_OBSTACLES,
}
#: Verbs the page must confirm (the server refuses them unconfirmed).
CONFIRMED_VERBS = frozenset({"start", "land"})


@dataclass(eq=False)
class _Client:
    """One browser: its websocket, latest-value slot and counters."""

    ws: web.WebSocketResponse
    dirty: asyncio.Event = field(default_factory=asyncio.Event)
    log_cursor: int = 0
    sent: int = 0
    dropped: int = 0


def is_loopback_host(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) is loopback."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_bind(host: str, *, allow_remote: bool, tls: bool) -> None:
    """Refuse a non-loopback ``host`` unless ``allow_remote`` and TLS (ValueError naming it)."""
    if is_loopback_host(host):
        return
    if not allow_remote:
        raise ValueError(
            f"web host {host!r} is not loopback: pass --allow-remote (with --tls-cert "
            "and --tls-key) to serve the map off this machine"
        )
    if not tls:
        raise ValueError(f"web host {host!r} is not loopback: TLS is required "
                         "(--tls-cert/--tls-key, e.g. make-certs' gcs.pem/gcs.key)")


class WebMap:
    """The web view's server: state bridge, command relay and the checks on every request."""

    def __init__(
        self,
        client: GcsClient,
        *,
        origin: GcsOrigin | None,
        host: str = "127.0.0.1",
        port: int = 0,
        allow_remote: bool = False,
        ssl_context: ssl.SSLContext | None = None,
        allowed_hosts: tuple[str, ...] = (),
        tile_url_template: str | None = None,
        token: str | None = None,
    ) -> None:
        check_bind(host, allow_remote=allow_remote, tls=ssl_context is not None)
        self.client = client
        self.host = host
        self.port = port
        self.ssl_context = ssl_context
        self.token = token or secrets.token_urlsafe(24)
        self.tile_url_template = tile_url_template
        self._extra_hosts = allowed_hosts
        self.origin = origin
        self.frame = self._frame(origin) if origin is not None else None
        self.origin_source = "settings" if origin is not None else None
        self._clients: set[_Client] = set()
        self._log: deque[dict[str, Any]] = deque(maxlen=LOG_LENGTH)
        self._log_seq = 0
        self._logged_alerts: dict[str, set[str]] = {}
        self.obstacles: list[GeoObstacle] = []
        self.goals: dict[str, dict[str, float]] = {}
        """The last goal this server sent to each drone (local metres and altitude)."""
        self.counters: dict[str, int] = {
            "frames_sent": 0, "frames_dropped": 0, "requests_refused_token": 0,
            "requests_refused_host": 0, "requests_refused_origin": 0, "ws_messages_invalid": 0,
            "commands_sent": 0, "commands_refused_unconfirmed": 0, "obstacle_maps_invalid": 0,
        }
        self._runner: web.AppRunner | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._obstacle_sub: Any = None

    # ------------------------------------------------------------------ lifecycle

    @staticmethod
    def _frame(origin: GcsOrigin) -> LocalFrame:
        return LocalFrame(origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)

    @property
    def scheme(self) -> str:
        """``https`` with TLS, else ``http``."""
        return "https" if self.ssl_context is not None else "http"

    @property
    def url(self) -> str:
        """The URL to open (with the token)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}/?token={self.token}"

    def allowed_hosts(self) -> set[str]:
        """``Host`` header values served (anything else is refused: DNS rebinding)."""
        names = {self.host, *self._extra_hosts}
        if is_loopback_host(self.host):
            names |= {"127.0.0.1", "localhost", "::1"}
        return {f"[{n}]:{self.port}" if ":" in n else f"{n}:{self.port}" for n in names}

    async def start(self) -> None:
        """Bind the server, subscribe to the obstacle map, start the push tick."""
        app = web.Application(
            middlewares=[self._guard], client_max_size=MAX_WS_MESSAGE_BYTES
        )
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._websocket)
        app.router.add_get("/{name:app\\.js|app\\.css}", self._static)
        self._runner = runner = web.AppRunner(app, access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, self.host, self.port, ssl_context=self.ssl_context)
        await site.start()
        server = site._server  # the bound port when 0 was asked
        if self.port == 0 and server is not None:
            sockets = getattr(server, "sockets", None) or []
            self.port = sockets[0].getsockname()[1]
        loop = asyncio.get_running_loop()

        def on_obstacles(sample: Any) -> None:  # Zenoh thread
            if len(sample.payload) > 65536:
                return
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._on_obstacle_map, sample.payload.to_bytes())

        self._obstacle_sub = self.client.session.declare_subscriber(
            keys.obstacles(self.client.fleet), on_obstacles
        )
        self._spawn(self._push_loop())

    async def close(self) -> None:
        """Stop the tick, close every websocket and the server."""
        for task in list(self._tasks):
            task.cancel()
        for task in list(self._tasks):
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        if self._obstacle_sub is not None:
            with contextlib.suppress(Exception):
                self._obstacle_sub.undeclare()
            self._obstacle_sub = None
        for client in list(self._clients):
            with contextlib.suppress(Exception):
                await asyncio.wait_for(client.ws.close(), 2.0)
        if self._runner is not None:
            await asyncio.wait_for(self._runner.cleanup(), 10.0)
            self._runner = None

    def _spawn(self, coro: Any) -> None:
        task: asyncio.Task[None] = asyncio.create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    # ------------------------------------------------------------------ checks

    @web.middleware
    async def _guard(self, request: web.Request, handler: Any) -> web.StreamResponse:
        """Host, Origin and token on every request."""
        host = request.headers.get("Host", "")
        if host not in self.allowed_hosts():
            self.counters["requests_refused_host"] += 1
            _log.warning("web: request with Host %r refused", host[:100])
            return web.Response(status=421, text="unknown Host\n")
        origin = request.headers.get("Origin")
        expected_origin = f"{self.scheme}://{host}"
        if (origin is not None or request.path == "/ws") and origin != expected_origin:
            self.counters["requests_refused_origin"] += 1
            _log.warning("web: request with Origin %r refused", (origin or "")[:100])
            return web.Response(status=403, text="cross-origin request refused\n")
        given = request.query.get("token") or request.cookies.get(self._cookie_name, "")
        if not secrets.compare_digest(given.encode(), self.token.encode()):
            self.counters["requests_refused_token"] += 1
            return web.Response(status=403, text="token missing or wrong: open the printed URL\n")
        response: web.StreamResponse = await handler(request)
        if response.prepared:  # the websocket, already answered
            return response
        response.headers["Cache-Control"] = "no-store"
        response.headers["Referrer-Policy"] = "no-referrer"
        response.headers["X-Frame-Options"] = "DENY"
        response.headers["X-Content-Type-Options"] = "nosniff"
        tiles = ""
        if self.tile_url_template:
            tiles = " " + "/".join(self.tile_url_template.split("/")[:3])
        response.headers["Content-Security-Policy"] = (
            "default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; "
            f"img-src 'self'{tiles}; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
        )
        return response

    @property
    def _cookie_name(self) -> str:
        return f"mapof_web_{self.port}"  # cookies ignore the port: one name per server

    # ------------------------------------------------------------------ handlers

    async def _index(self, request: web.Request) -> web.StreamResponse:
        body = resources.files("peers").joinpath(_STATIC, "index.html").read_bytes()
        response = web.Response(body=body, content_type="text/html", charset="utf-8")
        response.set_cookie(self._cookie_name, self.token, httponly=True, samesite="Strict",
                            secure=self.ssl_context is not None)
        return response

    async def _static(self, request: web.Request) -> web.StreamResponse:
        name = request.match_info["name"]
        body = resources.files("peers").joinpath(_STATIC, name).read_bytes()
        return web.Response(body=body, content_type=_CONTENT_TYPES[Path(name).suffix],
                            charset="utf-8")

    async def _websocket(self, request: web.Request) -> web.StreamResponse:
        ws = web.WebSocketResponse(max_msg_size=MAX_WS_MESSAGE_BYTES, heartbeat=10.0)
        await ws.prepare(request)
        client = _Client(ws)
        client.log_cursor = max(0, self._log_seq - 50)
        self._clients.add(client)
        sender = asyncio.create_task(self._sender(client))
        try:
            await ws.send_json(self._hello())
            client.dirty.set()
            async for message in ws:
                if message.type is WSMsgType.TEXT:
                    self._on_page_message(client, message.data)
                elif message.type is WSMsgType.ERROR:
                    break
        finally:
            self._clients.discard(client)
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await sender
        return ws

    def _hello(self) -> dict[str, Any]:
        frame = self.frame
        scale: dict[str, float] | None = None
        if frame is not None:  # metres per degree at the origin, for the tile layer
            east = frame.to_local(frame.lat_deg, frame.lon_deg + 1e-4).x / 1e-4
            north = frame.to_local(frame.lat_deg + 1e-4, frame.lon_deg).y / 1e-4
            scale = {"m_per_deg_east": east, "m_per_deg_north": north}
        return {
            "type": "hello", "fleet": self.client.fleet, "gcs_id": self.client.gcs_id,
            "origin": None if self.origin is None else self.origin.model_dump(),
            "origin_source": self.origin_source, "scale": scale,
            "tile_url_template": self.tile_url_template,
            "confirm_verbs": sorted(CONFIRMED_VERBS),
        }

    async def _sender(self, client: _Client) -> None:
        """Send the newest frame whenever the slot is dirty (one in flight at most)."""
        while True:
            await client.dirty.wait()
            client.dirty.clear()
            frame = self.snapshot()
            entries = [e for e in self._log if e["seq"] > client.log_cursor]
            if entries:
                client.log_cursor = entries[-1]["seq"]
            frame["log"] = entries
            frame["client"] = {"sent": client.sent, "dropped": client.dropped}
            try:
                await asyncio.wait_for(client.ws.send_str(json.dumps(frame)), SEND_TIMEOUT_S)
            except (TimeoutError, ConnectionError, RuntimeError):
                _log.warning("web: a browser did not take a frame within %.0f s: closed",
                             SEND_TIMEOUT_S)
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(client.ws.close(), 1.0)
                return
            client.sent += 1
            self.counters["frames_sent"] += 1

    async def _push_loop(self) -> None:
        period_s = 1.0 / PUSH_RATE_HZ
        while True:
            await asyncio.sleep(period_s)
            self._check_statuses()
            for client in self._clients:
                if client.dirty.is_set():  # the previous frame was never taken: coalesced
                    client.dropped += 1
                    self.counters["frames_dropped"] += 1
                client.dirty.set()

    # ------------------------------------------------------------------ fleet view

    def _origin_of(self, status: UavStatus) -> GcsOrigin | None:
        if status.origin_lat_deg is None or status.origin_lon_deg is None:
            return None
        return GcsOrigin(lat_deg=status.origin_lat_deg, lon_deg=status.origin_lon_deg,
                         alt_amsl_m=status.origin_alt_amsl_m or 0.0)

    def origin_mismatch_m(self, status: UavStatus) -> float | None:
        """How far the drone's origin is from the map's, m (``None``: unknown)."""
        theirs = self._origin_of(status)
        if theirs is None or self.frame is None or self.origin is None:
            return None
        offset = self.frame.to_local(theirs.lat_deg, theirs.lon_deg)
        return max(math.hypot(offset.x, offset.y),
                   abs(theirs.alt_amsl_m - self.origin.alt_amsl_m))

    def _check_statuses(self) -> None:
        """Adopt an origin if none is set; log each new alert and origin mismatch once."""
        for uav_id, status in sorted(self.client.statuses.items()):
            if self.origin is None:
                adopted = self._origin_of(status)
                if adopted is not None:
                    self.origin, self.frame = adopted, self._frame(adopted)
                    self.origin_source = f"adopted from {uav_id}"
                    self.add_log("info", f"map origin adopted from {uav_id}: "
                                 f"{adopted.lat_deg:.7f} {adopted.lon_deg:.7f}")
                    for client in self._clients:
                        self._spawn(self._send_hello(client))
            alerts = set(status.alerts)
            mismatch = self.origin_mismatch_m(status)
            if mismatch is not None and mismatch > ORIGIN_TOLERANCE_M:
                alerts.add(f"origin differs from the map's by {mismatch:.1f} m: goals refused")
            for alert in sorted(alerts - self._logged_alerts.get(uav_id, set())):
                self.add_log("alert", f"{uav_id}: {alert}")
            self._logged_alerts[uav_id] = alerts

    async def _send_hello(self, client: _Client) -> None:
        with contextlib.suppress(Exception):
            await asyncio.wait_for(client.ws.send_json(self._hello()), SEND_TIMEOUT_S)

    def _on_obstacle_map(self, payload: bytes) -> None:
        try:
            obstacle_map = ObstacleMap.model_validate_json(payload)
        except ValidationError:
            self.counters["obstacle_maps_invalid"] += 1
            return
        if obstacle_map.fleet == self.client.fleet:
            self.obstacles = list(obstacle_map.obstacles)

    def add_log(self, kind: str, text: str, **extra: Any) -> None:
        """Append a line to the page's log (acks, refusals, alerts)."""
        self._log_seq += 1
        self._log.append({"seq": self._log_seq, "t": time.time(), "kind": kind, "text": text,
                          **extra})

    def snapshot(self) -> dict[str, Any]:
        """One frame: every drone in local metres, obstacles, goals, counters."""
        now = time.monotonic()
        frame = self.frame
        drones = []
        for entry in self.client.entries():
            state = entry.state
            status = self.client.statuses.get(entry.uav_id)
            item: dict[str, Any] = {
                "uav_id": entry.uav_id, "state": state.state.value, "armed": state.armed,
                "lat_deg": state.lat_deg, "lon_deg": state.lon_deg,
                "alt_rel_m": state.alt_rel_m, "heading_deg": state.heading_deg,
                "speed_m_s": math.hypot(state.velocity_north_m_s, state.velocity_east_m_s),
                "climb_m_s": -state.velocity_down_m_s, "radius_m": state.radius_m,
                "battery_percent": state.battery_percent, "link_age_s": entry.age_s,
                "stale": entry.stale, "lost": entry.lost, "orphan": entry.orphan,
                "alive": entry.uav_id in self.client.alive_uavs, "seq": state.seq,
            }
            if frame is not None:
                local = frame.to_local(state.lat_deg, state.lon_deg)
                item["x_m"], item["y_m"] = local.x, local.y
            if status is not None:
                item["status"] = status.model_dump(mode="json")
                received = self.client.status_received_at_s.get(entry.uav_id)
                item["status_age_s"] = None if received is None else now - received
                item["origin_mismatch_m"] = self.origin_mismatch_m(status)
            if entry.uav_id in self.goals:
                item["sent_goal"] = self.goals[entry.uav_id]
            drones.append(item)
        obstacles = []
        for obstacle in self.obstacles:
            item = obstacle.model_dump()
            if frame is not None:
                local = frame.to_local(obstacle.lat_deg, obstacle.lon_deg)
                item["x_m"], item["y_m"] = local.x, local.y
            obstacles.append(item)
        return {
            "type": "frame", "drones": drones, "obstacles": obstacles,
            "gcs_counters": dict(self.client.counters), "web_counters": dict(self.counters),
            "browsers": len(self._clients),
        }

    # ------------------------------------------------------------------ commands

    def _on_page_message(self, client: _Client, data: str) -> None:
        try:
            request = PageCommand.model_validate_json(data)
        except ValidationError as exc:
            self.counters["ws_messages_invalid"] += 1
            error = exc.errors()[0]
            where = ".".join(str(part) for part in error["loc"])
            self.add_log("error", f"page request refused: {where}: {error['msg']}")
            client.dirty.set()
            return
        self._spawn(self.run_command(request))

    async def run_command(self, request: PageCommand) -> list[CommandResult]:
        """Check, convert, sign and send one page command; log every target's answer."""
        verb = request.verb
        targets = request.targets
        label = f"{verb} → {targets if targets == 'all' else ','.join(targets)}"
        try:
            if verb in CONFIRMED_VERBS and not request.confirmed:
                self.counters["commands_refused_unconfirmed"] += 1
                raise ValueError(f"{verb} needs the operator's confirmation")
            if targets != "all":
                for uav_id in targets:
                    keys.validate_uav_id(uav_id, "targets")
            goal = obstacles = None
            if request.goal is not None:
                goal = self._geo_goal(request.goal, targets)
            elif verb == "goal":
                raise ValueError("goal needs a point (click the map)")
            if verb == "obstacles":
                obstacles = [self._geo_obstacle(o) for o in request.obstacles or []]
        except ValueError as exc:
            self.add_log("refused", f"{label}: not sent: {exc}", request_id=request.request_id)
            return []
        self.counters["commands_sent"] += 1
        try:
            results = await self.client.send(
                _PAGE_VERBS[verb], targets, goal=goal, obstacles=obstacles,
                timeout_s=COMMAND_TIMEOUT_S,
            )
        except Exception as exc:  # zenoh, the counter file, ...: shown, never lost in a task
            _log.exception("web: %s failed", label)
            self.add_log("error", f"{label}: not sent: {type(exc).__name__}: {exc}",
                         request_id=request.request_id)
            return []
        if not results:
            self.add_log("refused", f"{label}: no drone found to command",
                         request_id=request.request_id)
        for result in results:
            state = f" [{result.state.value}]" if result.state is not None else ""
            reason = f": {result.reason}" if result.reason and not result.accepted else ""
            self.add_log(
                "ack" if result.accepted else "refused",
                f"{label}: {result.uav_id} {result.outcome.value}{state}{reason}",
                request_id=request.request_id, uav_id=result.uav_id,
                outcome=result.outcome.value, reason=result.reason,
            )
            if result.accepted and request.goal is not None:
                self.goals[result.uav_id] = request.goal.model_dump()
        if verb == "obstacles" and any(result.accepted for result in results):
            self.obstacles = list(obstacles or [])
        for client in self._clients:
            client.dirty.set()
        return results

    def _require_frame(self) -> LocalFrame:
        if self.frame is None:
            raise ValueError("the map has no origin yet (set origin in the GCS config)")
        return self.frame

    def _geo_goal(self, goal: LocalGoal, targets: Literal["all"] | list[str]) -> GeoGoal:
        frame = self._require_frame()
        addressed = self.client.statuses.keys() if targets == "all" else targets
        for uav_id in addressed:
            status = self.client.statuses.get(uav_id)
            mismatch = None if status is None else self.origin_mismatch_m(status)
            if mismatch is not None and mismatch > ORIGIN_TOLERANCE_M:
                raise ValueError(f"{uav_id}'s origin differs from the map's by {mismatch:.1f} m")
        lat, lon = frame.to_geodetic(goal.x_m, goal.y_m)
        return GeoGoal(lat_deg=lat, lon_deg=lon, alt_rel_m=goal.alt_rel_m)

    def _geo_obstacle(self, obstacle: LocalObstacle) -> GeoObstacle:
        lat, lon = self._require_frame().to_geodetic(obstacle.x_m, obstacle.y_m)
        return GeoObstacle(lat_deg=lat, lon_deg=lon, radius_m=obstacle.radius_m)


def load_tls(cert_path: Path | None, key_path: Path | None) -> ssl.SSLContext | None:
    """A server TLS context from ``make-certs``' PEM files (``None`` without them)."""
    if cert_path is None and key_path is None:
        return None
    if cert_path is None or key_path is None:
        raise ValueError("--tls-cert and --tls-key go together")
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    try:
        context.load_cert_chain(str(cert_path), str(key_path))
    except (OSError, ssl.SSLError) as exc:
        raise ValueError(f"--tls-cert {str(cert_path)!r} / --tls-key {str(key_path)!r}: {exc}"
                         ) from exc
    return context


async def serve(web_map: WebMap, *, announce: bool = True) -> None:
    """Run the map until cancelled (prints the URL)."""
    await web_map.start()
    try:
        if announce:
            print(f"fleet map: {web_map.url}", flush=True)
        await asyncio.Event().wait()
    finally:
        await web_map.close()
