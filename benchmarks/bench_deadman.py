"""The setpoint deadman's acceptance figure, read from the MAVLink simulator's own log.

From the last valid setpoint until the FCU *receives* a zero setpoint or BRAKE (target ≤ 0.5 s):
real mavsdk 4.1 drives ``MavsdkVehicle`` against the project's simulator on loopback; each run
streams distinct velocity setpoints at 20 Hz (so fresh setpoints are told from MAVSDK's 20 Hz
re-sends in the log), then one fault, and the stop is read from ``CopterSimulator.events()``
(simulator ticks, 100 Hz):

* ``loop-blocked``: the event loop itself is blocked (``time.sleep`` on it) — only the deadman
  thread can act;
* ``downlink-silent``: vehicle→companion stops, the uplink still works; the caller streams only
  while telemetry is fresh (≤ 0.3 s old, as the service does), so its setpoints simply stop.

Between runs the copter is taken back into GUIDED (``set_guided``) and streamed again.

    .venv/bin/python benchmarks/bench_deadman.py [--runs 5] [--valid-for 0.3]
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mapof_service.vehicle.mavsdk_vehicle import MavsdkVehicle
from mapof_service.vehicle.protocol import VelocitySetpoint
from mapof_service.vehicle.sim import CopterSimulator
from mapof_service.vehicle.sim.eventlog import StopLatency, stop_latency
from mapof_service.vehicle.sim.testing import running_simulator

FRESH_S = 0.3
"""The caller streams only on telemetry at most this old (the service's telemetry_max_age_s)."""


async def until(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll until ``predicate`` holds; raise naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"not within {timeout_s} s: {what}")
        await asyncio.sleep(0.02)


async def stream(vehicle: MavsdkVehicle, ticks: int, base_m_s: float, valid_for_s: float) -> int:
    """Send ``ticks`` distinct velocity setpoints at 20 Hz while telemetry is fresh."""
    sent = 0
    heading = vehicle.telemetry().heading_deg
    for k in range(ticks):
        telemetry = vehicle.telemetry()
        if not (telemetry.link_alive and time.monotonic() - telemetry.position_stamp_s <= FRESH_S):
            break
        await vehicle.send_setpoint(
            VelocitySetpoint(base_m_s + 0.001 * k, 0.0, 0.0, heading), valid_for_s=valid_for_s
        )
        sent += 1
        await asyncio.sleep(0.05)
    return sent


async def one_run(
    sim: CopterSimulator, vehicle: MavsdkVehicle, scenario: str, valid_for_s: float
) -> StopLatency:
    await vehicle.set_guided()
    await until(lambda: sim.snapshot().mode == "GUIDED", 5.0, "GUIDED")
    start_tick = sim.tick
    await stream(vehicle, 20, 1.0, valid_for_s)
    if scenario == "loop-blocked":
        time.sleep(1.0)  # noqa: ASYNC251 -- the dead event loop under test
    else:
        sim.silence_downlink(3.0)
        await stream(vehicle, 100, 1.05, valid_for_s)  # stops by itself once telemetry is stale
        await asyncio.sleep(1.0)
    await until(lambda: sim.snapshot().mode == "BRAKE", 10.0, "BRAKE")
    latency = stop_latency(sim.events(start_tick))
    if latency is None:
        raise RuntimeError(f"{scenario}: the autopilot never heard a stop")
    await until(lambda: vehicle.telemetry().link_alive, 10.0, "link back")
    return latency


def summary(name: str, runs: list[StopLatency]) -> str:
    ticks = [r.ticks for r in runs]
    seconds = [r.seconds for r in runs]
    return (
        f"{name:16s} runs {len(runs)}: ticks p50 {statistics.median(ticks):.0f} max {max(ticks)}"
        f"  |  s p50 {statistics.median(seconds):.3f} max {max(seconds):.3f}"
        f"  (bound 0.5 s = 50 ticks; stop = "
        f"{', '.join(sorted({'zero' if r.stop.is_zero_velocity else 'BRAKE' for r in runs}))})"
    )


async def main(runs: int, valid_for_s: float) -> None:
    async with running_simulator(ready_after_s=1.0) as sim:
        vehicle = MavsdkVehicle(sim.mavsdk_url, system_id=sim.config.system_id)
        await vehicle.connect(10.0)
        try:
            await vehicle.wait_ready(15.0)
            await vehicle.configure_autopilot(
                max_speed_m_s=3.0, guided_timeout_s=1.0, rtl_altitude_m=5.0
            )
            await vehicle.set_guided()
            await vehicle.arm()
            await vehicle.takeoff(3.0)
            await until(lambda: vehicle.telemetry().alt_rel_m > 2.7, 15.0, "takeoff")
            print(f"valid_for_s {valid_for_s} s, simulator {sim.config.rate_hz:g} Hz")
            for scenario in ("loop-blocked", "downlink-silent"):
                results = []
                for _ in range(runs):
                    result = await one_run(sim, vehicle, scenario, valid_for_s)
                    results.append(result)
                    print(
                        f"  {scenario}: {result.ticks} ticks ({result.seconds:.3f} s)", flush=True
                    )
                print(summary(scenario, results), flush=True)
        finally:
            await vehicle.close()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="runs per scenario (default 5)")
    parser.add_argument("--valid-for", type=float, default=0.3, help="setpoint validity, s")
    args = parser.parse_args()
    asyncio.run(main(args.runs, args.valid_for))
