"""The simulator reproduces the seed paper's results and measures the additive APF."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from mapof_service.commands.simulate import StartResult, run_scenario
from mapof_service.core.dynamics import SecondOrderParams, second_order_step
from mapof_service.core.geometry import Vec2
from mapof_service.core.law import MapofParams, PaperConditionWarning
from mapof_service.core.simulator import AgentSpec, LawChoice, simulate
from mapof_service.scenario import Scenario, load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "configs" / "scenarios"


def scenario(name: str) -> Scenario:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PaperConditionWarning)
        return load_scenario(SCENARIOS / name)


@pytest.fixture(scope="module")
def fig3() -> list[StartResult]:
    return run_scenario(scenario("paper_fig3.yaml"), LawChoice.MAPOF)


def test_fig3_every_start_arrives_without_entering_a_security_circle(
    fig3: list[StartResult],
) -> None:
    """Fig. 3: all three starts reach the goal, clearance >= r_m, at most 6 switches each."""
    for result in fig3:
        assert result.run.reached
        assert result.run.min_clearance_m >= 2.0
        assert result.run.switches <= 6


def test_fig3_middle_start_matches_the_paper_path_lengths(fig3: list[StartResult]) -> None:
    """Start i = 1: MAPOF path within 2 % of 27.10 m, shortest path within 1.5 % of 26.55 m."""
    middle = fig3[1]
    assert middle.start == pytest.approx((-2.0, 3.0 - 8.0 / 1.7), abs=1e-4)
    assert middle.run.path_length_m == pytest.approx(27.10, rel=0.02)
    assert middle.shortest_path_m == pytest.approx(26.55, rel=0.015)


def test_paper_test1_arrives_with_clearance() -> None:
    """Test 1 (two fixed obstacles): reaches, clearance >= r_m, <= 6 switches, path ~ 22.2 m."""
    (result,) = run_scenario(scenario("paper_test1.yaml"), LawChoice.MAPOF)
    assert result.run.reached
    assert result.run.min_clearance_m >= 2.0
    assert result.run.switches <= 6
    assert result.run.path_length_m == pytest.approx(22.2, rel=0.02)
    assert result.shortest_path_m == pytest.approx(20.9, rel=0.01)


def test_paper_test2_avoids_the_moving_uav_at_about_r_m() -> None:
    """Test 2 (moving UAV): reaches, min separation ~ r_m = 3 m, <= 6 switches, no shortest path."""
    (result,) = run_scenario(scenario("paper_test2.yaml"), LawChoice.MAPOF)
    assert result.run.reached
    assert result.run.min_clearance_m == pytest.approx(3.0, abs=0.25)
    assert result.run.switches <= 6
    assert result.shortest_path_m is None
    assert len(result.moving_runs) == 1
    assert result.moving_runs[0].path_length_m > 10.0


def test_additive_apf_enters_the_security_circles_mapof_keeps_out(fig3: list[StartResult]) -> None:
    """The paper's foil, measured: additive APF cuts inside r_m on Fig. 3; MAPOF does not."""
    apf = run_scenario(scenario("paper_fig3.yaml"), LawChoice.APF)
    assert all(r.run.reached for r in apf)
    assert min(r.run.min_clearance_m for r in apf) < 2.0
    assert min(r.run.min_clearance_m for r in fig3) >= 2.0


def test_symmetric_crossing_of_two_mapof_uavs_deadlocks() -> None:
    """Seed note 10: two drones both running MAPOF in an exact 90-degree crossing never arrive."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PaperConditionWarning)
        params = MapofParams(k_eta=1, k_g=2, k_zeta=2, r_m=3, r_d=6, temp_target_distance_m=8)
    dynamics = SecondOrderParams(
        mass_kg=0.619,
        k_d=3.0,
        dt_s=0.005,
        t_max_s=120.0,
        arrival_tolerance_m=0.1,
        max_speed_m_s=2.0,
    )
    runs = simulate(
        [
            AgentSpec(Vec2(-20.0, 0.0), Vec2(20.0, 0.0)),
            AgentSpec(Vec2(0.0, -20.0), Vec2(0.0, 20.0)),
        ],
        [],
        params,
        dynamics,
    )
    assert not any(run.reached for run in runs)
    assert all(run.switches > 100 for run in runs)


def test_head_on_encounter_of_two_mapof_uavs_passes() -> None:
    """Seed note 10: a head-on encounter with a small offset gets through with few switches."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PaperConditionWarning)
        params = MapofParams(k_eta=1, k_g=2, k_zeta=2, r_m=3, r_d=6, temp_target_distance_m=8)
    dynamics = SecondOrderParams(
        mass_kg=0.619,
        k_d=3.0,
        dt_s=0.002,
        t_max_s=120.0,
        arrival_tolerance_m=0.1,
        max_speed_m_s=2.0,
    )
    runs = simulate(
        [
            AgentSpec(Vec2(-20.0, 0.0), Vec2(20.0, -1.0)),
            AgentSpec(Vec2(20.0, -3.0), Vec2(-20.0, 2.4)),
        ],
        [],
        params,
        dynamics,
    )
    assert all(run.reached for run in runs)
    assert all(run.min_clearance_m >= 3.0 for run in runs)
    assert all(run.switches <= 6 for run in runs)


def test_speed_limit_caps_the_velocity() -> None:
    """With max_speed_m_s the integrated velocity never exceeds the limit."""
    x, y, vx, vy = 0.0, 0.0, 0.0, 0.0
    for _ in range(2000):
        x, y, vx, vy = second_order_step(
            x, y, vx, vy, 50.0, 0.0, mass_kg=0.619, k_d=3.0, dt_s=0.001, max_speed_m_s=1.5
        )
        assert (vx * vx + vy * vy) ** 0.5 <= 1.5 + 1e-12
    assert vx == pytest.approx(1.5)


def test_unlimited_model_reaches_terminal_velocity_f_over_kd() -> None:
    """Without a limit, a constant force F settles at v = F / k_d (the dissipation balance)."""
    vx = 0.0
    x = y = vy = 0.0
    for _ in range(20000):
        x, y, vx, vy = second_order_step(x, y, vx, vy, 6.0, 0.0, mass_kg=0.619, k_d=3.0, dt_s=0.001)
    assert vx == pytest.approx(2.0, rel=1e-4)
