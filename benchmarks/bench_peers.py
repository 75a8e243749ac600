"""Fleet bus benchmark: publish -> PeerTable latency, and 50-drone fan-in (drops, CPU).

Run:  .venv/bin/python benchmarks/bench_peers.py [--quick]

1. Latency: a drone in a spawned process publishes its UavState through FleetBus.publish_state
   at 20 Hz and at 200 Hz; this process receives it with a FleetBus and records, at the moment
   PeerTable.update() is called on the event loop, ``time.monotonic() - state.stamp_s``
   (CLOCK_MONOTONIC is shared by processes on one host). Includes JSON encoding, Zenoh TCP
   loopback, the callback -> loop hand-over and pydantic validation.
2. Fan-in: one spawned process simulates 50 drones (one Zenoh session, 50 publishers, each at
   20 Hz = 1000 msg/s in total) into one FleetBus here. Reports messages expected/received,
   drops (queue evictions, seq gaps, out-of-order) and this process's CPU (getrusage, all
   threads: Zenoh runtime + loop) as % of one core.

Targets on the 2-vCPU test VM: p50 <= 0.5 ms, p99 <= 3 ms at 20 Hz; fan-in with zero drops and
<= 15 % of one core. Loopback only, multicast off, free ports.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import multiprocessing
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from peers import keys
from peers.bus import FleetBus
from peers.config import SigningConfig
from peers.peer_table import PeerTable
from peers.testing import free_tcp_port, loopback_zenoh_config, make_state
from peers.wire import CommandAck, MissionCommand, MissionState, UavState

FLEET = "bench"


async def _refuse(command: MissionCommand) -> CommandAck:
    return CommandAck(command_id=command.command_id, uav_id="rx", accepted=False,
                      reason="bench", state=MissionState.READY)


class TimingTable(PeerTable):
    """A PeerTable that records publish -> update latency and per-drone seq gaps."""

    def __init__(self) -> None:
        super().__init__(FLEET, "rx", stale_after_s=0.5, forget_after_s=60.0)
        self.latencies_s: list[float] = []
        self.wire_s: list[float] = []
        """publish -> Zenoh callback (sender encode + Zenoh + receiver's pyo3 thread)."""
        self.bridge_s: list[float] = []
        """Zenoh callback -> PeerTable.update (inbox, loop wake-up, pydantic validation)."""
        self.last_seq: dict[str, int] = {}
        self.gaps = 0

    def update(self, state: UavState, received_at_s: float) -> bool:
        now_s = time.monotonic()
        accepted = super().update(state, received_at_s)
        if accepted:
            self.latencies_s.append(now_s - state.stamp_s)
            self.wire_s.append(received_at_s - state.stamp_s)
            self.bridge_s.append(now_s - received_at_s)
            last = self.last_seq.get(state.uav_id)
            if last is not None and state.seq > last + 1:
                self.gaps += state.seq - last - 1
            self.last_seq[state.uav_id] = state.seq
        return accepted


def _publisher_process(port: int, rate_hz: float, count: int, drones: int) -> None:
    """Child: ``drones`` simulated drones, each publishing ``count`` states at ``rate_hz``."""
    import zenoh

    logging.basicConfig(level=logging.ERROR)

    async def main() -> None:
        config = loopback_zenoh_config(None, [port]).to_zenoh_config()
        session = zenoh.open(config)
        try:
            if drones == 1:
                table = PeerTable(FLEET, "uav0")
                bus = FleetBus(loopback_zenoh_config(None, [port]), fleet=FLEET, uav_id="uav0",
                               signing=SigningConfig(insecure=True), command_handler=_refuse,
                               peer_table=table)
                async with bus:
                    await asyncio.sleep(1.0)
                    period_s = 1.0 / rate_hz
                    next_s = time.monotonic()
                    for seq in range(count):
                        bus.publish_state(make_state(FLEET, "uav0", seq=seq, boot_id="bench"))
                        next_s += period_s
                        await asyncio.sleep(max(0.0, next_s - time.monotonic()))
                    await asyncio.sleep(0.5)
                return
            publishers = [
                session.declare_publisher(keys.uav_state(FLEET, f"uav{i}"),
                                          congestion_control=zenoh.CongestionControl.DROP)
                for i in range(drones)
            ]
            await asyncio.sleep(1.0)
            period_s = 1.0 / rate_hz
            next_s = time.monotonic()
            for seq in range(count):
                for index, publisher in enumerate(publishers):
                    state = make_state(FLEET, f"uav{index}", seq=seq, boot_id="bench")
                    publisher.put(state.model_dump_json().encode())
                next_s += period_s
                await asyncio.sleep(max(0.0, next_s - time.monotonic()))
            await asyncio.sleep(0.5)
        finally:
            session.close()

    asyncio.run(main())


async def _receive(
    rate_hz: float, count: int, drones: int
) -> tuple[TimingTable, FleetBus, float, float]:
    port = free_tcp_port()
    table = TimingTable()
    bus = FleetBus(loopback_zenoh_config(port), fleet=FLEET, uav_id="rx",
                   signing=SigningConfig(insecure=True), command_handler=_refuse,
                   peer_table=table, telemetry_queue_size=256)
    context = multiprocessing.get_context("spawn")
    async with bus:
        child = context.Process(target=_publisher_process, args=(port, rate_hz, count, drones))
        child.start()
        # Measure CPU only over the steady publishing window.
        expected = count * drones
        deadline = time.monotonic() + 30.0 + count / rate_hz
        while not table.latencies_s and time.monotonic() < deadline:  # noqa: ASYNC110
            await asyncio.sleep(0.01)
        usage0 = resource.getrusage(resource.RUSAGE_SELF)
        wall0 = time.monotonic()
        while bus.counters.get("state_received", 0) < expected and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
            if not child.is_alive() and bus.counters.get("state_received", 0) < expected:
                await asyncio.sleep(0.5)
                break
        wall1 = time.monotonic()
        usage1 = resource.getrusage(resource.RUSAGE_SELF)
        await asyncio.to_thread(child.join, 10.0)
        if child.is_alive():
            child.kill()
    cpu_s = (usage1.ru_utime - usage0.ru_utime) + (usage1.ru_stime - usage0.ru_stime)
    return table, bus, cpu_s, wall1 - wall0


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


async def bench_latency(rate_hz: float, count: int) -> None:
    table, _bus, cpu_s, wall_s = await _receive(rate_hz, count, 1)
    lat_ms = [v * 1e3 for v in table.latencies_s[10:]]
    size = len(make_state(FLEET, "uav0", seq=123, boot_id="bench").model_dump_json())
    print(f"latency {rate_hz:>5.0f} Hz  n={len(lat_ms):>5}  payload={size} B  "
          f"p50={statistics.median(lat_ms):.3f} ms  p90={_percentile(lat_ms, 0.9):.3f} ms  "
          f"p99={_percentile(lat_ms, 0.99):.3f} ms  max={max(lat_ms):.3f} ms  "
          f"rx CPU={100 * cpu_s / wall_s:.1f} % of one core", flush=True)
    wire_ms = [v * 1e3 for v in table.wire_s[10:]]
    bridge_ms = [v * 1e3 for v in table.bridge_s[10:]]
    print(f"   profile: publish->callback p50={statistics.median(wire_ms):.3f} ms "
          f"p99={_percentile(wire_ms, 0.99):.3f} ms | callback->PeerTable "
          f"p50={statistics.median(bridge_ms):.3f} ms p99={_percentile(bridge_ms, 0.99):.3f} ms",
          flush=True)


async def bench_fan_in(drones: int, rate_hz: float, duration_s: float) -> None:
    count = int(rate_hz * duration_s)
    table, bus, cpu_s, wall_s = await _receive(rate_hz, count, drones)
    c = bus.counters
    expected = count * drones
    received = c.get("state_received", 0)
    lat_ms = [v * 1e3 for v in table.latencies_s]
    print(f"fan-in  {drones} drones x {rate_hz:.0f} Hz for {duration_s:.0f} s: "
          f"expected={expected} received={received} accepted={c['table_accepted']} "
          f"queue_dropped={c['state_queue_dropped']} seq_gaps={table.gaps} "
          f"out_of_order={c['table_out_of_order']} not_received={expected - received}  "
          f"rx CPU={100 * cpu_s / wall_s:.1f} % of one core over {wall_s:.1f} s  "
          f"latency p50={statistics.median(lat_ms):.3f} ms "
          f"p99={_percentile(lat_ms, 0.99):.3f} ms", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs (about 15 s total)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)  # the insecure-mode warnings are expected here
    scale = 0.3 if args.quick else 1.0
    calibration_s = min(
        __import__("timeit").repeat("sum(range(1000))", number=10_000, repeat=5)) / 10_000
    print(f"calibration: sum(range(1000)) = {calibration_s * 1e6:.1f} us "
          f"(notes machine: 24.2 us)", flush=True)
    asyncio.run(bench_latency(20.0, int(200 * scale)))
    asyncio.run(bench_latency(200.0, int(2000 * scale)))
    asyncio.run(bench_fan_in(50, 20.0, 10.0 * scale))


if __name__ == "__main__":
    main()
