"""End to end: the README's demo scenario, flown exactly as ``mapof-service demo`` flies it."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from mapof_service.demo.runner import format_outcome, run_demo
from mapof_service.demo.scenario import default_scenario

pytestmark = [
    pytest.mark.timeout(240),
    pytest.mark.filterwarnings("ignore::mapof_service.core.law.PaperConditionWarning"),
]


async def test_demo_scenario_succeeds(tmp_path: Path) -> None:
    """The default demo (4 drones, issue 10: none held as stuck while giving way): all arrive,
    land and disarm, never closer than r_m, within the speed bound."""
    scenario = default_scenario()
    output = io.StringIO()
    outcome = await run_demo(scenario, tmp_path / "demo", stream=output, tty=False)
    report = format_outcome(outcome)
    assert outcome.exit_code == 0, f"{report}\n{output.getvalue()[-3000:]}"
    r_m = scenario.mapof.r_m
    for drone in outcome.summary.drones:
        assert drone.arrived, report
        assert drone.min_separation_m >= r_m, report
        assert drone.min_obstacle_clearance_m >= r_m, report
        assert drone.switches > 0, report  # it did avoid: the law switched regions
        # The simulators boot with ArduCopter's 10 m/s: the bound is the service's own doing.
        assert drone.max_speed_m_s <= scenario.max_speed_m_s + 0.3, report
    assert outcome.landed
    assert outcome.plot_path is not None and outcome.plot_path.stat().st_size > 10_000
    logs = sorted(p.name for p in outcome.flight_log_dir.glob("*.jsonl"))
    assert [name.split("-")[0] for name in logs] == [d.uav_id for d in scenario.drones], logs
    assert "OK: every drone arrived" in report
