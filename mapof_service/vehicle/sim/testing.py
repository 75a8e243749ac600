"""Test helpers: a free UDP port and an async context manager that runs a simulator.

Other suites use them to fly the real ``mavsdk`` library against the simulator::

    async with running_simulator(ready_after_s=0.5) as sim:
        await sdk.add_any_connection(sim.mavsdk_url)
"""

from __future__ import annotations

import asyncio
import socket
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from mapof_service.vehicle.sim.config import SimulatorConfig
from mapof_service.vehicle.sim.simulator import CopterSimulator


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (bind to port 0 and release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (for ``transport="tcp"``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def free_consecutive_udp_ports(count: int, attempts: int = 50) -> int:
    """First of ``count`` consecutive UDP ports on 127.0.0.1 that were all free a moment ago.

    For ``sim-vehicle --instances N --port P``, which uses P … P + N − 1. Raises RuntimeError
    after ``attempts`` unlucky tries.
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    for _ in range(attempts):
        base = free_udp_port()
        if base + count - 1 > 65535:
            continue
        sockets: list[socket.socket] = []
        try:
            for offset in range(count):
                probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets.append(probe)
                probe.bind(("127.0.0.1", base + offset))
        except OSError:
            continue
        finally:
            for probe in sockets:
                probe.close()
        return base
    raise RuntimeError(f"no {count} consecutive free UDP ports found in {attempts} attempts")


@asynccontextmanager
async def running_simulator(**cfg_overrides: Any) -> AsyncIterator[CopterSimulator]:
    """Start a :class:`CopterSimulator` (free port unless ``udp_port`` given) and stop it after.

    With ``transport="tcp"`` the free port is a TCP one (the simulator listens on it).

    Keyword arguments are :class:`SimulatorConfig` fields. The simulator runs in its own thread;
    stopping joins it in an executor so the event loop never blocks.
    """
    overrides = dict(cfg_overrides)
    if "udp_port" not in overrides:
        tcp = overrides.get("transport") == "tcp"
        overrides["udp_port"] = free_tcp_port() if tcp else free_udp_port()
    simulator = CopterSimulator(SimulatorConfig(**overrides))
    simulator.start()
    try:
        yield simulator
    finally:
        await asyncio.get_running_loop().run_in_executor(None, simulator.stop)


@asynccontextmanager
async def connected_mavsdk(
    simulator: CopterSimulator, timeout_s: float = 10.0
) -> AsyncIterator[Any]:
    """A real ``mavsdk.asyncio`` session connected to ``simulator``; yields the ``System``.

    Raises TimeoutError when no autopilot shows up within ``timeout_s``.
    """
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    config = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(simulator.mavsdk_url)
        system = await sdk.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise TimeoutError(f"no autopilot on {simulator.mavsdk_url} within {timeout_s} s")
        yield system
