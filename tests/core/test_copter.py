"""Unit tests of the pure multicopter model in mapof_service.core.copter."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapof_service.core.copter import (
    CEP_TO_SIGMA,
    CopterLimits,
    CopterState,
    GustState,
    MotionCommand,
    braking_deceleration_m_s2,
    response_lag_s,
    sqrt_controller,
    step,
    step_gust,
    step_position_error,
    stopping_distance_m,
    time_to_fraction_s,
)

DT = 0.01
LIMITS = CopterLimits()

coordinate = st.floats(-200.0, 200.0, allow_nan=False)
velocity = st.floats(-30.0, 30.0, allow_nan=False)


@st.composite
def commands(draw: st.DrawFn) -> MotionCommand:
    kind = draw(st.sampled_from(["position", "velocity", "position_velocity", "brake"]))
    return MotionCommand(
        horizontal=kind,
        vertical="altitude",
        east_m=draw(coordinate),
        north_m=draw(coordinate),
        up_m=draw(st.floats(0.0, 50.0)),
        velocity_east_m_s=draw(velocity),
        velocity_north_m_s=draw(velocity),
        heading_deg=draw(st.none() | st.floats(0.0, 359.9)),
    )


def fly(state: CopterState, command: MotionCommand, seconds: float, limits: CopterLimits = LIMITS):
    """Step ``command`` for ``seconds``; return every state."""
    states = [state]
    for _ in range(round(seconds / DT)):
        states.append(step(states[-1], command, DT, limits))
    return states


def hovering(up_m: float = 5.0, **fields: float) -> CopterState:
    return CopterState(up_m=up_m, **fields)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(commands(), min_size=1, max_size=4),
    st.floats(1.0, 15.0),
    st.floats(0.5, 5.0),
)
def test_speed_and_acceleration_limits_hold_for_any_command_sequence(
    sequence: list[MotionCommand], speed_limit: float, accel_limit: float
) -> None:
    """Whatever is commanded: speed ≤ limit + overshoot, Δv ≤ lean limit·dt, shaped Δa ≤ j·dt."""
    limits = CopterLimits(speed_limit_m_s=speed_limit, accel_limit_m_s2=accel_limit)
    brake = limits.brake_accel_limit_m_s2
    # Starting from hover the shaped speed can pass the limit by at most the velocity the
    # acceleration still adds while the jerk limit ramps it down: a² / (2·j) per reversal.
    overshoot = max(accel_limit, brake) ** 2 / limits.jerk_limit_m_s3
    state = hovering()
    for command in sequence:
        for _ in range(150):
            new = step(state, command, DT, limits)
            assert new.horizontal_speed_m_s <= speed_limit + overshoot + 1e-9
            change = math.hypot(
                new.velocity_east_m_s - state.velocity_east_m_s,
                new.velocity_north_m_s - state.velocity_north_m_s,
            )
            assert change <= limits.lean_accel_limit_m_s2 * DT + 1e-9
            jerk = math.hypot(
                new.accel_east_m_s2 - state.accel_east_m_s2,
                new.accel_north_m_s2 - state.accel_north_m_s2,
            )
            assert jerk <= limits.jerk_limit_m_s3 * DT + 1e-9
            assert new.velocity_up_m_s <= limits.climb_rate_m_s + 1e-9
            assert new.velocity_up_m_s >= -limits.descent_rate_m_s - 1e-9
            assert new.up_m >= 0.0
            assert 0.0 <= new.heading_deg < 360.0
            state = new


@settings(max_examples=40, deadline=None)
@given(coordinate, coordinate, st.floats(1.0, 10.0))
def test_position_target_is_reached_and_held(east: float, north: float, speed: float) -> None:
    """A position target is reached within 5 cm and held there with no motion."""
    limits = CopterLimits(speed_limit_m_s=speed)
    distance = math.hypot(east, north)
    seconds = distance / speed + speed / limits.accel_limit_m_s2 + 12.0
    command = MotionCommand(
        horizontal="position", vertical="altitude", east_m=east, north_m=north, up_m=5.0
    )
    final = fly(hovering(), command, seconds, limits)[-1]
    assert math.hypot(final.east_m - east, final.north_m - north) < 0.05
    assert final.horizontal_speed_m_s < 0.05


def test_position_approach_has_no_overshoot() -> None:
    """Flying 100 m along north at 10 m/s the copter passes the target by < 0.25 m (jerk ramp)."""
    command = MotionCommand(horizontal="position", vertical="altitude", north_m=100.0, up_m=5.0)
    states = fly(hovering(), command, 25.0)
    assert max(s.north_m for s in states) <= 100.0 + 0.25
    assert max(s.horizontal_speed_m_s for s in states) == pytest.approx(10.0, abs=0.05)


def test_velocity_command_ramps_at_the_jerk_limit_and_holds_the_acceleration_limit() -> None:
    """From hover toward 5 m/s east the acceleration ramps at 5 m/s³ to 2.5 m/s², never more."""
    command = MotionCommand(
        horizontal="velocity", vertical="altitude", velocity_east_m_s=5.0, up_m=5.0
    )
    states = fly(hovering(), command, 6.0)
    assert states[20].accel_east_m_s2 == pytest.approx(5.0 * 0.2, abs=1e-6)
    assert max(s.accel_east_m_s2 for s in states) == pytest.approx(2.5, abs=1e-9)
    assert states[200].velocity_east_m_s < 4.5  # slower than an accel-only model (2 s)
    assert states[-1].velocity_east_m_s == pytest.approx(5.0, abs=0.01)
    assert time_to_fraction_s(5.0, LIMITS) == pytest.approx(
        next(i for i, s in enumerate(states) if s.velocity_east_m_s >= 4.5) * DT, abs=0.02
    )


def test_velocity_command_is_clipped_to_the_speed_limit() -> None:
    """A 30 m/s velocity demand flies at the 10 m/s limit in the demanded direction."""
    command = MotionCommand(
        horizontal="velocity",
        vertical="altitude",
        velocity_east_m_s=30.0,
        velocity_north_m_s=30.0,
        up_m=5.0,
    )
    final = fly(hovering(), command, 12.0)[-1]
    assert final.horizontal_speed_m_s == pytest.approx(10.0, abs=1e-3)
    assert final.velocity_east_m_s == pytest.approx(final.velocity_north_m_s)


def test_per_command_speed_override() -> None:
    """MotionCommand.speed_limit_m_s (DO_CHANGE_SPEED / RTL_SPEED) lowers the speed."""
    command = MotionCommand(
        horizontal="position", vertical="altitude", north_m=100.0, up_m=5.0, speed_limit_m_s=3.0
    )
    states = fly(hovering(), command, 6.0)
    assert max(s.horizontal_speed_m_s for s in states) == pytest.approx(3.0, abs=0.05)


def test_brake_stops_within_the_stopping_distance() -> None:
    """Braking from 8 m/s stops where stopping_distance_m(mode="brake") says, v·τ + v²/(2a)."""
    start = hovering(velocity_north_m_s=8.0)
    states = fly(start, MotionCommand(horizontal="brake", vertical="altitude", up_m=5.0), 15.0)
    assert states[-1].horizontal_speed_m_s < 0.01
    expected = stopping_distance_m(8.0, LIMITS, mode="brake")
    assert states[-1].north_m == pytest.approx(expected, abs=0.1)
    lag = response_lag_s(LIMITS, 8.0, mode="brake")
    assert expected == pytest.approx(8.0 * lag + 64.0 / (2 * 7.5), rel=1e-9)


def test_acceleration_limit_bends_a_right_angle_turn() -> None:
    """Switching from 5 m/s north to a target due east swings wide: the path overshoots north."""
    start = hovering(velocity_north_m_s=5.0)
    command = MotionCommand(horizontal="position", vertical="altitude", east_m=20.0, up_m=5.0)
    states = fly(start, command, 15.0)
    assert max(s.north_m for s in states) > 3.0  # a point-mass velocity model would turn at once
    assert states[-1].east_m == pytest.approx(20.0, abs=0.05)
    assert states[-1].north_m == pytest.approx(0.0, abs=0.05)


def test_climb_and_descent_rates_limited() -> None:
    """Altitude changes use the climb (2.5 m/s) and descent (1.5 m/s) limits."""
    up = fly(CopterState(), MotionCommand(horizontal="brake", vertical="altitude", up_m=30.0), 10.0)
    assert max(s.velocity_up_m_s for s in up) == pytest.approx(2.5, abs=1e-6)
    down = fly(
        hovering(30.0), MotionCommand(horizontal="brake", vertical="altitude", up_m=0.0), 10.0
    )
    assert min(s.velocity_up_m_s for s in down) == pytest.approx(-1.5, abs=1e-6)


def test_ground_holds_and_falling_stops_at_the_ground() -> None:
    """'ground' keeps the copter still; a disarmed copter falls and stops at up = 0."""
    sitting = step(CopterState(velocity_east_m_s=1.0), MotionCommand(vertical="ground"), DT, LIMITS)
    assert sitting.horizontal_speed_m_s == 0.0 and sitting.up_m == 0.0
    fallen = fly(hovering(10.0), MotionCommand(vertical="fall"), 3.0)
    assert fallen[-1].up_m == 0.0 and fallen[-1].velocity_up_m_s == 0.0
    assert min(s.velocity_up_m_s for s in fallen) < -10.0


def test_heading_turns_at_the_yaw_rate_limit_the_short_way() -> None:
    """From 350° to 10° the copter turns +20° through north at ≤ 90°/s."""
    command = MotionCommand(horizontal="brake", vertical="altitude", up_m=5.0, heading_deg=10.0)
    states = fly(hovering(heading_deg=350.0), command, 0.5)
    assert states[10].heading_deg == pytest.approx(350.0 + 9.0, abs=1e-6)
    assert states[-1].heading_deg == pytest.approx(10.0)


def test_disturbance_is_rejected_by_the_position_controller() -> None:
    """A steady 1 m/s push leaves a bounded offset (≈ disturbance / gain), not a drift."""
    command = MotionCommand(horizontal="position", vertical="altitude", up_m=5.0)
    state = hovering()
    for _ in range(3000):
        state = step(state, command, DT, LIMITS, disturbance_east_m_s=1.0)
    assert state.east_m == pytest.approx(1.0, abs=0.1)


def test_step_is_deterministic() -> None:
    """The same state, command and step give the same result."""
    command = MotionCommand(horizontal="position", vertical="altitude", east_m=3.0, up_m=2.0)
    assert fly(hovering(), command, 2.0) == fly(hovering(), command, 2.0)


def test_sqrt_controller_is_linear_near_and_sqrt_far() -> None:
    """Linear within a/k², √(2a(d − a/2k²)) beyond, sign following the error."""
    assert sqrt_controller(1.0, 1.0, 2.5) == pytest.approx(1.0)
    assert sqrt_controller(-10.0, 1.0, 2.5) == pytest.approx(-math.sqrt(2 * 2.5 * (10 - 1.25)))


def test_bad_limits_and_time_step_are_rejected_with_the_field_name() -> None:
    """Non-positive limits and time steps raise ValueError naming the field."""
    with pytest.raises(ValueError, match="accel_limit_m_s2"):
        CopterLimits(accel_limit_m_s2=0.0)
    with pytest.raises(ValueError, match="speed_limit_m_s"):
        CopterLimits(speed_limit_m_s=math.nan)
    with pytest.raises(ValueError, match="dt_s"):
        step(CopterState(), MotionCommand(), 0.0, LIMITS)


def test_gust_has_the_configured_spread() -> None:
    """The seeded gust process has a per-axis standard deviation close to sigma."""
    rng = random.Random(1)
    gust = GustState()
    samples = []
    for _ in range(20000):
        gust = step_gust(gust, rng.gauss(0, 1), rng.gauss(0, 1), 0.1, 2.0)
        samples.append(gust.east_m_s)
    std = math.sqrt(sum(x * x for x in samples) / len(samples))
    assert std == pytest.approx(2.0, rel=0.15)


def test_gps_error_has_the_configured_cep() -> None:
    """About half of the stationary GPS errors lie within the CEP radius."""
    rng = random.Random(2)
    cep = 2.0
    inside = 0
    chains = 1500
    for _ in range(chains):
        sigma = cep * CEP_TO_SIGMA
        error = (rng.gauss(0, sigma), rng.gauss(0, sigma))
        for _ in range(10):
            error = step_position_error(*error, rng.gauss(0, 1), rng.gauss(0, 1), 5.0, cep)
        inside += math.hypot(*error) <= cep
    assert inside / chains == pytest.approx(0.5, abs=0.05)


def test_heading_wrap_of_a_tiny_negative_angle_stays_below_360() -> None:
    """Turning to a heading a hair below 0 deg gives a heading in [0, 360), never 360.0."""
    command = MotionCommand(horizontal="brake", vertical="altitude", up_m=5.0, heading_deg=-1e-14)
    state = step(hovering(heading_deg=0.0), command, DT, LIMITS)
    assert 0.0 <= state.heading_deg < 360.0


def test_limits_from_fcu_params_read_either_generation_in_si_units() -> None:
    """WPNAV_* cm and 4.7's WP_* m names both map to SI fields; the newest name wins."""
    old = CopterLimits.from_fcu_params(
        {"WPNAV_SPEED": 200.0, "WPNAV_ACCEL": 150.0, "PSC_JERK_XY": 3.0, "WPNAV_ACCEL_Z": 100.0}
    )
    assert (old.speed_limit_m_s, old.accel_limit_m_s2, old.jerk_limit_m_s3) == (2.0, 1.5, 3.0)
    assert old.vertical_accel_limit_m_s2 == pytest.approx(1.0)
    new = CopterLimits.from_fcu_params({"WP_SPD": 3.0, "WPNAV_SPEED": 900.0, "PSC_JERK_NE": 4.0})
    assert (new.speed_limit_m_s, new.jerk_limit_m_s3) == (3.0, 4.0)
    assert CopterLimits.from_fcu_params({"WPNAV_ACCEL": 0.0}).accel_limit_m_s2 == 2.5  # 0 = default
    with pytest.raises(ValueError, match="WPNAV_ACCEL"):
        CopterLimits.from_fcu_params({"WPNAV_ACCEL": -1.0})


def test_jerk_is_capped_by_the_attitude_acceleration_limit_like_ac_poscontrol() -> None:
    """jerk ≤ ½·√(accel · ATC_ACCEL_R/P_MAX · g): a sluggish airframe caps the shaping jerk."""
    limits = CopterLimits.from_fcu_params(
        {"PSC_JERK_XY": 20.0, "ATC_ACCEL_R_MAX": 11000.0, "ATC_ACCEL_P_MAX": 20000.0}
    )
    expected = 0.5 * math.sqrt(2.5 * math.radians(110.0) * 9.80665)
    assert limits.jerk_limit_m_s3 == pytest.approx(expected)


def test_response_lag_and_braking_deceleration_reproduce_the_stopping_distance() -> None:
    """v·τ + v²/(2a) equals the model's own stop; τ grows with accel/jerk, BRAKE is softer."""
    for speed in (0.5, 2.0, 4.0):
        lag = response_lag_s(LIMITS, speed)
        assert speed * lag + speed**2 / (2 * braking_deceleration_m_s2(LIMITS)) == pytest.approx(
            stopping_distance_m(speed, LIMITS), rel=1e-9
        )
    stiff = CopterLimits(jerk_limit_m_s3=20.0)
    assert (
        response_lag_s(stiff)
        < response_lag_s(LIMITS)
        < response_lag_s(CopterLimits(jerk_limit_m_s3=2.0))
    )
    assert stopping_distance_m(2.0, LIMITS, mode="brake") > stopping_distance_m(2.0, LIMITS)
    assert braking_deceleration_m_s2(LIMITS, mode="brake") == 7.5


def test_legacy_model_is_kept_for_jerk_none() -> None:
    """jerk_limit_m_s3=None flies the pre-calibration model: 5 m/s after exactly 5/2.5 s."""
    legacy = CopterLimits(jerk_limit_m_s3=None)
    command = MotionCommand(
        horizontal="velocity", vertical="altitude", velocity_east_m_s=5.0, up_m=5.0
    )
    states = fly(hovering(), command, 3.0, legacy)
    assert states[190].velocity_east_m_s < 4.9
    assert states[201].velocity_east_m_s == pytest.approx(5.0, abs=1e-9)
    assert stopping_distance_m(8.0, legacy) == pytest.approx(64.0 / 5.0, abs=0.05)
