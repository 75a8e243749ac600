"""Measure what hostile input costs the drone (issue 11): the figures of docs/security.md.

Every experiment runs on loopback with real Zenoh sessions (multicast off, free ports) and the
real ``FleetBus``; request loops are bounded in count. Printed, then one JSON line:

1. **Oversized state, loop lag**: an attacker process puts ``--big-count`` states of 10 MB
   (0.2 s apart) on another drone's key while a 5 ms heartbeat task measures how late the event
   loop runs. Once with the
   shipped bus (size checked in the Zenoh callback) and once with the check lifted
   (``max_state_bytes`` = 100 MB: the pre-issue-11 behaviour, the payload validated on the loop).
2. **Decode cost** of a 1 MB and a 10 MB payload by ``UavState.model_validate_json`` (what the
   loop paid per oversized state before) and the callback's size check (``len`` of the ZBytes).
3. **Forged boot_id**: a real drone publishes at 20 Hz for ``--forge-seconds``; after 1 s a forger
   sends one state with a new boot_id, another position and max_speed 0. Counted: real states
   the receiver then dropped, and where the obstacle is at the end. Once with the shipped peer
   table, once with the pre-issue-11 rule (a new boot accepted without evidence).
4. **Billion laughs** and a 2 MiB file: time until ``read_yaml_document`` refuses them.

Usage: ``python benchmarks/bench_hostile.py [--big-count 5] [--forge-seconds 5]``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import zenoh  # noqa: E402

from peers import keys  # noqa: E402
from peers.bus import FleetBus  # noqa: E402
from peers.config import SigningConfig  # noqa: E402
from peers.gcs import GcsClient  # noqa: E402
from peers.peer_table import PeerTable  # noqa: E402
from peers.testing import free_tcp_port, loopback_zenoh_config, make_state  # noqa: E402
from peers.wire import CommandAck, MissionCommand, MissionState, UavState  # noqa: E402

FLEET = "bench"


async def _refuse(command: MissionCommand) -> CommandAck:
    return CommandAck(command_id=command.command_id, uav_id="me", accepted=False,
                      reason="bench", state=MissionState.READY)


class _PreIssue11Table(PeerTable):
    """The peer table's old rule: any new boot_id is taken as a restart (no evidence needed)."""

    def update(self, state: UavState, received_at_s: float) -> bool:
        peer = self._peers.get(state.uav_id)
        if peer is not None:
            peer.token_gone = peer.token_back = True
        return super().update(state, received_at_s)


async def _lag_monitor(stop: asyncio.Event, samples: list[float]) -> None:
    while not stop.is_set():
        started = time.perf_counter()
        await asyncio.sleep(0.005)
        samples.append((time.perf_counter() - started - 0.005) * 1e3)


_ATTACKER = """
import sys, time, zenoh
port, key, size, count = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
cfg = zenoh.Config()
cfg.insert_json5("mode", '"peer"')
cfg.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{port}"]')
cfg.insert_json5("listen/endpoints", "[]")
cfg.insert_json5("scouting/multicast/enabled", "false")
cfg.insert_json5("scouting/gossip/enabled", "false")
cfg.insert_json5("connect/exit_on_failure", "true")
with zenoh.open(cfg) as session:
    time.sleep(0.5)
    publisher = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    payload = b'{"pad":"' + b"x" * (size - 10) + b'"}'
    for _ in range(count):
        publisher.put(payload)
        time.sleep(0.2)
    time.sleep(1.0)
"""


async def oversized_lag(count: int, size: int, max_state_bytes: int) -> dict[str, Any]:
    """Loop lag while another process puts ``count`` payloads of ``size`` bytes (0.2 s apart)."""
    port = free_tcp_port()
    bus = FleetBus(loopback_zenoh_config(port), fleet=FLEET, uav_id="me",
                   signing=SigningConfig(insecure=True), command_handler=_refuse,
                   peer_table=PeerTable(FLEET, "me"), max_state_bytes=max_state_bytes)
    async with bus:
        stop: asyncio.Event = asyncio.Event()
        samples: list[float] = []
        monitor = asyncio.create_task(_lag_monitor(stop, samples))
        attacker = await asyncio.create_subprocess_exec(
            sys.executable, "-c", _ATTACKER, str(port), keys.uav_state(FLEET, "uav9"),
            str(size), str(count))
        await asyncio.wait_for(attacker.wait(), 120)
        await asyncio.sleep(0.5)
        stop.set()
        await monitor
        counters = bus.counters
    return {
        "payload_bytes": size, "sent": count, "max_state_bytes": max_state_bytes,
        "loop_lag_ms": {"p50": round(statistics.median(samples), 3),
                        "p99": round(sorted(samples)[int(0.99 * (len(samples) - 1))], 2),
                        "max": round(max(samples), 1)},
        "state_received": counters["state_received"],
        "state_oversized": counters["state_oversized"],
        "state_invalid": counters.get("state_invalid", 0),
    }


def decode_cost() -> dict[str, Any]:
    """What validating an oversized payload costs (the old loop path) vs the size check."""
    out: dict[str, Any] = {}
    for size in (1_000_000, 10_000_000):
        payload = b'{"pad":"' + b"x" * (size - 10) + b'"}'
        times = []
        for _ in range(3):
            started = time.perf_counter()
            with contextlib.suppress(Exception):  # refused, as expected
                UavState.model_validate_json(payload)
            times.append(time.perf_counter() - started)
        nested = b"[" * size  # the issue's pathological document
        started = time.perf_counter()
        with contextlib.suppress(Exception):
            UavState.model_validate_json(nested)
        out[f"validate_{size // 1_000_000}MB_ms"] = round(min(times) * 1e3, 2)
        out[f"validate_{size // 1_000_000}MB_nested_ms"] = round(
            (time.perf_counter() - started) * 1e3, 2)
        zbytes = zenoh.ZBytes(payload)
        started = time.perf_counter()
        for _ in range(10_000):
            len(zbytes) > 4096  # noqa: B015 - the callback's check
        out[f"size_check_{size // 1_000_000}MB_us"] = round(
            (time.perf_counter() - started) / 10_000 * 1e6, 3)
    return out


async def forged_boot(seconds: float, table_cls: type[PeerTable]) -> dict[str, Any]:
    """A real peer at 20 Hz; one forged state with a new boot_id after 1 s."""
    port, p2 = free_tcp_port(), free_tcp_port()
    signing = SigningConfig(insecure=True)
    table = table_cls(FLEET, "me")
    me = FleetBus(loopback_zenoh_config(port), fleet=FLEET, uav_id="me", signing=signing,
                  command_handler=_refuse, peer_table=table)
    real = FleetBus(loopback_zenoh_config(p2, [port]), fleet=FLEET, uav_id="uav2",
                    signing=signing, command_handler=_refuse, peer_table=PeerTable(FLEET, "uav2"))
    forger = GcsClient(loopback_zenoh_config(None, [port]), fleet=FLEET, gcs_id="forger",
                       signer=None, supervising=False)
    async with me, real, forger:
        await asyncio.sleep(0.5)
        sent = 0
        forged = False
        start = time.monotonic()
        while time.monotonic() - start < seconds:
            sent += 1
            real.publish_state(make_state(FLEET, "uav2", seq=sent, boot_id="real", lat_deg=47.0,
                                          state=MissionState.AVOIDING))
            if not forged and time.monotonic() - start > 1.0:
                forged = True
                forger.session.put(
                    keys.uav_state(FLEET, "uav2"),
                    make_state(FLEET, "uav2", seq=0, boot_id="forged", lat_deg=47.01,
                               max_speed_m_s=0.0).model_dump_json().encode())
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.3)
        counters = table.counters
        entry = table.get("uav2", time.monotonic())
    return {
        "rule": "shipped (token evidence)" if table_cls is PeerTable else "pre-issue-11",
        "real_states_sent": sent,
        "real_states_dropped_retired_boot": counters["retired_boot"],
        "forged_dropped_boot_unproven": counters["boot_unproven"],
        "obstacle_at_end": None if entry is None else entry.state.boot_id,
    }


def yaml_refusals() -> dict[str, Any]:
    from mapof_service.validation import InputFileError, read_yaml_document

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        laughs = Path(tmp) / "laughs.yaml"
        lines = ["a: &a ['lol','lol','lol','lol','lol','lol','lol','lol','lol']"]
        for i in range(8):
            lines.append(f"{chr(98 + i)}: &{chr(98 + i)} [" + ",".join(
                [f"*{chr(97 + i)}"] * 9) + "]")
        laughs.write_text("\n".join(lines) + "\n")
        big = Path(tmp) / "big.yaml"
        big.write_bytes(b"a: 1\n" + b"#" * (2 << 20))
        for name, path in (("billion_laughs", laughs), ("2MiB_file", big)):
            started = time.perf_counter()
            try:
                read_yaml_document(path)
                out[name] = "accepted?!"
            except InputFileError as exc:
                out[name] = {"refused_in_ms": round((time.perf_counter() - started) * 1e3, 2),
                             "error": str(exc).split(": ", 1)[1]}
    return out


async def run(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "oversized_shipped": await oversized_lag(args.big_count, 10_000_000, 4096),
        "oversized_unchecked": await oversized_lag(args.big_count, 10_000_000, 100_000_000),
        "decode_cost": decode_cost(),
        "forged_boot_shipped": await forged_boot(args.forge_seconds, PeerTable),
        "forged_boot_pre_issue_11": await forged_boot(args.forge_seconds, _PreIssue11Table),
        "yaml": yaml_refusals(),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--big-count", type=int, default=5, help="10 MB states sent per run")
    parser.add_argument("--forge-seconds", type=float, default=5.0,
                        help="real peer's publishing time around the forgery, s")
    args = parser.parse_args()
    result = asyncio.run(run(args))
    for name, value in result.items():
        print(f"{name}: {json.dumps(value)}")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
