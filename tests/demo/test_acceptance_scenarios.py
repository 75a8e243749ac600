"""The SITL acceptance scenarios of issue 12: valid fleet files with the documented geometry."""

from __future__ import annotations

from pathlib import Path

from mapof_service.demo.scenario import default_scenario, load_fleet_scenario

FLEET = Path(__file__).resolve().parents[2] / "configs" / "fleet"


def test_crossing_2_is_issue_5s_demo_geometry() -> None:
    """configs/fleet/crossing-2.yaml keeps the 2-drone demo of issue 5 (the default before 10)."""
    crossing = load_fleet_scenario(FLEET / "crossing-2.yaml")
    assert [(d.uav_id, d.start, d.goal) for d in crossing.drones] == [
        ("uav1", (-20.0, 0.0), (20.0, -1.0)),
        ("uav2", (20.0, -3.0), (-20.0, 2.4)),
    ]
    default = default_scenario()
    same = {"origin", "altitude_m", "max_speed_m_s", "mapof", "control_law", "obstacles"}
    assert crossing.model_dump(include=same) == default.model_dump(include=same)


def test_head_on_2_is_an_exact_head_on_pair() -> None:
    """configs/fleet/head-on-2.yaml: two drones swap the ends of one line, no obstacles."""
    head_on = load_fleet_scenario(FLEET / "head-on-2.yaml")
    one, two = head_on.drones
    assert one.start == two.goal and two.start == one.goal
    assert one.start[1] == one.goal[1] == 0.0 and not head_on.obstacles
