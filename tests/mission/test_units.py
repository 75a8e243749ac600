"""Pure parts of the mission service: shaping, monitors, watchdog, recorder, states, frames."""

from __future__ import annotations

import logging
import math
import threading
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapof_service.core.frames import LocalFrame, is_valid_fix
from mapof_service.core.geometry import Vec2
from mapof_service.logs import StructuredFormatter, log_event
from mapof_service.mission.machine import ACCEPTED_VERBS, refusal_reason
from mapof_service.mission.monitors import LoopStats, Progress, geofence_breach
from mapof_service.mission.recorder import FlightRecorder, read_records
from mapof_service.mission.shaping import ShapingLimits, shape_setpoint
from mapof_service.mission.watchdog import StallWatchdog
from mapof_service.vehicle.protocol import GotoSetpoint, PositionSetpoint, VelocitySetpoint
from peers.wire import CommandVerb, MissionState

FRAME = LocalFrame(47.3977, 8.5456, 500.0)
finite = st.floats(-50.0, 50.0)


def _limits(mode: str = "velocity", **kw: float) -> ShapingLimits:
    values = {"max_speed_m_s": 1.5, "k_d": 3.0, "min_approach_speed_m_s": 0.3,
              "handover_distance_m": 1.0, "position_lookahead_s": 1.0}
    values.update(kw)
    return ShapingLimits(output_mode=mode, **values)  # type: ignore[arg-type]


def _shape(mode: str, position: Vec2, goal: Vec2, force: Vec2, region: int = 1,
           **kw: float):  # type: ignore[no-untyped-def]
    return shape_setpoint(limits=_limits(mode, **kw), position=position, goal=goal, force=force,
                          region=region, heading_deg=90.0, altitude_rel_m=5.0,
                          target_altitude_rel_m=5.0, home_alt_amsl_m=500.0, frame=FRAME)


def test_velocity_is_force_over_kd_clipped() -> None:
    """Velocity mode: v = F / k_d, clipped to max speed, NED order, yaw = heading."""
    shaped = _shape("velocity", Vec2(0, 0), Vec2(20, 0), Vec2(3.0, 0.0), region=2)
    assert isinstance(shaped.setpoint, VelocitySetpoint)
    assert shaped.setpoint.east_m_s == pytest.approx(1.0) and shaped.setpoint.north_m_s == 0.0
    assert shaped.setpoint.yaw_deg == 90.0 and not shaped.clipped
    fast = _shape("velocity", Vec2(0, 0), Vec2(20, 0), Vec2(0.0, 30.0), region=2)
    assert isinstance(fast.setpoint, VelocitySetpoint)
    assert fast.setpoint.north_m_s == pytest.approx(1.5) and fast.clipped


def test_velocity_minimum_approach_speed_in_region_1() -> None:
    """Region 1 far from the goal: a weak pull is raised to the minimum approach speed."""
    shaped = _shape("velocity", Vec2(0, 0), Vec2(3, 0), Vec2(0.3, 0.0))
    assert isinstance(shaped.setpoint, VelocitySetpoint)
    assert shaped.setpoint.east_m_s == pytest.approx(0.3)
    avoiding = _shape("velocity", Vec2(0, 0), Vec2(3, 0), Vec2(0.3, 0.0), region=3)
    assert isinstance(avoiding.setpoint, VelocitySetpoint)
    assert avoiding.setpoint.east_m_s == pytest.approx(0.1)  # no floor while avoiding


def test_velocity_hands_over_to_a_position_target_at_the_goal() -> None:
    """Within the hand-over distance in region 1, a position target at the goal is sent."""
    shaped = _shape("velocity", Vec2(0, 0), Vec2(0.5, 0.5), Vec2(0.5, 0.5))
    assert isinstance(shaped.setpoint, PositionSetpoint)
    lat, _ = FRAME.to_geodetic(0.5, 0.5)
    assert shaped.setpoint.lat_deg == pytest.approx(lat) and shaped.setpoint.alt_rel_m == 5.0


def test_position_and_goto_targets_are_clamped_to_lookahead() -> None:
    """Position/goto: target = ξ + F, at most v_max × lookahead ahead; goto altitude is AMSL."""
    position = _shape("position", Vec2(1, 1), Vec2(20, 1), Vec2(19.0, 0.0))
    assert isinstance(position.setpoint, PositionSetpoint) and position.target is not None
    assert position.target.x == pytest.approx(2.5) and position.clipped
    goto = _shape("goto", Vec2(1, 1), Vec2(20, 1), Vec2(0.5, 0.0))
    assert isinstance(goto.setpoint, GotoSetpoint) and goto.target is not None
    assert goto.target.x == pytest.approx(1.5) and goto.setpoint.alt_amsl_m == 505.0


@settings(max_examples=300, deadline=None)
@given(px=finite, py=finite, gx=finite, gy=finite, fx=finite, fy=finite,
       region=st.integers(1, 4), mode=st.sampled_from(["velocity", "position", "goto"]))
def test_no_setpoint_exceeds_the_limits(px: float, py: float, gx: float, gy: float, fx: float,
                                        fy: float, region: int, mode: str) -> None:
    """Any force: velocity ≤ v_max, and position targets ≤ v_max × lookahead away (or the goal)."""
    shaped = _shape(mode, Vec2(px, py), Vec2(gx, gy), Vec2(fx, fy), region=region)
    if shaped.commanded_velocity is not None:
        assert math.hypot(*shaped.commanded_velocity) <= 1.5 + 1e-9
    else:
        assert shaped.target is not None
        distance = math.dist(shaped.target, (px, py))
        at_goal = shaped.target == Vec2(gx, gy)
        assert distance <= 1.5 + 1e-9 or (at_goal and distance <= 1.0 + 1e-9)


def test_stuck_detector() -> None:
    """Stuck only after stuck_time without min_progress toward the goal; progress resets it."""
    progress = Progress.reset(0.0).update(0.0, 10.0, 0.5)
    assert not progress.stuck(0.0, 2.0)
    progress = progress.update(1.9, 9.8, 0.5)
    assert not progress.stuck(1.9, 2.0)
    progress = progress.update(2.1, 9.7, 0.5)
    assert progress.stuck(2.1, 2.0)
    progress = progress.update(2.2, 9.0, 0.5)
    assert not progress.stuck(2.2, 2.0)
    progress = progress.update(4.1, 9.0, 0.5)
    assert not progress.stuck(4.1, 2.0)
    assert progress.update(4.3, 9.0, 0.5).stuck(4.3, 2.0)
    progress = Progress.reset(5.0).update(6.0, 9.0, 0.5)
    assert not progress.stuck(6.0, 2.0)


def test_geofence() -> None:
    """The fence trips on horizontal distance or altitude, naming which."""
    assert geofence_breach(x_m=3, y_m=4, alt_rel_m=5, max_distance_m=6, max_altitude_m=10) is None
    assert "distance" in str(geofence_breach(x_m=30, y_m=40, alt_rel_m=5, max_distance_m=6,
                                             max_altitude_m=10))
    assert "altitude" in str(geofence_breach(x_m=0, y_m=0, alt_rel_m=11, max_distance_m=6,
                                             max_altitude_m=10))


def test_loop_stats_percentiles() -> None:
    """Percentiles of |period error| and compute over the window; rate from tick starts."""
    stats = LoopStats(window=100)
    for index in range(100):
        stats.record(start_s=index * 0.05, period_error_s=(-1) ** index * index * 1e-5,
                     compute_s=1e-4)
    snap = stats.snapshot()
    assert snap.period_error_p50_ms == pytest.approx(0.49, abs=0.011)
    assert snap.period_error_p99_ms == pytest.approx(0.98, abs=0.011)
    assert snap.tick_rate_hz == pytest.approx(20.0) and snap.compute_p99_ms == pytest.approx(0.1)


def test_watchdog_fires_once_from_its_own_thread() -> None:
    """Armed and not kicked for the timeout: on_stall runs once on the watchdog's thread."""
    calls: list[str] = []
    dog = StallWatchdog(0.1, lambda: calls.append(threading.current_thread().name))
    dog.start()
    try:
        dog.arm()
        time.sleep(0.4)
        assert calls == ["stall-watchdog"] and dog.fired
        dog.acknowledge()
        dog.disarm()
        time.sleep(0.3)
        assert calls == ["stall-watchdog"] and not dog.fired
    finally:
        dog.stop()


def test_watchdog_quiet_while_kicked() -> None:
    """Regular kicks keep the watchdog from firing."""
    calls: list[int] = []
    dog = StallWatchdog(0.15, lambda: calls.append(1))
    dog.start()
    try:
        dog.arm()
        for _ in range(15):
            dog.kick()
            time.sleep(0.02)
        assert calls == []
    finally:
        dog.stop()


def test_watchdog_sleeps_to_the_deadline_instead_of_polling() -> None:
    """While kicked every 20 ms, the thread wakes about once per timeout, not once per tick."""

    class CountingEvent(threading.Event):
        waits = 0

        def wait(self, timeout: float | None = None) -> bool:
            CountingEvent.waits += 1
            return super().wait(timeout)

    dog = StallWatchdog(0.2, lambda: None)
    dog._stop = CountingEvent()  # count the thread's sleeps
    dog.start()
    try:
        dog.arm()
        started_s = time.monotonic()
        for _ in range(50):  # about 1 s of kicks, one per 20 ms
            dog.kick()
            time.sleep(0.02)
        elapsed_s = time.monotonic() - started_s
        # About one sleep per timeout (elapsed / 0.2 s), whatever the load; a 20 Hz poll would
        # be elapsed / 0.04 s, five times as many.
        assert CountingEvent.waits <= elapsed_s / 0.2 + 3
        assert not dog.fired
    finally:
        dog.stop()


def test_recorder_writes_jsonl_per_mission(tmp_path: Path) -> None:
    """Each mission gets its own JSONL file; NaN becomes null; records read back in order."""
    recorder = FlightRecorder(tmp_path, "uav1")
    first = recorder.open_mission()
    recorder.record({"type": "tick", "x_m": 1.0, "bad": float("nan")})
    recorder.record({"type": "tick", "x_m": 2.0})
    second = recorder.open_mission()
    recorder.record({"type": "tick", "x_m": 3.0})
    recorder.close()
    assert first != second
    assert [r["x_m"] for r in read_records(first)] == [1.0, 2.0]
    assert read_records(first)[0]["bad"] is None
    assert [r["x_m"] for r in read_records(second)] == [3.0]


def test_every_state_has_a_verb_table() -> None:
    """Each mission state has an accepted-verb set; STOPPED accepts nothing."""
    assert set(ACCEPTED_VERBS) == set(MissionState)
    assert refusal_reason(MissionState.STOPPED, CommandVerb.SET_GOAL) is not None
    assert refusal_reason(MissionState.READY, CommandVerb.START) is None
    reason = refusal_reason(MissionState.AVOIDING, CommandVerb.START)
    assert reason is not None and "'avoiding'" in reason


@settings(max_examples=100, deadline=None)
@given(x=st.floats(-500, 500), y=st.floats(-500, 500))
def test_frame_round_trip(x: float, y: float) -> None:
    """Local → geodetic → local returns the point to within a millimetre (pymap3d)."""
    lat, lon = FRAME.to_geodetic(x, y)
    back = FRAME.to_local(lat, lon)
    assert math.dist(back, (x, y)) < 1e-3


def test_invalid_fix() -> None:
    """NaN and ArduPilot's (0, 0) placeholder are not positions."""
    assert not is_valid_fix(float("nan"), 8.0) and not is_valid_fix(0.0, 0.0)
    assert is_valid_fix(47.0, 8.0)


def test_structured_log_line() -> None:
    """A structured event renders as one key=value line with quoted values where needed."""
    record = logging.LogRecord("mapof", logging.INFO, __file__, 1, "x", None, None)
    captured: list[logging.LogRecord] = []

    class Keep(logging.Handler):
        def emit(self, rec: logging.LogRecord) -> None:
            captured.append(rec)

    logger = logging.getLogger("test.structured")
    logger.addHandler(Keep())
    logger.setLevel(logging.INFO)
    log_event(logger, "transition", from_state="ready", reason="start by the GCS", n=3)
    line = StructuredFormatter().format(captured[0])
    assert line == ('INFO test.structured event=transition from_state=ready '
                    'reason="start by the GCS" n=3')
    assert "\n" not in StructuredFormatter().format(record)
