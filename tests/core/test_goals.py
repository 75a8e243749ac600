"""Goal validity: goals inside a security circle or outside the fence are refused, with reasons."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from mapof_service.core.geometry import Obstacle
from mapof_service.core.goals import check_goal


def test_goal_inside_a_security_circle_is_refused_naming_the_obstacle() -> None:
    """A goal 2 m from an obstacle with r_m 3 m is invalid; the reason names obstacle and radii."""
    verdict = check_goal((2.0, 0.0), [Obstacle(10.0, 10.0), Obstacle(0.0, 0.0)], 3.0)
    assert not verdict
    assert verdict.obstacle_index == 1
    assert "obstacle 1" in verdict.reason and "3" in verdict.reason


def test_obstacle_radius_inflates_the_circle() -> None:
    """The obstacle's own radius adds to r_m, as in the law."""
    assert check_goal((3.5, 0.0), [Obstacle(0.0, 0.0)], 3.0).valid
    assert not check_goal((3.5, 0.0), [Obstacle(0.0, 0.0, 1.0)], 3.0).valid


def test_goal_outside_the_geofence_is_refused() -> None:
    """A goal farther from the origin than the fence's radius is invalid, with the distances."""
    verdict = check_goal((150.0, 150.0), [], 3.0, geofence_max_distance_m=200.0)
    assert not verdict.valid
    assert "geofence" in verdict.reason and "212.1" in verdict.reason
    assert check_goal((100.0, 0.0), [], 3.0, geofence_max_distance_m=200.0).valid


def test_non_finite_goal_is_refused() -> None:
    """NaN or infinite goals are invalid, not an exception."""
    assert not check_goal((math.nan, 0.0), [], 3.0).valid
    assert not check_goal((0.0, math.inf), [], 3.0).valid


@settings(max_examples=100, deadline=None)
@given(
    st.floats(-50, 50), st.floats(-50, 50), st.floats(-50, 50), st.floats(-50, 50),
    st.floats(0, 5), st.floats(0.5, 5),
)
def test_valid_iff_outside_every_circle(
    gx: float, gy: float, ox: float, oy: float, radius: float, r_m: float
) -> None:
    """Valid exactly when the goal is at least r_m + radius from the obstacle's centre."""
    verdict = check_goal((gx, gy), [Obstacle(ox, oy, radius)], r_m)
    assert verdict.valid == (math.hypot(gx - ox, gy - oy) >= r_m + radius)
    assert verdict.valid == (verdict.reason == "")
