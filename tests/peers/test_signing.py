"""Ed25519 command signing and verification, replay guard persistence (no network)."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from peers.signing import (
    CommandRejected,
    CommandSigner,
    CommandVerifier,
    CounterStore,
    RejectReason,
    load_private_key,
    load_public_key,
    signed_bytes,
    write_keypair,
)
from peers.wire import CommandVerb, MissionCommand

DOC = Path(__file__).resolve().parents[2] / "docs" / "wire-protocol.md"
NOW_S = 1_765_612_800.0


def _command(counter: int = 1, issued_at_s: float = NOW_S, **extra: object) -> MissionCommand:
    return MissionCommand(
        command_id=f"c{counter}",
        fleet="alpha",
        issued_at_s=issued_at_s,
        issuer="gcs",
        counter=counter,
        targets=["uav1"],
        verb=CommandVerb.HOLD,
        **extra,  # type: ignore[arg-type]
    )


def _verifier(key: Ed25519PrivateKey, store: CounterStore) -> CommandVerifier:
    return CommandVerifier(
        key.public_key(), store, clock_skew_tolerance_s=5.0, max_command_age_s=30.0,
        wall_clock=lambda: NOW_S,
    )


def _verify(verifier: CommandVerifier, payload: bytes) -> MissionCommand:
    command, raw = verifier.parse(payload)
    verifier.check_signature(command, raw)
    verifier.check_time(command)
    verifier.check_counter(command)
    verifier.commit_counter(command)
    return command


def test_signed_command_verifies() -> None:
    """A command signed with the GCS key passes every check."""
    key = Ed25519PrivateKey.generate()
    signed = CommandSigner(key).sign(_command())
    assert _verify(_verifier(key, CounterStore(None)), signed.model_dump_json().encode()) == signed


def test_forged_command_signed_by_another_key_is_rejected() -> None:
    """A signature made with any key other than the GCS key is bad_signature."""
    key, rogue = Ed25519PrivateKey.generate(), Ed25519PrivateKey.generate()
    forged = CommandSigner(rogue).sign(_command())
    with pytest.raises(CommandRejected) as info:
        _verify(_verifier(key, CounterStore(None)), forged.model_dump_json().encode())
    assert info.value.reason is RejectReason.BAD_SIGNATURE


@pytest.mark.parametrize(
    ("field", "value"),
    [("verb", "land"), ("targets", ["uav1", "uav2"]), ("counter", 99), ("issued_at_s", NOW_S + 1)],
)
def test_altered_command_is_rejected(field: str, value: object) -> None:
    """Changing any signed field after signing makes the signature fail."""
    key = Ed25519PrivateKey.generate()
    data = json.loads(CommandSigner(key).sign(_command()).model_dump_json())
    data[field] = value
    with pytest.raises(CommandRejected) as info:
        _verify(_verifier(key, CounterStore(None)), json.dumps(data).encode())
    assert info.value.reason is RejectReason.BAD_SIGNATURE


def test_unsigned_command_is_rejected_when_signing_is_on() -> None:
    """No signature at all is its own counted reason."""
    key = Ed25519PrivateKey.generate()
    with pytest.raises(CommandRejected) as info:
        _verify(_verifier(key, CounterStore(None)), _command().model_dump_json().encode())
    assert info.value.reason is RejectReason.UNSIGNED


def test_malformed_signature_is_bad_signature() -> None:
    """A signature that is not base64 of 64 bytes is bad_signature, not a crash."""
    key = Ed25519PrivateKey.generate()
    for signature in ["!!!", base64.b64encode(b"short").decode(), ""]:
        payload = _command(signature=signature).model_dump_json().encode()
        with pytest.raises(CommandRejected) as info:
            _verify(_verifier(key, CounterStore(None)), payload)
        assert info.value.reason in (RejectReason.BAD_SIGNATURE, RejectReason.UNSIGNED)


def test_expired_and_future_commands_are_rejected() -> None:
    """Beyond max age + skew is expired; ahead of the drone clock by more than skew is future."""
    key = Ed25519PrivateKey.generate()
    signer = CommandSigner(key)
    verifier = _verifier(key, CounterStore(None))
    old = signer.sign(_command(counter=1, issued_at_s=NOW_S - 36.0))
    with pytest.raises(CommandRejected) as info:
        _verify(verifier, old.model_dump_json().encode())
    assert info.value.reason is RejectReason.EXPIRED
    future = signer.sign(_command(counter=2, issued_at_s=NOW_S + 6.0))
    with pytest.raises(CommandRejected) as info:
        _verify(verifier, future.model_dump_json().encode())
    assert info.value.reason is RejectReason.FUTURE
    within = signer.sign(_command(counter=3, issued_at_s=NOW_S + 4.0))
    _verify(verifier, within.model_dump_json().encode())


def test_replay_is_rejected_also_after_a_drone_restart(tmp_path: Path) -> None:
    """The high-water mark is persisted: a new verifier on the same file refuses the replay."""
    key = Ed25519PrivateKey.generate()
    store_path = tmp_path / "hwm.json"
    payload = CommandSigner(key).sign(_command(counter=10)).model_dump_json().encode()
    _verify(_verifier(key, CounterStore(store_path)), payload)
    with pytest.raises(CommandRejected) as info:
        _verify(_verifier(key, CounterStore(store_path)), payload)
    assert info.value.reason is RejectReason.REPLAY
    lower = CommandSigner(key).sign(_command(counter=9)).model_dump_json().encode()
    with pytest.raises(CommandRejected):
        _verify(_verifier(key, CounterStore(store_path)), lower)


def test_corrupt_counter_store_refuses_to_start(tmp_path: Path) -> None:
    """An unreadable high-water file is an error naming it (never silently reset)."""
    path = tmp_path / "hwm.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match="counter_store_path"):
        CounterStore(path)


def test_signer_counter_increases_across_restarts(tmp_path: Path) -> None:
    """The GCS counter is persisted and strictly increasing even with a frozen clock."""
    key = Ed25519PrivateKey.generate()
    path = tmp_path / "gcs.counter"
    first = CommandSigner(key, counter_path=path, wall_clock=lambda: 10.0)
    a, b = first.next_counter(), first.next_counter()
    c = CommandSigner(key, counter_path=path, wall_clock=lambda: 10.0).next_counter()
    assert a < b < c


def test_invalid_payload_is_rejected_with_field_named() -> None:
    """A payload that is not a MissionCommand is invalid_payload and the detail names the field."""
    key = Ed25519PrivateKey.generate()
    data = json.loads(_command().model_dump_json())
    data["verb"] = "explode"
    with pytest.raises(CommandRejected) as info:
        _verify(_verifier(key, CounterStore(None)), json.dumps(data).encode())
    assert info.value.reason is RejectReason.INVALID_PAYLOAD and "verb" in info.value.detail


def test_duplicate_json_keys_are_refused() -> None:
    """A payload with a key twice is invalid (signed and acted-on values could differ)."""
    key = Ed25519PrivateKey.generate()
    payload = CommandSigner(key).sign(_command()).model_dump_json()
    payload = payload[:-1] + ',"verb":"land"}'
    with pytest.raises(CommandRejected) as info:
        _verify(_verifier(key, CounterStore(None)), payload.encode())
    assert info.value.reason is RejectReason.INVALID_PAYLOAD


def test_key_files_round_trip(tmp_path: Path) -> None:
    """Generated PEM key files load back; the private file is owner-only."""
    write_keypair(tmp_path / "k.pem", tmp_path / "p.pem")
    assert (tmp_path / "k.pem").stat().st_mode & 0o077 == 0
    private = load_private_key(tmp_path / "k.pem")
    public = load_public_key(tmp_path / "p.pem")
    public.verify(private.sign(b"x"), b"x")


def test_loading_a_non_key_names_the_path(tmp_path: Path) -> None:
    """A file that is not a PEM key gives an error naming the path."""
    bad = tmp_path / "nope.pem"
    bad.write_text("hello")
    with pytest.raises(ValueError, match="nope"):
        load_public_key(bad)


def test_worked_example_in_docs_matches_the_implementation() -> None:
    """The documented worked example (bytes and signature) is what the code produces."""
    text = DOC.read_text()
    key = Ed25519PrivateKey.from_private_bytes(bytes(range(32)))
    example = re.search(r"Command to send \(before signing\):\s*```json\s*(\{.*?\})\s*```", text,
                        re.S)
    assert example is not None
    command = json.loads(example.group(1))
    expected_bytes = signed_bytes(command)
    assert expected_bytes.decode().replace("\n", "\\n") in text
    signature = CommandSigner(key).sign_object(command)
    assert signature in text
    command["signature"] = signature
    verifier = CommandVerifier(
        key.public_key(), CounterStore(None), clock_skew_tolerance_s=5.0,
        max_command_age_s=30.0, wall_clock=lambda: command["issued_at_s"],
    )
    verifier.check_issuer(_verify(verifier, json.dumps(command).encode()))


def test_issuer_other_than_the_signing_identity_is_refused() -> None:
    """A validly signed command whose issuer is not the key's fingerprint is wrong_issuer."""
    key = Ed25519PrivateKey.generate()
    verifier = _verifier(key, CounterStore(None))
    signer = CommandSigner(key)
    good = signer.sign(_command().model_copy(update={"issuer": signer.fingerprint}))
    verifier.check_issuer(_verify(verifier, good.model_dump_json().encode()))
    forged = signer.sign(_command(counter=2))  # issuer "gcs": a label nobody can check
    with pytest.raises(CommandRejected) as info:
        verifier.check_issuer(_verify(verifier, forged.model_dump_json().encode()))
    assert info.value.reason is RejectReason.WRONG_ISSUER
