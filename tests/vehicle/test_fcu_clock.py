"""Unit tests of ``FcuWallClock`` with a fake telemetry getter and fake clocks."""

from __future__ import annotations

import logging
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mapof_service.vehicle.clock import PLAUSIBLE_AFTER_UNIX_S, FcuWallClock
from mapof_service.vehicle.protocol import FlightMode, Telemetry

GPS_TIME_S = 1_800_000_000.0  # 2027-01-15, a plausible GPS time
SYSTEM_TIME_S = 1_000.0  # a Pi that booted without RTC or NTP


def telemetry(fcu_s: float | None = None, stamp_s: float | None = None) -> Telemetry:
    """A telemetry snapshot carrying only the FCU time fields of interest."""
    return Telemetry(
        position_stamp_s=math.nan,
        lat_deg=math.nan,
        lon_deg=math.nan,
        alt_amsl_m=math.nan,
        alt_rel_m=math.nan,
        velocity_north_m_s=0.0,
        velocity_east_m_s=0.0,
        velocity_down_m_s=0.0,
        heading_deg=0.0,
        mode=FlightMode.UNKNOWN,
        armed=False,
        in_air=False,
        battery_percent=None,
        link_alive=True,
        fcu_unix_time_s=fcu_s,
        fcu_unix_time_stamp_s=stamp_s,
    )


class Fakes:
    """A mutable telemetry snapshot and a settable monotonic clock."""

    def __init__(self) -> None:
        self.snapshot = telemetry()
        self.monotonic_s = 100.0

    def clock(self, max_age_s: float = 10.0) -> FcuWallClock:
        """An FcuWallClock reading these fakes (system clock fixed at SYSTEM_TIME_S)."""
        return FcuWallClock(
            lambda: self.snapshot,
            max_age_s=max_age_s,
            monotonic=lambda: self.monotonic_s,
            system_clock=lambda: SYSTEM_TIME_S,
        )


@pytest.fixture
def fakes() -> Fakes:
    """Fresh fakes for one test."""
    return Fakes()


def test_extrapolates_fresh_fcu_time_with_the_monotonic_clock(fakes: Fakes) -> None:
    """A fresh FCU time is returned advanced by the monotonic time since it was received."""
    fakes.snapshot = telemetry(GPS_TIME_S, 100.0)
    clock = fakes.clock()
    fakes.monotonic_s = 102.5
    assert clock() == pytest.approx(GPS_TIME_S + 2.5)
    assert clock.source == "fcu"
    assert clock.fallback_reads == 0


def test_no_fcu_time_falls_back_to_the_system_clock(fakes: Fakes) -> None:
    """Without any FCU time the system clock answers and the source is "system"."""
    clock = fakes.clock()
    assert clock() == SYSTEM_TIME_S
    assert clock.source == "system"
    assert clock.fallback_reads == 1
    assert clock.last_fallback_reason == "no FCU time received yet"


def test_zero_before_gps_lock_is_not_plausible(fakes: Fakes) -> None:
    """ArduPilot's 0 before GPS lock (and any time before 2020) is not used."""
    clock = fakes.clock()
    for fcu_s in (0.0, PLAUSIBLE_AFTER_UNIX_S - 1.0):
        fakes.snapshot = telemetry(fcu_s, 100.0)
        assert clock() == SYSTEM_TIME_S
        assert clock.source == "system"
        assert "2020" in (clock.last_fallback_reason or "")


def test_stale_fcu_time_falls_back(fakes: Fakes) -> None:
    """An FCU time older than max_age_s is not used; exactly max_age_s still is."""
    fakes.snapshot = telemetry(GPS_TIME_S, 100.0)
    clock = fakes.clock(max_age_s=10.0)
    fakes.monotonic_s = 110.0
    assert clock() == pytest.approx(GPS_TIME_S + 10.0)
    fakes.monotonic_s = 110.5
    assert clock() == SYSTEM_TIME_S
    assert clock.source == "system"
    assert "old" in (clock.last_fallback_reason or "")


def test_stamp_in_the_future_falls_back(fakes: Fakes) -> None:
    """A stamp later than now (a different monotonic clock) is refused, not extrapolated back."""
    fakes.snapshot = telemetry(GPS_TIME_S, 200.0)
    clock = fakes.clock()
    assert clock() == SYSTEM_TIME_S
    assert "future" in (clock.last_fallback_reason or "")


def test_non_finite_fcu_time_falls_back(fakes: Fakes) -> None:
    """NaN or infinite FCU times or stamps are refused."""
    clock = fakes.clock()
    for fcu_s, stamp_s in ((math.nan, 100.0), (math.inf, 100.0), (GPS_TIME_S, math.nan)):
        fakes.snapshot = telemetry(fcu_s, stamp_s)
        assert clock() == SYSTEM_TIME_S
        assert "finite" in (clock.last_fallback_reason or "")


def test_failing_getter_falls_back_instead_of_raising(fakes: Fakes) -> None:
    """A telemetry getter that raises yields the system clock, never an exception."""

    def broken() -> Telemetry:
        raise RuntimeError("adapter closed")

    clock = FcuWallClock(broken, monotonic=lambda: 0.0, system_clock=lambda: SYSTEM_TIME_S)
    assert clock() == SYSTEM_TIME_S
    assert "adapter closed" in (clock.last_fallback_reason or "")


def test_source_changes_are_logged_once_each(
    fakes: Fakes, caplog: pytest.LogCaptureFixture
) -> None:
    """Repeated reads log nothing new; each fcu<->system switch logs exactly one line."""
    caplog.set_level(logging.INFO, logger="mapof_service.vehicle.clock")
    clock = fakes.clock()
    for _ in range(5):
        clock()  # system: one warning
    fakes.snapshot = telemetry(GPS_TIME_S, 100.0)
    for _ in range(5):
        clock()  # fcu: one info
    fakes.monotonic_s = 200.0
    for _ in range(5):
        clock()  # stale -> system: one warning
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 3, messages
    levels = [r.levelno for r in caplog.records]
    assert levels == [logging.INFO, logging.INFO, logging.WARNING]  # only losing FCU time warns
    assert "falling back" in messages[0] and "no FCU time" in messages[0]
    assert "using FCU" in messages[1]
    assert "falling back" in messages[2] and "old" in messages[2]
    assert clock.source_changes == 3
    assert clock.fallback_reads == 10


def test_source_before_any_call_is_system(fakes: Fakes) -> None:
    """A clock never read reports "system" and has counted nothing."""
    clock = fakes.clock()
    assert clock.source == "system"
    assert clock.source_changes == 0 and clock.fallback_reads == 0


@pytest.mark.parametrize("max_age_s", [0.0, -1.0, math.nan, math.inf])
def test_rejects_bad_max_age(max_age_s: float) -> None:
    """A non-positive or non-finite max_age_s is refused, naming the field."""
    with pytest.raises(ValueError, match="max_age_s"):
        FcuWallClock(telemetry, max_age_s=max_age_s)


def test_existing_telemetry_constructors_default_to_no_fcu_time() -> None:
    """Telemetry built without the new fields has no FCU time (old constructors keep working)."""
    snapshot = Telemetry(
        position_stamp_s=1.0,
        lat_deg=47.0,
        lon_deg=8.0,
        alt_amsl_m=500.0,
        alt_rel_m=12.0,
        velocity_north_m_s=0.0,
        velocity_east_m_s=0.0,
        velocity_down_m_s=0.0,
        heading_deg=0.0,
        mode=FlightMode.GUIDED,
        armed=True,
        in_air=True,
        battery_percent=80.0,
        link_alive=True,
    )
    assert snapshot.fcu_unix_time_s is None and snapshot.fcu_unix_time_stamp_s is None


@given(
    fcu_s=st.floats(min_value=-1e12, max_value=1e12),
    stamp_s=st.floats(min_value=-1e6, max_value=1e6),
    now_s=st.floats(min_value=-1e6, max_value=1e6),
)
def test_answer_is_fcu_extrapolation_or_system_time(
    fcu_s: float, stamp_s: float, now_s: float
) -> None:
    """For any inputs the answer is either the fresh plausible FCU time or the system clock."""
    clock = FcuWallClock(
        lambda: telemetry(fcu_s, stamp_s),
        monotonic=lambda: now_s,
        system_clock=lambda: SYSTEM_TIME_S,
    )
    value = clock()
    age_s = now_s - stamp_s
    if fcu_s >= PLAUSIBLE_AFTER_UNIX_S and 0.0 <= age_s <= 10.0:
        assert clock.source == "fcu"
        assert value == fcu_s + age_s
    else:
        assert clock.source == "system"
        assert value == SYSTEM_TIME_S
