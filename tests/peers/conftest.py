"""Fixtures for the peers tests: keys, signing configs, drone buses on loopback."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from peers.bus import FleetBus
from peers.config import SigningConfig, ZenohConfig
from peers.gcs import GcsClient
from peers.peer_table import PeerTable
from peers.signing import CommandSigner, write_keypair
from peers.testing import free_tcp_port, loopback_zenoh_config
from peers.wire import CommandAck, MissionCommand, MissionState

FLEET = "test"


@dataclass
class Keys:
    private_path: Path
    public_path: Path
    counter_dir: Path

    def signing(self, uav_id: str, **kwargs: object) -> SigningConfig:
        return SigningConfig(
            gcs_public_key_path=self.public_path,
            counter_store_path=self.counter_dir / f"{uav_id}.counter.json",
            **kwargs,  # type: ignore[arg-type]
        )

    def signer(self) -> CommandSigner:
        from peers.signing import load_private_key

        return CommandSigner(
            load_private_key(self.private_path), counter_path=self.counter_dir / "gcs.counter"
        )


@pytest.fixture
def gcs_keys(tmp_path: Path) -> Keys:
    private_path, public_path = tmp_path / "gcs.key", tmp_path / "gcs.pub.pem"
    write_keypair(private_path, public_path)
    return Keys(private_path, public_path, tmp_path)


@dataclass
class RecordingHandler:
    """A command handler that records what it got and accepts (or refuses) it."""

    uav_id: str
    accept: bool = True
    received: list[MissionCommand] = field(default_factory=list)

    async def __call__(self, command: MissionCommand) -> CommandAck:
        self.received.append(command)
        return CommandAck(
            command_id=command.command_id,
            uav_id=self.uav_id,
            accepted=self.accept,
            reason="" if self.accept else "refused by test handler",
            state=MissionState.TAKEOFF if self.accept else MissionState.READY,
        )


@contextlib.asynccontextmanager
async def open_drone(
    uav_id: str,
    zenoh: ZenohConfig,
    signing: SigningConfig,
    handler: RecordingHandler | None = None,
    **kwargs: object,
) -> AsyncIterator[tuple[FleetBus, RecordingHandler]]:
    handler = handler or RecordingHandler(uav_id)
    table = PeerTable(FLEET, uav_id)
    async with FleetBus(
        zenoh,
        fleet=FLEET,
        uav_id=uav_id,
        signing=signing,
        command_handler=handler,
        peer_table=table,
        **kwargs,  # type: ignore[arg-type]
    ) as bus:
        yield bus, handler


@contextlib.asynccontextmanager
async def open_gcs(
    connect_port: int,
    signer: CommandSigner | None,
    gcs_id: str = "gcs1",
    *,
    supervising: bool = True,
) -> AsyncIterator[GcsClient]:
    async with GcsClient(
        loopback_zenoh_config(None, [connect_port]), fleet=FLEET, gcs_id=gcs_id, signer=signer,
        supervising=supervising,
    ) as client:
        yield client


async def wait_for(predicate: object, timeout_s: float = 5.0, what: str = "condition") -> None:
    """Poll ``predicate()`` until true; fail the test after ``timeout_s``."""
    assert callable(predicate)
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(0.01)


@pytest.fixture
def port() -> int:
    return free_tcp_port()
