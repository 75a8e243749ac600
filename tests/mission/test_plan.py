"""Mission files: QGroundControl .plan and the project's YAML, every refusal by index and field."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mapof_service.core.frames import LocalFrame
from mapof_service.mission.plan import (
    enclosing_circle,
    load_mission_file,
    parse_qgc_plan,
    parse_yaml_mission,
)
from peers.gcs import main as gcs_main
from peers.wire import MissionEnd

DATA = Path(__file__).parent.parent / "data" / "qgc"


def test_good_v2_plan_maps_items_frames_and_fences() -> None:
    """Takeoff, relative/AMSL/above-terrain waypoints, hold, land, exclusion circle and polygon."""
    plan = load_mission_file(DATA / "good_v2.plan")
    assert plan.faults == []
    assert plan.takeoff_alt_rel_m == 6
    assert [w.alt_rel_m for w in plan.waypoints] == [8, 10, 8]  # 510 and 508 AMSL, home 500
    assert [w.hold_s for w in plan.waypoints] == [2, 0, 0]
    assert plan.waypoints[0].lat_deg == pytest.approx(47.3979)
    assert plan.mission_end is MissionEnd.LAND
    circle, polygon = plan.obstacles
    assert (circle.lat_deg, circle.lon_deg, circle.radius_m) == (47.39779, 8.54573, 3.0)
    frame = LocalFrame(47.3976, 8.546, 0.0)
    centre = frame.to_local(polygon.lat_deg, polygon.lon_deg)
    corner = frame.to_local(47.39766, 8.5461)
    assert polygon.radius_m == pytest.approx(math.hypot(corner.x - centre.x, corner.y - centre.y),
                                             abs=1e-3)


def test_every_fault_is_named_by_item_index_and_field() -> None:
    """Terrain frame, DO_CHANGE_SPEED, a survey, a negative hold, an inclusion circle: all named."""
    plan = load_mission_file(DATA / "faults_v2.plan")
    where = [fault.where for fault in plan.faults]
    assert where == [
        "mission.items[1].frame",
        "mission.items[2].command",
        "mission.items[3].complexItemType",
        "mission.items[4].params[0]",
        "geoFence.circles[0].inclusion",
    ], plan.faults
    text = " | ".join(str(f) for f in plan.faults)
    assert "terrain" in text and "DO_CHANGE_SPEED" in text and "survey" in text


def test_qgc_own_section_test_plan_refuses_its_mount_control_item() -> None:
    """QGC's SectionTest.plan (v1 items with coordinate): waypoints read, item 3 (205) refused."""
    plan = load_mission_file(DATA / "qgc_SectionTest.plan")
    assert [str(f) for f in plan.faults] == [
        "mission.items[3].command: command 205 not supported (16 waypoint, 22 takeoff, 21 land, "
        "20 rtl are)"
    ]
    assert len(plan.waypoints) == 3 and plan.takeoff_alt_rel_m == 20


def _plan(*items: dict[str, Any], **top: Any) -> dict[str, Any]:
    return {"fileType": "Plan", "mission": {"items": list(items),
            "plannedHomePosition": [47.0, 8.0, 400.0]}, **top}


def _wp(lat: float = 47.0001, lon: float = 8.0, alt: float = 10.0, **kw: Any) -> dict[str, Any]:
    return {"type": "SimpleItem", "command": 16, "frame": 3,
            "params": [0, 0, 0, None, lat, lon, alt], **kw}


@pytest.mark.parametrize(("document", "where", "words"), [
    ([], "(top level)", "JSON object"),
    ({"fileType": "Plan"}, "mission", "missing"),
    (_plan(), "mission.items", "empty"),
    (_plan(_wp(), {"type": "SimpleItem", "command": 20, "frame": 2, "params": [0] * 7}, _wp()),
     "mission.items[2].command", "after the mission's end"),
    (_plan(_wp(), {"type": "SimpleItem", "command": 22, "frame": 3,
                   "params": [0, 0, 0, None, 0, 0, 5]}),
     "mission.items[1].command", "TAKEOFF after a waypoint"),
    (_plan(_wp(lat=91.0)), "mission.items[0].params[4:6][0]", "latitude"),
    (_plan(_wp(alt=None)), "mission.items[0].params[6]", "NaN"),
    (_plan(_wp(lat=None)), "mission.items[0].params[4]", "without a position"),
    (_plan(_wp(frame=2)), "mission.items[0].frame", "frame 2"),
    (_plan(_wp(params=[0, 0])), "mission.items[0].params", "7 params"),
    (_plan(_wp(alt=0.1)), "mission.items[0].params[6]", "0.5"),
    (_plan(_wp(), geoFence={"version": 1, "polygon": [[47, 8], [47.1, 8], [47, 8.1]]}),
     "geoFence.polygon", "inclusion"),
    (_plan(_wp(), geoFence={"version": 2, "polygons": [
        {"polygon": [[47, 8], [47.1, 8], [47, 8.1]], "inclusion": True}]}),
     "geoFence.polygons[0].inclusion", "inclusion"),
    (_plan(_wp(), geoFence={"version": 2, "circles": [
        {"circle": {"center": [47.0001, 8.0], "radius": 5.0}, "inclusion": False}]}),
     "mission.items[0]", "exclusion zone"),
    (_plan(_wp(), rallyPoints={"points": [[47, 8, 10]], "version": 2}),
     "rallyPoints.points", "rally"),
    (_plan(_wp(frame=0), **{}) | {"mission": {"items": [_wp(frame=0)]}},
     "mission.items[0].frame", "plannedHomePosition"),
])
def test_plan_refusals(document: Any, where: str, words: str) -> None:
    """Each malformed or unsupported part of a .plan is one fault naming its place."""
    plan = parse_qgc_plan(document)
    assert [f.where for f in plan.faults] == [where], plan.faults
    assert words in plan.faults[0].message


def test_more_than_256_waypoints_refused() -> None:
    """A mission is at most 256 waypoints."""
    plan = parse_qgc_plan(_plan(*[_wp(lat=47.0 + i * 1e-5) for i in range(257)]))
    assert [f.where for f in plan.faults] == ["mission.items"]


def test_yaml_mission_and_its_faults(tmp_path: Path) -> None:
    """The project's YAML: local and GPS waypoints; faults name waypoints[i].field."""
    good = tmp_path / "m.yaml"
    good.write_text("mission_end: rtl\nwaypoints:\n  - {x_m: 5, y_m: 0, alt_rel_m: 3, hold_s: 1}\n"
                    "  - {lat_deg: 47.1, lon_deg: 8.2, alt_rel_m: 4}\n")
    plan = load_mission_file(good)
    assert plan.faults == [] and plan.mission_end is MissionEnd.RTL
    assert (plan.waypoints[0].x_m, plan.waypoints[1].lat_deg) == (5, 47.1)
    bad = parse_yaml_mission({"waypoints": [{"x_m": 1, "y_m": 0, "alt_rel_m": 2},
                                            {"x_m": 1, "alt_rel_m": 2},
                                            {"x_m": 1, "y_m": 1, "alt_rel_m": -1}],
                              "speed": 3})
    assert [f.where for f in bad.faults] == ["waypoints[1]", "waypoints[2].alt_rel_m", "speed"]


def test_enclosing_circle_holds_every_vertex() -> None:
    """The exclusion polygon's circle contains each vertex (never smaller than the polygon)."""
    points = [(47.0, 8.0), (47.0003, 8.0), (47.0001, 8.0006)]
    lat, lon, radius = enclosing_circle(points)
    frame = LocalFrame(lat, lon, 0.0)
    assert all(math.hypot(*frame.to_local(*p)) <= radius + 1e-3 for p in points)


_json = st.recursive(
    st.none() | st.booleans() | st.integers(-300, 300) | st.floats(allow_nan=False)
    | st.sampled_from(["Plan", "SimpleItem", "ComplexItem", "survey"]),
    lambda children: st.lists(children, max_size=8)
    | st.dictionaries(st.sampled_from(["fileType", "mission", "items", "params", "command",
                                       "frame", "type", "geoFence", "circles", "polygons",
                                       "version", "inclusion", "circle", "center", "radius",
                                       "polygon", "plannedHomePosition", "coordinate"]),
                      children, max_size=8),
    max_leaves=40,
)


@given(document=_json)
def test_fuzzed_plans_give_only_clean_faults(document: Any) -> None:
    """Any JSON value: a plan or faults with a place and a message, never an exception."""
    plan = parse_qgc_plan(document)
    assert all(f.where and f.message for f in plan.faults)
    assert plan.faults or plan.waypoints


def test_check_cli_exit_codes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`mapof-gcs mission --check`: 0 for a good plan, 2 listing each fault, 2 for non-JSON."""
    assert gcs_main(["mission", "--check", str(DATA / "good_v2.plan")]) == 0
    assert "3 waypoints, takeoff to 6 m, then land; 2 exclusion zones" in capsys.readouterr().out
    assert gcs_main(["mission", "--check", str(DATA / "faults_v2.plan")]) == 2
    err = capsys.readouterr().err
    assert "5 fault(s)" in err and "mission.items[3].complexItemType" in err
    broken = tmp_path / "broken.plan"
    broken.write_text("{")
    assert gcs_main(["mission", "--check", str(broken)]) == 2
    assert "not JSON" in capsys.readouterr().err
    json.loads((DATA / "good_v2.plan").read_text())


def test_land_with_a_position_is_a_last_waypoint_at_the_altitude_flown() -> None:
    """LAND at a position: a waypoint there at the previous altitude, then mission_end land."""
    land = {"type": "SimpleItem", "command": 21, "frame": 3,
            "params": [0, 0, 0, None, 47.0002, 8.0, 0]}
    plan = parse_qgc_plan(_plan(_wp(alt=7.0), land))
    assert plan.faults == [] and plan.mission_end is MissionEnd.LAND
    assert [(w.lat_deg, w.alt_rel_m) for w in plan.waypoints] == [(47.0001, 7.0), (47.0002, 7.0)]
