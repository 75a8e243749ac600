"""The web map (`mapof-gcs web`): request checks, and a real Chromium against two services."""

from __future__ import annotations

import asyncio
import base64
import json
import math
import os
from collections.abc import AsyncIterator
from pathlib import Path
from typing import TYPE_CHECKING

import aiohttp
import pytest

from mapof_service.vehicle.protocol import FlightMode
from peers.gcs import GcsClient, GcsOrigin
from peers.testing import free_tcp_port
from peers.web import WebMap
from peers.wire import MissionState, UavStatus
from tests.mission.conftest import FRAME, ORIGIN, Fleet, open_fleet, wait_for, wait_state
from tests.web.conftest import chromium_page

if TYPE_CHECKING:
    from playwright.async_api import Dialog, Page

SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "img" / "web-map.png"


@pytest.fixture
async def offline_map() -> AsyncIterator[WebMap]:
    """A WebMap on a GcsClient with no drones (for the request checks)."""
    from peers.testing import loopback_zenoh_config

    client = GcsClient(loopback_zenoh_config(free_tcp_port()), fleet="test", gcs_id="gcs",
                       signer=None, supervising=False)
    async with client:
        web_map = WebMap(client, origin=GcsOrigin(**ORIGIN), port=0)
        await web_map.start()
        try:
            yield web_map
        finally:
            await web_map.close()


async def test_token_host_and_origin_are_checked_on_every_request(offline_map: WebMap) -> None:
    """No token, a foreign Host (DNS rebinding) or a foreign Origin (CSWSH) is refused."""
    base = f"http://127.0.0.1:{offline_map.port}"
    token = offline_map.token
    async with aiohttp.ClientSession() as http:
        async with http.get(f"{base}/?token={token}") as ok:
            assert ok.status == 200
            assert "script-src 'self'" in ok.headers["Content-Security-Policy"]
        async with aiohttp.ClientSession() as fresh, fresh.get(f"{base}/") as no_token:
            assert no_token.status == 403
        async with http.get(f"{base}/?token=wrong{token}") as wrong:
            assert wrong.status == 403
        async with http.get(f"{base}/?token={token}",
                            headers={"Host": f"evil.example:{offline_map.port}"}) as rebound:
            assert rebound.status == 421
        with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
            await http.ws_connect(f"{base}/ws?token={token}",
                                  headers={"Origin": "http://evil.example"})
        assert refused.value.status == 403
        with pytest.raises(aiohttp.WSServerHandshakeError):
            await http.ws_connect(f"{base}/ws?token={token}")  # no Origin at all
        async with http.ws_connect(f"{base}/ws?token={token}",
                                   headers={"Origin": base}) as ws:
            hello = json.loads((await ws.receive(timeout=5)).data)
            assert hello["type"] == "hello" and hello["origin"]["lat_deg"] == ORIGIN["lat_deg"]
            # An unconfirmed start is refused by the server, whatever the page does.
            await ws.send_str(json.dumps({"type": "command", "request_id": 1, "verb": "start",
                                          "targets": "all"}))
            for _ in range(40):
                frame = json.loads((await ws.receive(timeout=5)).data)
                texts = [entry["text"] for entry in frame.get("log", [])]
                if any("needs the operator's confirmation" in text for text in texts):
                    break
            else:
                pytest.fail("unconfirmed start was not refused")
    counters = offline_map.counters
    assert counters["requests_refused_token"] == 2
    assert counters["requests_refused_host"] == 1
    assert counters["requests_refused_origin"] == 2
    assert counters["commands_refused_unconfirmed"] == 1


async def test_off_loopback_needs_the_flag_and_tls(offline_map: WebMap) -> None:
    """A non-loopback bind is refused without --allow-remote, and without TLS."""
    with pytest.raises(ValueError, match="allow-remote"):
        WebMap(offline_map.client, origin=None, host="0.0.0.0")
    with pytest.raises(ValueError, match="TLS is required"):
        WebMap(offline_map.client, origin=None, host="0.0.0.0", allow_remote=True)


async def test_tls_from_make_certs_serves_https_and_the_token_is_still_required(
    offline_map: WebMap, tmp_path: Path
) -> None:
    """With make-certs' gcs.pem/gcs.key the map is HTTPS (CA-verified); no token is still 403."""
    import ssl

    from peers.certs import generate
    from peers.web import load_tls

    generate(tmp_path / "fleet", fleet="test", gcs_id="gcs", drone_ids=["uav1"])
    context = load_tls(tmp_path / "fleet" / "gcs.pem", tmp_path / "fleet" / "gcs.key")
    assert context is not None
    tls_map = WebMap(offline_map.client, origin=GcsOrigin(**ORIGIN), port=0,
                     ssl_context=context)
    await tls_map.start()
    try:
        assert tls_map.url.startswith("https://127.0.0.1:")
        trust = ssl.create_default_context(cafile=str(tmp_path / "fleet" / "ca.pem"))
        base = f"https://127.0.0.1:{tls_map.port}"
        connector = aiohttp.TCPConnector(ssl=trust)
        async with aiohttp.ClientSession(connector=connector) as https:
            async with https.get(tls_map.url) as page:
                assert page.status == 200
                assert "Secure" in page.headers["Set-Cookie"]
            async with https.ws_connect(f"{base}/ws?token={tls_map.token}",
                                        headers={"Origin": base}) as ws:
                assert json.loads((await ws.receive(timeout=5)).data)["type"] == "hello"
        async with aiohttp.ClientSession(
            connector=aiohttp.TCPConnector(ssl=trust)
        ) as fresh, fresh.get(f"{base}/") as no_token:
            assert no_token.status == 403
        with pytest.raises(ValueError, match="go together"):
            load_tls(tmp_path / "fleet" / "gcs.pem", None)
    finally:
        await tls_map.close()


async def test_a_browser_that_does_not_read_only_loses_frames(offline_map: WebMap) -> None:
    """Frames to a browser that does not take them are coalesced and counted, never queued."""
    base = f"http://127.0.0.1:{offline_map.port}"
    async with aiohttp.ClientSession() as http, http.ws_connect(
        f"{base}/ws?token={offline_map.token}", headers={"Origin": base}
    ) as ws:
        await asyncio.sleep(0.1)
        client = next(iter(offline_map._clients))
        sent_before = client.sent
        # Stall this client's sender: its slot stays dirty, ticks only count drops.
        stalled = asyncio.Event()
        original = client.ws.send_str

        async def slow_send(data: str, compress: int | None = None) -> None:
            await stalled.wait()
            await original(data)

        client.ws.send_str = slow_send  # type: ignore[method-assign]
        await asyncio.sleep(1.0)
        assert client.dropped >= 5, client.dropped  # ~10 ticks in 1 s, at most 1 in flight
        assert client.sent <= sent_before + 1
        stalled.set()
        await ws.receive(timeout=5)


async def test_a_drone_with_another_origin_is_alerted_and_gets_no_goal(
    offline_map: WebMap,
) -> None:
    """A status whose origin is not the map's raises an alert, and goals to it are refused."""
    from peers.web import LocalGoal, PageCommand

    status = UavStatus(
        fleet="test", uav_id="uav9", boot_id="b1", seq=0, state=MissionState.READY,
        origin_lat_deg=ORIGIN["lat_deg"] + 0.001, origin_lon_deg=ORIGIN["lon_deg"],
        origin_alt_amsl_m=ORIGIN["alt_amsl_m"],
    )
    assert offline_map.client.handle_status("mapof/test/uav/uav9/status",
                                            status.model_dump_json().encode())
    mismatch = offline_map.origin_mismatch_m(status)
    assert mismatch is not None and 110 < mismatch < 112  # 0.001° of latitude
    offline_map._check_statuses()
    results = await offline_map.run_command(PageCommand(
        type="command", request_id=7, verb="goal", targets=["uav9"],
        goal=LocalGoal(x_m=1.0, y_m=1.0, alt_rel_m=3.0)))
    assert results == []  # never sent
    texts = [entry["text"] for entry in offline_map._log]
    assert any("uav9: origin differs from the map's by 111" in t for t in texts), texts
    assert any("goal → uav9: not sent: uav9's origin differs" in t for t in texts), texts


async def test_a_command_that_fails_to_send_is_logged_not_lost(
    offline_map: WebMap, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An exception while sending (e.g. the counter file) ends in an error line on the page."""
    from peers.web import PageCommand

    async def broken_send(*args: object, **kwargs: object) -> list[object]:
        raise OSError("counter file not writable")

    monkeypatch.setattr(offline_map.client, "send", broken_send)
    results = await offline_map.run_command(PageCommand(
        type="command", request_id=3, verb="hold", targets="all"))
    assert results == []
    [entry] = [e for e in offline_map._log if e["kind"] == "error"]
    assert "hold → all: not sent: OSError: counter file not writable" in entry["text"]


async def _drawn(page: Page) -> dict[str, dict[str, float | str]]:
    drawn: dict[str, dict[str, float | str]] = await page.evaluate(
        """() => Object.fromEntries([...document.querySelectorAll('g.drone')].map(g => [
            g.dataset.uavId, {x: Number(g.dataset.xM), y: Number(g.dataset.yM),
                              state: g.dataset.state}]))"""
    )
    return drawn


async def _check_positions(page: Page, fleet: Fleet) -> None:
    """Each drawn position equals the GCS's latest state through the same LocalFrame (0.1 m)."""
    assert fleet.gcs is not None
    await asyncio.sleep(0.5)  # at rest: a frame or two after the latest state
    drawn = await _drawn(page)
    states = {state.uav_id: state for state in await fleet.gcs.states()}
    assert set(drawn) == set(states) == {"uav1", "uav2"}
    for uav_id, state in states.items():
        expected = FRAME.to_local(state.lat_deg, state.lon_deg)
        assert abs(float(drawn[uav_id]["x"]) - expected.x) < 0.1, (uav_id, drawn, expected)
        assert abs(float(drawn[uav_id]["y"]) - expected.y) < 0.1, (uav_id, drawn, expected)
        truth_x, truth_y = fleet.drones[uav_id].position()  # and the vehicle itself
        assert abs(float(drawn[uav_id]["x"]) - truth_x) < 0.1, (uav_id, drawn, truth_x)
        assert abs(float(drawn[uav_id]["y"]) - truth_y) < 0.1, (uav_id, drawn, truth_y)


_TILE_PNG = base64.b64decode(
    "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAIAAACQd1PeAAAADElEQVR4nGN48eEBAAV8Arl9qM5WAAAAAElFTkSuQmCC")


async def _tile_server() -> tuple[aiohttp.web.AppRunner, int, list[tuple[int, int, int]]]:
    """A loopback tile server (pale 1-pixel PNGs) recording the (z, x, y) asked for."""
    from aiohttp import web

    requested: list[tuple[int, int, int]] = []

    async def tile(request: web.Request) -> web.Response:
        info = request.match_info
        requested.append((int(info["z"]), int(info["x"]), int(info["y"])))
        return web.Response(body=_TILE_PNG, content_type="image/png")

    app = web.Application()
    app.router.add_get("/{z}/{x}/{y}.png", tile)
    runner = web.AppRunner(app)
    await runner.setup()
    port = free_tcp_port()
    await web.TCPSite(runner, "127.0.0.1", port).start()
    return runner, port, requested


async def _click_at(page: Page, x_m: float, y_m: float) -> None:
    """Click the map where the local point (x_m, y_m) is drawn."""
    point = await page.evaluate("([x, y]) => window.mapofClientPoint(x, y)", [x_m, y_m])
    await page.mouse.click(point["x"], point["y"])


async def _log_line(page: Page, contains: str, timeout_s: float = 10.0) -> str:
    """The newest log line containing ``contains`` (fails after ``timeout_s``)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    texts: list[str] = []
    while loop.time() < deadline:
        texts = await page.evaluate(
            "() => [...document.querySelectorAll('#log li')].map(li => li.textContent)")
        found = [text for text in texts if contains in text]
        if found:
            return found[0]
        await asyncio.sleep(0.1)
    raise AssertionError(f"no log line with {contains!r}: {texts}")


async def test_chromium_map_draws_the_fleet_and_commands_it(
    tmp_path: Path, chromium: str
) -> None:
    """In Chromium: positions within 0.1 m, a refusal's reason, Start (confirmed), Hold → BRAKE."""
    async with open_fleet(tmp_path) as fleet:
        gcs = fleet.gcs
        assert gcs is not None
        drones = [
            await fleet.launch(fleet.config("uav1", start=(0.0, 0.0), goal=(12.0, 0.0))),
            await fleet.launch(fleet.config("uav2", start=(0.0, 8.0), goal=(12.0, 8.0))),
        ]
        for drone in drones:
            await wait_state(drone, MissionState.READY, 15)
        await wait_for(lambda: set(gcs.statuses) == {"uav1", "uav2"}, 10, "statuses")
        tiles, tile_port, tile_requests = await _tile_server()
        web_map = WebMap(gcs, origin=GcsOrigin(**ORIGIN), port=0, tile_url_template=(
            f"http://127.0.0.1:{tile_port}/{{z}}/{{x}}/{{y}}.png"))
        await web_map.start()
        try:
            async with chromium_page(chromium, web_map.url) as page:
                # A function, not an expression: Playwright polls an expression with eval(),
                # which the page's CSP (script-src 'self') refuses whenever the first check fails.
                await page.wait_for_function(
                    "() => document.querySelectorAll('g.drone').length === 2")
                await _check_positions(page, fleet)
                # The configured tile layer is drawn, and the origin's own tile is among them.
                await page.wait_for_selector("#tiles image")
                z = tile_requests[0][0]
                n = 2**z
                origin_x = int((ORIGIN["lon_deg"] + 180) / 360 * n)
                lat = math.radians(ORIGIN["lat_deg"])
                origin_y = int((1 - math.asinh(math.tan(lat)) / math.pi) / 2 * n)
                assert 14 <= z <= 22, tile_requests
                assert (z, origin_x, origin_y) in tile_requests, (origin_x, origin_y, tile_requests)

                # A refused command shows its reason: resume on the ground.
                await page.click("button[data-verb=resume]")
                line = await _log_line(page, "refused")
                assert "state_refused" in line and "not accepted in state 'ready'" in line, line

                # An obstacle placed by clicking, sent to every drone.
                await page.check("input[name=mode][value=obstacle]")
                await page.fill("#radius", "1")
                await _click_at(page, 6.0, 4.0)
                await page.click("#send-obstacles")
                await _log_line(page, "obstacles → all: uav2 accepted")
                for drone in drones:
                    [obstacle] = drone.service.static_obstacles
                    assert abs(obstacle.x_m - 6.0) < 0.05, obstacle
                    assert abs(obstacle.y_m - 4.0) < 0.05, obstacle
                    assert obstacle.radius_m == pytest.approx(1.0)
                await page.wait_for_selector("circle.obstacle[data-obstacle='0']")

                # A goal by clicking the map for the selected drone, at the stated altitude.
                await page.select_option("#target", "uav1")
                await page.check("input[name=mode][value=goal]")
                await page.fill("#alt", "2")
                await _click_at(page, 10.0, 2.0)
                await _log_line(page, "goal → uav1: uav1 accepted")
                goal = drones[0].service.goal
                assert goal is not None and abs(goal.x - 10.0) < 0.05 and abs(goal.y - 2.0) < 0.05
                await page.check("input[name=mode][value=select]")
                await page.select_option("#target", "all")

                # Start asks for confirmation (accepted here); both take off.
                dialogs: list[str] = []

                async def accept(dialog: Dialog) -> None:
                    dialogs.append(dialog.message)
                    await dialog.accept()

                page.once("dialog", accept)
                await page.click("button[data-verb=start]")
                for drone in drones:
                    await wait_for(
                        lambda d=drone: d.state is MissionState.AVOIDING, 20,  # type: ignore[misc]
                        f"{drone.config.uav_id} flying")
                assert dialogs and "START" in dialogs[0], dialogs
                # mapof_plus's route (status key) is drawn as waypoints, ending at the goal.
                await page.wait_for_selector("rect[data-waypoint-of=uav1]")
                last = await page.evaluate("""() => { const w = [...document.querySelectorAll(
                    'rect[data-waypoint-of=uav1]')].pop(); return [Number(w.dataset.xM),
                    Number(w.dataset.yM)]; }""")
                assert abs(last[0] - goal.x) < 0.05 and abs(last[1] - goal.y) < 0.05, last
                await asyncio.sleep(3.0)

                await page.click("button[data-verb=hold]")
                for drone in drones:
                    await wait_state(drone, MissionState.HOLDING, 10)
                    await wait_for(
                        lambda d=drone: d.vehicle.mode is FlightMode.BRAKE,  # type: ignore[misc]
                        5, f"{drone.config.uav_id} in BRAKE")
                await _log_line(page, "uav1 accepted [holding]")
                await _log_line(page, "uav2 accepted [holding]")
                await asyncio.sleep(2.0)  # braked to rest
                await _check_positions(page, fleet)
                x1, y1 = fleet.drones["uav1"].position()
                await _click_at(page, x1, y1)  # select uav1 by clicking it
                await page.wait_for_selector("#table tr.selected")
                assert (await page.inner_text("#table tr.selected")).startswith("uav1")
                # docs/img/web-map.png is this shot: MAPOF_WRITE_SCREENSHOT=1 rewrites it.
                shot = (SCREENSHOT if os.environ.get("MAPOF_WRITE_SCREENSHOT") == "1"
                        else tmp_path / "web-map.png")
                await page.screenshot(path=str(shot))
                assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            # The browser is gone: the server holds the GCS token, the drones notice nothing.
            await asyncio.sleep(1.5)  # > gcs_lost_grace_s (0.5 s)
            for drone in drones:
                assert drone.state is MissionState.HOLDING, drone.service.reason
                assert drone.vehicle.mode is FlightMode.BRAKE
        finally:
            await web_map.close()
            await tiles.cleanup()
