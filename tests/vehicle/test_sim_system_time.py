"""The simulator's SYSTEM_TIME (the FCU's GPS clock) read through the real mavsdk 4.1.0."""

from __future__ import annotations

import asyncio
import math
import time
from contextlib import aclosing

import pytest
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from pydantic import ValidationError

from mapof_service.vehicle.sim import SimulatorConfig
from mapof_service.vehicle.sim.testing import connected_mavsdk, running_simulator

pytestmark = pytest.mark.timeout(60)


async def test_system_time_is_zero_until_ready_then_host_time_plus_offset() -> None:
    """time_unix_usec is 0 before readiness (no GPS lock), then host time + fcu_clock_offset_s."""
    offset_s = 3600.0
    async with (
        running_simulator(ready_after_s=3.0, fcu_clock_offset_s=offset_s) as sim,
        connected_mavsdk(sim) as system,
    ):
        telemetry = TelemetryAsync(system)
        values_us: list[int] = []
        errors_s: list[float] = []
        async with asyncio.timeout(15.0), aclosing(telemetry.subscribe_unix_epoch_time()) as gen:
            async for time_us in gen:
                values_us.append(int(time_us))
                if time_us:
                    errors_s.append(time_us / 1e6 - (time.time() + offset_s))
                    if len(errors_s) >= 2:
                        break
        first_nonzero = next(i for i, v in enumerate(values_us) if v)
        assert first_nonzero >= 1, f"expected zeros before readiness, got {values_us}"
        assert all(v == 0 for v in values_us[:first_nonzero])
        assert all(v for v in values_us[first_nonzero:])
        assert sim.snapshot().ready
        assert all(abs(e) < 2.0 for e in errors_s), errors_s


async def test_system_time_streams_at_1_hz_and_follows_set_rate() -> None:
    """SYSTEM_TIME streams at 1 Hz by default; set_rate_unix_epoch_time changes the rate."""
    async with running_simulator(ready_after_s=0.5) as sim, connected_mavsdk(sim) as system:
        assert sim.stream_rates_hz()["SYSTEM_TIME"] == pytest.approx(1.0)
        await TelemetryAsync(system).set_rate_unix_epoch_time(4.0)
        assert sim.stream_rates_hz()["SYSTEM_TIME"] == pytest.approx(4.0)


async def test_default_offset_reports_the_host_clock() -> None:
    """With the default offset 0 the FCU clock agrees with the host's time.time()."""
    async with running_simulator(ready_after_s=0.2) as sim, connected_mavsdk(sim) as system:
        telemetry = TelemetryAsync(system)
        async with asyncio.timeout(10.0), aclosing(telemetry.subscribe_unix_epoch_time()) as gen:
            async for time_us in gen:
                if time_us:
                    assert abs(time_us / 1e6 - time.time()) < 2.0
                    break


@pytest.mark.parametrize("offset_s", [math.nan, math.inf, 2e9])
def test_bad_fcu_clock_offset_is_refused(offset_s: float) -> None:
    """A non-finite or absurd fcu_clock_offset_s is refused, naming the field."""
    with pytest.raises(ValidationError, match="fcu_clock_offset_s"):
        SimulatorConfig(fcu_clock_offset_s=offset_s)
