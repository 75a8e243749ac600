"""The speed bound's arithmetic: its limits fit the margin exactly, τ from accel and jerk."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mapof_service.core.speed_bound import SpeedBoundTerms, velocity_response_lag_s


def _terms(latency: float, lag: float, accel: float, margin: float) -> SpeedBoundTerms:
    return SpeedBoundTerms(
        latency_s=latency,
        response_lag_s=lag,
        accel_m_s2=accel,
        acting_distance_m=3.0 + margin,
        security_radius_m=3.0,
    )


def test_issue_figure_075_m_s() -> None:
    """τ 1 s, a 2.5 m/s², D_act − r_m 3 m, L 0.85 s: ~0.75 m/s, as issue 8 says."""
    terms = _terms(0.85, 1.0, 2.5, 3.0)
    assert terms.peer_limit_m_s == pytest.approx(0.75, abs=0.005)
    assert terms.largest_safe_speed_m_s == terms.peer_limit_m_s < terms.static_limit_m_s


@given(
    latency=st.floats(0.0, 5.0),
    lag=st.floats(0.0, 5.0),
    accel=st.floats(0.1, 20.0),
    margin=st.floats(0.01, 50.0),
)
def test_limits_fill_the_margin_exactly(
    latency: float, lag: float, accel: float, margin: float
) -> None:
    """At its own limit each case closes exactly the margin; a bit faster closes more."""
    terms = _terms(latency, lag, accel, margin)
    peer, static = terms.peer_limit_m_s, terms.static_limit_m_s
    assert 0.0 < peer <= static
    assert terms.peer_closing_m(peer) == pytest.approx(terms.margin_m, rel=1e-9)
    assert terms.static_closing_m(static) == pytest.approx(terms.margin_m, rel=1e-9)
    assert terms.peer_closing_m(peer * 1.01) > terms.margin_m


def test_no_margin_no_speed() -> None:
    """D_act at or inside r_m allows no speed at all."""
    assert _terms(0.5, 1.0, 2.5, 0.0).largest_safe_speed_m_s == 0.0


def test_lag_grows_as_jerk_falls() -> None:
    """τ is 1 s at ArduCopter's defaults and longer for a softer jerk limit."""
    assert velocity_response_lag_s(2.5, 5.0) == pytest.approx(1.0)
    assert velocity_response_lag_s(2.5, 2.0) > velocity_response_lag_s(2.5, 5.0)
    with pytest.raises(ValueError, match="jerk_m_s3"):
        velocity_response_lag_s(2.5, 0.0)
