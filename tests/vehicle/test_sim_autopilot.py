"""Unit tests of the simulated autopilot's ArduCopter rules (no network, explicit time steps)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapof_service.core.copter import stopping_distance_m
from mapof_service.vehicle.ekf_status import EKF_CONST_POS_MODE, EKF_POS_HORIZ_ABS
from mapof_service.vehicle.sim import SimulatorConfig
from mapof_service.vehicle.sim.autopilot import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    CopterMode,
    GuidedTarget,
    SimulatedAutopilot,
    parse_mode,
)
from mapof_service.vehicle.sim.params import ParamStore

DT = 0.01


def advance(autopilot: SimulatedAutopilot, seconds: float) -> None:
    for _ in range(round(seconds / DT)):
        autopilot.step(DT)


def ready_autopilot(**fields: object) -> SimulatedAutopilot:
    config = SimulatorConfig.model_validate({"ready_after_s": 0.1, **fields})
    autopilot = SimulatedAutopilot(config)
    advance(autopilot, 0.2)
    assert autopilot.ready
    return autopilot


def flying(altitude_m: float = 3.0, **fields: object) -> SimulatedAutopilot:
    autopilot = ready_autopilot(**fields)
    assert autopilot.set_mode(CopterMode.GUIDED) == MAV_RESULT_ACCEPTED
    assert autopilot.arm(force=False) == MAV_RESULT_ACCEPTED
    assert autopilot.takeoff(altitude_m) == MAV_RESULT_ACCEPTED
    advance(autopilot, altitude_m / 2.5 + 6.0)
    assert autopilot.state.up_m == pytest.approx(altitude_m, abs=0.05)
    return autopilot


def texts(autopilot: SimulatedAutopilot) -> list[str]:
    return [text for _, text in autopilot.statustexts]


@pytest.mark.parametrize("mode", ["BRAKE", "AUTO", "RTL", "LAND", "SMART_RTL"])
def test_arming_refused_in_modes_that_do_not_allow_it(mode: str) -> None:
    """ArduCopter's allows_arming() is false in BRAKE/AUTO/RTL/LAND/SMART_RTL."""
    autopilot = ready_autopilot()
    assert autopilot.set_mode(parse_mode(mode)) == MAV_RESULT_ACCEPTED
    assert autopilot.arm(force=False) == MAV_RESULT_FAILED
    assert autopilot.arm(force=True) == MAV_RESULT_FAILED
    assert not autopilot.armed
    assert "Arm: Mode not armable" in texts(autopilot)


def test_arming_waits_for_the_position_estimate_unless_forced() -> None:
    """Before ready_after_s arming fails with 'PreArm: Need Position Estimate'; force arms."""
    autopilot = SimulatedAutopilot(SimulatorConfig(ready_after_s=5.0))
    advance(autopilot, 1.0)
    assert autopilot.set_mode(CopterMode.GUIDED) == MAV_RESULT_ACCEPTED
    assert autopilot.set_mode(CopterMode.LOITER) == MAV_RESULT_FAILED  # needs a position
    assert autopilot.arm(force=False) == MAV_RESULT_FAILED
    assert "PreArm: Need Position Estimate" in texts(autopilot)
    assert autopilot.arm(force=True) == MAV_RESULT_ACCEPTED


def test_position_and_home_before_armable() -> None:
    """position_after_s sets home and allows LOITER; arming still waits for ready_after_s."""
    autopilot = SimulatedAutopilot(SimulatorConfig(position_after_s=1.0, ready_after_s=3.0))
    advance(autopilot, 1.5)
    assert autopilot.has_position and autopilot.home is not None and not autopilot.ready
    assert autopilot.set_mode(CopterMode.LOITER) == MAV_RESULT_ACCEPTED
    assert autopilot.arm(force=False) == MAV_RESULT_FAILED
    advance(autopilot, 1.6)
    assert autopilot.ready
    assert autopilot.arm(force=False) == MAV_RESULT_ACCEPTED


def test_position_after_must_not_exceed_ready_after() -> None:
    """A config with position_after_s > ready_after_s is rejected naming both fields."""
    with pytest.raises(ValueError, match="position_after_s"):
        SimulatorConfig(position_after_s=5.0, ready_after_s=2.0)


def test_prearm_reported_before_the_ekf_allows_guided_arming() -> None:
    """armable_after_s: SYS_STATUS says pre-arm OK while the EKF still has no horizontal fix."""
    autopilot = SimulatedAutopilot(
        SimulatorConfig(position_after_s=0.5, armable_after_s=1.0, ready_after_s=3.0)
    )
    advance(autopilot, 1.5)
    assert autopilot.prearm_reported and not autopilot.ready
    flags = autopilot.ekf_status_flags
    assert flags & EKF_CONST_POS_MODE and not flags & EKF_POS_HORIZ_ABS
    assert autopilot.set_mode(CopterMode.GUIDED) == MAV_RESULT_ACCEPTED
    assert autopilot.arm(force=False) == MAV_RESULT_FAILED
    assert "PreArm: Need Position Estimate" in texts(autopilot)
    advance(autopilot, 1.6)
    assert autopilot.ekf_status_flags & EKF_POS_HORIZ_ABS
    assert not autopilot.ekf_status_flags & EKF_CONST_POS_MODE
    assert autopilot.arm(force=False) == MAV_RESULT_ACCEPTED


def test_armable_after_must_lie_between_position_and_ready() -> None:
    """armable_after_s outside [position time, ready_after_s] is rejected naming the field."""
    with pytest.raises(ValueError, match="armable_after_s"):
        SimulatorConfig(position_after_s=1.0, armable_after_s=0.5, ready_after_s=2.0)
    with pytest.raises(ValueError, match="armable_after_s"):
        SimulatorConfig(armable_after_s=3.0, ready_after_s=2.0)


def test_takeoff_needs_armed_guided_and_landed() -> None:
    """NAV_TAKEOFF fails disarmed, outside GUIDED and in the air."""
    autopilot = ready_autopilot()
    assert autopilot.set_mode(CopterMode.GUIDED) == MAV_RESULT_ACCEPTED
    assert autopilot.takeoff(3.0) == MAV_RESULT_FAILED  # disarmed
    assert autopilot.set_mode(CopterMode.LOITER) == MAV_RESULT_ACCEPTED
    assert autopilot.arm(force=False) == MAV_RESULT_ACCEPTED
    assert autopilot.takeoff(3.0) == MAV_RESULT_FAILED  # not GUIDED
    assert autopilot.set_mode(CopterMode.GUIDED) == MAV_RESULT_ACCEPTED
    assert autopilot.takeoff(math.nan) == MAV_RESULT_FAILED
    assert autopilot.takeoff(3.0) == MAV_RESULT_ACCEPTED
    advance(autopilot, 1.0)
    assert autopilot.takeoff(5.0) == MAV_RESULT_FAILED  # in the air


def test_position_targets_alone_do_not_lift_off() -> None:
    """Armed on the ground in GUIDED, a position target does not take off (needs NAV_TAKEOFF)."""
    autopilot = ready_autopilot()
    autopilot.set_mode(CopterMode.GUIDED)
    autopilot.arm(force=False)
    autopilot.set_guided_target(GuidedTarget(kind="position", east_m=5.0, north_m=0.0, up_m=5.0))
    advance(autopilot, 2.0)
    assert autopilot.state.up_m == 0.0 and autopilot.state.east_m == 0.0


def test_setpoints_ignored_outside_guided_are_counted() -> None:
    """Outside GUIDED a setpoint is refused and counted."""
    autopilot = flying()
    autopilot.set_mode(CopterMode.LOITER)
    assert not autopilot.set_guided_target(GuidedTarget(kind="velocity", velocity_east_m_s=2.0))
    assert autopilot.counters["setpoints_ignored_not_guided"] == 1


def test_velocity_timeout_then_hold_but_position_never_times_out() -> None:
    """Velocity stops after GUID_TIMEOUT and holds; a position target is held for ever."""
    autopilot = flying()
    autopilot.set_guided_target(GuidedTarget(kind="velocity", velocity_north_m_s=2.0))
    advance(autopilot, 2.9)
    assert autopilot.state.velocity_north_m_s == pytest.approx(2.0, abs=0.03)
    advance(autopilot, 8.0)  # GUIDED's shaped zero-velocity stop (core/copter.py), then hold
    assert autopilot.state.horizontal_speed_m_s < 0.01
    stop_north = autopilot.state.north_m
    advance(autopilot, 5.0)
    assert autopilot.state.north_m == pytest.approx(stop_north, abs=0.02)
    autopilot.set_guided_target(GuidedTarget(kind="position", east_m=4.0, north_m=0.0, up_m=3.0))
    advance(autopilot, 30.0)
    assert autopilot.state.east_m == pytest.approx(4.0, abs=0.01)
    assert autopilot.state.north_m == pytest.approx(0.0, abs=0.01)


def test_position_velocity_target_keeps_its_position_after_timeout() -> None:
    """A position+velocity target loses only its velocity feed-forward at GUID_TIMEOUT."""
    autopilot = flying()
    autopilot.set_guided_target(
        GuidedTarget(
            kind="position_velocity", east_m=6.0, north_m=0.0, up_m=3.0, velocity_east_m_s=1.0
        )
    )
    advance(autopilot, 15.0)
    assert autopilot.guided is not None and autopilot.guided.kind == "position"
    assert autopilot.state.east_m == pytest.approx(6.0, abs=0.02)


def test_rtl_climbs_returns_waits_lands_and_disarms() -> None:
    """RTL: climb to RTL_ALT, fly home, loiter RTL_LOIT_TIME, land, disarm."""
    autopilot = flying(3.0)
    autopilot.params.set_value("rtl_alt_m", 6.0)
    autopilot.params.set_value("rtl_loiter_time_s", 1.0)
    autopilot.set_guided_target(GuidedTarget(kind="position", east_m=10.0, north_m=0.0, up_m=3.0))
    advance(autopilot, 10.0)
    assert autopilot.set_mode(CopterMode.RTL) == MAV_RESULT_ACCEPTED
    advance(autopilot, 1.0)
    assert autopilot.state.east_m > 9.5  # climbing first
    advance(autopilot, 4.0)
    assert autopilot.state.up_m == pytest.approx(6.0, abs=0.25)
    peak_up = 0.0
    for _ in range(6000):
        autopilot.step(DT)
        peak_up = max(peak_up, autopilot.state.up_m)
        if not autopilot.armed:
            break
    assert not autopilot.armed and autopilot.landed
    assert peak_up < 6.3
    assert math.hypot(autopilot.state.east_m, autopilot.state.north_m) < 0.3


def test_rtl_from_above_rtl_alt_returns_at_current_altitude() -> None:
    """Above RTL_ALT, RTL does not descend before flying home."""
    autopilot = flying(8.0)
    autopilot.params.set_value("rtl_alt_m", 3.0)
    autopilot.set_mode(CopterMode.RTL)
    advance(autopilot, 2.0)
    assert autopilot.state.up_m == pytest.approx(8.0, abs=0.05)


def test_land_descends_at_land_speed_then_disarms() -> None:
    """LAND descends at WPNAV_SPEED_DN above LAND_ALT_LOW and LAND_SPEED below, then disarms."""
    autopilot = flying(20.0)
    autopilot.set_mode(CopterMode.LAND)
    advance(autopilot, 3.0)  # the descent rate is reached through the jerk-limited shaping
    assert autopilot.state.velocity_up_m_s == pytest.approx(-1.5, abs=0.02)
    advance(autopilot, 8.0)
    assert autopilot.state.velocity_up_m_s == pytest.approx(-0.5, abs=0.02)
    advance(autopilot, 30.0)
    assert not autopilot.armed and autopilot.landed and autopilot.state.up_m == 0.0


def test_disarm_in_the_air_needs_force_and_then_falls() -> None:
    """Disarm in flight is refused unless forced (kill); a killed copter falls to the ground."""
    autopilot = flying()
    assert autopilot.disarm(force=False) == MAV_RESULT_FAILED
    assert autopilot.armed
    assert autopilot.disarm(force=True) == MAV_RESULT_ACCEPTED
    advance(autopilot, 2.0)
    assert autopilot.state.up_m == 0.0 and autopilot.landed


def test_auto_disarm_after_disarm_delay_and_zero_disables_it() -> None:
    """Armed on the ground: disarmed after DISARM_DELAY; DISARM_DELAY = 0 keeps it armed."""
    autopilot = ready_autopilot()
    autopilot.set_mode(CopterMode.GUIDED)
    autopilot.arm(force=False)
    advance(autopilot, 9.9)
    assert autopilot.armed
    advance(autopilot, 0.2)
    assert not autopilot.armed
    autopilot.params.set_value("disarm_delay_s", 0.0)
    autopilot.arm(force=False)
    advance(autopilot, 20.0)
    assert autopilot.armed


def test_brake_stops_and_holds() -> None:
    """BRAKE from 5 m/s stops after the model's BRAKE stopping distance and holds there."""
    autopilot = flying()
    for _ in range(3):  # re-sent within GUID_TIMEOUT
        autopilot.set_guided_target(GuidedTarget(kind="velocity", velocity_east_m_s=5.0))
        advance(autopilot, 2.0)
    assert autopilot.state.velocity_east_m_s == pytest.approx(5.0, abs=0.02)
    start_east = autopilot.state.east_m
    autopilot.set_mode(CopterMode.BRAKE)
    advance(autopilot, 15.0)
    assert autopilot.state.horizontal_speed_m_s < 0.01
    expected = stopping_distance_m(5.0, autopilot.limits(), mode="brake")
    assert autopilot.state.east_m - start_east == pytest.approx(expected, abs=0.3)


def test_battery_drains_only_while_armed_and_failsafe_lands() -> None:
    """The battery drains at the configured rate while armed; at the threshold it LANDs."""
    autopilot = flying(3.0, battery_drain_percent_per_min=60.0, battery_failsafe_percent=90.0)
    flown_s = autopilot.time_s - 0.2  # armed right after readiness
    assert autopilot.battery_percent == pytest.approx(100.0 - flown_s, abs=0.05)  # 1 %/s
    assert autopilot.mode == CopterMode.GUIDED
    advance(autopilot, 100.0 - 90.0 - flown_s + 0.1)
    assert autopilot.mode == CopterMode.LAND
    assert "Battery 1 is low: failsafe LAND" in texts(autopilot)
    idle = ready_autopilot(battery_drain_percent_per_min=600.0)
    assert idle.battery_percent == 100.0


def test_gcs_failsafe_after_heartbeats_stop() -> None:
    """FS_GCS_ENABLE=1: no GCS heartbeat for FS_GCS_TIMEOUT in flight → RTL."""
    autopilot = flying()
    autopilot.params.set_value("fs_gcs_enable", 1)
    autopilot.note_gcs_heartbeat()
    advance(autopilot, 4.9)
    assert autopilot.mode == CopterMode.GUIDED
    advance(autopilot, 0.2)
    assert autopilot.mode == CopterMode.RTL
    assert "GCS Failsafe" in texts(autopilot)


def test_gps_glitch_moves_the_vehicle_opposite_to_the_offset() -> None:
    """While the estimate is shifted 5 m east, the copter holding position flies 5 m west."""
    autopilot = flying()
    autopilot.gps_glitch(5.0, 0.0, 6.0)
    advance(autopilot, 5.0)
    assert autopilot.state.east_m == pytest.approx(-5.0, abs=0.1)
    assert autopilot.estimate.east_m == pytest.approx(0.0, abs=0.1)
    advance(autopilot, 6.0)
    assert autopilot.state.east_m == pytest.approx(0.0, abs=0.1)


def test_gps_error_and_gusts_are_seeded() -> None:
    """The same seed gives the same flight; another seed another one."""

    def run(seed: int) -> tuple[float, float]:
        autopilot = flying(gps_cep_m=1.0, wind_gust_m_s=1.0, seed=seed)
        return autopilot.state.east_m, autopilot.estimate.east_m

    assert run(1) == run(1)
    assert run(1) != run(2)


def test_parse_mode_names_the_bad_input() -> None:
    """Unknown modes raise ValueError naming the input."""
    assert parse_mode("guided") == CopterMode.GUIDED
    assert parse_mode(17) == CopterMode.BRAKE
    with pytest.raises(ValueError, match="'FLYING'"):
        parse_mode("FLYING")
    with pytest.raises(ValueError, match="99"):
        parse_mode(99)


def test_a_target_during_takeoff_replaces_it() -> None:
    """A position target sent while still climbing ends the takeoff; its height applies."""
    autopilot = ready_autopilot()
    autopilot.set_mode(CopterMode.GUIDED)
    autopilot.arm(force=False)
    autopilot.takeoff(3.0)
    advance(autopilot, 0.5)
    autopilot.set_guided_target(GuidedTarget(kind="position", east_m=2.0, north_m=0.0, up_m=6.0))
    advance(autopilot, 10.0)
    assert autopilot.takeoff_up_m is None and not autopilot.landed
    assert autopilot.state.up_m == pytest.approx(6.0, abs=0.05)
    assert autopilot.state.east_m == pytest.approx(2.0, abs=0.05)


def test_unsimulated_mode_refused() -> None:
    """A mode the simulator does not fly (ACRO) is refused, not silently accepted."""
    autopilot = ready_autopilot()
    assert autopilot.set_mode(CopterMode.ACRO) == MAV_RESULT_FAILED


@settings(max_examples=50, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True, width=32))
def test_param_set_keeps_aliases_consistent(value: float) -> None:
    """Any PARAM_SET value keeps WPNAV_SPEED = 100 × WP_SPD, finite and in range."""
    store = ParamStore()
    reply = store.write("WPNAV_SPEED", value)
    assert reply is not None
    new = store.read("WP_SPD")
    assert new is not None
    assert math.isfinite(new.value) and 0.2 <= new.value <= 20.0
    assert reply.value == pytest.approx(new.value * 100.0)


def test_param_generations_and_indices() -> None:
    """4.6 lacks WP_SPD/RTL_ALT_M, 4.7 lacks SYSID_THISMAV; indices and count are consistent."""
    old, new = ParamStore("4.6"), ParamStore("4.7")
    assert old.read("WP_SPD") is None and old.read("RTL_ALT") is not None
    assert new.read("SYSID_THISMAV") is None and new.read("MAV_SYSID") is not None
    for store in (old, new, ParamStore()):
        for index, name in enumerate(store.names()):
            value = store.read(name)
            assert value is not None and value.index == index and value.count == store.count
        assert store.read_index(store.count) is None


def test_int_params_are_rounded_and_typed() -> None:
    """RTL_ALT is INT32 in cm: 812.6 is stored as 813 cm = 8.13 m."""
    store = ParamStore()
    reply = store.write("RTL_ALT", 812.6)
    assert reply is not None and reply.value == 813.0 and reply.param_type == 6
    assert store.value("rtl_alt_m") == pytest.approx(8.13)
