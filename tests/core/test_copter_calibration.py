"""The copter model against real ArduCopter SITL: every golden trace, replayed through the model.

The fixtures (tests/data/ardupilot/, recorded by scripts/record_sitl_traces.py on ArduCopter
4.7.0-dev SITL) carry the commands SITL was given and the state it flew; the model is driven by
the same commands with the limits mapped from the fixture's FCU parameters. Figures per trace:
docs/simulator.md ("Calibration against ArduCopter SITL").
"""

from __future__ import annotations

import functools

import pytest

from mapof_service.core.copter import CopterLimits

from .copter_traces import FIXTURES, Fit, Trace, all_traces, fit

POSITION_RMS_M = 0.3
"""Largest RMS of the 3-D position error over a trace, m (issue 8)."""
VELOCITY_RMS_M_S = 0.2
"""Largest RMS of the 3-D velocity error over a trace, m/s (issue 8)."""
POSITION_MAX_M = 0.5
"""Largest single position error, m."""
VELOCITY_MAX_M_S = 0.45
"""Largest single velocity error, m/s."""
RISE_TOLERANCE_S = 0.1
"""The model's time to 90 % of a step must be within this of SITL's, s (issue 8)."""
BRAKE_RISE_TOLERANCE_S = 0.2
"""The same for BRAKE, s: its speed decays exponentially (τ = 7.5/jerk, 1.5-2.5 s), so 0.02 m/s
at the 10 % point is 0.1-0.3 s, and SITL itself repeats it only to ±0.2 s (gentle brake,
two recordings: 5.58 s and 5.97 s)."""

TRACES = all_traces()


@functools.cache
def _fit(index: int) -> Fit:
    return fit(TRACES[index])


def _fit_of(trace: Trace) -> Fit:
    return _fit(TRACES.index(trace))


def _id(trace: Trace) -> str:
    return f"{trace.setting}-{trace.name}"


def test_every_manoeuvre_is_recorded_at_both_parameter_settings() -> None:
    """Both settings have every issue-8 manoeuvre, with firmware and parameters in the header."""
    names = {
        "takeoff",
        "velocity_step_up",
        "velocity_step_down",
        "velocity_reversal",
        "turn_90",
        "rotating_velocity",
        "position_step",
        "brake",
        "goto",
        "land",
        "crossing",
        "crossing_demo",
    }
    for setting in ("default", "gentle"):
        recorded = {t.name for t in TRACES if t.setting == setting}
        assert names <= recorded, f"{setting}: missing {sorted(names - recorded)}"
    for trace in TRACES:
        assert trace.firmware.startswith("ArduCopter 4.7"), trace.path
        assert {"WPNAV_ACCEL", "PSC_JERK_XY", "WPNAV_SPEED"} <= set(trace.params), trace.path
    gentle = {t.params["WPNAV_ACCEL"] for t in TRACES if t.setting == "gentle"}
    default = {t.params["WPNAV_ACCEL"] for t in TRACES if t.setting == "default"}
    assert gentle.isdisjoint(default)
    assert sum(p.stat().st_size for p in FIXTURES.glob("*.csv")) < 800_000


@pytest.mark.parametrize("trace", TRACES, ids=_id)
def test_model_follows_sitl_within_the_error_bounds(trace: Trace) -> None:
    """Position RMS ≤ 0.3 m, velocity RMS ≤ 0.2 m/s, max errors ≤ 0.5 m and 0.45 m/s."""
    result = _fit_of(trace)
    assert result.position_rms_m <= POSITION_RMS_M, result
    assert result.velocity_rms_m_s <= VELOCITY_RMS_M_S, result
    assert result.position_max_m <= POSITION_MAX_M, result
    assert result.velocity_max_m_s <= VELOCITY_MAX_M_S, result


@pytest.mark.parametrize(
    "trace", [t for t in TRACES if _fit_of(t).rise_sitl_s is not None], ids=_id
)
def test_model_reaches_90_percent_of_each_step_when_sitl_does(trace: Trace) -> None:
    """The model's time to 90 % of a step is within ±0.1 s of SITL's (BRAKE: ±0.2 s)."""
    result = _fit_of(trace)
    assert result.rise_sitl_s is not None and result.rise_model_s is not None
    tolerance = BRAKE_RISE_TOLERANCE_S if trace.name == "brake" else RISE_TOLERANCE_S
    assert abs(result.rise_model_s - result.rise_sitl_s) <= tolerance, result


def test_the_pre_calibration_model_does_not_fit_sitl() -> None:
    """Without the jerk-limited shaping the model misses SITL's step response (the test bites)."""
    trace = next(t for t in TRACES if t.setting == "default" and t.name == "velocity_step_up")
    legacy = CopterLimits.from_fcu_params(trace.params, base=CopterLimits(jerk_limit_m_s3=None))
    legacy = CopterLimits(
        accel_limit_m_s2=legacy.accel_limit_m_s2,
        speed_limit_m_s=legacy.speed_limit_m_s,
        jerk_limit_m_s3=None,
    )
    result = fit(trace, legacy)
    assert result.rise_sitl_s is not None and result.rise_model_s is not None
    assert abs(result.rise_model_s - result.rise_sitl_s) > RISE_TOLERANCE_S
