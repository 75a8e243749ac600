"""FcuWallClock figures against the project's MAVLink simulator (real mavsdk, loopback).

Prints: time from connect until the clock answers from the FCU, the error of ``clock()``
against host time + ``fcu_clock_offset_s`` (sampled at 10 Hz for a few seconds, so it includes
the 1 Hz SYSTEM_TIME sampling and the link latency), the cost of one ``clock()`` call, and the
time from a link silence until the fallback to the system clock (``max_age_s`` = 1.5 s).

    .venv/bin/python benchmarks/bench_fcu_clock.py
"""

from __future__ import annotations

import asyncio
import logging
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mapof_service.vehicle.clock import FcuWallClock
from mapof_service.vehicle.mavsdk_vehicle import MavsdkVehicle
from mapof_service.vehicle.sim.testing import running_simulator

OFFSET_S = 3600.0
SAMPLES = 50


async def main() -> int:
    """Run the measurements once and print them."""
    logging.basicConfig(level=logging.WARNING)
    async with running_simulator(ready_after_s=0.5, fcu_clock_offset_s=OFFSET_S) as sim:
        vehicle = MavsdkVehicle(sim.mavsdk_url, system_id=sim.config.system_id)
        start = time.monotonic()
        await vehicle.connect(timeout_s=10.0)
        clock = FcuWallClock(vehicle.telemetry, max_age_s=1.5)
        try:
            async with asyncio.timeout(10.0):
                while True:
                    clock()
                    if clock.source == "fcu":
                        break
                    await asyncio.sleep(0.01)
            print(f"connect -> clock source fcu: {time.monotonic() - start:.2f} s")

            errors_ms = []
            for _ in range(SAMPLES):
                errors_ms.append((clock() - (time.time() + OFFSET_S)) * 1e3)
                await asyncio.sleep(0.1)
            print(
                f"clock() - (host + {OFFSET_S:g} s) over {SAMPLES} samples at 10 Hz: "
                f"median {statistics.median(errors_ms):+.2f} ms, "
                f"min {min(errors_ms):+.2f} ms, max {max(errors_ms):+.2f} ms"
            )

            calls = 20_000
            t0 = time.perf_counter()
            for _ in range(calls):
                clock()
            print(f"clock() call: {(time.perf_counter() - t0) / calls * 1e6:.2f} µs")

            sim.silence_link(4.0)
            silenced = time.monotonic()
            async with asyncio.timeout(10.0):
                while True:
                    clock()
                    if clock.source == "system":
                        break
                    await asyncio.sleep(0.01)
            print(f"link silence -> system fallback: {time.monotonic() - silenced:.2f} s")
            async with asyncio.timeout(15.0):
                while True:
                    clock()
                    if clock.source == "fcu":
                        break
                    await asyncio.sleep(0.01)
            print(f"link silence -> back on fcu: {time.monotonic() - silenced:.2f} s")
        finally:
            await vehicle.close()
    return 0


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
