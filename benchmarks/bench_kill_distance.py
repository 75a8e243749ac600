"""How far the copter goes after the service is SIGKILLed, per output mode: simulator or SITL.

A child process stands in for the service (``MavsdkVehicle``: configure ``WP_SPD`` 2 m/s and
``GUID_TIMEOUT`` 1 s, take off, stream 20 Hz setpoints north: velocity 2 m/s, or a position
target 4 m ahead = v_max 2 m/s × lookahead 2 s, as set_position_global or as a goto) and is
SIGKILLed mid-stream; the parent watches
the copter on its own link and reports the horizontal travel from the kill until it stands still.

* ``--target sim``: the project's MAVLink simulator in this process (its true position);
* ``--target sitl --instance N``: real ArduCopter SITL started with ``/work/sitl/run_instance.sh
  N`` (MAVSDK on udp 14550+10N, system id N+1); the parent reads GLOBAL_POSITION_INT on the
  second serial port (14551+10N) with pymavlink. Runs reuse the airborne copter.

    .venv/bin/python benchmarks/bench_kill_distance.py --target sim --runs 2
    .venv/bin/python benchmarks/bench_kill_distance.py --target sitl --instance 6 --runs 2
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CHILD = r"""
import asyncio, sys
import pymap3d
from mapof_service.vehicle.mavsdk_vehicle import MavsdkVehicle
from mapof_service.vehicle.protocol import GotoSetpoint, PositionSetpoint, VelocitySetpoint

async def main(url: str, sysid: int, mode: str, altitude: float) -> None:
    v = MavsdkVehicle(url, system_id=sysid)
    await v.connect(30.0)
    await v.wait_ready(120.0)
    await v.configure_autopilot(max_speed_m_s=2.0, guided_timeout_s=1.0, rtl_altitude_m=15.0)
    if not v.telemetry().in_air:
        await v.set_guided()
        await v.arm()
        await v.takeoff(altitude)
        while v.telemetry().alt_rel_m < altitude - 0.4:
            await asyncio.sleep(0.05)
    else:
        await v.set_guided()
    heading = v.telemetry().heading_deg
    for tick in range(100000):
        t = v.telemetry()
        if mode == "velocity":
            setpoint = VelocitySetpoint(2.0, 0.0, 0.0, heading)
        else:
            lat, lon, _ = pymap3d.enu2geodetic(0.0, 4.0, 0.0, t.lat_deg, t.lon_deg, 0.0)
            if mode == "goto":
                setpoint = GotoSetpoint(
                    float(lat), float(lon), t.home_alt_amsl_m + altitude, heading
                )
            else:
                setpoint = PositionSetpoint(float(lat), float(lon), altitude, heading)
        await v.send_setpoint(setpoint, valid_for_s=1.0)
        if tick == 100:
            print("STREAMING", flush=True)
        await asyncio.sleep(0.05)

asyncio.run(main(sys.argv[1], int(sys.argv[2]), sys.argv[3], float(sys.argv[4])))
"""


Position = tuple[float, float, float]
"""(east m, north m, horizontal speed m/s) in some local frame."""


def start_child(url: str, sysid: int, mode: str, altitude_m: float) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, url, str(sysid), mode, str(altitude_m)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
    )


async def wait_streaming(child: subprocess.Popen[str], timeout_s: float) -> None:
    assert child.stdout is not None
    line = await asyncio.wait_for(asyncio.to_thread(child.stdout.readline), timeout_s)
    if "STREAMING" not in line:
        raise RuntimeError(f"child did not stream (rc {child.poll()}): {line!r}")


async def one_kill(
    url: str, sysid: int, mode: str, altitude_m: float, read: Callable[[], Position]
) -> float:
    child = start_child(url, sysid, mode, altitude_m)
    try:
        await wait_streaming(child, 180.0)
        await asyncio.sleep(1.0)  # at cruise speed
        os.kill(child.pid, signal.SIGKILL)
        at_kill = read()
        child.wait(10)
        deadline = time.monotonic() + 30.0
        still_since: float | None = None
        while time.monotonic() < deadline:
            here = read()
            if here[2] < 0.05:
                still_since = still_since or time.monotonic()
                if time.monotonic() - still_since > 1.0:
                    break
            else:
                still_since = None
            await asyncio.sleep(0.05)
        return math.hypot(here[0] - at_kill[0], here[1] - at_kill[1])
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)


async def run_sim(mode: str, runs: int) -> list[float]:
    from mapof_service.vehicle.sim.testing import running_simulator

    out = []
    async with running_simulator(ready_after_s=1.0) as sim:

        def read() -> Position:
            s = sim.snapshot()
            return (s.east_m, s.north_m, s.horizontal_speed_m_s)

        for _ in range(runs):
            out.append(await one_kill(sim.mavsdk_url, sim.config.system_id, mode, 3.0, read))
    return out


class SitlMonitor:
    """GLOBAL_POSITION_INT from SITL's second serial port, on a pymavlink thread."""

    def __init__(self, port: int) -> None:
        from pymavlink import mavutil

        self._mav = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
        self._last: Position | None = None
        self._origin: tuple[float, float] | None = None
        self._stop = False
        self._asked = 0.0

    def run(self) -> None:
        import pymap3d

        while not self._stop:
            message = self._mav.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.5)
            now = time.monotonic()
            if now - self._asked > 2.0 and self._mav.target_system:
                self._mav.mav.command_long_send(
                    self._mav.target_system, 1, 511, 0, 33, 50_000, 0, 0, 0, 0, 0
                )
                self._asked = now
            if message is None or (message.lat == 0 and message.lon == 0):
                if self._mav.target_system == 0:
                    self._mav.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                continue
            lat, lon = message.lat / 1e7, message.lon / 1e7
            if self._origin is None:
                self._origin = (lat, lon)
            east, north, _ = pymap3d.geodetic2enu(lat, lon, 0.0, *self._origin, 0.0)
            speed = math.hypot(message.vx, message.vy) / 100.0
            self._last = (float(east), float(north), speed)

    def read(self) -> Position:
        if self._last is None:
            raise RuntimeError("no GLOBAL_POSITION_INT from SITL yet")
        return self._last

    def close(self) -> None:
        self._stop = True


async def run_sitl(mode: str, runs: int, instance: int) -> list[float]:
    import threading

    monitor = SitlMonitor(14551 + 10 * instance)
    thread = threading.Thread(target=monitor.run, daemon=True)
    thread.start()
    try:
        url = f"udpin://127.0.0.1:{14550 + 10 * instance}"
        return [await one_kill(url, instance + 1, mode, 5.0, monitor.read) for _ in range(runs)]
    finally:
        monitor.close()
        thread.join(2.0)


async def main(target: str, runs: int, instance: int, modes: list[str]) -> None:
    for mode in modes:
        if target == "sim":
            travel = await run_sim(mode, runs)
        else:
            travel = await run_sitl(mode, runs, instance)
        shown = ", ".join(f"{t:.2f}" for t in travel)
        print(f"{target} {mode}: travel after SIGKILL {shown} m", flush=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target", choices=("sim", "sitl"), default="sim")
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--instance", type=int, default=6, help="SITL instance (ports 14550+10N)")
    parser.add_argument("--modes", default="velocity,position", help="velocity,position,goto")
    args = parser.parse_args()
    asyncio.run(main(args.target, args.runs, args.instance, args.modes.split(",")))
