"""Fleet scenario files and the generated opposing-lanes layout."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from mapof_service.demo.scenario import (
    DEFAULT_SCENARIO_PATH,
    FleetScenarioError,
    default_scenario,
    load_fleet_scenario,
    opposing_lanes,
)

pytestmark = pytest.mark.filterwarnings("ignore::mapof_service.core.law.PaperConditionWarning")


def test_default_scenario_is_the_issue_layout() -> None:
    """configs/fleet/demo.yaml holds issue 10's fleet: head-on and crossing pairs, radii, speed."""
    scenario = load_fleet_scenario(DEFAULT_SCENARIO_PATH)
    assert [(d.uav_id, d.start, d.goal) for d in scenario.drones] == [
        ("uav1", (-20.0, 0.0), (20.0, 0.0)),
        ("uav2", (20.0, 0.0), (-20.0, 0.0)),
        ("uav3", (-12.0, -16.0), (12.0, 16.0)),
        ("uav4", (12.0, -16.0), (-12.0, 16.0)),
    ]
    assert [(o.x_m, o.y_m) for o in scenario.obstacles] == [(-8.0, -0.5), (8.0, -1.5)]
    assert (scenario.mapof.r_m, scenario.mapof.r_d, scenario.mapof.temp_target_distance_m) == (
        3.0,
        6.0,
        8.0,
    )
    assert scenario.altitude_m == 5.0 and scenario.max_speed_m_s == 0.85


def test_duplicate_drone_ids_are_refused_by_name(tmp_path: Path) -> None:
    """Two drones with one id: the error names the drones key and the repeated id."""
    path = tmp_path / "dup.yaml"
    text = DEFAULT_SCENARIO_PATH.read_text(encoding="utf-8").replace("uav_id: uav2", "uav_id: uav1")
    path.write_text(text, encoding="utf-8")
    with pytest.raises(FleetScenarioError, match=r"drones.*unique.*uav1"):
        load_fleet_scenario(path)


def test_start_inside_an_obstacle_security_circle_is_refused(tmp_path: Path) -> None:
    """A start within r_m of an obstacle is refused, naming the drone and the obstacle."""
    path = tmp_path / "bad.yaml"
    text = DEFAULT_SCENARIO_PATH.read_text(encoding="utf-8").replace(
        "start: [-20.0, 0.0]", "start: [-9.0, 0.0]"
    )
    path.write_text(text, encoding="utf-8")
    with pytest.raises(FleetScenarioError, match=r"uav1\.start.*obstacle at \(-8, -0\.5\)"):
        load_fleet_scenario(path)


def test_bad_value_error_names_key_and_value(tmp_path: Path) -> None:
    """A wrong type in the file: the message names the key path and the given value."""
    path = tmp_path / "bad.yaml"
    text = DEFAULT_SCENARIO_PATH.read_text(encoding="utf-8").replace(
        "max_speed_m_s: 0.85", "max_speed_m_s: fast"
    )
    path.write_text(text, encoding="utf-8")
    with pytest.raises(FleetScenarioError, match=r"max_speed_m_s.*'fast'"):
        load_fleet_scenario(path)


@pytest.mark.parametrize("count", [2, 3, 4, 5, 6, 8, 12, 16])
def test_opposing_lanes_alternate_directions_and_cross(count: int) -> None:
    """--drones N: N valid drones, alternately east- and westbound, each to the mirrored lane."""
    base = load_fleet_scenario(DEFAULT_SCENARIO_PATH)
    scenario = opposing_lanes(count, base)
    assert len(scenario.drones) == count
    assert len({d.uav_id for d in scenario.drones}) == count
    for index, drone in enumerate(scenario.drones):
        eastbound = index % 2 == 0
        assert (drone.goal[0] > drone.start[0]) == eastbound
        assert math.isclose(abs(drone.goal[0] - drone.start[0]), 40.0)
    assert scenario.mapof == base.mapof and scenario.max_speed_m_s == base.max_speed_m_s


@pytest.mark.parametrize("count", [0, 1, 17])
def test_opposing_lanes_refuses_counts_outside_2_to_16(count: int) -> None:
    """--drones outside 2..16 is refused with the allowed range in the message."""
    with pytest.raises(FleetScenarioError, match="between 2 and 16"):
        opposing_lanes(count, load_fleet_scenario(DEFAULT_SCENARIO_PATH))


def test_built_in_default_equals_the_config_file() -> None:
    """The demo's built-in default scenario is exactly configs/fleet/demo.yaml."""
    assert default_scenario() == load_fleet_scenario(DEFAULT_SCENARIO_PATH)
