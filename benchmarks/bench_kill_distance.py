"""How far the copter goes after the service is SIGKILLed, per output mode: simulator or SITL.

A child process stands in for the service (``MavsdkVehicle``: configure ``WP_SPD`` 2 m/s and
``GUID_TIMEOUT`` 1 s, take off, stream 20 Hz setpoints north: velocity 2 m/s, or a position
target 4 m ahead = v_max 2 m/s × lookahead 2 s, as set_position_global or as a goto) and is
SIGKILLed mid-stream; the parent watches
the copter on its own link and reports the horizontal travel from the kill until it stands still.

The combined case (``--modes velocity-handover,velocity-before-handover``): the child flies the
service's own setpoint pipeline -- a ``ServiceConfig`` (velocity output, defaults but
``max_speed_m_s`` 2 and ``--approach-speed`` = ``min_approach_speed_m_s``), ``mapof_plus``'s
command, ``shape_setpoint`` -- at 20 Hz toward a goal 6 m north, so within
``handover_distance_m`` (1 m) of it a position target *at the goal* replaces the velocity, as
the service sends it. ``velocity-handover`` SIGKILLs it 5 ticks after the hand-over (the target
at the goal active), ``velocity-before-handover`` at the last velocity ticks, within 5 cm of the
boundary. Reported per run: distance to the goal and speed at the kill, travel, the farthest
excursion from the kill point against the calibrated model's bound
(:func:`combined_kill_bound_m`), how far past the goal it went and where it stands (watched
``SETTLE_S`` after it stood still) relative to the goal.

* ``--target sim``: the project's MAVLink simulator in this process (its true position);
* ``--target sitl --instance N``: real ArduCopter SITL started with ``/work/sitl/run_instance.sh
  N`` (MAVSDK on udp 14550+10N, system id N+1); the parent reads GLOBAL_POSITION_INT on the
  second serial port (14551+10N) with pymavlink (50 Hz; 20 Hz before the combined modes came).
  Runs reuse the airborne copter.

    .venv/bin/python benchmarks/bench_kill_distance.py --target sim --runs 2
    .venv/bin/python benchmarks/bench_kill_distance.py --target sitl --instance 6 --runs 2
    .venv/bin/python benchmarks/bench_kill_distance.py --target sitl --instance 10 --runs 3 \
        --modes velocity-handover,velocity-before-handover [--approach-speed 1.0]
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import pymap3d  # noqa: E402

from mapof_service.config import ServiceConfig, plus_params  # noqa: E402
from mapof_service.core.copter import (  # noqa: E402
    CopterLimits,
    CopterState,
    MotionCommand,
    desired_horizontal_velocity,
    stopping_distance_m,
)

GOAL_AHEAD_M = 6.0
"""Combined modes: the goal this far north of where the copter hovers when the child starts, m."""
HANDOVER_TICKS = 5
"""``velocity-handover``: SIGKILL once this many position targets at the goal were sent."""
BEFORE_HANDOVER_M = 0.05
"""``velocity-before-handover``: SIGKILL at the first velocity tick this close to the boundary
(or two ticks' travel, when that is more)."""
MAPOF = {"k_eta": 1.0, "k_g": 2.0, "k_zeta": 2.0, "r_m": 3.0, "r_d": 6.0,
         "temp_target_distance_m": 8.0}
"""The law's parameters (configs/sim.yaml's; no obstacle is in the way, only region 1 acts)."""

CHILD = f"""
GOAL_AHEAD_M = {GOAL_AHEAD_M!r}
HANDOVER_TICKS = {HANDOVER_TICKS!r}
BEFORE_HANDOVER_M = {BEFORE_HANDOVER_M!r}
MAPOF = {MAPOF!r}
""" + r"""
import asyncio, sys, warnings
warnings.simplefilter("ignore")
import pymap3d
from mapof_service.vehicle.mavsdk_vehicle import MavsdkVehicle
from mapof_service.vehicle.protocol import GotoSetpoint, PositionSetpoint, VelocitySetpoint

async def approach(v, mode: str, altitude: float, approach_speed: float) -> None:
    # The service's own setpoint pipeline (config -> mapof_plus -> shaping) toward a goal.
    import math
    from mapof_service.config import ServiceConfig, plus_params
    from mapof_service.core.frames import LocalFrame
    from mapof_service.core.geometry import Vec2
    from mapof_service.core.law_plus import MapofPlusLaw
    from mapof_service.mission.machine import plus_as_law
    from mapof_service.mission.service import machine_config
    from mapof_service.mission.shaping import shape_setpoint

    t = v.telemetry()
    home_alt = t.home_alt_amsl_m if t.home_alt_amsl_m is not None else t.alt_amsl_m - t.alt_rel_m
    config = ServiceConfig.model_validate({
        "uav_id": "bench", "fleet": "bench",
        "origin": {"lat_deg": t.lat_deg, "lon_deg": t.lon_deg, "alt_amsl_m": home_alt},
        "mapof": MAPOF, "signing": {"insecure": True},
        "flight": {"altitude_m": altitude},
        "control": {"output_mode": "velocity", "max_speed_m_s": 2.0,
                    "min_approach_speed_m_s": approach_speed},
    })
    frame = LocalFrame(t.lat_deg, t.lon_deg, home_alt)
    machine = machine_config(config, frame)
    limits = machine.limits
    law = MapofPlusLaw(config.mapof, plus_params(config), config.uav_id)
    goal = Vec2(0.0, GOAL_AHEAD_M)
    targets_at_goal = 0
    frozen = None
    while True:
        t = v.telemetry()
        position = frame.to_local(t.lat_deg, t.lon_deg)
        to_goal = math.hypot(goal.x - position.x, goal.y - position.y)
        if frozen is None:
            if to_goal <= machine.arrival_tolerance_m:
                print(f"ARRIVED {to_goal:.3f}", flush=True)  # never killed: a bench defect
                return
            command = law.command(position, Vec2(t.velocity_east_m_s, t.velocity_north_m_s), goal)
            _, force, region = plus_as_law(command, goal, machine)
            shaped = shape_setpoint(
                limits=limits, position=position, goal=goal, force=force, region=region,
                heading_deg=t.heading_deg, altitude_rel_m=t.alt_rel_m,
                target_altitude_rel_m=altitude, home_alt_amsl_m=home_alt, frame=frame,
            )
            setpoint = shaped.setpoint
            at_goal = isinstance(setpoint, PositionSetpoint)
            targets_at_goal += at_goal
            if mode == "velocity-handover":
                kill = targets_at_goal >= HANDOVER_TICKS
            else:  # velocity-before-handover: the last velocity before the boundary
                speed = math.hypot(t.velocity_east_m_s, t.velocity_north_m_s)
                window = max(BEFORE_HANDOVER_M, 2.0 * speed / config.control.rate_hz)
                kill = not at_goal and to_goal <= limits.handover_distance_m + window
            if kill:
                frozen = setpoint
                kind = "position" if at_goal else "velocity"
                goal_lat, goal_lon = frame.to_geodetic(goal.x, goal.y)
                print(f"KILL {goal_lat:.9f} {goal_lon:.9f} {kind} {to_goal:.4f}", flush=True)
        else:
            setpoint = frozen  # the parent SIGKILLs us now; until then the same setpoint
        await v.send_setpoint(setpoint, valid_for_s=machine.setpoint_lifetime_s)
        await asyncio.sleep(1.0 / config.control.rate_hz)

async def main(url: str, sysid: int, mode: str, altitude: float, approach_speed: float) -> None:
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
    if mode.startswith("velocity-"):
        await approach(v, mode, altitude, approach_speed)
        return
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

asyncio.run(main(
    sys.argv[1], int(sys.argv[2]), sys.argv[3], float(sys.argv[4]), float(sys.argv[5])
))
"""


Position = tuple[float, float, float]
"""(east m, north m, horizontal speed m/s) in some local frame."""

COMBINED_MODES = ("velocity-handover", "velocity-before-handover")
"""The combined case: velocity output flown by the service's own pipeline toward a goal."""
GUIDED_TIMEOUT_S = 1.0
"""``GUID_TIMEOUT`` the child writes (``configure_autopilot``), s."""
SETTLE_S = 3.0
"""Combined modes: after standing still, the copter is watched this much longer, s."""
CHILD_STDERR = Path(tempfile.gettempdir()) / f"bench_kill_distance-child-{os.getpid()}.log"
"""The child's stderr (the last run's), shown when it fails."""
WP_SPD_M_S = 2.0
"""``WP_SPD`` the child writes: the FCU's speed limit of position targets, m/s."""


def start_child(
    url: str, sysid: int, mode: str, altitude_m: float, approach_speed_m_s: float = 0.3
) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, url, str(sysid), mode, str(altitude_m),
         str(approach_speed_m_s)],
        stdout=subprocess.PIPE,
        stderr=CHILD_STDERR.open("w"),
        text=True,
        env=env,
    )


async def wait_streaming(child: subprocess.Popen[str], timeout_s: float) -> None:
    assert child.stdout is not None
    line = await asyncio.wait_for(asyncio.to_thread(child.stdout.readline), timeout_s)
    if "STREAMING" not in line:
        raise RuntimeError(f"child did not stream (rc {child.poll()}): {line!r}")


async def until_still(
    read: Callable[[], Position], timeout_s: float = 30.0, on_sample: Callable[[Position], None]
    | None = None, poll_s: float = 0.05
) -> Position:
    """Poll ``read`` until the copter has stood still (< 0.05 m/s) for 1 s; the last sample."""
    deadline = time.monotonic() + timeout_s
    still_since: float | None = None
    here = read()
    while time.monotonic() < deadline:
        here = read()
        if on_sample is not None:
            on_sample(here)
        if here[2] < 0.05:
            still_since = still_since or time.monotonic()
            if time.monotonic() - still_since > 1.0:
                break
        else:
            still_since = None
        await asyncio.sleep(poll_s)
    return here


async def one_kill(
    url: str, sysid: int, mode: str, altitude_m: float, read: Callable[[], Position],
    read_now: Callable[[], Position] | None = None,
) -> float:
    child = start_child(url, sysid, mode, altitude_m)
    try:
        await wait_streaming(child, 180.0)
        await asyncio.sleep(1.0)  # at cruise speed
        os.kill(child.pid, signal.SIGKILL)
        at_kill = (read_now or read)()
        child.wait(10)
        here = await until_still(read)
        return math.hypot(here[0] - at_kill[0], here[1] - at_kill[1])
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)


@dataclass(frozen=True, slots=True)
class CombinedKill:
    """One SIGKILL in the combined case, with the bound the calibrated model gives it."""

    last_setpoint: str
    """What the FCU was flying: ``position`` (the target at the goal) or ``velocity``."""
    to_goal_m: float
    """Distance from the copter to the goal at the kill, m (the parent's own observation)."""
    speed_m_s: float
    """Horizontal speed at the kill, m/s."""
    travel_m: float
    """Kill point to where the copter stands (still, then ``SETTLE_S`` later), m."""
    excursion_m: float
    """Farthest the copter got from the kill point, m."""
    past_goal_m: float
    """Farthest beyond the goal along the approach direction, m (0: never passed it)."""
    end_from_goal_m: float
    """Where it stands still, distance from the goal, m."""
    bound_m: float
    """The model's bound on ``excursion_m`` for this kill (:func:`combined_kill_bound_m`)."""
    slowed_95_s: float
    """Vehicle time from the kill until the speed fell below 95 % of the kill speed, s."""
    slowed_50_s: float
    """The same to 50 %, s (velocity kills: ``GUID_TIMEOUT`` plus the stop's onset)."""


def position_demand_m_s(distance_m: float, limits: CopterLimits) -> float:
    """The speed the FCU's position controller asks for ``distance_m`` from its target, m/s."""
    state = CopterState(up_m=10.0)
    command = MotionCommand(horizontal="position", vertical="altitude", up_m=10.0,
                            north_m=distance_m)
    return math.hypot(*desired_horizontal_velocity(state, command, limits))


def combined_kill_bound_m(
    last_setpoint: str, to_goal_m: float, speed_m_s: float, commanded_m_s: float,
    limits: CopterLimits
) -> float:
    """The calibrated model's bound on the excursion after a kill in the combined case, m.

    ``position`` (the target at the goal): the copter flies to the goal and holds it; it never
    flies faster than u = max(speed at the kill, the position controller's demand at that
    distance), and past the goal the controller pulls back at least as hard as a zero-velocity
    stop, so it overshoots by at most ``stopping_distance_m(u)``: bound = distance + S_guided(u).
    ``velocity`` (killed before the hand-over): the velocity case's ``u·GUID_TIMEOUT +
    S_guided(u)``, u = max(speed at the kill, the last commanded speed).
    """
    if last_setpoint == "position":
        u = max(speed_m_s, position_demand_m_s(to_goal_m, limits))
        return to_goal_m + stopping_distance_m(u, limits)
    u = max(speed_m_s, commanded_m_s)
    return u * GUIDED_TIMEOUT_S + stopping_distance_m(u, limits)


class ChildFailed(RuntimeError):
    """The child ended before the kill point (e.g. its own deadman fired on a starved loop)."""


async def combined_kill_retrying(
    attempts: int, *args: Any, **kwargs: Any
) -> CombinedKill:
    """:func:`one_combined_kill`, retried when the child failed before the kill (said on stderr)."""
    for attempt in range(1, attempts + 1):
        try:
            return await one_combined_kill(*args, **kwargs)
        except ChildFailed as exc:
            print(f"attempt {attempt}/{attempts} failed before the kill: {exc}", file=sys.stderr)
            if attempt == attempts:
                raise
    raise AssertionError("unreachable")


async def one_combined_kill(
    url: str, sysid: int, mode: str, altitude_m: float, approach_speed_m_s: float,
    read: Callable[[], Position], locate: Callable[[float, float], tuple[float, float]],
    read_now: Callable[[], Position] | None = None,
    clock: Callable[[bool], float] | None = None,
) -> CombinedKill:
    """Fly the service's pipeline toward a goal; SIGKILL where ``mode`` says; watch the stop.

    ``locate`` puts a latitude/longitude into ``read``'s frame (the goal the child printed);
    ``read_now`` (default ``read``) gives the position at the instant of the kill; ``clock``
    the vehicle's own time, s (``clock(True)``: now; ``clock(False)``: of ``read``'s sample).
    """
    child = start_child(url, sysid, mode, altitude_m, approach_speed_m_s)
    assert child.stdout is not None
    try:
        deadline = time.monotonic() + 240.0
        line = ""
        while not line.startswith(("KILL ", "ARRIVED")):
            left = deadline - time.monotonic()
            line = await asyncio.wait_for(asyncio.to_thread(child.stdout.readline), left)
            if not line:
                break
        if not line.startswith("KILL "):
            tail = CHILD_STDERR.read_text()[-600:]
            raise ChildFailed(
                f"child did not reach the kill point (rc {child.poll()}): {line!r}\n{tail}"
            )
        os.kill(child.pid, signal.SIGKILL)
        at_kill = (read_now or read)()
        killed_at_s = clock(True) if clock is not None else math.nan
        child.wait(10)
        _, lat_s, lon_s, last_setpoint, _ = line.split()
        goal = locate(float(lat_s), float(lon_s))
        to_goal = math.hypot(goal[0] - at_kill[0], goal[1] - at_kill[1])
        unit = ((goal[0] - at_kill[0]) / to_goal, (goal[1] - at_kill[1]) / to_goal)
        farthest = [0.0, 0.0]
        slowed_s = [math.nan, math.nan]  # below 95 % / 50 % of the kill speed, vehicle time

        def watch(here: Position) -> None:
            if clock is not None and at_kill[2] > 0.1:
                for index, fraction in enumerate((0.95, 0.5)):
                    if math.isnan(slowed_s[index]) and here[2] < fraction * at_kill[2]:
                        slowed_s[index] = clock(False) - killed_at_s
            farthest[0] = max(farthest[0], math.hypot(here[0] - at_kill[0], here[1] - at_kill[1]))
            along = (here[0] - goal[0]) * unit[0] + (here[1] - goal[1]) * unit[1]
            farthest[1] = max(farthest[1], along)

        await until_still(read, on_sample=watch, poll_s=0.01)
        # Then watch it hover a while: does the FCU hold the target, or creep on?
        settle_until = time.monotonic() + SETTLE_S
        while time.monotonic() < settle_until:
            watch(read())
            await asyncio.sleep(0.05)
        here = read()
        limits = CopterLimits(speed_limit_m_s=WP_SPD_M_S)
        # The law's speed at the boundary (the least approach speed floors it).
        commanded = max(approach_speed_m_s, min(WP_SPD_M_S, commanded_approach_m_s(to_goal)))
        return CombinedKill(
            last_setpoint=last_setpoint,
            to_goal_m=to_goal,
            speed_m_s=at_kill[2],
            travel_m=math.hypot(here[0] - at_kill[0], here[1] - at_kill[1]),
            excursion_m=farthest[0],
            past_goal_m=farthest[1],
            end_from_goal_m=math.hypot(here[0] - goal[0], here[1] - goal[1]),
            bound_m=combined_kill_bound_m(last_setpoint, to_goal, at_kill[2], commanded, limits),
            slowed_95_s=slowed_s[0],
            slowed_50_s=slowed_s[1],
        )
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)


def commanded_approach_m_s(to_goal_m: float) -> float:
    """mapof_plus's speed toward a free goal ``to_goal_m`` away, at the child's config, m/s."""
    config = bench_config(0.3)
    gain = min(plus_params(config).approach_gain_1_s, 0.25 / plus_params(config).response_lag_s)
    return gain * to_goal_m


def bench_config(approach_speed_m_s: float) -> ServiceConfig:
    """The service config the child flies (as its CHILD code builds it)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ServiceConfig.model_validate({
            "uav_id": "bench", "fleet": "bench",
            "origin": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0},
            "mapof": MAPOF, "signing": {"insecure": True},
            "control": {"output_mode": "velocity", "max_speed_m_s": WP_SPD_M_S,
                        "min_approach_speed_m_s": approach_speed_m_s},
        })


async def run_sim(mode: str, runs: int, approach_speed_m_s: float) -> list[float | CombinedKill]:
    from mapof_service.vehicle.sim.testing import running_simulator

    out: list[float | CombinedKill] = []
    async with running_simulator(ready_after_s=1.0) as sim:

        last_time_s = [0.0]

        def read() -> Position:
            s = sim.snapshot()
            last_time_s[0] = s.time_s
            return (s.east_m, s.north_m, s.horizontal_speed_m_s)

        def clock(now: bool) -> float:
            return sim.snapshot().time_s if now else last_time_s[0]

        def locate(lat_deg: float, lon_deg: float) -> tuple[float, float]:
            c = sim.config
            east, north, _ = pymap3d.geodetic2enu(
                lat_deg, lon_deg, 0.0, c.home_lat_deg, c.home_lon_deg, 0.0
            )
            return float(east), float(north)

        for _ in range(runs):
            if mode in COMBINED_MODES:
                out.append(await combined_kill_retrying(
                    3,
                    sim.mavsdk_url, sim.config.system_id, mode, 3.0, approach_speed_m_s, read,
                    locate, clock=clock,
                ))
            else:
                out.append(await one_kill(sim.mavsdk_url, sim.config.system_id, mode, 3.0, read))
    return out


class SitlMonitor:
    """GLOBAL_POSITION_INT (asked at 50 Hz) from SITL's second serial port, on its own thread."""

    def __init__(self, port: int) -> None:
        from pymavlink import mavutil

        self._mav = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
        self._last: Position | None = None
        self._last_velocity = (0.0, 0.0)
        self._last_at = 0.0
        self._last_boot_s = 0.0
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
                    self._mav.target_system, 1, 511, 0, 33, 20_000, 0, 0, 0, 0, 0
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
            self._last_velocity = (message.vy / 100.0, message.vx / 100.0)  # (east, north)
            self._last_at = now
            self._last_boot_s = message.time_boot_ms / 1000.0

    def locate(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """``lat_deg``/``lon_deg`` in :meth:`read`'s frame (origin: the first fix), m."""
        import pymap3d

        if self._origin is None:
            raise RuntimeError("no GLOBAL_POSITION_INT from SITL yet")
        east, north, _ = pymap3d.geodetic2enu(lat_deg, lon_deg, 0.0, *self._origin, 0.0)
        return float(east), float(north)

    def read(self) -> Position:
        if self._last is None:
            raise RuntimeError("no GLOBAL_POSITION_INT from SITL yet")
        return self._last

    def clock(self, now: bool) -> float:
        """FCU time, s: of the last sample, or (``now``) moved on by its age."""
        return self._last_boot_s + (time.monotonic() - self._last_at if now else 0.0)

    def read_now(self) -> Position:
        """The last sample moved on by its velocity to now (a 50 Hz sample is up to 20 ms old)."""
        east, north, speed = self.read()
        age = time.monotonic() - self._last_at
        return (east + self._last_velocity[0] * age, north + self._last_velocity[1] * age, speed)

    def close(self) -> None:
        self._stop = True


async def run_sitl(
    mode: str, runs: int, instance: int, approach_speed_m_s: float
) -> list[float | CombinedKill]:
    import threading

    monitor = SitlMonitor(14551 + 10 * instance)
    thread = threading.Thread(target=monitor.run, daemon=True)
    thread.start()
    try:
        url = f"udpin://127.0.0.1:{14550 + 10 * instance}"
        out: list[float | CombinedKill] = []
        for _ in range(runs):
            if mode in COMBINED_MODES:
                out.append(await combined_kill_retrying(
                    3,
                    url, instance + 1, mode, 5.0, approach_speed_m_s, monitor.read,
                    monitor.locate, monitor.read_now, monitor.clock,
                ))
            else:
                out.append(
                    await one_kill(url, instance + 1, mode, 5.0, monitor.read, monitor.read_now)
                )
        return out
    finally:
        monitor.close()
        thread.join(2.0)


def describe(kill: CombinedKill) -> str:
    """One line per combined kill."""
    return (
        f"killed on a {kill.last_setpoint} setpoint {kill.to_goal_m:.2f} m from the goal at "
        f"{kill.speed_m_s:.2f} m/s: travel {kill.travel_m:.2f} m, excursion {kill.excursion_m:.2f} "
        f"m (bound {kill.bound_m:.2f}), past the goal {kill.past_goal_m:.2f} m, stands "
        f"{kill.end_from_goal_m:.2f} m from the goal; speed < 95 % / 50 % "
        f"{kill.slowed_95_s:.2f} / {kill.slowed_50_s:.2f} s after the kill (vehicle time)"
    )


async def main(
    target: str, runs: int, instance: int, modes: list[str], approach_speed_m_s: float
) -> None:
    for mode in modes:
        if target == "sim":
            results = await run_sim(mode, runs, approach_speed_m_s)
        else:
            results = await run_sitl(mode, runs, instance, approach_speed_m_s)
        if mode in COMBINED_MODES:
            for result in results:
                assert isinstance(result, CombinedKill)
                print(f"{target} {mode} (least approach {approach_speed_m_s:g} m/s): "
                      f"{describe(result)}", flush=True)
            continue
        shown = ", ".join(f"{t:.2f}" for t in results if isinstance(t, float))
        print(f"{target} {mode}: travel after SIGKILL {shown} m", flush=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target", choices=("sim", "sitl"), default="sim")
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--instance", type=int, default=6, help="SITL instance (ports 14550+10N)")
    parser.add_argument(
        "--modes",
        default="velocity,position",
        help="velocity,position,goto,velocity-handover,velocity-before-handover",
    )
    parser.add_argument(
        "--approach-speed",
        type=float,
        default=0.3,
        help="combined modes: control.min_approach_speed_m_s (the service's default 0.3 m/s)",
    )
    args = parser.parse_args()
    asyncio.run(
        main(args.target, args.runs, args.instance, args.modes.split(","), args.approach_speed)
    )
