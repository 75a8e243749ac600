"""Wire models, key expressions and Zenoh config building (no network)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pydantic import ValidationError

from peers import keys
from peers.config import SigningConfig, TlsConfig, UsrPwdConfig, ZenohConfig, ZenohConfigError
from peers.testing import make_state
from peers.wire import CommandAck, CommandVerb, MissionCommand, MissionState, UavState


def _command(**overrides: object) -> dict[str, object]:
    base: dict[str, object] = {
        "command_id": "c1",
        "issued_at_s": 1.7e9,
        "issuer": "gcs",
        "counter": 1,
        "targets": "all",
        "verb": "hold",
    }
    base.update(overrides)
    return base


def test_uav_state_round_trips_through_json_bytes() -> None:
    """A UavState dumped to JSON validates back from the raw bytes to an equal model."""
    state = make_state("alpha", "uav1", seq=7)
    assert UavState.model_validate_json(state.model_dump_json().encode()) == state


def test_uav_state_rejects_unknown_field_naming_it() -> None:
    """An unknown field is refused and the error names it."""
    data = json.loads(make_state().model_dump_json())
    data["speed"] = 3
    with pytest.raises(ValidationError, match="speed"):
        UavState.model_validate_json(json.dumps(data))


def test_uav_state_rejects_future_schema_version() -> None:
    """A message with schema_version 2 is refused (versioned contract)."""
    data = json.loads(make_state().model_dump_json())
    data["schema_version"] = 2
    with pytest.raises(ValidationError, match="schema_version"):
        UavState.model_validate_json(json.dumps(data))


@pytest.mark.parametrize(
    ("field", "value"),
    [("lat_deg", 91.0), ("lon_deg", -181.0), ("uav_id", "a/b"), ("uav_id", "*"), ("seq", -1),
     ("radius_m", 0.0), ("state", "flying"), ("alt_rel_m", float("nan"))],
)
def test_uav_state_rejects_out_of_range_values_naming_the_field(field: str, value: object) -> None:
    """Out-of-range or malformed values are refused with an error naming the field."""
    data = json.loads(make_state().model_dump_json())
    data[field] = value
    with pytest.raises(ValidationError, match=field):
        UavState.model_validate(data)


def test_mission_state_values_are_lower_case_strings() -> None:
    """The state enum serialises as the documented lower-case strings."""
    assert [s.value for s in MissionState][:3] == ["connecting", "ready", "takeoff"]
    assert CommandVerb.SET_GOAL.value == "set_goal"


def test_set_goal_requires_all_goal_fields() -> None:
    """set_goal without a complete goal is refused."""
    with pytest.raises(ValidationError, match="go together"):
        MissionCommand.model_validate(_command(verb="set_goal", goal_lat_deg=47.0))
    with pytest.raises(ValidationError, match="set_goal needs"):
        MissionCommand.model_validate(_command(verb="set_goal"))


def test_goal_on_hold_is_refused() -> None:
    """A goal attached to a verb that takes none is refused."""
    with pytest.raises(ValidationError, match="takes no goal"):
        MissionCommand.model_validate(
            _command(verb="hold", goal_lat_deg=47.0, goal_lon_deg=8.0, goal_alt_rel_m=10.0)
        )


def test_set_obstacles_requires_obstacles_and_empty_list_is_allowed() -> None:
    """set_obstacles needs an obstacle list; an empty list (clear) is valid."""
    with pytest.raises(ValidationError, match="obstacles"):
        MissionCommand.model_validate(_command(verb="set_obstacles"))
    cmd = MissionCommand.model_validate(_command(verb="set_obstacles", obstacles=[]))
    assert cmd.obstacles == []


def test_targets_list_and_is_for() -> None:
    """A command for a list of drones is for those drones only; empty lists are refused."""
    cmd = MissionCommand.model_validate(_command(targets=["uav1", "uav2"]))
    assert cmd.is_for("uav1") and not cmd.is_for("uav3")
    assert MissionCommand.model_validate(_command()).is_for("anyone")
    with pytest.raises(ValidationError):
        MissionCommand.model_validate(_command(targets=[]))


def test_ack_is_frozen() -> None:
    """Wire models are immutable."""
    ack = CommandAck(command_id="c", uav_id="u", accepted=True, state=MissionState.READY)
    with pytest.raises(ValidationError):
        ack.accepted = False  # type: ignore[misc]


def test_keys_layout() -> None:
    """Key expressions follow the documented layout."""
    assert keys.uav_state("f", "uav1") == "mapof/f/uav/uav1/state"
    assert keys.uav_cmd("f", "uav1") == "mapof/f/uav/uav1/cmd"
    assert keys.all_uav_states("f") == "mapof/f/uav/*/state"
    assert keys.obstacles("f") == "mapof/f/obstacles"
    assert keys.uav_alive("f", "uav1") == "mapof/f/alive/uav1"
    assert keys.gcs_alive("f", "g1") == "mapof/f/alive/gcs/g1"


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "a*", "$x", "a?b", "a#b", "-x", "x" * 65])
def test_keys_refuse_ids_with_key_syntax(bad: str) -> None:
    """Ids containing key-expression syntax or out of length are refused, naming the field."""
    with pytest.raises(keys.InvalidIdError, match="uav_id"):
        keys.uav_state("f", bad)


def test_gcs_is_reserved_as_uav_id() -> None:
    """'gcs' cannot be a drone id (it would shadow GCS liveliness keys)."""
    with pytest.raises(keys.InvalidIdError, match="reserved"):
        keys.uav_alive("f", "gcs")


def test_parse_alive_and_uav_keys() -> None:
    """Liveliness and per-drone keys parse back to who holds them; foreign keys give None."""
    assert keys.parse_alive("f", "mapof/f/alive/uav1") == keys.AliveKey("uav", "uav1")
    assert keys.parse_alive("f", "mapof/f/alive/gcs/g1") == keys.AliveKey("gcs", "g1")
    assert keys.parse_alive("f", "mapof/other/alive/uav1") is None
    assert keys.parse_alive("f", "mapof/f/alive/gcs") is None
    assert keys.parse_uav_key("f", "mapof/f/uav/uav1/state", "state") == "uav1"
    assert keys.parse_uav_key("f", "mapof/f/uav/uav1/cmd", "state") is None


def test_zenoh_config_applies_every_field() -> None:
    """Without a file, every field lands on its Zenoh key."""
    cfg = ZenohConfig(
        mode="client",
        connect_endpoints=["tcp/127.0.0.1:7447"],
        lease_ms=1500,
        connect_timeout_ms=1234,
        exit_on_failure=True,
    ).to_zenoh_config()
    assert json.loads(cfg.get_json("mode")) == "client"
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == 1500
    assert json.loads(cfg.get_json("connect/timeout_ms")) == 1234
    assert json.loads(cfg.get_json("connect/exit_on_failure")) is True
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False


def test_zenoh_config_file_is_base_and_only_set_fields_override(tmp_path: Path) -> None:
    """With a JSON5 file, its values stay unless the model field was set explicitly."""
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "client", transport: { link: { tx: { lease: 4321 } } } }')
    cfg = ZenohConfig(config_file=path, lease_ms=999).to_zenoh_config()
    assert json.loads(cfg.get_json("mode")) == "client"
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == 999


def test_zenoh_config_tls_and_usrpwd_keys(tmp_path: Path) -> None:
    """TLS and usrpwd settings map to Zenoh's transport keys, TLS-only by default."""
    cfg = ZenohConfig(
        tls=TlsConfig(
            root_ca_certificate_path=tmp_path / "ca.pem",
            certificate_path=tmp_path / "n.pem",
            private_key_path=tmp_path / "n.key",
        ),
        usrpwd=UsrPwdConfig(user="u", password="p"),  # type: ignore[arg-type]
    ).to_zenoh_config()
    assert json.loads(cfg.get_json("transport/link/tls/enable_mtls")) is True
    assert json.loads(cfg.get_json("transport/link/protocols")) == ["tls"]
    assert json.loads(cfg.get_json("transport/auth/usrpwd/user")) == "u"


def test_zenoh_config_bad_override_names_the_key() -> None:
    """An override Zenoh refuses raises an error naming the key path."""
    with pytest.raises(ZenohConfigError, match="no/such/key"):
        ZenohConfig(overrides={"no/such/key": 1}).to_zenoh_config()


def test_zenoh_config_bad_file_names_it(tmp_path: Path) -> None:
    """An unparsable config file is reported with its path."""
    path = tmp_path / "broken.json5"
    path.write_text("{ mode: ")
    with pytest.raises(ZenohConfigError, match=r"broken\.json5"):
        ZenohConfig(config_file=path).to_zenoh_config()


def test_zenoh_config_rejects_unknown_mode() -> None:
    """Only peer, client and router modes are accepted."""
    with pytest.raises(ValidationError, match="mode"):
        ZenohConfig(mode="broker")  # type: ignore[arg-type]


def test_signing_config_requires_key_and_store_unless_insecure(tmp_path: Path) -> None:
    """Signing is on by default: the public key and counter store are required."""
    with pytest.raises(ValidationError, match="gcs_public_key_path and counter_store_path"):
        SigningConfig()
    SigningConfig(insecure=True)
    SigningConfig(gcs_public_key_path=tmp_path / "k", counter_store_path=tmp_path / "c")


def test_insecure_signing_logs_a_loud_warning(caplog: pytest.LogCaptureFixture) -> None:
    """insecure: true logs a warning that commands are unauthenticated."""
    SigningConfig(insecure=True)
    assert any("insecure" in r.message.lower() and r.levelname == "WARNING" for r in caplog.records)


async def test_drop_oldest_inbox_bounds_counts_and_reports_evictions() -> None:
    """The callback inbox keeps the newest maxsize items, counts evictions and hands them over."""
    import asyncio

    from peers.session import DropOldestInbox

    evicted: list[int] = []
    inbox: DropOldestInbox[int] = DropOldestInbox(
        asyncio.get_running_loop(), 4, name="t", on_evicted=evicted.append)
    for item in range(10):
        inbox.push(item)
    assert await inbox.get_batch() == [6, 7, 8, 9]
    await asyncio.sleep(0)
    assert (inbox.received, inbox.dropped, evicted) == (10, 6, [0, 1, 2, 3, 4, 5])
    with pytest.raises(ValueError, match="queue size"):
        DropOldestInbox(asyncio.get_running_loop(), 0, name="bad")


async def test_drop_oldest_inbox_deliver_runs_on_the_loop_in_batches() -> None:
    """deliver mode hands pushes from another thread to a loop callback, in order, coalesced."""
    import asyncio
    import threading

    from peers.session import DropOldestInbox

    loop = asyncio.get_running_loop()
    batches: list[tuple[list[int], bool]] = []
    done = asyncio.Event()

    def deliver(items: list[int]) -> None:
        batches.append((items, threading.current_thread() is threading.main_thread()))
        if sum(len(b) for b, _ in batches) == 100:
            done.set()

    inbox: DropOldestInbox[int] = DropOldestInbox(loop, 1000, name="t", deliver=deliver)
    thread = threading.Thread(target=lambda: [inbox.push(i) for i in range(100)])
    thread.start()
    await asyncio.wait_for(done.wait(), 5)
    thread.join(5)
    assert [i for b, _ in batches for i in b] == list(range(100))
    assert all(on_loop for _, on_loop in batches)
    assert inbox.received == 100 and inbox.dropped == 0


async def test_drop_oldest_inbox_deliver_errors_are_counted_and_close_stops_delivery(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """A raising deliver is counted and logged, never raised into the loop; close() stops it."""
    import asyncio

    from peers.session import DropOldestInbox

    seen: list[int] = []

    def deliver(items: list[int]) -> None:
        seen.extend(items)
        raise RuntimeError("handler bug")

    inbox: DropOldestInbox[int] = DropOldestInbox(
        asyncio.get_running_loop(), 8, name="t", deliver=deliver)
    inbox.push(1)
    await asyncio.sleep(0.01)
    assert seen == [1] and inbox.deliver_errors == 1
    assert any("deliver raised" in r.message for r in caplog.records)
    inbox.push(2)
    inbox.close()  # the delivery for 2 is already scheduled: it must be dropped
    await asyncio.sleep(0.01)
    assert seen == [1] and inbox.deliver_errors == 1


async def test_close_session_is_bounded_when_close_hangs() -> None:
    """close_session gives up after its timeout (zenoh #2675: close can block ~10 s under loss).

    A stand-in object with a blocking close() is used because a real hang needs packet loss.
    """
    import threading
    import time as time_module

    from peers.session import close_session

    release = threading.Event()

    class HangingSession:
        def is_closed(self) -> bool:
            return False

        def close(self) -> None:
            release.wait(5.0)

    started = time_module.monotonic()
    assert await close_session(HangingSession(), timeout_s=0.2) is False  # type: ignore[arg-type]
    assert time_module.monotonic() - started < 2.0
    release.set()
