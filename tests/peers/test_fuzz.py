"""Fuzzing every decoder and handler: random and mutated payloads never escape, all are counted.

In-process: >= 100 000 payloads (seeded mutations of valid messages plus hypothesis-generated
structures) through the drone's state decoder, command path (parse, signature, clocks, replay,
handler), the GCS's state and ack decoders, and key parsing. Through real Zenoh: a few thousand
payloads, published with congestion control BLOCK, at the drone's and the GCS's state
subscribers and the drone's command queryable; afterwards the bus still serves.
"""

from __future__ import annotations

import asyncio
import json
import random
import time
from collections.abc import Iterator

import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from peers import keys
from peers.bus import FleetBus
from peers.gcs import CommandOutcome, GcsClient
from peers.peer_table import PeerTable
from peers.testing import loopback_zenoh_config, make_state
from peers.wire import CommandVerb, GeoObstacle
from tests.peers.conftest import FLEET, Keys, RecordingHandler, open_drone, open_gcs, wait_for

IN_PROCESS_STATES = 50_000
IN_PROCESS_COMMANDS = 30_000
IN_PROCESS_ACKS = 20_000
OVER_ZENOH_STATES = 3_000
OVER_ZENOH_COMMANDS = 400

_INTERESTING = [
    b"", b"{}", b"[]", b"null", b"true", b"0", b'"x"', b"NaN", b"Infinity", b"-1e309", b"1e309",
    b"\x00", b"\xff\xfe", b'{"a":' * 300 + b"1" + b"}" * 300, b"[" * 5000, b"\xc3\x28",
    "\u202e\ud83d\ude80".encode("utf-8", "surrogatepass"), b'"\\ud800"', b" " * 1000,
]
_VALUES: list[object] = [None, True, False, 0, -1, 2**63, 2**64, 1e308, -1e308, 0.5, "", "a/b",
                         "*", "$*", "x" * 10_000, [], {}, [1, 2], {"k": "v"}, "all", "\u0000"]


def _json_mutation(rng: random.Random, seed: bytes) -> bytes:
    obj = json.loads(seed)
    keys_ = list(obj)
    action = rng.randrange(5)
    if action == 0 and keys_:
        obj[rng.choice(keys_)] = rng.choice(_VALUES)
    elif action == 1 and keys_:
        del obj[rng.choice(keys_)]
    elif action == 2:
        obj[rng.choice(["extra", "schema_version", "signature", "uav_id", "seq"])] = rng.choice(
            _VALUES)
    elif action == 3 and keys_:
        key = rng.choice(keys_)
        if isinstance(obj[key], int | float) and not isinstance(obj[key], bool):
            obj[key] = obj[key] * rng.choice([-1, 0, 10, 1e6]) + rng.choice([0, 1, -1])
    else:
        return json.dumps(obj).replace(",", ", ", rng.randrange(3)).encode()
    return json.dumps(obj).encode()


def _byte_mutation(rng: random.Random, seed: bytes) -> bytes:
    data = bytearray(seed)
    for _ in range(rng.randint(1, 8)):
        action = rng.randrange(6)
        pos = rng.randrange(len(data) + 1) if data else 0
        if action == 0 and data:
            data[min(pos, len(data) - 1)] ^= 1 << rng.randrange(8)
        elif action == 1:
            data[pos:pos] = bytes([rng.randrange(256)])
        elif action == 2 and data:
            del data[pos:pos + rng.randint(1, 16)]
        elif action == 3:
            data = data[:pos]
        elif action == 4:
            data[pos:pos] = rng.choice(_INTERESTING)
        else:
            other = rng.choice([b'"', b"{", b"}", b"[", b"]", b",", b":", b"\\", b"\\u0000"])
            data[pos:pos] = other
    return bytes(data)


def payloads(rng: random.Random, seeds: list[bytes], count: int) -> Iterator[bytes]:
    """``count`` payloads: valid seeds, JSON-aware and byte mutations, pure noise."""
    for index in range(count):
        kind = index % 10
        seed = rng.choice(seeds)
        if kind == 0:
            yield seed
        elif kind < 5:
            yield _json_mutation(rng, seed)
        elif kind < 9:
            yield _byte_mutation(rng, seed)
        else:
            yield rng.choice(_INTERESTING) if rng.random() < 0.3 else rng.randbytes(
                rng.randrange(600))


def _state_seeds() -> list[bytes]:
    return [make_state(FLEET, f"uav{i}", seq=i, boot_id=f"b{i}").model_dump_json().encode()
            for i in range(5)]


def _bus(gcs_keys: Keys, handler: RecordingHandler) -> FleetBus:
    return FleetBus(
        loopback_zenoh_config(1), fleet=FLEET, uav_id="me", signing=gcs_keys.signing("me"),
        command_handler=handler, peer_table=PeerTable(FLEET, "me"),
    )


def _command_seeds(gcs_keys: Keys) -> list[bytes]:
    gcs = GcsClient(loopback_zenoh_config(None, [1]), fleet=FLEET, gcs_id="g",
                    signer=gcs_keys.signer())
    return [
        gcs.build_command(CommandVerb.HOLD, "all").model_dump_json().encode(),
        gcs.build_command(CommandVerb.LAND, ["me", "uav2"]).model_dump_json().encode(),
        gcs.build_command(CommandVerb.SET_OBSTACLES, "all", obstacles=[
            GeoObstacle(lat_deg=47.0, lon_deg=8.0, radius_m=3.0)]).model_dump_json().encode(),
    ]


def _state_accounting(counters: dict[str, int]) -> int:
    table = sum(counters[f"table_{name}"] for name in PeerTable.COUNTER_NAMES
                if name not in ("new_peer", "restart", "lost", "lost_unknown", "forgotten",
                                "forgotten_by_command", "unparsable", "unparsable_unknown"))
    return (counters.get("state_invalid", 0) + counters.get("state_key_mismatch", 0)
            + counters.get("state_oversized", 0) + table)


def _command_accounting(counters: dict[str, int]) -> int:
    return (counters.get("cmd_rejected", 0) + counters.get("cmd_accepted", 0)
            + counters.get("cmd_refused_by_handler", 0))


def test_state_decoders_survive_50k_payloads_and_count_every_one(gcs_keys: Keys) -> None:
    """Drone and GCS state paths: no exception escapes, outcome counters sum to the input count."""
    rng = random.Random(1234)
    bus = _bus(gcs_keys, RecordingHandler("me"))
    gcs = GcsClient(loopback_zenoh_config(None, [1]), fleet=FLEET, gcs_id="g", signer=None)
    seeds = _state_seeds()
    key_choices = [keys.uav_state(FLEET, f"uav{i}") for i in range(5)] + [
        "mapof/test/uav/x/state", "mapof/other/uav/uav1/state", "junk"]
    now = time.monotonic()
    for index, payload in enumerate(payloads(rng, seeds, IN_PROCESS_STATES)):
        key = rng.choice(key_choices)
        bus._handle_state(key, payload, now + index * 1e-4)
        gcs.handle_state(key, payload, now + index * 1e-4)
    assert _state_accounting(bus.counters) == IN_PROCESS_STATES
    gcs_table = gcs.peer_table.counters
    gcs_handled = gcs.counters["state_invalid"] + sum(
        gcs_table[name] for name in ("accepted", "duplicate", "out_of_order", "retired_boot",
                                     "boot_unproven", "other_fleet", "self"))
    assert gcs_handled == IN_PROCESS_STATES
    assert bus.counters["state_invalid"] > 0 and bus.counters["table_accepted"] > 0


async def test_command_path_survives_30k_payloads_and_counts_every_one(gcs_keys: Keys) -> None:
    """parse/verify/handler never raise; every payload ends in exactly one counted outcome."""
    rng = random.Random(99)
    handler = RecordingHandler("me")
    bus = _bus(gcs_keys, handler)
    seeds = _command_seeds(gcs_keys)
    reasons: set[str] = set()
    for payload in payloads(rng, seeds, IN_PROCESS_COMMANDS):
        ack = await bus._process_command(payload)
        assert ack.uav_id == "me"
        if not ack.accepted:
            reasons.add(ack.reason.split(":")[0])
    counters = bus.counters
    assert _command_accounting(counters) == IN_PROCESS_COMMANDS
    assert counters["cmd_accepted"] == len(handler.received)
    assert {"invalid_payload", "bad_signature", "replay"} <= reasons


def test_ack_and_key_parsers_survive_20k_payloads(gcs_keys: Keys) -> None:
    """The GCS ack decoder and the key parsers never raise on hostile input; all counted."""
    rng = random.Random(7)
    gcs = GcsClient(loopback_zenoh_config(None, [1]), fleet=FLEET, gcs_id="g", signer=None)
    seeds = [json.dumps({"schema_version": 1, "command_id": "c1", "uav_id": "uav1",
                         "accepted": True, "reason": "", "state": "ready"}).encode()]
    key_seeds = [keys.uav_cmd(FLEET, "uav1").encode(), keys.gcs_alive(FLEET, "g").encode()]
    for payload in payloads(rng, seeds, IN_PROCESS_ACKS):
        key = _byte_mutation(rng, rng.choice(key_seeds)).decode("utf-8", "replace")
        keys.parse_alive(FLEET, key)
        keys.parse_uav_key(FLEET, key, "state")
        gcs.parse_ack(rng.choice([keys.uav_cmd(FLEET, "uav1"), key]), payload, "c1")
    assert gcs.counters["ack_invalid"] + gcs.counters["ack_valid"] == IN_PROCESS_ACKS


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.dictionaries(
    st.sampled_from(["schema_version", "fleet", "uav_id", "seq", "stamp_s", "boot_id", "lat_deg",
                     "lon_deg", "state", "radius_m", "max_speed_m_s", "command_id", "verb",
                     "targets", "counter", "issued_at_s", "issuer", "signature", "obstacles"]),
    st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
                 lambda inner: st.lists(inner, max_size=3) | st.dictionaries(
                     st.text(max_size=5), inner, max_size=3), max_leaves=8),
    max_size=19))
def test_structured_garbage_is_rejected_cleanly(gcs_keys: Keys, data: dict[str, object]) -> None:
    """Hypothesis-built JSON objects with the right field names never crash any decoder.

    (The key files the fixture made are only read, so sharing them between examples is safe.)
    """
    payload = json.dumps(data, allow_nan=True).encode()
    bus = _bus(gcs_keys, RecordingHandler("me"))
    bus._handle_state(keys.uav_state(FLEET, "uav1"), payload, 0.0)
    ack = asyncio.run(bus._process_command(payload))
    assert not ack.accepted
    assert _state_accounting(bus.counters) == 1 and _command_accounting(bus.counters) == 1


async def test_fuzz_through_real_zenoh_every_payload_accounted(gcs_keys: Keys, port: int) -> None:
    """Thousands of payloads via Zenoh (BLOCK) at every subscriber and the queryable; all counted.

    Afterwards the drone still accepts a valid state and a valid signed command.
    """
    rng = random.Random(4242)
    async with (
        open_drone("me", loopback_zenoh_config(port), gcs_keys.signing("me"),
                   telemetry_queue_size=64) as (bus, handler),
        open_gcs(port, gcs_keys.signer()) as gcs,
    ):
        await wait_for(lambda: "me" in gcs.alive_uavs, what="liveliness")
        attacker = gcs.session
        publishers = {
            uav: attacker.declare_publisher(keys.uav_state(FLEET, uav),
                                            congestion_control=zenoh.CongestionControl.BLOCK)
            for uav in ("uav1", "uav2", "uav3")
        }
        state_payloads = list(payloads(rng, _state_seeds(), OVER_ZENOH_STATES))

        def publish_all() -> None:
            for index, payload in enumerate(state_payloads):
                publishers[("uav1", "uav2", "uav3")[index % 3]].put(payload)

        await asyncio.to_thread(publish_all)
        await wait_for(lambda: bus.counters["state_received"] == OVER_ZENOH_STATES,
                       timeout_s=20.0, what="all state samples at the drone")
        await wait_for(lambda: len(bus._telemetry or []) == 0, what="drone inbox drained")
        await asyncio.sleep(0.2)
        counters = bus.counters
        assert (_state_accounting(counters) + counters["state_queue_dropped"]
                == OVER_ZENOH_STATES)
        gcs_inbox = gcs._inbox
        assert gcs_inbox is not None
        await wait_for(
            lambda: gcs_inbox.received + gcs.counters["state_oversized"] == OVER_ZENOH_STATES,
            what="GCS samples")
        await wait_for(lambda: len(gcs_inbox) == 0, what="GCS inbox drained")
        await asyncio.sleep(0.2)
        gcs_table = gcs.peer_table.counters
        gcs_handled = gcs.counters["state_invalid"] + gcs.counters["state_oversized"] + (
            gcs_inbox.dropped) + sum(
            gcs_table[name] for name in ("accepted", "duplicate", "out_of_order", "retired_boot",
                                         "boot_unproven", "other_fleet", "self"))
        assert gcs_handled == OVER_ZENOH_STATES

        # Liveliness subscriber: odd token keys inside the namespace are counted, not fatal.
        odd_keys = ["mapof/test/alive/gcs", "mapof/test/alive/a/b/c", "mapof/test/alive/gcs/x/y"]
        tokens = [attacker.liveliness().declare_token(key) for key in odd_keys]
        await wait_for(lambda: bus.counters.get("alive_unknown_key", 0) == len(odd_keys),
                       what="odd liveliness keys counted")
        for token in tokens:
            token.undeclare()

        command_payloads = list(payloads(rng, _command_seeds(gcs_keys), OVER_ZENOH_COMMANDS))
        answered = 0
        for start in range(0, OVER_ZENOH_COMMANDS, 20):
            batch = command_payloads[start:start + 20]
            replies = await asyncio.gather(*(
                gcs.query(keys.uav_cmd(FLEET, "me"), payload, 5.0) for payload in batch))
            answered += sum(len(r) for r in replies)
        counters = bus.counters
        assert counters["cmd_received"] == OVER_ZENOH_COMMANDS
        assert _command_accounting(counters) == OVER_ZENOH_COMMANDS
        assert answered == OVER_ZENOH_COMMANDS

        bus_before = bus.counters["table_accepted"]
        # Of the boot the table holds (a new boot needs liveliness evidence the fuzz never gave).
        known = bus.peer_table.get("uav1", time.monotonic())
        boot_id = known.state.boot_id if known is not None else "b0"
        publishers["uav1"].put(make_state(FLEET, "uav1", seq=10**9, boot_id=boot_id)
                               .model_dump_json().encode())
        await wait_for(lambda: bus.counters["table_accepted"] > bus_before, what="valid state")
        (result,) = await gcs.send(CommandVerb.HOLD, ["me"])
        assert result.outcome is CommandOutcome.ACCEPTED
        assert handler.received[-1].verb is CommandVerb.HOLD
        for publisher in publishers.values():
            publisher.undeclare()


def test_total_fuzz_volume_is_at_least_100k() -> None:
    """The in-process fuzz volume meets the 100 000 payload floor."""
    assert IN_PROCESS_STATES + IN_PROCESS_COMMANDS + IN_PROCESS_ACKS >= 100_000
