"""Ed25519 command signing (GCS) and verification (drones), with a persisted replay guard.

Canonical bytes (also in docs/wire-protocol.md, with a worked example)::

    signed = "mapof-command-v1" LF + canonical_json(command_object_without_"signature")

where ``canonical_json`` is ``json.dumps(obj, sort_keys=True, separators=(",", ":"),
ensure_ascii=True, allow_nan=False)`` encoded as ASCII. The verifier rebuilds it from the
*received* JSON object (``json.loads`` of the payload, key ``signature`` removed), so numbers keep
the form the sender wrote (``5`` stays ``5``, ``5.0`` stays ``5.0``). The signature is the
standard base64 (with padding) of the 64-byte Ed25519 signature, placed in the ``signature`` field.

Drones hold only the GCS *public* key, so a captured drone cannot forge commands. Each command
carries a per-GCS-key ``counter`` that must be strictly greater than the highest one accepted so
far (the high-water mark), which is persisted before the command is acted upon.
"""

from __future__ import annotations

import base64
import binascii
import enum
import hashlib
import json
import logging
import os
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from peers.wire import MissionCommand

_log = logging.getLogger(__name__)

SIGNING_CONTEXT = b"mapof-command-v1\n"


class RejectReason(enum.StrEnum):
    """Why a drone refused a command (the first word of ``CommandAck.reason``; counted)."""

    INVALID_PAYLOAD = "invalid_payload"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"
    EXPIRED = "expired"
    FUTURE = "future"
    REPLAY = "replay"
    WRONG_ISSUER = "wrong_issuer"
    WRONG_FLEET = "wrong_fleet"
    NOT_TARGETED = "not_targeted"
    COUNTER_STORE_ERROR = "counter_store_error"
    QUEUE_OVERFLOW = "queue_overflow"
    HANDLER_ERROR = "handler_error"
    HANDLER_TIMEOUT = "handler_timeout"


class CommandRejected(Exception):
    """A command failed verification; ``reason`` is the counted code, ``detail`` for humans."""

    def __init__(self, reason: RejectReason, detail: str) -> None:
        super().__init__(f"{reason.value}: {detail}")
        self.reason = reason
        self.detail = detail


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``json.loads`` hook refusing duplicate keys (signed and acted-on values must agree)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate JSON key {key!r}")
        out[key] = value
    return out


def canonical_json(obj: Any) -> bytes:
    """The canonical JSON bytes of ``obj`` (sorted keys, no whitespace, ASCII)."""
    return json.dumps(
        obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False
    ).encode("ascii")


def signed_bytes(command_object: dict[str, Any]) -> bytes:
    """The exact bytes signed for a command given as a JSON object (``signature`` ignored)."""
    body = {key: value for key, value in command_object.items() if key != "signature"}
    return SIGNING_CONTEXT + canonical_json(body)


def key_fingerprint(public_key: Ed25519PublicKey) -> str:
    """Short stable id of a public key: the first 16 hex digits of SHA-256 of its raw bytes."""
    raw = public_key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return hashlib.sha256(raw).hexdigest()[:16]


def load_private_key(path: Path) -> Ed25519PrivateKey:
    """Load an unencrypted PEM (PKCS#8) Ed25519 private key; errors name the path."""
    try:
        key = serialization.load_pem_private_key(path.read_bytes(), password=None)
    except (OSError, ValueError, TypeError) as exc:
        raise ValueError(f"private key {str(path)!r}: {exc}") from exc
    if not isinstance(key, Ed25519PrivateKey):
        raise ValueError(f"private key {str(path)!r} is not an Ed25519 key")
    return key


def load_public_key(path: Path) -> Ed25519PublicKey:
    """Load a PEM (SubjectPublicKeyInfo) Ed25519 public key; errors name the path."""
    try:
        key = serialization.load_pem_public_key(path.read_bytes())
    except (OSError, ValueError, TypeError) as exc:
        raise ValueError(f"gcs_public_key_path={str(path)!r}: {exc}") from exc
    if not isinstance(key, Ed25519PublicKey):
        raise ValueError(f"gcs_public_key_path={str(path)!r} is not an Ed25519 public key")
    return key


def write_keypair(private_path: Path, public_path: Path) -> Ed25519PrivateKey:
    """Generate an Ed25519 key pair; write the private key (mode 0600) and the public key."""
    key = Ed25519PrivateKey.generate()
    private_pem = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    public_pem = key.public_key().public_bytes(
        serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
    )
    private_path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(private_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as out:
        out.write(private_pem)
    public_path.write_bytes(public_pem)
    return key


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (temporary file, fsync, rename, fsync dir)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as out:
            json.dump(obj, out, sort_keys=True)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


class CounterStore:
    """Persisted high-water marks, one per key fingerprint (a small JSON file, atomic writes).

    ``path=None`` keeps them in memory only (tests, insecure benches).
    """

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._lock = threading.Lock()
        self._marks: dict[str, int] = {}
        if path is not None and path.exists():
            try:
                data = json.loads(path.read_text())
                if not isinstance(data, dict) or not all(
                    isinstance(k, str) and isinstance(v, int) for k, v in data.items()
                ):
                    raise ValueError("expected an object of key fingerprint -> integer")
            except (OSError, ValueError) as exc:
                # Refusing to start is safer than forgetting the mark (replays would pass).
                raise ValueError(f"counter_store_path={str(path)!r} is unreadable: {exc}") from exc
            self._marks = dict(data)

    def high_water(self, fingerprint: str) -> int:
        """Highest counter accepted for ``fingerprint`` (-1 if none)."""
        with self._lock:
            return self._marks.get(fingerprint, -1)

    def advance(self, fingerprint: str, counter: int) -> None:
        """Persist ``counter`` as the new mark; raise if it is not above the current one."""
        with self._lock:
            current = self._marks.get(fingerprint, -1)
            if counter <= current:
                raise ValueError(f"counter {counter} is not above the high-water mark {current}")
            marks = dict(self._marks)
            marks[fingerprint] = counter
            if self.path is not None:
                atomic_write_json(self.path, marks)
            self._marks = marks


class CommandSigner:
    """Signs commands with a GCS private key and hands out strictly increasing counters.

    The counter is ``max(last + 1, wall-clock microseconds)``, persisted in ``counter_path`` when
    given, so it keeps increasing across GCS restarts and between several GCS processes sharing
    a key (as long as their clocks do not go backwards by more than the store covers).
    """

    def __init__(
        self,
        private_key: Ed25519PrivateKey,
        *,
        counter_path: Path | None = None,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self._key = private_key
        self.fingerprint = key_fingerprint(private_key.public_key())
        self._store = CounterStore(counter_path)
        self._wall_clock = wall_clock

    def next_counter(self) -> int:
        """The next counter value (persisted before it is returned)."""
        counter = max(self._store.high_water(self.fingerprint) + 1, int(self._wall_clock() * 1e6))
        self._store.advance(self.fingerprint, counter)
        return counter

    def sign_object(self, command_object: dict[str, Any]) -> str:
        """Base64 signature of a command given as a JSON object."""
        signature = self._key.sign(signed_bytes(command_object))
        return base64.b64encode(signature).decode("ascii")

    def sign(self, command: MissionCommand) -> MissionCommand:
        """Return ``command`` with its ``signature`` set (fields as ``model_dump(mode="json")``)."""
        obj = command.model_dump(mode="json", exclude={"signature"})
        return command.model_copy(update={"signature": self.sign_object(obj)})


class CommandVerifier:
    """Verifies a command's signature, age and replay counter (drone side).

    ``public_key=None`` is insecure mode: signature and counter checks are skipped (with a
    warning per command) but fleet, age and targeting checks still apply.
    """

    def __init__(
        self,
        public_key: Ed25519PublicKey | None,
        store: CounterStore,
        *,
        clock_skew_tolerance_s: float,
        max_command_age_s: float,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self._public_key = public_key
        self.fingerprint = key_fingerprint(public_key) if public_key is not None else "insecure"
        self._store = store
        self.clock_skew_tolerance_s = clock_skew_tolerance_s
        self.max_command_age_s = max_command_age_s
        self._wall_clock = wall_clock

    def parse(self, payload: bytes) -> tuple[MissionCommand, dict[str, Any]]:
        """Validate ``payload``; return the model and the raw JSON object (for the signature)."""
        try:
            command = MissionCommand.model_validate_json(payload)
            raw = json.loads(payload, object_pairs_hook=_no_duplicate_keys)
        except (ValueError, RecursionError) as exc:
            detail = str(exc).replace("\n", "; ")[:300]
            raise CommandRejected(RejectReason.INVALID_PAYLOAD, detail) from exc
        return command, raw

    def check_signature(self, command: MissionCommand, raw: dict[str, Any]) -> None:
        """Raise :class:`CommandRejected` unless the signature verifies (no-op when insecure)."""
        if self._public_key is None:
            return
        if not command.signature:
            raise CommandRejected(RejectReason.UNSIGNED, "command carries no signature")
        try:
            signature = base64.b64decode(command.signature, validate=True)
            self._public_key.verify(signature, signed_bytes(raw))
        except (InvalidSignature, binascii.Error, ValueError) as exc:
            raise CommandRejected(
                RejectReason.BAD_SIGNATURE, "signature does not verify with the GCS key"
            ) from exc

    def check_issuer(self, command: MissionCommand) -> None:
        """Raise unless ``issuer`` names the signing identity (the GCS key's fingerprint).

        The signature proves who holds the key, so that is the only identity a command can
        claim; an ``issuer`` naming anything else would be a label nobody checked. No-op when
        insecure.
        """
        if self._public_key is None or command.issuer == self.fingerprint:
            return
        raise CommandRejected(
            RejectReason.WRONG_ISSUER,
            f"issuer={command.issuer!r} is not the signing key's identity {self.fingerprint!r}",
        )

    def check_time(self, command: MissionCommand) -> None:
        """Raise unless ``issued_at_s`` is within [now - age - skew, now + skew]."""
        now_s = self._wall_clock()
        if command.issued_at_s > now_s + self.clock_skew_tolerance_s:
            raise CommandRejected(
                RejectReason.FUTURE,
                f"issued_at_s={command.issued_at_s:.3f} is {command.issued_at_s - now_s:.1f} s "
                f"ahead of this drone's clock (tolerance {self.clock_skew_tolerance_s} s)",
            )
        age_s = now_s - command.issued_at_s
        if age_s > self.max_command_age_s + self.clock_skew_tolerance_s:
            raise CommandRejected(
                RejectReason.EXPIRED,
                f"command is {age_s:.1f} s old (max {self.max_command_age_s} s "
                f"+ skew {self.clock_skew_tolerance_s} s)",
            )

    def check_counter(self, command: MissionCommand) -> None:
        """Raise unless the counter is above the high-water mark (no-op when insecure)."""
        if self._public_key is None:
            return
        mark = self._store.high_water(self.fingerprint)
        if command.counter <= mark:
            raise CommandRejected(
                RejectReason.REPLAY,
                f"counter {command.counter} <= high-water mark {mark} (replayed or reordered)",
            )

    def commit_counter(self, command: MissionCommand) -> None:
        """Persist the command's counter as the new mark (blocking file I/O: run in a thread)."""
        if self._public_key is None:
            return
        try:
            self._store.advance(self.fingerprint, command.counter)
        except ValueError as exc:  # raced by another command with a higher counter
            raise CommandRejected(RejectReason.REPLAY, str(exc)) from exc
        except OSError as exc:
            raise CommandRejected(
                RejectReason.COUNTER_STORE_ERROR, f"could not persist the counter: {exc}"
            ) from exc
