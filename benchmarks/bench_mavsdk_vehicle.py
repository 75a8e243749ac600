"""MavsdkVehicle timing figures against the project's MAVLink simulator (real mavsdk, loopback).

Prints: connect time, set_guided / arm / takeoff latency, the cost of one ``send_setpoint`` and
one ``telemetry()`` call at 20 Hz, link-loss detection latency, and the loop's default executor
latency while 10 un-acked commands wait on the adapter's own executor (notes §4 starvation).

    .venv/bin/python benchmarks/bench_mavsdk_vehicle.py
"""

from __future__ import annotations

import asyncio
import logging
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mapof_service.vehicle.mavsdk_vehicle import MavsdkVehicle
from mapof_service.vehicle.protocol import VehicleError, VelocitySetpoint
from mapof_service.vehicle.sim.testing import running_simulator

REPO = Path(__file__).resolve().parents[1]


def pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def ms(seconds: float) -> str:
    return f"{seconds * 1e3:.2f} ms"


async def until(predicate: Callable[[], bool], period_s: float) -> None:
    """Poll a cached value (telemetry() never waits) until ``predicate`` holds."""
    while not predicate():  # noqa: ASYNC110 -- polling a cache, there is no event to wait on
        await asyncio.sleep(period_s)


async def timed(coro: object) -> float:
    start = time.perf_counter()
    await coro  # type: ignore[misc]
    return time.perf_counter() - start


async def main() -> None:
    async with running_simulator(ready_after_s=1.0) as sim:
        vehicle = MavsdkVehicle(sim.mavsdk_url)
        print(f"connect:               {ms(await timed(vehicle.connect(10.0)))}")
        print(f"wait_ready:            {ms(await timed(vehicle.wait_ready(15.0)))}")
        config = vehicle.configure_autopilot(
            max_speed_m_s=3.0, guided_timeout_s=1.0, rtl_altitude_m=5.0
        )
        print(f"configure_autopilot:   {ms(await timed(config))}  (4.7 names present)")
        print(f"set_guided (confirmed): {ms(await timed(vehicle.set_guided()))}")
        print(f"arm (confirmed):       {ms(await timed(vehicle.arm()))}")
        print(f"takeoff (ack):         {ms(await timed(vehicle.takeoff(3.0)))}")
        await until(lambda: vehicle.telemetry().alt_rel_m > 2.7, 0.05)

        heading = vehicle.telemetry().heading_deg
        send_s: list[float] = []
        read_s: list[float] = []
        for tick in range(200):  # 10 s at 20 Hz, alternating north/south
            north = 1.0 if (tick // 40) % 2 == 0 else -1.0
            start = time.perf_counter()
            await vehicle.send_setpoint(VelocitySetpoint(north, 0.0, 0.0, heading))
            send_s.append(time.perf_counter() - start)
            start = time.perf_counter()
            vehicle.telemetry()
            read_s.append(time.perf_counter() - start)
            await asyncio.sleep(0.05)
        first = send_s.pop(0)  # includes offboard.start (one round trip)
        print(f"send_setpoint first:   {ms(first)}  (set + offboard.start round trip)")
        print(
            f"send_setpoint 20 Hz:   p50 {ms(statistics.median(send_s))}  "
            f"p99 {ms(pct(send_s, 0.99))}  max {ms(max(send_s))}"
        )
        print(
            f"telemetry():           p50 {ms(statistics.median(read_s))}  "
            f"p99 {ms(pct(read_s, 0.99))}"
        )
        await vehicle.hold()

        # Starvation: 10 commands whose acks never come, on the adapter's executor.
        sim.drop_acks(True)
        loop = asyncio.get_running_loop()
        pending = [asyncio.create_task(vehicle.hold()) for _ in range(10)]
        await asyncio.sleep(0.2)
        lag_s = [await timed(loop.run_in_executor(None, lambda: None)) for _ in range(20)]
        age_s = time.monotonic() - vehicle.telemetry().position_stamp_s
        results = await asyncio.gather(*pending, return_exceptions=True)
        sim.drop_acks(False)
        failed = sum(isinstance(r, VehicleError) for r in results)
        print(
            f"10 un-acked commands:  default-executor hop p50 {ms(statistics.median(lag_s))} "
            f"max {ms(max(lag_s))}; telemetry age {ms(age_s)}; {failed}/10 failed as expected"
        )

        # Link loss: how long until telemetry() says link_alive False.
        sim.silence_link(6.0)
        start = time.monotonic()
        await until(lambda: not vehicle.telemetry().link_alive, 0.01)
        print(f"link loss detected:    {ms(time.monotonic() - start)} after the link went silent")
        await until(lambda: vehicle.telemetry().link_alive, 0.05)
        await vehicle.land()
        await vehicle.close()
    for position_rate_hz in (20.0, 10.0):
        await cpu_while_streaming(position_rate_hz)


_SIM_CHILD = """
import sys, time
from mapof_service.vehicle.sim import CopterSimulator, SimulatorConfig
sim = CopterSimulator(SimulatorConfig(udp_port=int(sys.argv[1]), ready_after_s=1.0))
sim.start()
sys.stdin.read()  # until the parent closes the pipe
sim.stop()
"""


async def cpu_while_streaming(position_rate_hz: float, seconds: float = 20.0) -> None:
    """CPU and RSS of this process (adapter + MAVSDK only; the simulator runs in a child)."""
    import resource

    from mapof_service.vehicle.sim.testing import free_udp_port

    port = free_udp_port()
    child = await asyncio.create_subprocess_exec(
        sys.executable,
        "-c",
        _SIM_CHILD,
        str(port),
        stdin=asyncio.subprocess.PIPE,
        env={"PYTHONPATH": str(REPO)},
    )
    try:
        vehicle = MavsdkVehicle(f"udpin://127.0.0.1:{port}", position_rate_hz=position_rate_hz)
        await vehicle.connect(10.0)
        await vehicle.wait_ready(15.0)
        await vehicle.set_guided()
        await vehicle.arm()
        await vehicle.takeoff(3.0)
        await until(lambda: vehicle.telemetry().alt_rel_m > 2.7, 0.05)
        heading = vehicle.telemetry().heading_deg
        usage0 = resource.getrusage(resource.RUSAGE_SELF)
        start = time.monotonic()
        tick = 0
        while time.monotonic() - start < seconds:
            north = 0.5 if (tick // 40) % 2 == 0 else -0.5
            vehicle.telemetry()
            await vehicle.send_setpoint(VelocitySetpoint(north, 0.0, 0.0, heading))
            tick += 1
            await asyncio.sleep(max(0.0, start + tick * 0.05 - time.monotonic()))
        usage1 = resource.getrusage(resource.RUSAGE_SELF)
        wall = time.monotonic() - start
        cpu = (usage1.ru_utime - usage0.ru_utime) + (usage1.ru_stime - usage0.ru_stime)
        print(
            f"20 Hz setpoints, {position_rate_hz:g} Hz position, {wall:.0f} s: "
            f"CPU {100 * cpu / wall:.1f} % of one core, "
            f"max RSS {usage1.ru_maxrss / 1024:.0f} MB (adapter + MAVSDK, no simulator)"
        )
        await vehicle.hold()
        await vehicle.close()
    finally:
        assert child.stdin is not None
        child.stdin.close()
        await asyncio.wait_for(child.wait(), 10.0)


if __name__ == "__main__":
    logging.basicConfig(level=logging.ERROR)  # the expected warnings (un-acked commands) muted
    asyncio.run(main())
