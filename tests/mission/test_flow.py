"""Service flow on the simulated vehicle with real Zenoh: start → takeoff → avoid → arrive."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from mapof_service.cli import main
from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.mission.recorder import read_records
from peers.wire import CommandVerb, MissionState
from tests.mission.conftest import Fleet, closest_while_avoiding, wait_for, wait_state

S = MissionState


async def test_start_takeoff_avoid_arrive(fleet: Fleet) -> None:
    """A signed start flies the drone around a static obstacle to the goal and holds there.

    On the paper's law, whose regions the recorder shows; mapof_plus: the test after this one.
    """
    config = fleet.config(
        "uav1", start=(0.0, 0.0), goal=(9.0, 0.3),
        obstacles=[{"x_m": 4.5, "y_m": 0.0, "radius_m": 0.0}], control_law="mapof",
    )
    drone = await fleet.launch(config)
    await wait_state(drone, S.READY)
    result = await fleet.send(CommandVerb.START, "uav1")
    assert result.accepted, result
    await wait_state(drone, S.AVOIDING, 5)
    min_clearance = await closest_while_avoiding(drone, lambda x, y: math.hypot(x - 4.5, y))
    assert drone.state == S.ARRIVED, drone.service.reason
    x, y = drone.position()
    assert math.hypot(x - 9.0, y - 0.3) < 0.8
    assert min_clearance > 2.0 - 0.5  # r_m minus own radius budget
    assert drone.service.counters.get("region_switch", 0) >= 1
    log = drone.service.recorder.path if drone.service.recorder else None
    service = await fleet.stop_drone("uav1")
    assert service.state == S.STOPPED
    assert log is not None
    records = read_records(log)
    ticks = [r for r in records if r["type"] == "tick"]
    assert records[0]["type"] == "mission"
    regions = {t["sigma"] for t in ticks if t["sigma"]}
    assert 1 in regions and regions & {2, 3}, regions
    assert all("period_error_ms" in t and "nearest" in t for t in ticks)
    assert min(t["nearest"]["clearance_m"] for t in ticks if t["nearest"]) > 1.0
    png = log.with_suffix(".png")
    assert main(["plot", str(log), "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


async def test_mapof_plus_routes_around_the_obstacle_and_arrives(fleet: Fleet) -> None:
    """The default law plans its route off the loop, flies it clear of the circle and arrives."""
    config = fleet.config(
        "uav1", start=(0.0, 0.0), goal=(9.0, 0.3),
        obstacles=[{"x_m": 4.5, "y_m": 0.0, "radius_m": 0.0}],
    )
    assert config.control_law == "mapof_plus"
    drone = await fleet.launch(config)
    await wait_state(drone, S.READY)
    assert (await fleet.send(CommandVerb.START, "uav1")).accepted
    await wait_state(drone, S.AVOIDING, 5)
    min_clearance = await closest_while_avoiding(drone, lambda x, y: math.hypot(x - 4.5, y))
    assert drone.state == S.ARRIVED, drone.service.reason
    x, y = drone.position()
    assert math.hypot(x - 9.0, y - 0.3) < 0.8
    assert min_clearance > config.mapof.r_m + config.control.vehicle_radius_m - 0.1
    assert drone.service.counters.get("route_plan", 0) >= 1



async def test_a_re_plan_the_yielded_peer_shuts_keeps_a_route(fleet: Fleet) -> None:
    """A re-plan off the loop whose yielded-to peer's disc covers the goal installs the route
    round the statics alone (and drops that disc), not no route for the rest of the leg."""
    config = fleet.config(
        "uav1", start=(0.0, 0.0), goal=(9.0, 0.3),
        obstacles=[{"x_m": 4.5, "y_m": 0.0, "radius_m": 0.0}],
    )
    drone = await fleet.launch(config)
    await wait_state(drone, S.READY)
    assert (await fleet.send(CommandVerb.START, "uav1")).accepted
    await wait_state(drone, S.AVOIDING, 5)
    law = drone.service._plus
    assert law is not None
    await wait_for(lambda: law.route is not None, 5, "the first route")
    law._yield_discs = (Obstacle(9.0, 0.3, 1.0),)  # as a corridor deadlock would set it
    law.set_route(None)
    x, y = drone.position()
    drone.service._plan_route(Vec2(x, y), Vec2(9.0, 0.3), drone.service._plus_key,
                              replace_running=True)
    await wait_for(lambda: law.route is not None, 5, "the re-planned route")
    assert law.yield_discs == ()
    assert drone.service.counters.get("route_yield_dropped", 0) == 1


def test_plot_refuses_a_log_without_ticks(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """plot exits 2 naming the problem when the log holds no tick records and no header."""
    log = tmp_path / "empty.jsonl"
    log.write_text('{"type": "transition", "t_s": 0.0}\n')
    assert main(["plot", str(log), "-o", str(tmp_path / "x.png")]) == 2
    assert "no tick records" in capsys.readouterr().err
