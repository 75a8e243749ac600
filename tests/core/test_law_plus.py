"""mapof_plus: the fleet-grade law's behaviours (passing side, swaps, escape, filter, routes)."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mapof_service.core.dynamics import SecondOrderParams
from mapof_service.core.fleet_sim import FleetDrone, simulate_fleet
from mapof_service.core.geometry import NonFiniteInputError, Obstacle, Vec2
from mapof_service.core.goals import check_goal
from mapof_service.core.law import MapofParams, PaperConditionWarning
from mapof_service.core.law_plus import (
    MapofPlusLaw,
    MapofPlusParams,
    PeerState,
    _solve,
    acting_distance_m,
    plan_route,
    plan_route_yielding,
)
from mapof_service.core.shortest_path import Disc, shortest_path_length

with warnings.catch_warnings():
    warnings.simplefilter("ignore", PaperConditionWarning)
    PARAMS = MapofParams(k_eta=1, k_g=2, k_zeta=2, r_m=3, r_d=6, temp_target_distance_m=8)
DYNAMICS = SecondOrderParams(
    mass_kg=0.619, k_d=3.0, dt_s=0.01, t_max_s=60.0, arrival_tolerance_m=0.3, max_speed_m_s=2.0
)
REPO = Path(__file__).resolve().parents[2]


def circle_swap(count: int, radius_m: float = 10.0) -> list[FleetDrone]:
    """``count`` drones evenly on a circle, each flying to the diametrically opposite point."""
    drones = []
    for k in range(count):
        angle = math.tau * k / count
        start = Vec2(radius_m * math.cos(angle), radius_m * math.sin(angle))
        drones.append(FleetDrone(start, Vec2(-start.x, -start.y), f"uav{k + 1}"))
    return drones


def test_head_on_pair_passes_both_on_their_right() -> None:
    """An exact head-on pair arrives; each swerves to its own right (one rule), ≥ r_m apart."""
    drones = [
        FleetDrone(Vec2(-10.0, 0.0), Vec2(10.0, 0.0), "uav1"),
        FleetDrone(Vec2(10.0, 0.0), Vec2(-10.0, 0.0), "uav2"),
    ]
    result = simulate_fleet(
        drones, [], PARAMS, DYNAMICS, vehicle="copter", control_period_s=0.05
    )
    assert result.all_reached
    assert result.min_separation_m >= PARAMS.r_m
    # uav1 flies east: its right is south (y < 0); uav2 flies west: its right is north.
    east_bound, west_bound = (run.trajectory for run in result.runs)
    assert min(p.y for p in east_bound) < -0.5 and max(p.y for p in east_bound) < 0.05
    assert max(p.y for p in west_bound) > 0.5 and min(p.y for p in west_bound) > -0.05


@pytest.mark.parametrize("vehicle", ["copter", "paper"])
def test_symmetric_four_way_swap_arrives(vehicle: str) -> None:
    """Four drones swapping through one point (exactly symmetric) all arrive, never < r_m apart."""
    result = simulate_fleet(
        circle_swap(4), [], PARAMS, DYNAMICS, vehicle=vehicle,  # type: ignore[arg-type]
        control_period_s=0.05,
    )
    assert result.all_reached
    assert result.min_separation_m >= PARAMS.r_m
    assert max(run.path_length_m for run in result.runs) < 1.15 * 20.0


def test_the_paper_law_deadlocks_where_mapof_plus_passes() -> None:
    """The same exact head-on swap deadlocks under the paper's law (the reason for mapof_plus)."""
    drones = circle_swap(2)
    paper = simulate_fleet(
        drones, [], PARAMS, DYNAMICS.model_copy(update={"t_max_s": 30.0}), law="mapof",
        vehicle="copter", control_period_s=0.05,
    )
    assert not paper.all_reached


def test_goal_inside_a_circle_is_refused_and_has_no_route() -> None:
    """A goal inside a static obstacle's security circle: check_goal refuses it, no route plans."""
    obstacles = [Obstacle(5.0, 0.0)]
    goal = Vec2(6.0, 0.5)
    verdict = check_goal(goal, obstacles, PARAMS.r_m)
    assert not verdict.valid and "obstacle 0" in verdict.reason
    assert plan_route(Vec2(-10.0, 0.0), goal, obstacles, PARAMS, MapofPlusParams()) is None


def test_a_yielded_peer_shutting_the_goal_drops_out_of_the_re_plan() -> None:
    """A yielded-to peer's disc over the goal: the re-plan routes round the statics alone and
    says so; with a way left round the peer the route keeps it as an obstacle."""
    statics = [Obstacle(0.0, 0.0)]
    goal = Vec2(12.0, 0.0)
    over_goal = (Obstacle(12.0, 0.0, 1.0),)
    route, dropped = plan_route_yielding(
        Vec2(-12.0, 0.0), goal, statics, over_goal, PARAMS, MapofPlusParams()
    )
    assert dropped and route is not None
    assert route == plan_route(Vec2(-12.0, 0.0), goal, statics, PARAMS, MapofPlusParams())
    beside = (Obstacle(6.0, 0.0, 1.0),)
    route, dropped = plan_route_yielding(
        Vec2(-12.0, 0.0), goal, statics, beside, PARAMS, MapofPlusParams()
    )
    assert not dropped and route is not None
    assert route == plan_route(Vec2(-12.0, 0.0), goal, [*statics, *beside], PARAMS,
                               MapofPlusParams())


def test_dropping_yield_discs_keeps_newer_ones() -> None:
    """drop_yield_discs forgets only the discs a re-plan saw: a newer deadlock's discs stay."""
    law = MapofPlusLaw(PARAMS, MapofPlusParams(), "uav1")
    law.set_static_obstacles([Obstacle(0.0, 0.0)])
    first = (Obstacle(12.0, 0.0, 1.0),)
    law._yield_discs = first  # as _yield_if_deadlocked sets it
    law.drop_yield_discs((Obstacle(3.0, 3.0, 1.0),))
    assert law.yield_discs == first
    law.drop_yield_discs(first)
    assert law.yield_discs == () and law.planning_obstacles == law.obstacles


def test_peer_right_on_top_escapes() -> None:
    """Two drones on the same spot are pushed apart (ties by id) and end beyond r_m."""
    law_a = MapofPlusLaw(PARAMS, MapofPlusParams(), "uav1")
    law_b = MapofPlusLaw(PARAMS, MapofPlusParams(), "uav2")
    here = Vec2(0.0, 0.0)
    still = Vec2(0.0, 0.0)
    command_a = law_a.command(here, still, Vec2(0.0, 10.0), [PeerState("uav2", here, still)])
    command_b = law_b.command(here, still, Vec2(0.0, 10.0), [PeerState("uav1", here, still)])
    assert command_a.mode == command_b.mode == "escape"
    # Opposite, non-vanishing escapes.
    assert math.hypot(*command_a.velocity) > 0.5
    dot = command_a.velocity.x * command_b.velocity.x + command_a.velocity.y * command_b.velocity.y
    assert dot < 0.0
    drones = [
        FleetDrone(here, Vec2(0.0, 10.0), "uav1"), FleetDrone(here, Vec2(0.0, -10.0), "uav2")
    ]
    result = simulate_fleet(drones, [], PARAMS, DYNAMICS, vehicle="copter", control_period_s=0.05)
    assert result.all_reached
    final = [run.trajectory[-1] for run in result.runs]
    assert math.dist(final[0], final[1]) > PARAMS.r_m


def test_giving_way_is_reported_for_moving_peers_only() -> None:
    """PlusCommand.giving_way: a moving head-on peer shapes the command; a still one or none not."""
    law = MapofPlusLaw(PARAMS, MapofPlusParams(), "uav1")
    here, east = Vec2(0.0, 0.0), Vec2(2.0, 0.0)
    free = law.command(here, east, Vec2(20.0, 0.0), [])
    assert free.mode == "goal" and not free.giving_way
    coming = PeerState("uav2", Vec2(6.0, 0.0), Vec2(-2.0, 0.0))
    passing = law.command(here, east, Vec2(20.0, 0.0), [coming])
    assert passing.mode == "avoid_peer" and passing.giving_way
    # A standoff: the peer in the way does not move (cooperative, so not a static disc).
    standing = PeerState("uav2", Vec2(4.5, 0.0), Vec2(0.0, 0.0))
    standoff = MapofPlusLaw(PARAMS, MapofPlusParams(), "uav1").command(
        here, Vec2(0.0, 0.0), Vec2(20.0, 0.0), [standing]
    )
    assert standoff.peer_id == "uav2" or standoff.filter_active
    assert not standoff.giving_way


def test_peer_hovering_at_the_goal_makes_the_drone_hold_short() -> None:
    """A peer hovering on the goal: the drone stops short, outside the separation, no chatter."""
    plus = MapofPlusParams()
    law = MapofPlusLaw(PARAMS, plus, "uav1")
    goal = Vec2(10.0, 0.0)
    position, velocity = Vec2(0.0, 0.0), Vec2(0.0, 0.0)
    modes = set()
    for _ in range(600):  # 30 s at 20 Hz, a first-order vehicle
        command = law.command(position, velocity, goal, [PeerState("uav2", goal, Vec2(0, 0))])
        modes.add(command.mode)
        velocity = command.velocity
        position = Vec2(position.x + velocity.x * 0.05, position.y + velocity.y * 0.05)
    assert modes <= {"hold_short", "filtered", "escape"} and "hold_short" in modes
    distance = math.dist(position, goal)
    assert PARAMS.r_m <= distance <= PARAMS.r_m + 2.0
    assert math.hypot(*velocity) < 0.05


def test_fig3_under_mapof_plus_arrives_clear_and_near_shortest() -> None:
    """Fig. 3 starts under mapof_plus: arrive, clearance ≥ r_m, path ≤ 1.03 × shortest."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PaperConditionWarning)
        params = MapofParams(k_eta=1, k_g=2, k_zeta=2, r_m=2, r_d=4, temp_target_distance_m=3)
    obstacles = [Obstacle(6.0, 0.0), Obstacle(12.5, 3.5), Obstacle(18.0, -1.0)]
    goal = Vec2(24.0, 2.0)
    dynamics = DYNAMICS.model_copy(update={"arrival_tolerance_m": 0.05})
    for start in (Vec2(-2.0, 3.0), Vec2(-2.0, 3.0 - 8 / 1.7), Vec2(-2.0, 3.0 - 16 / 1.7)):
        result = simulate_fleet(
            [FleetDrone(start, goal)], obstacles, params, dynamics, vehicle="paper",
            control_period_s=0.05,
        )
        shortest = shortest_path_length(start, goal, [Disc(o.x_m, o.y_m, 2.0) for o in obstacles])
        assert shortest is not None
        run = result.runs[0]
        assert run.reached
        assert run.min_clearance_m >= params.r_m
        assert run.path_length_m <= 1.03 * shortest


def test_route_polyline_stays_outside_the_security_circles() -> None:
    """The planned route's points and chords keep out of every r_m circle of a dense field."""
    obstacles = [Obstacle(x, y) for x, y in [(0, 0), (4, 1), (2, 5), (-3, 4), (6, -4), (-5, -3)]]
    route = plan_route(Vec2(-15.0, 0.0), Vec2(15.0, 1.0), obstacles, PARAMS, MapofPlusParams())
    assert route is not None
    for a, b in zip(route.points, route.points[1:], strict=False):
        for k in range(21):
            x = a.x + (b.x - a.x) * k / 20
            y = a.y + (b.y - a.y) * k / 20
            assert min(math.hypot(x - o.x_m, y - o.y_m) for o in obstacles) >= PARAMS.r_m


def test_overlapping_circles_are_one_cluster_passed_on_the_outside() -> None:
    """Without a route, a wall of overlapping circles is passed round its end, never through it."""
    wall = [Obstacle(0.0, y) for y in (-4.0, -1.5, 1.0, 3.5)]
    plus = MapofPlusParams(route=False)
    result = simulate_fleet(
        [FleetDrone(Vec2(-12.0, 0.3), Vec2(12.0, 0.0))], wall, PARAMS, DYNAMICS,
        plus=plus, vehicle="copter", control_period_s=0.05,
    )
    assert result.all_reached
    assert result.min_clearance_m >= PARAMS.r_m - 0.05


def test_non_finite_input_is_refused_naming_it() -> None:
    """NaN in the position or a peer raises NonFiniteInputError naming it."""
    law = MapofPlusLaw(PARAMS, MapofPlusParams(), "uav1")
    with pytest.raises(NonFiniteInputError, match="position"):
        law.command(Vec2(math.nan, 0.0), Vec2(0.0, 0.0), Vec2(1.0, 1.0))
    with pytest.raises(NonFiniteInputError, match="uav2"):
        law.command(
            Vec2(0.0, 0.0), Vec2(0.0, 0.0), Vec2(1.0, 1.0),
            [PeerState("uav2", Vec2(math.inf, 0.0), Vec2(0.0, 0.0))],
        )


def test_acting_distance_grows_with_speed_and_horizon() -> None:
    """D_act = separation + 2·v·horizon: beyond r_d at 2 m/s with the default 4 s horizon."""
    plus = MapofPlusParams()
    assert acting_distance_m(PARAMS, plus, 2.0) > PARAMS.r_d
    assert acting_distance_m(PARAMS, plus, 2.0) == pytest.approx(
        PARAMS.r_m + plus.safety_margin_m + plus.peer_conflict_margin_m + 16.0
    )


half_planes = st.lists(
    st.tuples(st.floats(-math.pi, math.pi), st.floats(-2.5, 1.0)), min_size=1, max_size=6
)


@settings(max_examples=150, deadline=None)
@given(half_planes, st.floats(-3, 3), st.floats(-3, 3))
def test_filter_lp_meets_every_feasible_constraint(
    planes: list[tuple[float, float]], px: float, py: float
) -> None:
    """When the half-planes n·v ≥ b meet inside the speed disc, the LP's answer satisfies them."""
    constraints = [(math.cos(a), math.sin(a), b) for a, b in planes]
    result = _solve([], constraints, Vec2(px, py), 2.0)
    assert math.hypot(*result) <= 2.0 + 1e-9
    # Feasible when some grid velocity meets every constraint with room to spare.
    grid = [(x / 10, y / 10) for x in range(-20, 21) for y in range(-20, 21)]
    feasible = any(
        math.hypot(*v) <= 2.0
        and all(nx * v[0] + ny * v[1] >= b + 1e-3 for nx, ny, b in constraints)
        for v in grid
    )
    if feasible:
        for nx, ny, b in constraints:
            assert nx * result.x + ny * result.y >= b - 1e-7


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    st.integers(2, 4),
    st.floats(0.0, math.tau),
    st.lists(st.floats(-0.6, 0.6), min_size=4, max_size=4),
    st.floats(0.0, 0.15),
)
def test_realised_separation_holds_under_an_unmodelled_lag(
    count: int, rotation: float, jitter: list[float], delay_s: float
) -> None:
    """Random 2-4-drone encounters on the copter model with an extra command delay the filter does
    not model: the realised separation stays ≥ r_m − 0.05 m."""
    drones = []
    for k in range(count):
        angle = rotation + math.tau * k / count + jitter[k]
        start = Vec2(10.0 * math.cos(angle), 10.0 * math.sin(angle))
        back = angle + math.pi + jitter[(k + 1) % 4]
        drones.append(FleetDrone(start, Vec2(10.0 * math.cos(back), 10.0 * math.sin(back)),
                                 f"uav{k + 1}"))
    if min(math.dist(a.goal, b.goal) for a in drones for b in drones if a is not b) < 4.0:
        return  # goals closer than the separation cannot both be reached
    result = simulate_fleet(
        drones, [], PARAMS, DYNAMICS.model_copy(update={"t_max_s": 40.0}),
        vehicle="copter", control_period_s=0.05, command_delay_s=delay_s,
    )
    assert result.min_separation_m >= PARAMS.r_m - 0.05


def test_a_moving_obstacle_that_does_not_avoid_is_passed_clear() -> None:
    """A UAV flying straight at the drone (F1 alone, not cooperating) is dodged, ≥ r_m apart."""
    drones = [
        FleetDrone(Vec2(-12.0, 0.0), Vec2(12.0, 0.0), "uav1"),
        FleetDrone(Vec2(12.0, 0.3), Vec2(-12.0, 0.3), "intruder", avoids=False),
    ]
    result = simulate_fleet(
        drones, [], PARAMS, DYNAMICS, vehicle="copter", control_period_s=0.05
    )
    assert result.runs[0].reached
    assert result.min_separation_m >= PARAMS.r_m


def test_corridor_deadlock_the_lower_id_yields_the_other_way_round() -> None:
    """Two drones meeting head-on in a channel too narrow for both: the lower id re-plans round
    the outside, the other goes through, both arrive and never come within r_m."""
    walls = [Obstacle(x, y) for x in (-4.0, -2.0, 0.0, 2.0, 4.0) for y in (-3.7, 3.7)]
    drones = [
        FleetDrone(Vec2(-14.0, 0.2), Vec2(14.0, 0.0), "uav1"),
        FleetDrone(Vec2(14.0, -0.2), Vec2(-14.0, 0.0), "uav2"),
    ]
    result = simulate_fleet(
        drones, walls, PARAMS, DYNAMICS.model_copy(update={"t_max_s": 90.0}), vehicle="copter",
        control_period_s=0.05,
    )
    assert result.all_reached
    assert result.min_separation_m >= PARAMS.r_m
    assert result.min_clearance_m >= PARAMS.r_m - 0.05
    yielder, keeper = result.runs
    assert yielder.path_length_m > keeper.path_length_m + 10.0  # uav1 went the other way round
