"""Harness for service tests: simulated vehicles + the real service + REAL Zenoh sessions.

Every drone runs ``run_service`` (its real FleetBus, signed-command verification, PeerTable) on
loopback TCP with multicast and gossip off; a real ``GcsClient`` signs and sends commands.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from mapof_service.config import ServiceConfig
from mapof_service.core.frames import LocalFrame
from mapof_service.mission.runner import build_vehicle, run_service
from mapof_service.mission.service import MissionService
from mapof_service.vehicle.simulated import SimulatedVehicle
from peers.gcs import CommandResult, GcsClient, GeoGoal
from peers.signing import CommandSigner, write_keypair
from peers.testing import free_tcp_port, loopback_zenoh_config
from peers.wire import CommandVerb, MissionState

ORIGIN = {"lat_deg": 47.3977, "lon_deg": 8.5456, "alt_amsl_m": 500.0}
FRAME = LocalFrame(ORIGIN["lat_deg"], ORIGIN["lon_deg"], ORIGIN["alt_amsl_m"])
FLEET = "test"
#: Position age the harness still flies on: the product's default ``fcu.telemetry_max_age_s``.
#: The simulated vehicle's 100 Hz stepping thread starves under heavy load: a 0.165 s old sample
#: was seen (a 'downlink silent' FAILSAFE at the 0.15 s this harness used before).
TELEMETRY_MAX_AGE_S = 0.3
#: Test speed limit, the default law (mapof_plus: D_act 13.9 m, the bound allows 5.2 m/s).
V_MAX = 1.3
#: Test speed limit on the paper's law (``control_law="mapof"``): D_act = r_d, a ring r_d - r_m of
#: 2 m. 2·v·(L + τ) + v²/a ≤ 2 with L = 1/20 + TELEMETRY_MAX_AGE_S + peer_stale_after_s = 0.6 s,
#: τ = mass/k_d = 0.21 s, a = 8 allows 1.14 m/s; V_MAX there would need a position age <= 0.18 s.
PAPER_LAW_V_MAX = 1.1


def base_config(
    uav_id: str,
    tmp_path: Path,
    *,
    listen_port: int,
    connect_ports: list[int],
    public_key: Path,
    start: tuple[float, float] = (0.0, 0.0),
    goal: tuple[float, float] | None = (10.0, 0.0),
    **overrides: Any,
) -> ServiceConfig:
    """A small, fast simulated-drone config (2 m altitude, V_MAX, short failsafe timers).

    The paper's law (``control_law="mapof"``) flies at PAPER_LAW_V_MAX unless the test sets
    ``control.max_speed_m_s``.
    """
    paper_law = overrides.get("control_law") == "mapof"
    data: dict[str, Any] = {
        "uav_id": uav_id,
        "fleet": FLEET,
        "fcu": {"kind": "simulated", "url": "sim://", "telemetry_max_age_s": TELEMETRY_MAX_AGE_S},
        "origin": ORIGIN,
        "goal": {"x_m": goal[0], "y_m": goal[1]} if goal is not None else None,
        "mapof": {
            "k_eta": 1.0, "k_g": 2.0, "k_zeta": 2.0, "r_m": 2.0, "r_d": 4.0,
            "temp_target_distance_m": 6.5,
        },
        "flight": {"altitude_m": 2.0, "arrival_tolerance_m": 0.5, "takeoff_timeout_s": 10.0},
        "control": {"max_speed_m_s": PAPER_LAW_V_MAX if paper_law else V_MAX,
                    "max_accel_m_s2": 8.0, "min_approach_speed_m_s": 1.5,
                    "handover_distance_m": 0.6, "stats_interval_s": 2.0},
        "failsafe": {"stuck_time_s": 4.0, "gcs_lost_grace_s": 0.5},
        "zenoh": loopback_zenoh_config(listen_port, connect_ports).model_dump(mode="json"),
        "signing": {
            "gcs_public_key_path": str(public_key),
            "counter_store_path": str(tmp_path / f"{uav_id}-counter.json"),
        },
        "recorder": {"folder": str(tmp_path / "logs")},
        "simulated": {"start_x_m": start[0], "start_y_m": start[1], "climb_rate_m_s": 3.0},
        "peer_stale_after_s": 0.25,
    }
    for section, values in overrides.items():
        if isinstance(values, dict) and isinstance(data.get(section), dict):
            data[section] = {**data[section], **values}
        else:
            data[section] = values
    return ServiceConfig(**data)


@dataclass
class Drone:
    """One running service."""

    config: ServiceConfig
    vehicle: SimulatedVehicle
    service: MissionService
    stop: asyncio.Event
    task: asyncio.Task[MissionService]

    @property
    def state(self) -> MissionState:
        return self.service.state

    def position(self) -> tuple[float, float]:
        x, y, _, _, _ = self.vehicle.local_state()
        return (x, y)


@dataclass
class Fleet:
    """A GCS plus drones on loopback."""

    tmp_path: Path
    gcs_port: int
    public_key: Path
    signer: CommandSigner
    gcs: GcsClient | None = None
    drones: dict[str, Drone] = field(default_factory=dict)
    ports: list[int] = field(default_factory=list)

    def config(self, uav_id: str, **kwargs: Any) -> ServiceConfig:
        port = free_tcp_port()
        connect = [self.gcs_port, *self.ports]
        self.ports.append(port)
        return base_config(uav_id, self.tmp_path, listen_port=port, connect_ports=connect,
                           public_key=self.public_key, **kwargs)

    async def launch(
        self, config: ServiceConfig, prepare: Callable[[SimulatedVehicle], None] | None = None
    ) -> Drone:
        vehicle = build_vehicle(config)
        assert isinstance(vehicle, SimulatedVehicle)
        if prepare is not None:
            prepare(vehicle)
        stop = asyncio.Event()
        ready: asyncio.Future[MissionService] = asyncio.get_running_loop().create_future()
        task = asyncio.create_task(run_service(config, vehicle, stop, service_ready=ready))
        done, _ = await asyncio.wait({ready, task}, timeout=15, return_when="FIRST_COMPLETED")
        if task in done:
            task.result()
        service = await asyncio.wait_for(ready, 1)
        drone = Drone(config, vehicle, service, stop, task)
        self.drones[config.uav_id] = drone
        return drone

    async def send(self, verb: CommandVerb, uav_id: str, **kwargs: Any) -> CommandResult:
        assert self.gcs is not None
        results = await self.gcs.send(verb, [uav_id], timeout_s=3.0, **kwargs)
        assert len(results) == 1, results
        return results[0]

    async def stop_drone(self, uav_id: str) -> MissionService:
        drone = self.drones.pop(uav_id)
        drone.stop.set()
        return await asyncio.wait_for(drone.task, 15)


def geo_goal(x_m: float, y_m: float, alt_rel_m: float = 2.0) -> GeoGoal:
    lat, lon = FRAME.to_geodetic(x_m, y_m)
    return GeoGoal(lat_deg=lat, lon_deg=lon, alt_rel_m=alt_rel_m)


async def wait_for(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``predicate`` every 20 ms; fail with ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(0.02)


async def wait_state(drone: Drone, state: MissionState, timeout_s: float = 10.0) -> None:
    await wait_for(lambda: drone.state == state, timeout_s,
                   f"{drone.config.uav_id} in {state.value} (now {drone.state.value}: "
                   f"{drone.service.reason})")


async def closest_while_avoiding(
    drone: Drone, distance_m: Callable[[float, float], float], timeout_s: float = 40.0
) -> float:
    """Poll every 20 ms while ``drone`` is AVOIDING: the least ``distance_m(x, y)`` seen, m.

    Fails after ``timeout_s`` still AVOIDING.
    """
    deadline = time.monotonic() + timeout_s
    closest = math.inf
    while drone.state == MissionState.AVOIDING:
        if time.monotonic() > deadline:
            raise AssertionError(f"{drone.config.uav_id} still avoiding after {timeout_s} s")
        closest = min(closest, distance_m(*drone.position()))
        await asyncio.sleep(0.02)
    return closest


@contextlib.asynccontextmanager
async def open_fleet(tmp_path: Path, *, supervising: bool = True) -> AsyncIterator[Fleet]:
    """A listening GCS for drones to connect to; ``supervising``: it holds the GCS token."""
    private = write_keypair(tmp_path / "gcs.key", tmp_path / "gcs.pub")
    signer = CommandSigner(private, counter_path=tmp_path / "gcs-counter.json")
    gcs_port = free_tcp_port()
    fleet = Fleet(tmp_path, gcs_port, tmp_path / "gcs.pub", signer)
    gcs = GcsClient(loopback_zenoh_config(gcs_port), fleet=FLEET, gcs_id="gcs", signer=signer,
                    supervising=supervising)
    async with gcs:
        fleet.gcs = gcs
        try:
            yield fleet
        finally:
            for uav_id in list(fleet.drones):
                with contextlib.suppress(Exception):
                    await fleet.stop_drone(uav_id)


@pytest.fixture
async def fleet(tmp_path: Path) -> AsyncIterator[Fleet]:
    """A GCS (listening, holding its liveliness token) ready for drones to connect to."""
    async with open_fleet(tmp_path) as opened:
        yield opened
