"""Hostile peers over real Zenoh: oversized states, floods, forged boots, newer schemas, status."""

from __future__ import annotations

import asyncio
import time
from typing import Any

import pytest
import zenoh

from peers import bus as bus_module
from peers import keys
from peers.gcs import GcsClient, format_status
from peers.testing import free_tcp_port, loopback_zenoh_config, make_state
from peers.wire import CommandVerb, MissionState, UavState, UavStatus
from tests.peers.conftest import FLEET, Keys, open_drone, open_gcs, wait_for


class _DecodeSpy:
    """Stands in for UavState in the bus module: records every payload size decoded."""

    sizes: list[int]

    def __init__(self) -> None:
        self.sizes = []

    def model_validate_json(self, payload: bytes) -> UavState:
        self.sizes.append(len(payload))
        return UavState.model_validate_json(payload)


async def test_oversized_states_are_never_decoded_and_a_1mb_flood_is_counted(
    gcs_keys: Keys, port: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """40 states of 1 MB and one of 10 MB are dropped in the callback; a valid one still lands."""
    spy = _DecodeSpy()
    monkeypatch.setattr(bus_module, "UavState", spy)
    async with (
        open_drone("me", loopback_zenoh_config(port), gcs_keys.signing("me")) as (bus, _),
        open_gcs(port, None, supervising=False) as attacker,
    ):
        await wait_for(lambda: "me" in attacker.alive_uavs, what="liveliness")
        publisher = attacker.session.declare_publisher(
            keys.uav_state(FLEET, "uav1"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        huge = b'{"pad":"' + b"x" * 1_000_000 + b'"}'

        def flood() -> None:
            for _ in range(40):
                publisher.put(huge)
            publisher.put(b"[" * 10_000_000)

        await asyncio.to_thread(flood)
        publisher.put(make_state(FLEET, "uav1", seq=1).model_dump_json().encode())
        await wait_for(lambda: bus.counters["table_accepted"] == 1, what="valid state")
        await wait_for(lambda: bus.counters["state_oversized"] >= 40, what="flood counted")
        counters = bus.counters
        assert counters["state_oversized"] in (40, 41)  # the 10 MB put: Zenoh may drop it first
        assert max(spy.sizes) <= bus.max_state_bytes and len(spy.sizes) == 1
        assert counters["state_received"] == counters["state_oversized"] + 1
        publisher.undeclare()


async def test_forged_boot_cannot_retire_the_real_peer_but_a_real_restart_can(
    gcs_keys: Keys, port: int
) -> None:
    """A forged new boot_id is dropped (boot_unproven); a restart with its token cycle is not."""
    p2 = free_tcp_port()
    async with (
        open_drone("me", loopback_zenoh_config(port), gcs_keys.signing("me")) as (bus, _),
        open_gcs(port, None, supervising=False) as attacker,
    ):
        forger = attacker.session.declare_publisher(keys.uav_state(FLEET, "uav2"))
        async with open_drone(
            "uav2", loopback_zenoh_config(p2, [port]), gcs_keys.signing("uav2")
        ) as (real, _):
            real.publish_state(make_state(FLEET, "uav2", seq=1, boot_id="real", lat_deg=10.0))
            await wait_for(lambda: "uav2" in bus.peer_table, what="real state")
            forger.put(make_state(FLEET, "uav2", seq=0, boot_id="forged", lat_deg=20.0,
                                  max_speed_m_s=0.0).model_dump_json().encode())
            await wait_for(lambda: bus.counters["table_boot_unproven"] == 1, what="forgery")
            for seq in range(2, 12):
                real.publish_state(make_state(FLEET, "uav2", seq=seq, boot_id="real",
                                              lat_deg=10.0))
            await wait_for(lambda: bus.counters["table_accepted"] == 11, what="real states")
            entry = bus.peer_table.get("uav2", time.monotonic())
            assert entry is not None and entry.state.boot_id == "real"
            assert entry.state.lat_deg == 10.0 and bus.counters["table_retired_boot"] == 0
        await wait_for(lambda: bus.peer_table.counters["lost"] == 1, what="token gone")
        async with open_drone(
            "uav2", loopback_zenoh_config(p2, [port]), gcs_keys.signing("uav2")
        ) as (restarted, _):
            await wait_for(lambda: bus.peer_table.counters["found"] == 1, what="token back")
            restarted.publish_state(make_state(FLEET, "uav2", seq=0, boot_id="second",
                                               lat_deg=11.0))
            await wait_for(lambda: bus.peer_table.counters["restart"] == 1, what="restart")
        forger.undeclare()


async def test_unparsable_peer_state_keeps_the_last_position_and_alerts(
    gcs_keys: Keys, port: int
) -> None:
    """A newer-schema state leaves the last known position an obstacle and raises an alert."""
    async with (
        open_drone("me", loopback_zenoh_config(port), gcs_keys.signing("me")) as (bus, _),
        open_gcs(port, None, supervising=False) as other,
    ):
        publisher = other.session.declare_publisher(keys.uav_state(FLEET, "uav3"))
        state = make_state(FLEET, "uav3", seq=1, lat_deg=47.0, state=MissionState.AVOIDING)
        publisher.put(state.model_dump_json().encode())
        await wait_for(lambda: "uav3" in bus.peer_table, what="v1 state")
        newer: dict[str, Any] = {**state.model_dump(mode="json"), "schema_version": 2, "seq": 2,
                                 "lat_deg": 48.0, "new_field": 1}
        import json

        for _ in range(5):
            publisher.put(json.dumps(newer).encode())
        await wait_for(lambda: bus.peer_table.counters["unparsable"] == 5, what="unparsable")
        await asyncio.sleep(0.6)  # past stale_after_s
        entry = bus.peer_table.get("uav3", time.monotonic())
        assert entry is not None and entry.unparsable and entry.stale
        assert entry.state.lat_deg == 47.0 and entry.obstacle_radius_m > state.radius_m
        assert any("unparsable states from uav3" in alert for alert in bus.alerts())
        await wait_for(lambda: "uav3" in other.peer_table, what="v1 state at the GCS")
        assert "UNPARSABLE" in format_status(other.entries(), other.alive_uavs)
        publisher.undeclare()


async def test_status_key_carries_the_bus_counters_at_most_twice_a_second(
    gcs_keys: Keys, port: int
) -> None:
    """publish_status every tick reaches the GCS at <= 2 Hz with counters; status shows them."""
    async with (
        open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (bus, _),
        open_gcs(port, None, supervising=False) as gcs,
    ):
        await wait_for(lambda: "uav1" in gcs.alive_uavs, what="liveliness")
        assert not bus.publish_status(region=1)  # no state published yet: nothing to show
        bus.publish_state(make_state(FLEET, "uav1", seq=1))
        published = 0
        started = time.monotonic()
        while time.monotonic() - started < 1.2:
            published += bus.publish_status(region=2, temporary_target=(1.0, 2.0),
                                            waypoint_index=0, waypoint_count=3,
                                            goal_distance_m=12.5)
            await asyncio.sleep(0.05)
        assert 1 <= published <= 3
        await wait_for(lambda: "uav1" in gcs.statuses, what="status at the GCS")
        status = gcs.statuses["uav1"]
        assert isinstance(status, UavStatus) and status.region == 2
        assert status.counters["state_published"] == 1 and "state_received" in status.counters
        await wait_for(lambda: len(gcs.peer_table) == 1, what="state at the GCS")
        text = format_status(gcs.entries(), gcs.alive_uavs, gcs.statuses)
        assert "uav1        bus rx=0 ok=0" in text


async def test_one_shot_gcs_holds_no_token_only_a_supervising_one_does(
    gcs_keys: Keys, port: int
) -> None:
    """A one-shot client never makes gcs_present change; a supervising one arms it."""
    async with open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (
        bus, handler,
    ):
        async with open_gcs(port, gcs_keys.signer(), supervising=False) as one_shot:
            await wait_for(lambda: "uav1" in one_shot.alive_uavs, what="liveliness")
            (result,) = await one_shot.send(CommandVerb.HOLD, ["uav1"])
            assert result.accepted
        await asyncio.sleep(0.3)
        assert bus.gcs_present is None and bus.gcs_presence_changed_at_s is None
        async with open_gcs(port, None, supervising=True):
            await wait_for(lambda: bus.gcs_present is True, what="supervisor seen")
        await wait_for(lambda: bus.gcs_present is False, what="supervisor gone")
        assert [c.verb for c in handler.received] == [CommandVerb.HOLD]


async def test_forget_peer_verb_and_the_gcs_orphan_alarm(gcs_keys: Keys, port: int) -> None:
    """A drone lost while avoiding is an orphan alarm at the GCS; forget-peer reaches the drone."""
    gcs_port = free_tcp_port()
    async with (
        open_drone("uav1", loopback_zenoh_config(port), gcs_keys.signing("uav1")) as (_, handler),
        GcsClient(loopback_zenoh_config(gcs_port, [port]), fleet=FLEET, gcs_id="g",
                  signer=gcs_keys.signer(), supervising=False) as gcs,
    ):
        async with open_drone(
            "uav2", loopback_zenoh_config(None, [port, gcs_port]), gcs_keys.signing("uav2")
        ) as (doomed, _):
            await wait_for(lambda: "uav2" in gcs.alive_uavs, what="liveliness")
            doomed.publish_state(make_state(FLEET, "uav2", seq=1, state=MissionState.AVOIDING))
            await wait_for(lambda: len(gcs.peer_table) == 1, what="state")
            assert gcs.orphan_alarms() == []
        await wait_for(lambda: bool(gcs.orphan_alarms()), what="orphan alarm")
        (alarm,) = gcs.orphan_alarms()
        assert alarm.startswith("ALARM: uav2 is an airborne orphan: last state avoiding")
        assert "ORPHAN" in format_status(gcs.entries(), gcs.alive_uavs, alarms=[alarm])
        (result,) = await gcs.send(CommandVerb.FORGET_PEER, ["uav1"], peer_id="uav2")
        assert result.accepted
        assert handler.received[-1].verb is CommandVerb.FORGET_PEER
        assert handler.received[-1].peer_id == "uav2"
        assert gcs.orphan_alarms() == [] and "uav2" not in gcs.peer_table


async def test_oversized_command_is_refused_unread_and_answered(gcs_keys: Keys, port: int) -> None:
    """A 1 MB query payload on the command queryable gets an invalid_payload ack, never parsed."""
    from peers.wire import CommandAck

    async with (
        open_drone("me", loopback_zenoh_config(port), gcs_keys.signing("me")) as (bus, handler),
        open_gcs(port, gcs_keys.signer(), supervising=False) as gcs,
    ):
        await wait_for(lambda: "me" in gcs.alive_uavs, what="liveliness")
        replies = await gcs.query(keys.uav_cmd(FLEET, "me"), b'{"a":"' + b"x" * 1_000_000 + b'"}',
                                  3.0)
        (ack,) = [CommandAck.model_validate_json(data) for _, data in replies]
        assert not ack.accepted and ack.reason.startswith("invalid_payload: command larger")
        assert bus.counters["cmd_oversized"] == 1 and handler.received == []
        (result,) = await gcs.send(CommandVerb.HOLD, ["me"])  # and the next command is served
        assert result.accepted
