"""A mission on the web map: its waypoints drawn where they are, its progress k/n shown."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import TYPE_CHECKING

from peers.gcs import GcsOrigin, MissionArguments
from peers.web import WebMap
from peers.wire import CommandVerb, MissionEnd, MissionState, MissionWaypoint
from tests.mission.conftest import FRAME, ORIGIN, open_fleet, wait_for, wait_state
from tests.web.conftest import chromium_page

if TYPE_CHECKING:
    from playwright.async_api import Page

#: The mission's waypoints in the map's local frame, m (the second one is sent as GPS).
WAYPOINTS_M = [(3.0, 0.0), (3.0, 3.0), (0.0, 3.0)]


async def _until(page: Page, predicate: str, what: str, timeout_s: float = 15.0) -> None:
    """Poll the page's ``predicate`` (a JS function; the page's CSP forbids string eval)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not await page.evaluate(predicate):
        assert loop.time() < deadline, f"timed out waiting for {what}"
        await asyncio.sleep(0.1)


def _mission() -> MissionArguments:
    lat_deg, lon_deg = FRAME.to_geodetic(*WAYPOINTS_M[1])
    return MissionArguments(
        waypoints=[
            MissionWaypoint(x_m=WAYPOINTS_M[0][0], y_m=WAYPOINTS_M[0][1], alt_rel_m=2.0),
            MissionWaypoint(lat_deg=lat_deg, lon_deg=lon_deg, alt_rel_m=2.0),
            MissionWaypoint(x_m=WAYPOINTS_M[2][0], y_m=WAYPOINTS_M[2][1], alt_rel_m=2.0),
        ],
        mission_end=MissionEnd.HOLD,
    )


async def test_chromium_draws_a_sent_missions_waypoints_and_its_progress(
    tmp_path: Path, chromium: str
) -> None:
    """A sent 3-waypoint mission: pushed frame and drawn diamonds at its points (0.1 m), 0/3→1/3."""
    async with open_fleet(tmp_path) as fleet:
        gcs = fleet.gcs
        assert gcs is not None
        drone = await fleet.launch(fleet.config("uav1", goal=None, control_law="mapof"))
        await wait_state(drone, MissionState.READY, 15)
        result = await fleet.send(CommandVerb.MISSION, "uav1", mission=_mission())
        assert result.accepted, result
        await wait_for(lambda: "uav1" in gcs.statuses
                       and len(gcs.statuses["uav1"].mission_waypoints) == 3, 10, "mission status")
        web_map = WebMap(gcs, origin=GcsOrigin(**ORIGIN), port=0)
        await web_map.start()
        try:
            # The frame the server pushes carries the waypoints in local metres and k/n.
            [item] = web_map.snapshot()["drones"]
            status = item["status"]
            assert (status["mission_reached"], status["mission_count"]) == (0, 3), status
            for sent, (x_m, y_m) in zip(status["mission_waypoints"], WAYPOINTS_M, strict=True):
                assert abs(sent["x_m"] - x_m) < 0.1 and abs(sent["y_m"] - y_m) < 0.1, sent

            async with chromium_page(chromium, web_map.url) as page:
                selector = "path.mission-waypoint[data-mission-waypoint-of=uav1]"
                await _until(page, f"() => document.querySelectorAll('{selector}').length === 3",
                             "3 mission waypoints drawn")
                drawn = await page.evaluate(
                    f"""() => [...document.querySelectorAll('{selector}')].map(w => [
                        Number(w.dataset.index), Number(w.dataset.xM), Number(w.dataset.yM)])""")
                assert [index for index, _, _ in drawn] == [0, 1, 2], drawn
                for (_, x_m, y_m), (want_x, want_y) in zip(drawn, WAYPOINTS_M, strict=True):
                    assert abs(x_m - want_x) < 0.1 and abs(y_m - want_y) < 0.1, drawn
                # Drawn where the data says: the diamond's centre is the point's pixel.
                centre = await page.evaluate(f"""() => {{
                    const b = document.querySelector('{selector}[data-index="2"]').getBBox();
                    return [b.x + b.width / 2, b.y + b.height / 2]; }}""")
                box = await page.evaluate(
                    "() => { const b = document.getElementById('map').getBoundingClientRect();"
                    " return [b.left, b.top]; }")
                expected = await page.evaluate("([x, y]) => window.mapofClientPoint(x, y)",
                                               list(WAYPOINTS_M[2]))
                assert abs(centre[0] + box[0] - expected["x"]) < 1.0, (centre, expected)
                assert abs(centre[1] + box[1] - expected["y"]) < 1.0, (centre, expected)
                label = "text[data-label-of=uav1]"
                assert "mission 0/3" in (await page.text_content(label) or "")
                await _until(page, "() => [...document.querySelectorAll('#table tbody td')]"
                             ".some(td => td.textContent === 'mission 0/3')", "table 0/3")
                await page.select_option("#target", "uav1")
                assert "mission 0/3, next M1 at 3.0 m E, 0.0 m N" in await page.inner_text(
                    "#detail")

                # In flight the progress follows the vehicle: 1/3 once the first is reached.
                assert (await fleet.send(CommandVerb.START, "uav1")).accepted
                await _until(page, f"() => document.querySelector('{label}').textContent"
                             ".includes('mission 1/3')", "label 1/3", timeout_s=40.0)
                reached = await page.get_attribute(f"{selector}[data-index='0']", "data-reached")
                assert reached == "true"
                assert drone.service.machine.mission_progress is not None
                assert drone.service.machine.mission_progress[0] >= 1
        finally:
            await web_map.close()
