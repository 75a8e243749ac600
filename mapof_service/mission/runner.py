"""Wire one drone's service from its config: vehicle, peer table, fleet bus, signals, hooks.

``run_from_config(config)`` is what ``mapof-service run`` executes; tests call
``run_service(config, vehicle, stop)`` with their own vehicle and stop event.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
from collections.abc import Callable

from mapof_service.config import ServiceConfig, make_peer_table, original_params_path
from mapof_service.logs import log_event
from mapof_service.mission.health import HealthFile, default_health_path
from mapof_service.mission.service import MissionService
from mapof_service.mission.systemd import SystemdNotifier
from mapof_service.vehicle.clock import FcuWallClock
from mapof_service.vehicle.protocol import Vehicle
from mapof_service.vehicle.simulated import SimulatedPhysics, SimulatedVehicle
from peers.bus import FleetBus

_log = logging.getLogger(__name__)


class DeploymentHooks:
    """systemd notify (READY, WATCHDOG, STATUS, STOPPING) and the health file."""

    def __init__(self, notifier: SystemdNotifier, health: HealthFile | None) -> None:
        self.notifier = notifier
        self.health = health
        self.counters: Callable[[], dict[str, int]] | None = None
        """Source of the counters the health file shows (the bus's, once it is open)."""

    def on_ready(self) -> None:
        """Tell systemd the service is up."""
        self.notifier.ready()

    def on_tick(self, state: str, tick: int) -> None:
        """Feed the systemd watchdog and refresh the health file (both rate-limited)."""
        self.notifier.watchdog_if_due()
        if self.health is not None:
            self.health.update(state, tick, self.counters)

    def on_transition(self, state: str, reason: str) -> None:
        """Show the state in ``systemctl status``."""
        self.notifier.status(f"{state}: {reason}"[:200])

    def on_stopping(self, tick: int) -> None:
        """Tell systemd we are stopping and mark the health file stopped."""
        self.notifier.stopping()
        if self.health is not None:
            self.health.mark_stopped(tick)


def build_vehicle(config: ServiceConfig) -> Vehicle:
    """The vehicle adapter named by ``config.fcu.kind``."""
    if config.fcu.kind == "simulated":
        sim = config.simulated
        return SimulatedVehicle(
            origin_lat_deg=config.origin.lat_deg,
            origin_lon_deg=config.origin.lon_deg,
            origin_alt_amsl_m=config.origin.alt_amsl_m,
            start_x_m=sim.start_x_m,
            start_y_m=sim.start_y_m,
            physics=SimulatedPhysics(
                mass_kg=sim.mass_kg,
                k_d=sim.k_d,
                position_gain_1_s=sim.position_gain,
                climb_rate_m_s=sim.climb_rate_m_s,
                step_hz=sim.step_hz,
                battery_drain_percent_s=sim.battery_drain_percent_s,
            ),
        )
    from mapof_service.vehicle.mavsdk_vehicle import MavsdkVehicle

    return MavsdkVehicle(
        config.fcu.url,
        system_id=config.fcu.system_id,
        companion_component_id=config.fcu.component_id,
        telemetry_timeout_s=config.fcu.telemetry_max_age_s,
        original_params_path=original_params_path(config),
    )


async def run_service(
    config: ServiceConfig,
    vehicle: Vehicle,
    stop: asyncio.Event,
    *,
    hooks: DeploymentHooks | None = None,
    service_ready: asyncio.Future[MissionService] | None = None,
) -> MissionService:
    """Run one drone's service until ``stop`` is set; return the finished service.

    The bus is opened first (a failed Zenoh open is an error before anything flies) and closed
    last, after the service has published its final state.
    """
    peer_table = make_peer_table(config)
    # Command ages (the bus's checks and the service's stale-start check) on the FCU's GPS time
    # when the autopilot reports it: a Pi without RTC or NTP can be hours off after boot.
    wall_clock = FcuWallClock(vehicle.telemetry)
    service = MissionService(
        config, vehicle, peer_table=peer_table, hooks=hooks, wall_clock=wall_clock
    )
    bus = FleetBus(
        config.zenoh,
        fleet=config.fleet,
        uav_id=config.uav_id,
        signing=config.signing,
        command_handler=service.handle_command,
        peer_table=peer_table,
        wall_clock=wall_clock,
    )
    async with bus:
        if hooks is not None:
            hooks.counters = lambda: bus.counters
        service.attach_bus(bus)
        if service_ready is not None and not service_ready.done():
            service_ready.set_result(service)
        await service.run(stop)
        log_event(_log, "bus_counters", **{k: v for k, v in sorted(bus.counters.items())})
    return service


async def run_from_config(
    config: ServiceConfig,
    vehicle: Vehicle | None = None,
    *,
    service_ready: asyncio.Future[MissionService] | None = None,
) -> int:
    """The ``run`` command's main: signals → stop, systemd hooks, the service; exit code.

    ``vehicle`` defaults to the one ``config.fcu.kind`` names (tests pass their own).
    """
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()

    def on_signal(name: str) -> None:
        log_event(_log, "signal", name=name, action=config.failsafe.shutdown_action)
        stop.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, on_signal, sig.name)
    notifier = SystemdNotifier()
    health = HealthFile(config.health_file_path or default_health_path())
    hooks = DeploymentHooks(notifier, health)
    try:
        await run_service(
            config,
            vehicle or build_vehicle(config),
            stop,
            hooks=hooks,
            service_ready=service_ready,
        )
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):
            with contextlib.suppress(Exception):
                loop.remove_signal_handler(sig)
        notifier.close()
    return 0
