"""How long the service's FCU parameter set-up takes: the list read, the writes, the restore.

Against the project's MAVLink simulator (both parameter generations) by default, or against a
running ArduCopter SITL with ``--url udpin://127.0.0.1:PORT --system-id N``. Prints, per run: the
parameter-list read (count, seconds), the whole ``configure_autopilot`` (list + writes +
read-backs), the acceleration/jerk limits found, the MAVSDK ERROR lines logged (0 = no name the FCU
lacks was asked for) and the restore at ``close()``.

    .venv/bin/python benchmarks/bench_param_discovery.py
    .venv/bin/python benchmarks/bench_param_discovery.py --url udpin://127.0.0.1:14570 --system-id 3
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mapof_service.vehicle.mavsdk_vehicle import MavsdkVehicle
from mapof_service.vehicle.sim.testing import running_simulator


class _ErrorCounter(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1


async def _measure(url: str, system_id: int, label: str) -> None:
    errors = _ErrorCounter()
    logging.getLogger().addHandler(errors)
    with tempfile.TemporaryDirectory() as state:
        vehicle = MavsdkVehicle(
            url, system_id=system_id, original_params_path=Path(state) / "fcu-params.json"
        )
        await vehicle.connect(30.0)
        try:
            started = time.perf_counter()
            limits = await vehicle.configure_autopilot(
                max_speed_m_s=0.7, guided_timeout_s=1.0, rtl_altitude_m=15.0
            )
            configure_s = time.perf_counter() - started
            listed = await vehicle.read_param_list()
            count = len(listed) if listed is not None else 0
        finally:
            started = time.perf_counter()
            await vehicle.close()
            close_s = time.perf_counter() - started
    logging.getLogger().removeHandler(errors)
    list_s = vehicle.param_list_duration_s or float("nan")
    print(
        f"{label:<22} list {count:>5} params in {list_s:.3f} s"
        f" | configure_autopilot {configure_s:.3f} s | {limits.source} | ERROR lines "
        f"{errors.count} | close (restore) {close_s:.3f} s"
    )


async def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", help="MAVSDK URL of a running autopilot (default: simulators)")
    parser.add_argument("--system-id", type=int, default=1)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    for run in range(args.runs):
        if args.url:
            await _measure(args.url, args.system_id, f"{args.url} #{run + 1}")
            continue
        for generation in ("4.6", "4.7"):
            async with running_simulator(ready_after_s=0.5, param_generation=generation) as sim:
                await _measure(sim.mavsdk_url, sim.config.system_id, f"sim {generation} #{run + 1}")


if __name__ == "__main__":
    asyncio.run(main())
