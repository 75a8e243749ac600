"""A 3-waypoint mission flown by a real service (simulated vehicle, real Zenoh), then exported."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from mapof_service.cli import main
from mapof_service.commands.export import to_geojson
from mapof_service.mission.plan import load_mission_file
from mapof_service.mission.recorder import read_records
from peers.gcs import MissionArguments, format_status
from peers.wire import CommandVerb, MissionState
from tests.mission.conftest import FRAME, Fleet, wait_for, wait_state

S = MissionState


async def test_three_waypoint_mission_reaches_3_of_3_and_exports(
    fleet: Fleet, tmp_path: Path
) -> None:
    """mission (YAML, one exclusion zone) then start: 0/3 → 3/3 on the status key and in the
    recorder, ARRIVED at the last waypoint, clear of the zone; the log exports to GeoJSON."""
    mission_file = tmp_path / "mission.yaml"
    zone_lat, zone_lon = FRAME.to_geodetic(6.5, 6.5)
    mission_file.write_text(
        "mission_end: hold\nwaypoints:\n"
        "  - {x_m: 3.0, y_m: 0.0, alt_rel_m: 2.0}\n"
        "  - {x_m: 3.0, y_m: 3.0, alt_rel_m: 2.5, hold_s: 0.5}\n"
        "  - {x_m: 0.0, y_m: 3.0, alt_rel_m: 2.0}\n"
        f"obstacles:\n  - {{lat_deg: {zone_lat}, lon_deg: {zone_lon}, radius_m: 0.2}}\n"
    )
    plan = load_mission_file(mission_file)
    assert plan.faults == []
    drone = await fleet.launch(fleet.config("uav1", goal=None, control_law="mapof"))
    await wait_state(drone, S.READY)
    arguments = MissionArguments(plan.waypoints, plan.mission_end, plan.takeoff_alt_rel_m)
    result = await fleet.send(CommandVerb.MISSION, "uav1", mission=arguments,
                              obstacles=plan.obstacles)
    assert result.accepted, result
    assert (await fleet.send(CommandVerb.START, "uav1")).accepted
    await wait_state(drone, S.AVOIDING, 5)
    await wait_state(drone, S.ARRIVED, 40)
    assert drone.service.machine.mission_progress == (3, 3), drone.service.reason
    x, y = drone.position()
    assert math.hypot(x - 0.0, y - 3.0) < 0.8
    gcs = fleet.gcs
    assert gcs is not None
    await wait_for(lambda: "uav1" in gcs.statuses and gcs.statuses["uav1"].mission_reached == 3,
                   3, "status 3/3")
    assert gcs.statuses["uav1"].mission_count == 3
    assert "mission 3/3" in format_status(gcs.entries(), gcs.alive_uavs, gcs.statuses)
    log = drone.service.recorder.path if drone.service.recorder else None
    await fleet.stop_drone("uav1")
    assert log is not None
    records = read_records(log)
    ticks = [r for r in records if r["type"] == "tick"]
    progress = [tuple(t["mission"]) for t in ticks if t.get("mission")]
    assert progress[0] == (0, 3) and progress[-1] == (3, 3)
    assert sorted(set(progress)) == [(0, 3), (1, 3), (2, 3), (3, 3)]
    assert len(records[0]["obstacles"]) == 1  # the exclusion zone, in the header
    out = tmp_path / "flight.geojson"
    assert main(["export", str(log), "--geojson", str(out)]) == 0
    collection = json.loads(out.read_text())
    assert collection["type"] == "FeatureCollection"
    kinds = [f["properties"]["kind"] for f in collection["features"]]
    assert kinds.count("waypoint_reached") == 3 and "track" in kinds and "obstacle" in kinds


def test_geojson_is_lon_lat_through_the_local_frame() -> None:
    """Every position is [lon, lat] of LocalFrame.to_geodetic(x, y); security circle closed."""
    origin = {"lat_deg": 47.3977, "lon_deg": 8.5456, "alt_amsl_m": 500.0}
    records = [
        {"type": "mission", "origin": origin, "uav_id": "uav1", "goal": [10.0, 0.0],
         "obstacles": [[0.0, 20.0, 1.0]], "r_m": 2.0, "vehicle_radius_m": 0.5},
        {"type": "tick", "t_s": 0.0, "x_m": 0.0, "y_m": 0.0, "sigma": 1, "mission": None},
        {"type": "tick", "t_s": 0.1, "x_m": 100.0, "y_m": 0.0, "sigma": 2, "mission": None},
    ]
    collection = to_geojson(records)
    by_kind = {f["properties"]["kind"]: f for f in collection["features"]}
    track = by_kind["track"]["geometry"]["coordinates"]
    lat, lon = FRAME.to_geodetic(100.0, 0.0)
    assert track[1] == pytest.approx([lon, lat], abs=1e-8)
    assert track[1][0] > track[0][0] and track[1][1] == pytest.approx(track[0][1], abs=1e-6)
    obstacle = by_kind["obstacle"]["geometry"]["coordinates"]
    assert obstacle[1] > track[0][1] and obstacle[0] == pytest.approx(track[0][0], abs=1e-8)
    ring = by_kind["security_circle"]["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1]
    east = FRAME.to_local(ring[0][1], ring[0][0])
    assert (east.x, east.y) == pytest.approx((3.5, 20.0), abs=1e-3)  # r_m + radius + own
    assert by_kind["region_switch"]["properties"]["to_sigma"] == 2
    with pytest.raises(ValueError, match="mission header"):
        to_geojson(records[1:])
