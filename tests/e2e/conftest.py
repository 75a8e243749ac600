"""Harness for the end-to-end tests: the demo's stack (``mapof_service.demo.fleet.DemoFleet``).

In-process ArduCopter simulators (so tests inject faults directly), one real
``mapof-service run`` OS process per drone (real MAVSDK, real Zenoh) and a real signing GCS, all
on loopback. Waits poll observed states with timeouts; :func:`holds_for` watches that a
condition *stays* true over a window (an observation, not a synchronisation).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
import warnings
from collections.abc import AsyncIterator, Callable, Mapping
from pathlib import Path
from typing import Any

import pytest

from mapof_service.config import GeoOrigin
from mapof_service.core.law import MapofParams, PaperConditionWarning
from mapof_service.demo.fleet import DemoFleet, FleetOptions
from mapof_service.demo.scenario import DroneSpec, FleetScenario
from mapof_service.vehicle.sim import SimulatorSnapshot
from peers.wire import CommandVerb, MissionState

POLL_S = 0.05

MAX_SPEED_M_S = 2.0
"""The shared fleets' speed (and ``WP_SPD``), m/s."""
GUIDED_TIMEOUT_S = 1.0
"""The shared fleets' ``GUID_TIMEOUT``, s."""
MAX_ACCEL_M_S2 = 2.5
"""The shared fleets' ``control.max_accel_m_s2`` (ArduCopter's ``WPNAV_ACCEL``), m/s²."""
ORIGIN = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0)
"""Where the end-to-end fleets fly."""

with warnings.catch_warnings():
    warnings.simplefilter("ignore", PaperConditionWarning)
    #: r_d 11: the speed bound (2·v·(L+τ) + v²/a ≤ r_d − r_m, τ = 1 s) allows 2 m/s; the targets
    #: at 15 m < r_m + r_d knowingly break the paper's condition.
    FAST_MAPOF = MapofParams(
        k_eta=1.0, k_g=2.0, k_zeta=2.0, r_m=3.0, r_d=11.0, temp_target_distance_m=15.0
    )


def fleet_scenario(name: str, fleet: str, drones: list[DroneSpec]) -> FleetScenario:
    """``drones`` at ORIGIN, 3 m altitude, the shared speed and FAST_MAPOF."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PaperConditionWarning)
        return FleetScenario(
            name=name,
            fleet=fleet,
            origin=ORIGIN,
            altitude_m=3.0,
            max_speed_m_s=MAX_SPEED_M_S,
            mapof=FAST_MAPOF,
            drones=drones,
        )


def two_lanes(name: str, fleet: str, half_leg_m: float) -> FleetScenario:
    """Two drones on parallel lanes 24 m apart (no interaction), legs ±``half_leg_m`` east."""
    return fleet_scenario(name, fleet, [
        DroneSpec(uav_id="uav1", start=(-half_leg_m, 0.0), goal=(half_leg_m, 0.0)),
        DroneSpec(uav_id="uav2", start=(half_leg_m, 24.0), goal=(-half_leg_m, 24.0)),
    ])


def solo(
    name: str, fleet: str, start: tuple[float, float], goal: tuple[float, float]
) -> FleetScenario:
    """One drone, ``solo``, from ``start`` to ``goal`` (east, north m): shared speed and law."""
    return fleet_scenario(name, fleet, [DroneSpec(uav_id="solo", start=start, goal=goal)])


def solo_options(output_mode: str, control: Mapping[str, Any]) -> FleetOptions:
    """A single-drone test's options: readiness 0.5 s, ``output_mode``, ``control`` overrides."""
    return FleetOptions(ready_after_s=0.5, output_mode=output_mode,
                        service_overrides={"control": dict(control)})


def fast_options(extra: Mapping[str, Mapping[str, Any]] | None = None) -> FleetOptions:
    """Short readiness (1 s), the shared acceleration and ``GUID_TIMEOUT``, plus ``extra``."""
    overrides: dict[str, dict[str, Any]] = {
        "control": {"max_accel_m_s2": MAX_ACCEL_M_S2},
        "failsafe": {"guided_timeout_s": GUIDED_TIMEOUT_S},
    }
    for section, values in (extra or {}).items():
        overrides.setdefault(section, {}).update(values)
    return FleetOptions(ready_after_s=1.0, service_overrides=overrides)


@contextlib.asynccontextmanager
async def ready_fleet(
    scenario: FleetScenario, options: FleetOptions, base: Path
) -> AsyncIterator[DemoFleet]:
    """The fleet running (runs and logs under ``base``), every drone READY on the ground."""
    async with DemoFleet(scenario, base / "run", base / "logs", options) as running:
        await running.wait_states(MissionState.READY, 30)
        yield running


async def until(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``predicate`` until it holds; fail naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"not within {timeout_s:g} s: {what}")
        await asyncio.sleep(POLL_S)


async def holds_for(
    predicate: Callable[[], bool],
    window_s: float,
    what: str,
    seen: Callable[[], str] | None = None,
) -> None:
    """Fail as soon as ``predicate`` is false during the next ``window_s`` seconds.

    ``seen`` describes what was observed instead (which half of a compound check broke).
    """
    deadline = time.monotonic() + window_s
    while time.monotonic() < deadline:
        if not predicate():
            observed = f" (seen: {seen()})" if seen is not None else ""
            pytest.fail(f"stopped holding within {window_s:g} s: {what}{observed}")
        await asyncio.sleep(POLL_S)


def horizontal_m(a: SimulatorSnapshot, b: SimulatorSnapshot) -> float:
    """Horizontal distance between two simulator snapshots, m."""
    return math.hypot(a.east_m - b.east_m, a.north_m - b.north_m)


def state_of(fleet: DemoFleet, uav_id: str) -> MissionState | None:
    """The drone's last published mission state (``None`` if never heard)."""
    state = fleet.states().get(uav_id)
    return state.state if state is not None else None


async def ensure_avoiding(fleet: DemoFleet, uav_id: str) -> None:
    """Resume ``uav_id`` if a previous check left it holding, then wait until it cruises."""
    if state_of(fleet, uav_id) in (MissionState.HOLDING, MissionState.STOOD_DOWN):
        await fleet.command(CommandVerb.RESUME, [uav_id])
    await fleet.wait_states(MissionState.AVOIDING, 10, uav_ids=[uav_id])
    sim = fleet.drones[uav_id].simulator
    await until(lambda: sim.snapshot().horizontal_speed_m_s > 1.5, 10, f"{uav_id} cruising")
