"""The exact shortest path among discs: closed forms, infeasible cases, and bounds."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapof_service.core.shortest_path import Disc, shortest_path_length


def around_one_disc(half_span_m: float, radius_m: float) -> float:
    """Closed form: from (-a, 0) to (a, 0) around a disc of radius R at the origin."""
    tangent = math.sqrt(half_span_m**2 - radius_m**2)
    arc = radius_m * (math.pi - 2.0 * math.acos(radius_m / half_span_m))
    return 2.0 * tangent + arc


def test_free_line_is_straight() -> None:
    """With nothing in the way the shortest path is the straight segment."""
    assert shortest_path_length((0.0, 0.0), (3.0, 4.0), [Disc(10.0, 10.0, 1.0)]) == pytest.approx(
        5.0
    )


@pytest.mark.parametrize(("a", "r"), [(5.0, 2.0), (10.0, 1.0), (3.0, 2.9)])
def test_symmetric_detour_matches_closed_form(a: float, r: float) -> None:
    """Tangent-arc-tangent around one disc equals the closed form to 1e-9 m."""
    length = shortest_path_length((-a, 0.0), (a, 0.0), [Disc(0.0, 0.0, r)])
    assert length == pytest.approx(around_one_disc(a, r), abs=1e-9)


def test_start_inside_a_disc_has_no_path() -> None:
    """A start (or goal) inside an obstacle's disc has no collision-free path: None."""
    assert shortest_path_length((0.5, 0.0), (9.0, 0.0), [Disc(0.0, 0.0, 1.0)]) is None
    assert shortest_path_length((9.0, 0.0), (0.5, 0.0), [Disc(0.0, 0.0, 1.0)]) is None


def test_enclosed_goal_has_no_path() -> None:
    """A goal ringed by overlapping discs cannot be reached: None."""
    ring = [
        Disc(3.0 * math.cos(k * math.pi / 4), 3.0 * math.sin(k * math.pi / 4), 1.5)
        for k in range(8)
    ]
    assert shortest_path_length((20.0, 0.0), (0.0, 0.0), ring) is None


def test_overlapping_wall_is_passed_around_its_end() -> None:
    """Two overlapping discs form a wall; the path goes around the outside, not through the seam."""
    wall = [Disc(0.0, 1.0, 1.5), Disc(0.0, -1.0, 1.5)]
    length = shortest_path_length((-5.0, 0.0), (5.0, 0.0), wall)
    assert length is not None
    # Any path must leave the x axis by at least the wall's half-height at x = 0 (1 + 1.5 = 2.5 m).
    assert length > 2.0 * math.hypot(5.0, 2.5) - 1e-9
    assert length < 2.0 * math.hypot(5.0, 2.5) + 1.0


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(0.2, 3.0)), max_size=4),
)
def test_never_shorter_than_the_straight_line(discs: list[tuple[float, float, float]]) -> None:
    """The shortest path (when it exists) is never shorter than the straight distance."""
    start, goal = (-15.0, 0.3), (15.0, -0.2)
    length = shortest_path_length(start, goal, [Disc(*d) for d in discs])
    if length is not None:
        assert length >= math.dist(start, goal) - 1e-9


@settings(max_examples=200, deadline=None)
@given(st.floats(-8, 8), st.floats(-3, 3), st.floats(0.3, 3.0))
def test_one_disc_costs_at_most_half_its_circumference(cx: float, cy: float, r: float) -> None:
    """Around one disc the path is at most the straight line plus pi r (chord -> arc)."""
    start, goal = (-15.0, 0.0), (15.0, 0.0)
    length = shortest_path_length(start, goal, [Disc(cx, cy, r)])
    assert length is not None
    assert math.dist(start, goal) - 1e-9 <= length <= math.dist(start, goal) + math.pi * r + 1e-9
