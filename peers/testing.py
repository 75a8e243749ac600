"""Helpers for tests and demos that open real Zenoh sessions on loopback.

Importable by every test suite (``from peers.testing import free_tcp_port, loopback_zenoh_config``).
Sessions built here never use multicast or gossip scouting, use explicit ``tcp/127.0.0.1:<port>``
endpoints, and fail loudly when a connect fails (``exit_on_failure``), so a test can never run
silently isolated.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import socket
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ClassVar

from peers.config import SigningConfig, ZenohConfig
from peers.wire import CommandAck, CommandVerb, MissionCommand, MissionState, UavState


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bind to port 0, then release)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def loopback_zenoh_config(
    listen_port: int | None = None,
    connect_ports: Sequence[int] = (),
    *,
    mode: str = "peer",
    connect_timeout_ms: int = 2000,
    lease_ms: int = 1000,
    scheme: str = "tcp",
    **extra: Any,
) -> ZenohConfig:
    """A :class:`ZenohConfig` listening on ``127.0.0.1:listen_port`` and connecting to ports.

    ``extra`` are further :class:`ZenohConfig` fields (e.g. ``tls=...``, ``overrides=...``).
    """
    return ZenohConfig.model_validate(
        {
            "mode": mode,
            "listen_endpoints": (
                [f"{scheme}/127.0.0.1:{listen_port}"] if listen_port is not None else []
            ),
            "connect_endpoints": [f"{scheme}/127.0.0.1:{port}" for port in connect_ports],
            "multicast_scouting": False,
            "gossip_scouting": False,
            "lease_ms": lease_ms,
            "connect_timeout_ms": connect_timeout_ms,
            "exit_on_failure": True,
            **extra,
        }
    )


def make_state(
    fleet: str = "test",
    uav_id: str = "uav1",
    *,
    seq: int = 0,
    boot_id: str | None = None,
    lat_deg: float = 47.3977,
    lon_deg: float = 8.5456,
    state: MissionState = MissionState.READY,
    stamp_s: float | None = None,
    radius_m: float = 1.0,
    max_speed_m_s: float = 5.0,
) -> UavState:
    """A plausible :class:`UavState` for tests (about 400 bytes of JSON)."""
    return UavState(
        fleet=fleet,
        uav_id=uav_id,
        seq=seq,
        stamp_s=time.monotonic() if stamp_s is None else stamp_s,
        boot_id=boot_id or uuid.uuid4().hex[:12],
        lat_deg=lat_deg,
        lon_deg=lon_deg,
        alt_amsl_m=500.0,
        alt_rel_m=10.0,
        velocity_north_m_s=0.0,
        velocity_east_m_s=0.0,
        velocity_down_m_s=0.0,
        heading_deg=90.0,
        state=state,
        armed=False,
        battery_percent=87.5,
        radius_m=radius_m,
        max_speed_m_s=max_speed_m_s,
        tick_rate_hz=20.0,
        period_error_p99_ms=1.5,
    )


# ---------------------------------------------------------------------- a stand-alone test drone


class TestDrone:
    """A fake drone on the real bus: publishes a state at ``rate_hz``, accepts verified commands.

    For integration tests and demos (``python -m peers.testing drone ...``): it is the peer a
    ``mapof-gcs`` command can be tried against without a flight controller. Commands change its
    published mission state the obvious way (start -> takeoff, hold -> holding, land -> landing,
    rtl -> returning, abort -> holding); abort also ends :meth:`run` when ``exit_on_abort``.
    """

    __test__ = False  # not a pytest test class

    _NEXT_STATE: ClassVar[dict[str, MissionState]] = {
        "start": MissionState.TAKEOFF,
        "hold": MissionState.HOLDING,
        "resume": MissionState.AVOIDING,
        "land": MissionState.LANDING,
        "rtl": MissionState.RETURNING,
        "abort": MissionState.HOLDING,
    }

    def __init__(
        self,
        zenoh: ZenohConfig,
        *,
        fleet: str,
        uav_id: str,
        signing: SigningConfig,
        rate_hz: float = 20.0,
        exit_on_abort: bool = False,
        lat_deg: float = 47.3977,
        lon_deg: float = 8.5456,
    ) -> None:
        self.lat_deg = lat_deg
        self.lon_deg = lon_deg
        self.zenoh = zenoh
        self.fleet = fleet
        self.uav_id = uav_id
        self.signing = signing
        self.rate_hz = rate_hz
        self.exit_on_abort = exit_on_abort
        self.state = MissionState.READY
        self.commands: list[MissionCommand] = []
        self._stop = asyncio.Event()

    async def _handle(self, command: MissionCommand) -> CommandAck:
        self.commands.append(command)
        self.state = self._NEXT_STATE.get(command.verb.value, self.state)
        if command.verb is CommandVerb.ABORT and self.exit_on_abort:
            self._stop.set()
        return CommandAck(
            command_id=command.command_id, uav_id=self.uav_id, accepted=True, state=self.state
        )

    def stop(self) -> None:
        """Ask :meth:`run` to return (loop thread)."""
        self._stop.set()

    async def run(
        self, duration_s: float | None = None, on_open: Callable[[], None] | None = None
    ) -> dict[str, int]:
        """Run until :meth:`stop`, abort (if enabled) or ``duration_s``; return bus counters.

        ``on_open`` is called once the bus is open (e.g. to print a readiness line).
        """
        from peers.bus import FleetBus
        from peers.peer_table import PeerTable

        boot_id = uuid.uuid4().hex[:12]
        table = PeerTable(self.fleet, self.uav_id)
        loop = asyncio.get_running_loop()
        deadline = None if duration_s is None else loop.time() + duration_s
        async with FleetBus(
            self.zenoh,
            fleet=self.fleet,
            uav_id=self.uav_id,
            signing=self.signing,
            command_handler=self._handle,
            peer_table=table,
        ) as bus:
            if on_open is not None:
                on_open()
            seq = 0
            while not self._stop.is_set():
                if deadline is not None and loop.time() >= deadline:
                    break
                bus.publish_state(
                    make_state(self.fleet, self.uav_id, seq=seq, boot_id=boot_id,
                               state=self.state, lat_deg=self.lat_deg, lon_deg=self.lon_deg)
                )
                seq += 1
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), 1.0 / self.rate_hz)
            return bus.counters


def run_test_drone_process(settings: dict[str, Any], duration_s: float = 30.0) -> int:
    """Entry point for a spawned child process (``multiprocessing`` spawn, never fork).

    ``settings`` holds ``zenoh`` and ``signing`` (model dicts), ``fleet`` and ``uav_id``. Runs
    until an abort command, SIGTERM or ``duration_s``; returns 0 after a clean close.
    """
    drone = TestDrone(
        ZenohConfig.model_validate(settings["zenoh"]),
        fleet=settings["fleet"],
        uav_id=settings["uav_id"],
        signing=SigningConfig.model_validate(settings["signing"]),
        exit_on_abort=True,
    )

    async def main() -> None:
        asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, drone.stop)
        await drone.run(duration_s)

    asyncio.run(main())
    return 0


def _main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m peers.testing", description="Run a fake drone on the fleet bus."
    )
    sub = parser.add_subparsers(dest="what", required=True)
    drone = sub.add_parser("drone", help="a fake drone that accepts verified commands")
    drone.add_argument("--fleet", default="default")
    drone.add_argument("--uav-id", required=True)
    drone.add_argument("--listen", action="append", default=[])
    drone.add_argument("--connect", action="append", default=[])
    drone.add_argument("--public-key", type=Path, help="GCS command public key (PEM)")
    drone.add_argument("--counter-store", type=Path, help="replay high-water file")
    drone.add_argument("--insecure", action="store_true")
    drone.add_argument("--duration-s", type=float, default=None)
    drone.add_argument("--lat-deg", type=float, default=47.3977)
    drone.add_argument("--lon-deg", type=float, default=8.5456)
    args = parser.parse_args(argv)
    logging.basicConfig(
        stream=sys.stderr,
        level=logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    zenoh = ZenohConfig(
        listen_endpoints=args.listen,
        connect_endpoints=args.connect,
        multicast_scouting=False,
        gossip_scouting=False,
        exit_on_failure=True,
        connect_timeout_ms=2000,
    )
    signing = SigningConfig(
        gcs_public_key_path=args.public_key,
        counter_store_path=args.counter_store,
        insecure=args.insecure,
    )
    test_drone = TestDrone(zenoh, fleet=args.fleet, uav_id=args.uav_id, signing=signing,
                           lat_deg=args.lat_deg, lon_deg=args.lon_deg)

    async def main() -> None:
        loop = asyncio.get_running_loop()
        for signum in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(signum, test_drone.stop)
        counters = await test_drone.run(
            args.duration_s,
            on_open=lambda: print(f"test drone {args.fleet}/{args.uav_id} running", flush=True),
        )
        print(f"test drone {args.uav_id} stopped: {counters}", flush=True)

    asyncio.run(main())
    return 0


if __name__ == "__main__":
    sys.exit(_main())
