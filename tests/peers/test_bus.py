"""FleetBus and GcsClient over real Zenoh sessions on loopback."""

from __future__ import annotations

import asyncio
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from peers import keys
from peers.bus import FleetBus
from peers.config import SigningConfig
from peers.gcs import CommandOutcome, GcsClient, GeoGoal
from peers.peer_table import PeerTable
from peers.session import SessionOpenError
from peers.signing import CommandSigner
from peers.testing import free_tcp_port, loopback_zenoh_config, make_state
from peers.wire import (
    CommandVerb,
    GeoObstacle,
    MissionCommand,
    MissionState,
    ObstacleMap,
    UavStateEncoder,
)
from tests.peers.conftest import FLEET, Keys, RecordingHandler, open_drone, open_gcs, wait_for

DOC = Path(__file__).resolve().parents[2] / "docs" / "wire-protocol.md"


async def test_state_reaches_the_other_drone_and_the_gcs(gcs_keys: Keys, port: int) -> None:
    """A published UavState lands in the other drone's PeerTable and in the GCS snapshot."""
    p2 = free_tcp_port()
    async with (
        open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (b1, _),
        open_drone("uav2", loopback_zenoh_config(p2, [port]), gcs_keys.signing("uav2")) as (b2, _),
        GcsClient(loopback_zenoh_config(None, [port, p2]), fleet=FLEET, gcs_id="g",
                  signer=None) as gcs,
    ):
        await wait_for(lambda: "uav1" in gcs.alive_uavs and "uav2" in gcs.alive_uavs,
                       what="liveliness")
        sent = make_state(FLEET, "uav1", seq=3, lat_deg=47.1)
        b1.publish_state(sent)
        await wait_for(lambda: "uav1" in b2.peer_table, what="state at uav2")
        entry = b2.peer_table.get("uav1", time.monotonic())
        assert entry is not None and entry.state == sent and not entry.stale
        await wait_for(lambda: len(gcs.peer_table) == 1, what="state at gcs")
        assert (await gcs.states()) == [sent]
        assert b1.counters["state_published"] == 1


async def test_closing_a_drone_marks_it_lost_at_once(gcs_keys: Keys, port: int) -> None:
    """The liveliness DELETE of a closed drone marks it lost while it stays an obstacle."""
    async with open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (b1, _):
        async with open_drone(
            "uav2", loopback_zenoh_config(None, [port]), gcs_keys.signing("uav2")
        ) as (b2, _):
            b2.publish_state(make_state(FLEET, "uav2"))
            await wait_for(lambda: "uav2" in b1.peer_table, what="state")
        await wait_for(lambda: b1.peer_table.counters["lost"] == 1, what="lost")
        entry = b1.peer_table.get("uav2", time.monotonic())
        assert entry is not None and entry.lost and entry.stale


async def test_gcs_presence_none_then_present_then_lost(gcs_keys: Keys, port: int) -> None:
    """gcs_present is None before any GCS token, True while one exists, False after it goes."""
    async with open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (b1, _):
        await asyncio.sleep(0.2)
        assert b1.gcs_present is None and b1.gcs_presence_changed_at_s is None
        async with open_gcs(port, None):
            await wait_for(lambda: b1.gcs_present is True, what="gcs present")
        await wait_for(lambda: b1.gcs_present is False, what="gcs lost")
        assert b1.gcs_presence_changed_at_s is not None


async def test_signed_command_to_all_is_acked_by_every_drone(gcs_keys: Keys, port: int) -> None:
    """A start to "all" reaches both drones' handlers and both acks come back accepted."""
    p2 = free_tcp_port()
    async with (
        open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (_, h1),
        open_drone("uav2", loopback_zenoh_config(p2, [port]), gcs_keys.signing("uav2")) as (_, h2),
        GcsClient(loopback_zenoh_config(None, [port, p2]), fleet=FLEET, gcs_id="g",
                  signer=gcs_keys.signer()) as gcs,
    ):
        await wait_for(lambda: gcs.alive_uavs == {"uav1", "uav2"}, what="liveliness")
        goal = GeoGoal(lat_deg=47.0, lon_deg=8.0, alt_rel_m=10.0)
        results = await gcs.send(CommandVerb.START, "all", goal=goal)
        assert [(r.uav_id, r.outcome) for r in results] == [
            ("uav1", CommandOutcome.ACCEPTED), ("uav2", CommandOutcome.ACCEPTED)]
        assert h1.received[0].verb is CommandVerb.START
        assert h2.received[0].goal_lat_deg == 47.0


async def test_targeted_command_and_missing_target(gcs_keys: Keys, port: int) -> None:
    """A list-targeted command is answered by its targets; an absent target is no_answer."""
    async with (
        open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (_, h1),
        open_gcs(port, gcs_keys.signer()) as gcs,
    ):
        await wait_for(lambda: "uav1" in gcs.alive_uavs, what="liveliness")
        results = await gcs.send(CommandVerb.HOLD, ["uav1", "uav9"], timeout_s=1.0)
        assert [(r.uav_id, r.outcome) for r in results] == [
            ("uav1", CommandOutcome.ACCEPTED), ("uav9", CommandOutcome.NO_ANSWER)]
        assert len(h1.received) == 1


async def test_handler_refusal_error_and_timeout_are_reported(gcs_keys: Keys, port: int) -> None:
    """A refusing, raising or too-slow handler gives a refused ack with the reason."""
    refusing = RecordingHandler("uav1", accept=False)
    async with (
        open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1"),
                   refusing, handler_timeout_s=0.2) as (bus, _),
        open_gcs(port, gcs_keys.signer()) as gcs,
    ):
        await wait_for(lambda: "uav1" in gcs.alive_uavs, what="liveliness")
        (result,) = await gcs.send(CommandVerb.LAND, ["uav1"])
        assert result.outcome is CommandOutcome.REFUSED
        assert result.reason == "refused by test handler"

        async def raising(command: MissionCommand) -> object:
            raise RuntimeError("boom")

        bus._handler = raising  # type: ignore[assignment]
        (result,) = await gcs.send(CommandVerb.LAND, ["uav1"])
        assert result.reason.startswith("handler_error") and "boom" in result.reason

        async def slow(command: MissionCommand) -> object:
            await asyncio.sleep(5.0)
            raise AssertionError("unreachable")

        bus._handler = slow  # type: ignore[assignment]
        (result,) = await gcs.send(CommandVerb.LAND, ["uav1"])
        assert result.reason.startswith("handler_timeout")
        counters = bus.counters
        assert counters["cmd_refused_by_handler"] == 1
        assert counters["cmd_rejected_handler_error"] == 1
        assert counters["cmd_rejected_handler_timeout"] == 1


async def _send_raw(gcs: GcsClient, uav_id: str, payload: bytes) -> dict[str, object]:
    (reply,) = await gcs.query(keys.uav_cmd(FLEET, uav_id), payload, 3.0)
    ack: dict[str, object] = json.loads(reply[1])
    return ack


async def test_forged_altered_expired_and_replayed_commands_are_rejected(
    gcs_keys: Keys, port: int
) -> None:
    """Each attack gets a refused ack with its counted reason and never reaches the handler."""
    async with (
        open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (bus, h),
        open_gcs(port, gcs_keys.signer()) as gcs,
    ):
        await wait_for(lambda: "uav1" in gcs.alive_uavs, what="liveliness")
        signer = gcs_keys.signer()
        forged = CommandSigner(Ed25519PrivateKey.generate()).sign(
            gcs.build_command(CommandVerb.LAND, ["uav1"]))
        ack = await _send_raw(gcs, "uav1", forged.model_dump_json().encode())
        assert ack["accepted"] is False and str(ack["reason"]).startswith("bad_signature")

        altered = json.loads(gcs.build_command(CommandVerb.HOLD, ["uav1"]).model_dump_json())
        altered["verb"] = "land"
        ack = await _send_raw(gcs, "uav1", json.dumps(altered).encode())
        assert str(ack["reason"]).startswith("bad_signature")

        stale = signer.sign(gcs.build_command(CommandVerb.HOLD, ["uav1"]).model_copy(
            update={"issued_at_s": time.time() - 3600.0, "signature": None}))
        ack = await _send_raw(gcs, "uav1", stale.model_dump_json().encode())
        assert str(ack["reason"]).startswith("expired")

        good = gcs.build_command(CommandVerb.HOLD, ["uav1"]).model_dump_json().encode()
        first = await _send_raw(gcs, "uav1", good)
        replay = await _send_raw(gcs, "uav1", good)
        assert first["accepted"] is True
        assert replay["accepted"] is False and str(replay["reason"]).startswith("replay")

        other_fleet = signer.sign(gcs.build_command(CommandVerb.HOLD, ["uav1"]).model_copy(
            update={"fleet": "other", "signature": None}))
        ack = await _send_raw(gcs, "uav1", other_fleet.model_dump_json().encode())
        assert str(ack["reason"]).startswith("wrong_fleet")

        counters = bus.counters
        for reason in ("bad_signature", "expired", "replay", "wrong_fleet"):
            assert counters[f"cmd_rejected_{reason}"] >= 1, reason
        assert counters["cmd_rejected_bad_signature"] == 2
        assert counters["cmd_rejected"] == 5
        assert len(h.received) == 1


async def test_recorded_command_is_refused_by_a_restarted_drone(gcs_keys: Keys, port: int) -> None:
    """After a drone restart (same counter store) a recorded, once-accepted command is a replay."""
    unopened = GcsClient(loopback_zenoh_config(None, [port]), fleet=FLEET, gcs_id="g",
                         signer=gcs_keys.signer())
    recorded = unopened.build_command(CommandVerb.START, ["uav1"]).model_dump_json().encode()
    for expected in (True, False):
        async with (
            open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (bus, _),
            open_gcs(port, None) as attacker,
        ):
            await wait_for(lambda: "uav1" in attacker.alive_uavs, what="liveliness")
            ack = await _send_raw(attacker, "uav1", recorded)
            assert ack["accepted"] is expected
    assert str(ack["reason"]).startswith("replay")
    assert bus.counters["cmd_rejected_replay"] == 1


async def test_unsigned_commands_work_only_in_insecure_mode(gcs_keys: Keys, port: int) -> None:
    """Insecure drones accept unsigned commands; secure ones reject them as unsigned."""
    async with (
        open_drone("uav1", loopback_zenoh_config(port), SigningConfig(insecure=True)) as (_, h),
        open_gcs(port, None) as gcs,
    ):
        await wait_for(lambda: "uav1" in gcs.alive_uavs, what="liveliness")
        (result,) = await gcs.send(CommandVerb.HOLD, ["uav1"])
        assert result.accepted and len(h.received) == 1
    async with (
        open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (_, h),
        open_gcs(port, None) as gcs,
    ):
        await wait_for(lambda: "uav1" in gcs.alive_uavs, what="liveliness")
        (result,) = await gcs.send(CommandVerb.HOLD, ["uav1"])
        assert result.outcome is CommandOutcome.REFUSED and result.reason.startswith("unsigned")


async def test_obstacles_command_also_publishes_the_fleet_map(gcs_keys: Keys, port: int) -> None:
    """set_obstacles is delivered signed and the map is published on mapof/<fleet>/obstacles."""
    received: list[bytes] = []
    async with (
        open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (bus, h),
        open_gcs(port, gcs_keys.signer()) as gcs,
    ):
        sub = bus.session.declare_subscriber(
            keys.obstacles(FLEET), lambda s: received.append(s.payload.to_bytes()))
        await wait_for(lambda: "uav1" in gcs.alive_uavs, what="liveliness")
        obstacles = [GeoObstacle(lat_deg=47.0, lon_deg=8.0, radius_m=5.0)]
        (result,) = await gcs.send(CommandVerb.SET_OBSTACLES, "all", obstacles=obstacles)
        assert result.accepted and h.received[0].obstacles == obstacles
        await wait_for(lambda: bool(received), what="obstacle map")
        assert ObstacleMap.model_validate_json(received[0]).obstacles == obstacles
        sub.undeclare()


async def test_telemetry_flood_does_not_block_commands(gcs_keys: Keys, port: int) -> None:
    """With the telemetry inbox overflowing, a command is still served; drops are counted."""
    async with (
        open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1"),
                   telemetry_queue_size=8) as (bus, h),
        open_gcs(port, gcs_keys.signer()) as gcs,
    ):
        await wait_for(lambda: "uav1" in gcs.alive_uavs, what="liveliness")
        import zenoh

        pub = gcs.session.declare_publisher(
            keys.uav_state(FLEET, "uav7"), congestion_control=zenoh.CongestionControl.BLOCK)
        payloads = [make_state(FLEET, "uav7", seq=i, boot_id="flood").model_dump_json().encode()
                    for i in range(3000)]

        def flood() -> None:
            for payload in payloads:
                pub.put(payload)

        flooding = asyncio.create_task(asyncio.to_thread(flood))
        (result,) = await gcs.send(CommandVerb.HOLD, ["uav1"])
        await flooding
        assert result.accepted and len(h.received) == 1
        await wait_for(lambda: bus.counters["state_received"] == 3000, what="all samples")
        await asyncio.sleep(0.1)
        c = bus.counters
        handled = c["table_accepted"] + c["table_duplicate"] + c["table_out_of_order"]
        assert c["state_queue_dropped"] > 0
        assert handled + c["state_queue_dropped"] == 3000
        pub.undeclare()


async def test_failed_connect_is_an_error_not_silent_isolation(gcs_keys: Keys) -> None:
    """Connecting to a port nobody listens on raises SessionOpenError (exit_on_failure)."""
    dead = free_tcp_port()
    config = loopback_zenoh_config(None, [dead], connect_timeout_ms=300)
    with pytest.raises(SessionOpenError):
        async with open_drone("uav1", config, gcs_keys.signing("uav1")):
            pass


async def test_publish_state_of_another_drone_is_refused(gcs_keys: Keys, port: int) -> None:
    """A bus only publishes its own drone's state, as a model or encoded."""
    async with open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (b, _):
        with pytest.raises(ValueError, match="uav2"):
            b.publish_state(make_state(FLEET, "uav2"))
        foreign = UavStateEncoder(fleet=FLEET, uav_id="uav2", boot_id="x", radius_m=0.5,
                                  max_speed_m_s=1.0)
        with pytest.raises(ValueError, match="uav2"):
            b.publish_state_json(b"{}", foreign, MissionState.AVOIDING)


async def test_encoded_state_arrives_as_the_model(gcs_keys: Keys, port: int) -> None:
    """A state sent through the bus's encoder lands in a peer's table as the model it encodes."""
    p2 = free_tcp_port()
    async with (
        open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (b1, _),
        open_drone("uav2", loopback_zenoh_config(p2, [port]), gcs_keys.signing("uav2")) as (b2, _),
    ):
        sent = make_state(FLEET, "uav1", seq=4, lat_deg=47.2, state=MissionState.AVOIDING)
        encoder = b1.state_encoder(boot_id=sent.boot_id, radius_m=sent.radius_m,
                                   max_speed_m_s=sent.max_speed_m_s)
        fields = sent.model_dump(exclude={"schema_version", "fleet", "uav_id", "boot_id",
                                          "radius_m", "max_speed_m_s"})
        payload = encoder.encode(**fields)
        deadline = time.monotonic() + 10
        while "uav1" not in b2.peer_table and time.monotonic() < deadline:
            b1.publish_state_json(payload, encoder, sent.state)
            await asyncio.sleep(0.1)
        entry = b2.peer_table.get("uav1", time.monotonic())
        assert entry is not None and entry.state == sent
        assert b1.counters["state_published"] >= 1


def test_peer_table_must_match_the_bus(gcs_keys: Keys) -> None:
    """A PeerTable for another drone or fleet is refused at construction."""
    with pytest.raises(ValueError, match="peer_table"):
        FleetBus(loopback_zenoh_config(1), fleet=FLEET, uav_id="uav1",
                 signing=gcs_keys.signing("uav1"), command_handler=RecordingHandler("uav1"),
                 peer_table=PeerTable(FLEET, "uav2"))


async def test_third_party_script_from_the_docs_commands_a_drone(
    gcs_keys: Keys, port: int, tmp_path: Path
) -> None:
    """The documented stand-alone sender script works against a real drone bus."""
    match = re.search(r"### A third-party sender.*?```python\n(.*?)```", DOC.read_text(), re.S)
    assert match is not None
    script = (
        match.group(1)
        .replace("tcp/10.0.0.1:7447", f"tcp/127.0.0.1:{port}")
        .replace('"gcs-command.key"', repr(str(gcs_keys.private_path)))
        .replace('"alpha"', repr(FLEET)).replace("mapof/alpha/", f"mapof/{FLEET}/")
    )
    (tmp_path / "sender.py").write_text(script)
    async with open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (_, h):
        proc = await asyncio.create_subprocess_exec(
            sys.executable, str(tmp_path / "sender.py"),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out, err = await asyncio.wait_for(proc.communicate(), 30.0)
    assert proc.returncode == 0, err.decode()
    assert "'accepted': True" in out.decode(), out.decode() + err.decode()
    assert h.received[0].verb is CommandVerb.HOLD
