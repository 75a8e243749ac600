"""Issue 10: the 4-drone demo fleet, predicted with the services' law use (demo/predict.py)."""

from __future__ import annotations

import pytest

from mapof_service.demo.predict import predict_demo, service_config
from mapof_service.demo.scenario import default_scenario

pytestmark = pytest.mark.filterwarnings("ignore::mapof_service.core.law.PaperConditionWarning")


def test_demo_fleet_waits_longer_than_stuck_time_yet_none_is_held_as_stuck() -> None:
    """The cause pinned: uav1 gives way > stuck_time_s (the real stack held it); now excused."""
    scenario = default_scenario()
    config = service_config(scenario)
    assert config.control.vehicle_radius_m == 0.5  # peers kept r_m + 1 m + margins apart
    prediction = predict_demo(scenario, config)
    result = prediction.result
    assert result.all_reached
    assert result.min_separation_m >= scenario.mapof.r_m
    assert result.min_clearance_m >= scenario.mapof.r_m
    stuck_time = config.failsafe.stuck_time_s
    waits = {run.drone.uav_id: run.longest_no_progress_s for run in result.runs}
    # The meeting in the middle: one drone waits and backs off for longer than stuck_time_s
    # while the others pass (what the plain stuck detector held on the real stack) ...
    assert max(waits.values()) > stuck_time, waits
    # ... but all of that wait is giving way to moving peers or flying the route: not stuck.
    assert all(run.longest_stall_s < 0.5 * stuck_time for run in result.runs), [
        (run.drone.uav_id, run.longest_stall_s) for run in result.runs
    ]
    assert prediction.held_as_stuck() == []
