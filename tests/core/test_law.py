"""The MAPOF law: regions, forces, degenerate inputs and the symmetries it must respect."""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Sequence

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from mapof_service.core.geometry import NonFiniteInputError, Obstacle, ObstacleArray, Vec2
from mapof_service.core.law import (
    REGION_ATTRACT,
    REGION_AVOID_P1,
    REGION_AVOID_P2,
    REGION_REPEL,
    LawResult,
    MapofParams,
    PaperConditionWarning,
    mapof_law,
    partition_around,
)

with warnings.catch_warnings():
    warnings.simplefilter("ignore", PaperConditionWarning)
    PARAMS = MapofParams(
        k_eta=1.0, k_g=2.0, k_zeta=2.0, r_m=2.0, r_d=4.0, temp_target_distance_m=3.0
    )

GOAL = Vec2(10.0, 0.0)
OBSTACLE = Obstacle(0.0, 0.0)


def law(
    position: tuple[float, float],
    goal: tuple[float, float] = GOAL,
    obstacles: Sequence[Obstacle] | None = None,
    previous: LawResult | None = None,
) -> LawResult:
    obstacles = [OBSTACLE] if obstacles is None else obstacles
    return mapof_law(Vec2(*position), Vec2(*goal), obstacles, PARAMS, previous)


# --- regions and forces -------------------------------------------------------------------------


def test_no_obstacle_in_range_attracts_to_goal() -> None:
    """Far from every obstacle the law is F1 = k_eta (eta - xi), region 1, no partition."""
    result = law((-20.0, 5.0))
    assert result.region == REGION_ATTRACT
    assert result.force == pytest.approx((PARAMS.k_eta * 30.0, PARAMS.k_eta * -5.0))
    assert result.obstacle_index is None and result.partition is None


def test_shadow_left_half_is_region_3_pulled_to_left_target() -> None:
    """Behind the obstacle (seen from the goal), left of the line: region 3 towards g2*."""
    result = law((-3.0, 0.5))
    assert result.region == REGION_AVOID_P1
    assert result.partition is not None
    g2 = result.partition.g2
    assert g2 == pytest.approx((0.0, 3.0))  # n is the left normal of +x, D = 3 m
    assert result.force == pytest.approx((2.0 * (0.0 + 3.0), 2.0 * (3.0 - 0.5)))


def test_shadow_right_half_is_region_2_pulled_to_right_target() -> None:
    """The mirror case: right of the line, region 2 towards g1* = zeta - D n."""
    result = law((-3.0, -0.5))
    assert result.region == REGION_AVOID_P2
    assert result.force == pytest.approx((2.0 * 3.0, 2.0 * (-3.0 + 0.5)))


def test_outside_shadow_cone_is_region_1_even_inside_detection() -> None:
    """Inside r_d but with a clear line to the goal (beside the obstacle) the UAV is attracted."""
    result = law((-1.0, 3.5))
    assert result.region == REGION_ATTRACT
    assert result.obstacle_index == 0


def test_between_obstacle_and_goal_is_region_1() -> None:
    """In front of the obstacle (on the goal's side) nothing blocks the goal: region 1."""
    assert law((3.0, 0.1)).region == REGION_ATTRACT


def test_inside_security_circle_repels() -> None:
    """Inside r_m the force is F4 = -k_zeta (zeta - xi)."""
    result = law((-1.0, 1.0))
    assert result.region == REGION_REPEL
    assert result.force == pytest.approx((-2.0, 2.0))


def test_partition_points_match_the_paper_geometry() -> None:
    """The angle mu is the goal direction, theta = atan(r_m/|eta-zeta|), p1/p2 on the normal."""
    partition = partition_around(Vec2(0.0, 10.0), Obstacle(0.0, 0.0), PARAMS)
    assert partition.mu_rad == pytest.approx(math.pi / 2)
    assert partition.theta_rad == pytest.approx(math.atan(2.0 / 10.0))
    assert partition.p1 == pytest.approx((-2.0, 0.0))
    assert partition.p2 == pytest.approx((2.0, 0.0))
    assert partition.g2 == pytest.approx((-3.0, 0.0))
    assert partition.g1 == pytest.approx((3.0, 0.0))


def test_obstacle_radius_grows_both_circles() -> None:
    """An obstacle of radius 1 m has security radius r_m + 1 and detection radius r_d + 1."""
    big = [Obstacle(0.0, 0.0, 1.0)]
    assert law((-2.5, 0.0), obstacles=big).region == REGION_REPEL
    assert law((-4.5, 0.3), obstacles=big).region == REGION_AVOID_P1
    assert law((-5.5, 0.3), obstacles=big).region == REGION_ATTRACT
    partition = law((-4.5, 0.3), obstacles=big).partition
    assert partition is not None and partition.g2 == pytest.approx((0.0, 4.0))


def test_nearest_by_clearance_not_by_centre() -> None:
    """With two obstacles in range the one with the smaller clearance (edge distance) is used."""
    near_centre = Obstacle(-3.0, 2.5)  # centre 2.5 m away, radius 0
    big_further = Obstacle(-3.0, -3.5, 1.5)  # centre 3.5 m away, edge 2.0 m away
    result = law((-3.0, 0.0), obstacles=[near_centre, big_further])
    assert result.obstacle_index == 1
    assert result.clearance_m == pytest.approx(2.0)


# --- degenerate inputs --------------------------------------------------------------------------


def test_uav_exactly_on_obstacle_is_pushed_out_deterministically() -> None:
    """On the obstacle centre F4 would vanish: the law pushes along the goal's left normal."""
    first = law((0.0, 0.0))
    second = law((0.0, 0.0))
    assert first == second
    assert first.region == REGION_REPEL
    assert first.force == pytest.approx((0.0, PARAMS.k_zeta * PARAMS.r_m))


def test_uav_on_obstacle_which_is_on_the_goal_pushes_plus_x() -> None:
    """UAV, obstacle and goal all at one point: a defined push along +x."""
    result = law((0.0, 0.0), goal=(0.0, 0.0))
    assert result.region == REGION_REPEL
    assert result.force == pytest.approx((PARAMS.k_zeta * PARAMS.r_m, 0.0))


def test_goal_inside_security_circle_has_no_partition() -> None:
    """A goal inside r_m gives no regions 2/3 (goal_blocked); region 4 still protects the UAV."""
    goal = (0.5, 0.0)
    behind = law((-3.0, 0.1), goal=goal)
    assert behind.region == REGION_ATTRACT and behind.goal_blocked
    inside = law((0.0, 1.0), goal=goal)
    assert inside.region == REGION_REPEL and inside.goal_blocked


def test_on_the_line_without_history_is_region_3() -> None:
    """Exactly on the goal-obstacle line with no previous result the tie goes to region 3."""
    assert law((-3.0, 0.0)).region == REGION_AVOID_P1


def test_on_the_line_keeps_the_previous_side() -> None:
    """Exactly on the line, a UAV already avoiding in region 2 stays in region 2."""
    previous = law((-3.0, -0.5))
    assert law((-3.0, 0.0), previous=previous).region == REGION_AVOID_P2


def test_noise_across_the_line_does_not_flip_regions() -> None:
    """Positions jittering +/-5 cm around the line keep one side while fed the previous result."""
    previous = law((-3.0, 0.04))
    for tick in range(200):
        previous = law((-3.0, 0.05 * (-1) ** tick), previous=previous)
        assert previous.region == REGION_AVOID_P1


def test_hysteresis_releases_beyond_the_band() -> None:
    """Beyond side_hysteresis_m the geometric side wins again."""
    previous = law((-3.0, 0.04))
    assert law((-3.0, -0.5), previous=previous).region == REGION_AVOID_P2


def test_coincident_obstacles_pick_the_first() -> None:
    """Two obstacles at the same point: the lower index is used, every time."""
    twins = [Obstacle(0.0, 0.0), Obstacle(0.0, 0.0)]
    assert law((-3.0, 0.5), obstacles=twins).obstacle_index == 0


@pytest.mark.parametrize(
    ("position", "goal", "obstacles", "name"),
    [
        ((math.nan, 0.0), (1.0, 0.0), [], "position"),
        ((0.0, 0.0), (math.inf, 0.0), [], "goal"),
        ((0.0, 0.0), (1.0, 0.0), [Obstacle(1.0, 1.0), Obstacle(math.nan, 0.0)], "obstacles[1]"),
        ((0.0, 0.0), (1.0, 0.0), [Obstacle(1.0, 1.0, -math.inf)], "obstacles[0]"),
        ((0.0, 0.0), (1.0, 0.0), [Obstacle(1.0, 1.0, -1.0)], "obstacles[0]"),
    ],
)
def test_non_finite_input_is_rejected_with_its_name(
    position: tuple[float, float], goal: tuple[float, float], obstacles: list[Obstacle], name: str
) -> None:
    """NaN, inf or a negative radius raises NonFiniteInputError naming the argument."""
    with pytest.raises(NonFiniteInputError, match=re_escape(name)):
        mapof_law(Vec2(*position), Vec2(*goal), obstacles, PARAMS)


def re_escape(text: str) -> str:
    return re.escape(text)


# --- parameters ---------------------------------------------------------------------------------


def test_params_reject_security_radius_not_inside_detection() -> None:
    """r_m >= r_d is an error that names both values."""
    with pytest.raises(ValidationError, match=r"r_m \(4.0\) must be smaller than r_d \(4.0\)"):
        MapofParams(k_eta=1, k_g=2, k_zeta=2, r_m=4, r_d=4, temp_target_distance_m=9)


@pytest.mark.parametrize("field", ["k_eta", "k_g", "k_zeta", "r_m", "temp_target_distance_m"])
def test_params_reject_non_positive_gains_and_radii(field: str) -> None:
    """Each gain/radius must be > 0; the error names the field."""
    values = {
        "k_eta": 1.0,
        "k_g": 2.0,
        "k_zeta": 2.0,
        "r_m": 2.0,
        "r_d": 4.0,
        "temp_target_distance_m": 7.0,
        field: 0.0,
    }
    with pytest.raises(ValidationError, match=field):
        MapofParams(**values)


def test_params_reject_nan() -> None:
    """NaN parameters are refused at validation."""
    with pytest.raises(ValidationError, match="k_eta"):
        MapofParams(k_eta=math.nan, k_g=2, k_zeta=2, r_m=2, r_d=4, temp_target_distance_m=7)


def test_params_reject_target_inside_security_circle() -> None:
    """A temporary target closer than r_m could never be reached: refused."""
    with pytest.raises(ValidationError, match="temp_target_distance_m"):
        MapofParams(k_eta=1, k_g=2, k_zeta=2, r_m=2, r_d=4, temp_target_distance_m=1.5)


def test_params_warn_when_paper_condition_fails() -> None:
    """The paper's d > 1 + r_d/r_m failing (targets inside r_d) warns but still validates."""
    with pytest.warns(PaperConditionWarning, match="r_m \\+ r_d = 6.0"):
        params = MapofParams(k_eta=1, k_g=2, k_zeta=2, r_m=2, r_d=4, temp_target_distance_m=3)
    assert not params.paper_condition_holds


def test_params_do_not_warn_when_paper_condition_holds() -> None:
    """Targets beyond r_m + r_d raise no warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        params = MapofParams(k_eta=1, k_g=2, k_zeta=2, r_m=2, r_d=4, temp_target_distance_m=6.5)
    assert params.paper_condition_holds


# --- properties ---------------------------------------------------------------------------------

coordinate = st.floats(-30.0, 30.0, allow_nan=False, allow_infinity=False)
radius = st.floats(0.0, 2.0, allow_nan=False)
point = st.tuples(coordinate, coordinate)
obstacles_strategy = st.lists(st.tuples(coordinate, coordinate, radius), min_size=0, max_size=4)


def boundary_margin(
    position: tuple[float, float],
    goal: tuple[float, float],
    obstacles: list[tuple[float, float, float]],
) -> float:
    """Smallest distance (m) of the UAV to any decision boundary of the law."""
    px, py = position
    margins = [math.inf]
    clearances = sorted(
        (math.hypot(px - ox, py - oy) - r, i) for i, (ox, oy, r) in enumerate(obstacles)
    )
    if len(clearances) > 1:
        margins.append(clearances[1][0] - clearances[0][0])
    for ox, oy, r in obstacles:
        d = math.hypot(px - ox, py - oy)
        margins += [abs(d - (PARAMS.r_m + r)), abs(d - (PARAMS.r_d + r)), d]
        ux, uy = goal[0] - ox, goal[1] - oy
        length = math.hypot(ux, uy)
        margins.append(abs(length - (PARAMS.r_m + r)))
        if length > 0:
            ex, ey = ux / length, uy / length
            along = (px - ox) * ex + (py - oy) * ey
            side = -(px - ox) * ey + (py - oy) * ex
            margins += [abs(along), abs(side)]
            security = PARAMS.r_m + r
            margins.append(abs(abs(side) * length - (length - along) * security) / length)
    return min(margins)


def rotate(p: tuple[float, float], angle: float, shift: tuple[float, float]) -> tuple[float, float]:
    c, s = math.cos(angle), math.sin(angle)
    return (c * p[0] - s * p[1] + shift[0], s * p[0] + c * p[1] + shift[1])


@settings(max_examples=400, deadline=None)
@given(point, point, obstacles_strategy, st.floats(-math.pi, math.pi), point)
def test_invariant_under_rotation_and_translation(
    position: tuple[float, float],
    goal: tuple[float, float],
    obstacles: list[tuple[float, float, float]],
    angle: float,
    shift: tuple[float, float],
) -> None:
    """Rotating and translating the whole scene rotates the force and keeps the region."""
    assume(boundary_margin(position, goal, obstacles) > 1e-6)
    original = law(position, goal, [Obstacle(*o) for o in obstacles])
    moved = law(
        rotate(position, angle, shift),
        rotate(goal, angle, shift),
        [Obstacle(*rotate((o[0], o[1]), angle, shift), o[2]) for o in obstacles],
    )
    assert moved.region == original.region
    assert moved.obstacle_index == original.obstacle_index
    assert moved.obstacle_index == original.obstacle_index
    expected = rotate(original.force, angle, (0.0, 0.0))
    assert moved.force == pytest.approx(expected, abs=1e-6)


@settings(max_examples=400, deadline=None)
@given(point, point, obstacles_strategy)
def test_mirroring_swaps_regions_2_and_3(
    position: tuple[float, float],
    goal: tuple[float, float],
    obstacles: list[tuple[float, float, float]],
) -> None:
    """Mirroring the scene in the x axis swaps regions 2 and 3 and mirrors the force."""
    assume(boundary_margin(position, goal, obstacles) > 1e-6)
    original = law(position, goal, [Obstacle(*o) for o in obstacles])
    mirrored = law(
        (position[0], -position[1]),
        (goal[0], -goal[1]),
        [Obstacle(o[0], -o[1], o[2]) for o in obstacles],
    )
    swap = {REGION_AVOID_P1: REGION_AVOID_P2, REGION_AVOID_P2: REGION_AVOID_P1}
    assert mirrored.region == swap.get(original.region, original.region)
    assert mirrored.force == pytest.approx((original.force[0], -original.force[1]), abs=1e-9)


@settings(max_examples=500, deadline=None)
@given(point, point, obstacles_strategy)
def test_region_4_iff_inside_a_security_circle(
    position: tuple[float, float],
    goal: tuple[float, float],
    obstacles: list[tuple[float, float, float]],
) -> None:
    """The region is 4 exactly when the UAV is inside some obstacle's r_m + radius."""
    inside = any(
        math.hypot(position[0] - ox, position[1] - oy) < PARAMS.r_m + r for ox, oy, r in obstacles
    )
    assert (law(position, goal, [Obstacle(*o) for o in obstacles]).region == REGION_REPEL) == inside


@settings(max_examples=500, deadline=None)
@given(
    point,
    st.tuples(coordinate, coordinate, radius),
    st.floats(0.01, 0.999),
    st.floats(-math.pi, math.pi),
    obstacles_strategy,
)
def test_repulsion_points_away_from_the_obstacle(
    goal: tuple[float, float],
    obstacle: tuple[float, float, float],
    depth: float,
    bearing: float,
    others: list[tuple[float, float, float]],
) -> None:
    """In region 4 the force has a positive component along (xi - zeta) of the obstacle in use."""
    ox, oy, r = obstacle
    distance = depth * (PARAMS.r_m + r)
    position = (ox + distance * math.cos(bearing), oy + distance * math.sin(bearing))
    scene = [obstacle, *others]
    result = law(position, goal, [Obstacle(*o) for o in scene])
    assert result.region == REGION_REPEL and result.obstacle_index is not None
    cx, cy, _ = scene[result.obstacle_index]
    away = (position[0] - cx, position[1] - cy)
    assume(math.hypot(*away) > 1e-9)
    assert result.force[0] * away[0] + result.force[1] * away[1] > 0.0


@settings(max_examples=500, deadline=None)
@given(point, point, obstacles_strategy)
def test_nothing_within_detection_means_region_1(
    position: tuple[float, float],
    goal: tuple[float, float],
    obstacles: list[tuple[float, float, float]],
) -> None:
    """With no obstacle inside r_d + radius the law is pure attraction."""
    assume(
        all(
            math.hypot(position[0] - ox, position[1] - oy) >= PARAMS.r_d + r
            for ox, oy, r in obstacles
        )
    )
    result = law(position, goal, [Obstacle(*o) for o in obstacles])
    assert result.region == REGION_ATTRACT and result.obstacle_index is None
    assert result.force == pytest.approx((goal[0] - position[0], goal[1] - position[1]))


@settings(max_examples=300, deadline=None)
@given(
    point,
    point,
    obstacles_strategy,
    st.integers(0, 3),
    st.tuples(st.integers(-50, 50), st.integers(-50, 50)),
)
def test_quarter_turns_and_integer_shifts_are_exact(
    position: tuple[float, float],
    goal: tuple[float, float],
    obstacles: list[tuple[float, float, float]],
    quarter_turns: int,
    shift: tuple[int, int],
) -> None:
    """Exact symmetries (quarter turns, 1/64 m grid shifts) keep region and obstacle, ties too."""

    def snap(v: float) -> float:
        return round(v * 64) / 64

    def turn(p: tuple[float, float]) -> tuple[float, float]:
        x, y = p
        for _ in range(quarter_turns):
            x, y = -y, x
        return (x + shift[0], y + shift[1])

    position = (snap(position[0]), snap(position[1]))
    goal = (snap(goal[0]), snap(goal[1]))
    snapped = [(snap(o[0]), snap(o[1]), snap(o[2])) for o in obstacles]
    original = law(position, goal, [Obstacle(*o) for o in snapped])
    moved = law(turn(position), turn(goal), [Obstacle(*turn((o[0], o[1])), o[2]) for o in snapped])
    assert moved.region == original.region
    assert moved.obstacle_index == original.obstacle_index


@settings(max_examples=150, deadline=None)
@given(point, point, st.lists(st.tuples(coordinate, coordinate, radius), min_size=48, max_size=120))
def test_vectorised_search_agrees_with_the_loop(
    position: tuple[float, float],
    goal: tuple[float, float],
    obstacles: list[tuple[float, float, float]],
) -> None:
    """An ObstacleArray (numpy search) gives bit-identical results to the plain list (loop)."""
    plain = law(position, goal, [Obstacle(*o) for o in obstacles])
    packed = law(position, goal, ObstacleArray(obstacles))
    assert packed.region == plain.region
    assert packed.obstacle_index == plain.obstacle_index
    assert packed.force == plain.force  # same float operations in the same order


def test_vectorised_search_rejects_non_finite_obstacles() -> None:
    """The numpy path names a NaN obstacle just like the loop does."""
    obstacles = [Obstacle(float(i), 50.0) for i in range(60)] + [Obstacle(math.nan, 0.0)]
    with pytest.raises(NonFiniteInputError, match=re.escape("obstacles[60]")):
        law((0.0, 0.0), obstacles=ObstacleArray(obstacles))
