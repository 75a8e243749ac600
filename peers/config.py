"""Configuration of the fleet bus: the Zenoh session and command signing.

:class:`ZenohConfig` builds a ``zenoh.Config``. With ``config_file`` set, the JSON5 file is the
base and only the fields *explicitly set* in this model are applied on top of it (so a file's
``mode`` is not silently reset to the model default). Without a file, Zenoh's defaults are the base
and every field here is applied. ``overrides`` (key path -> JSON value) are applied last, for any
Zenoh key this model does not name (e.g. ``access_control``).

Plain (unauthenticated, unencrypted) links -- ``tcp/``, ``udp/``, ``ws/`` -- to or on any
non-loopback address are refused unless ``insecure: true``: in the field use ``tls/`` with mTLS
(docs/security.md). The check covers the model's endpoints and, at build time, those a
``config_file`` brings.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SecretStr,
    ValidationInfo,
    field_validator,
    model_validator,
)

if TYPE_CHECKING:
    import zenoh

_log = logging.getLogger(__name__)


class ZenohConfigError(ValueError):
    """A Zenoh configuration value Zenoh refused; the message names the key and value."""


#: ``<protocol>/<address>[?<metadata>][#<config>]`` (Zenoh's endpoint grammar).
_ENDPOINT_RE = re.compile(r"^(?P<proto>[a-z][a-z0-9-]*)/(?P<address>[^?#]+)(?:\?[^#]*)?(?:#.*)?$")
#: Link protocols without authentication or encryption of their own.
PLAIN_PROTOCOLS = frozenset({"tcp", "udp", "ws"})


def _host_of(address: str) -> str:
    if address.startswith("["):
        return address[1:].split("]", 1)[0]
    return address.rsplit(":", 1)[0] if ":" in address else address


def is_loopback_endpoint(endpoint: str) -> bool:
    """Whether ``endpoint`` is on this host only (127.0.0.0/8, ::1, localhost, unix sockets)."""
    match = _ENDPOINT_RE.match(endpoint)
    if match is None:
        return False
    if match["proto"].startswith("unixsock"):
        return True
    host = _host_of(match["address"])
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_endpoint(field: str, endpoint: str, *, insecure: bool) -> None:
    """Raise ``ValueError`` naming ``field`` and the value for a bad or plain remote endpoint.

    Bad: not ``<protocol>/<address>``. Plain remote: tcp/udp/ws to a non-loopback address,
    allowed only when ``insecure``.
    """
    match = _ENDPOINT_RE.match(endpoint) if isinstance(endpoint, str) else None
    if match is None:
        raise ValueError(
            f"{field}: {endpoint!r} is not a Zenoh endpoint "
            "(<protocol>/<address>:<port>, e.g. tls/10.0.0.1:7447)"
        )
    if match["proto"] in PLAIN_PROTOCOLS and not insecure and not is_loopback_endpoint(endpoint):
        raise ValueError(
            f"{field}: {endpoint!r} is plain {match['proto'].upper()} to a non-loopback address "
            "(anyone on the network can read and inject): use tls/ with mTLS "
            "(docs/security.md), or set zenoh.insecure: true for a bench network"
        )


class TlsConfig(BaseModel):
    """Mutual TLS from a fleet CA (see docs/security.md)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    root_ca_certificate_path: Path = Field(description="PEM of the fleet CA certificate.")
    certificate_path: Path = Field(description="PEM of this node's certificate (CN = its id).")
    private_key_path: Path = Field(description="PEM of this node's private key.")
    enable_mtls: bool = Field(
        default=True,
        description="Require and present client certificates (both sides must set it).",
    )
    verify_name_on_connect: bool = Field(
        default=True, description="Check the listener's certificate name against the endpoint host."
    )
    tls_only: bool = Field(
        default=True, description="Refuse every non-TLS link (transport/link/protocols = [tls])."
    )


class UsrPwdConfig(BaseModel):
    """Zenoh user/password authentication (HMAC challenge; combine with TLS in the field)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    @model_validator(mode="after")
    def _one_password(self) -> UsrPwdConfig:
        if self.password is not None and self.password_file_path is not None:
            raise ValueError("give password or password_file_path, not both")
        return self

    def read_password(self) -> str | None:
        """The password (from the file when ``password_file_path`` is set); errors name it."""
        if self.password_file_path is None:
            return None if self.password is None else self.password.get_secret_value()
        try:
            text = self.password_file_path.read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError) as exc:
            raise ZenohConfigError(
                f"usrpwd.password_file_path={str(self.password_file_path)!r}: cannot read: {exc}"
            ) from exc
        if not text:
            raise ZenohConfigError(
                f"usrpwd.password_file_path={str(self.password_file_path)!r} is empty"
            )
        return text

    user: str | None = Field(default=None, description="User name this node presents.")
    password: SecretStr | None = Field(default=None, description="Password this node presents.")
    password_file_path: Path | None = Field(
        default=None,
        description="File holding the password (make-certs writes <id>.password); instead of "
        "password.",
    )
    dictionary_file_path: Path | None = Field(
        default=None, description="File of `user:password` lines this node accepts (listeners)."
    )


class ZenohConfig(BaseModel):
    """How the fleet bus opens its Zenoh session."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    mode: Literal["peer", "client", "router"] = Field(
        default="peer", description="Zenoh mode: peer-to-peer (field default), client of a router."
    )
    insecure: bool = Field(
        default=False,
        description="Allow plain tcp/udp/ws links to non-loopback addresses (bench networks only).",
    )
    listen_endpoints: list[str] = Field(
        default_factory=list, description='Endpoints to listen on, e.g. "tcp/0.0.0.0:7447".'
    )
    connect_endpoints: list[str] = Field(
        default_factory=list, description='Endpoints to connect to, e.g. "tcp/10.0.0.1:7447".'
    )
    multicast_scouting: bool = Field(
        default=False, description="UDP multicast discovery (off: explicit endpoints only)."
    )
    gossip_scouting: bool = Field(default=True, description="Learn peers from connected peers.")
    lease_ms: int = Field(
        default=3000, ge=100, le=600_000, description="Link lease, ms: bounds peer-loss detection."
    )
    connect_timeout_ms: int = Field(
        default=5000, ge=-1, description="Connect timeout per endpoint, ms (-1 = forever)."
    )
    exit_on_failure: bool = Field(
        default=False,
        description="Fail session open when a connect/listen endpoint fails (true in tests).",
    )
    reconnect_period_max_ms: int = Field(
        default=500,
        ge=50,
        le=60_000,
        description="Longest pause between attempts to (re)connect an endpoint, ms (first retry "
        "after min(100, this), doubling; Zenoh's own default grows to 4000). Keeps a drone's "
        "reconnect to a one-shot GCS shorter than the GCS's discovery_s (docs/deployment.md).",
    )
    max_message_size_bytes: int = Field(
        default=1 << 20, ge=1024, description="Largest message accepted, bytes (Zenoh: 1 GiB)."
    )
    config_file: Path | None = Field(
        default=None, description="Zenoh JSON5 config used as the base; set fields apply on top."
    )
    tls: TlsConfig | None = Field(default=None, description="Mutual TLS settings.")
    usrpwd: UsrPwdConfig | None = Field(default=None, description="User/password authentication.")
    acl_file_path: Path | None = Field(
        default=None,
        description="JSON5 access_control section (make-certs writes acl.json5), applied as "
        "access_control.",
    )
    overrides: dict[str, Any] = Field(
        default_factory=dict,
        description='Extra Zenoh keys, path -> JSON value, e.g. {"access_control/enabled": true}.',
    )

    @field_validator("listen_endpoints", "connect_endpoints")
    @classmethod
    def _check_endpoints(cls, endpoints: list[str], info: ValidationInfo) -> list[str]:
        insecure = bool(info.data.get("insecure", False))
        for index, endpoint in enumerate(endpoints):
            try:
                check_endpoint(f"endpoint {index}", endpoint, insecure=insecure)
            except ValueError as exc:
                raise ValueError(str(exc).split(": ", 1)[1]) from None
        return endpoints

    def _settings(self) -> list[tuple[str, str, Any]]:
        """(model field, Zenoh key path, JSON value) for every setting to apply."""
        explicit = self.model_fields_set if self.config_file is not None else None

        def wanted(name: str) -> bool:
            return explicit is None or name in explicit

        out: list[tuple[str, str, Any]] = []
        if wanted("mode"):
            out.append(("mode", "mode", self.mode))
        if wanted("listen_endpoints"):
            out.append(("listen_endpoints", "listen/endpoints", self.listen_endpoints))
        if wanted("connect_endpoints"):
            out.append(("connect_endpoints", "connect/endpoints", self.connect_endpoints))
        if wanted("multicast_scouting"):
            out.append(
                ("multicast_scouting", "scouting/multicast/enabled", self.multicast_scouting)
            )
        if wanted("gossip_scouting"):
            out.append(("gossip_scouting", "scouting/gossip/enabled", self.gossip_scouting))
        if wanted("lease_ms"):
            out.append(("lease_ms", "transport/link/tx/lease", self.lease_ms))
        if wanted("connect_timeout_ms"):
            out.append(("connect_timeout_ms", "connect/timeout_ms", self.connect_timeout_ms))
        if wanted("exit_on_failure"):
            out.append(("exit_on_failure", "connect/exit_on_failure", self.exit_on_failure))
            out.append(("exit_on_failure", "listen/exit_on_failure", self.exit_on_failure))
        if wanted("reconnect_period_max_ms"):
            retry = {
                "period_init_ms": min(100, self.reconnect_period_max_ms),
                "period_max_ms": self.reconnect_period_max_ms,
                "period_increase_factor": 2,
            }
            out.append(("reconnect_period_max_ms", "connect/retry", retry))
        if wanted("max_message_size_bytes"):
            out.append(
                (
                    "max_message_size_bytes",
                    "transport/link/rx/max_message_size",
                    self.max_message_size_bytes,
                )
            )
        if self.tls is not None:
            tls = "transport/link/tls"
            out += [
                ("tls", f"{tls}/root_ca_certificate", str(self.tls.root_ca_certificate_path)),
                ("tls", f"{tls}/listen_certificate", str(self.tls.certificate_path)),
                ("tls", f"{tls}/listen_private_key", str(self.tls.private_key_path)),
                ("tls", f"{tls}/connect_certificate", str(self.tls.certificate_path)),
                ("tls", f"{tls}/connect_private_key", str(self.tls.private_key_path)),
                ("tls", f"{tls}/enable_mtls", self.tls.enable_mtls),
                ("tls", f"{tls}/verify_name_on_connect", self.tls.verify_name_on_connect),
            ]
            if self.tls.tls_only:
                out.append(("tls", "transport/link/protocols", ["tls"]))
        if self.usrpwd is not None:
            auth = "transport/auth/usrpwd"
            if self.usrpwd.user is not None:
                out.append(("usrpwd", f"{auth}/user", self.usrpwd.user))
            password = self.usrpwd.read_password()
            if password is not None:
                out.append(("usrpwd", f"{auth}/password", password))
            if self.usrpwd.dictionary_file_path is not None:
                out.append(
                    ("usrpwd", f"{auth}/dictionary_file", str(self.usrpwd.dictionary_file_path))
                )
        if self.acl_file_path is not None:
            out.append(("acl_file_path", "access_control", self._read_acl()))
        out += [("overrides", path, value) for path, value in self.overrides.items()]
        return out

    def _read_acl(self) -> Any:
        assert self.acl_file_path is not None
        path = self.acl_file_path
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ZenohConfigError(f"acl_file_path={str(path)!r}: cannot read: {exc}") from exc
        body = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("//"))
        try:
            acl = json.loads(body)
        except ValueError as exc:
            raise ZenohConfigError(f"acl_file_path={str(path)!r}: not JSON: {exc}") from exc
        if not isinstance(acl, dict) or acl.get("enabled") is not True:
            raise ZenohConfigError(
                f"acl_file_path={str(path)!r}: expected an access_control object with "
                '"enabled": true'
            )
        return acl

    def to_zenoh_config(self) -> zenoh.Config:
        """Build the ``zenoh.Config``; raise :class:`ZenohConfigError` naming a refused key."""
        import zenoh

        if self.config_file is not None:
            try:
                cfg = zenoh.Config.from_file(str(self.config_file))
            except Exception as exc:
                raise ZenohConfigError(
                    f"config_file={str(self.config_file)!r} could not be loaded: {exc}"
                ) from exc
        else:
            cfg = zenoh.Config()
        for field, path, value in self._settings():
            try:
                cfg.insert_json5(path, json.dumps(value))
            except Exception as exc:
                shown = "***" if "password" in path else json.dumps(value)
                raise ZenohConfigError(
                    f"{field}: Zenoh refused {path}={shown}: {exc}"
                ) from exc
        for path in ("listen/endpoints", "connect/endpoints"):
            for endpoint in _endpoints_of(cfg, path):
                try:
                    check_endpoint(path, endpoint, insecure=self.insecure)
                except ValueError as exc:
                    raise ZenohConfigError(str(exc)) from exc
        return cfg


def _endpoints_of(cfg: zenoh.Config, path: str) -> list[str]:
    """The endpoints at ``path`` of a built config in effect for its mode (list or per mode)."""
    value = json.loads(cfg.get_json(path))
    if isinstance(value, dict):
        mode = json.loads(cfg.get_json("mode")) or "peer"
        value = value.get(mode)
    return list(value or [])


class SigningConfig(BaseModel):
    """How drones verify GCS commands (Ed25519, see docs/security.md)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    gcs_public_key_path: Path | None = Field(
        default=None, description="PEM Ed25519 public key of the GCS (required unless insecure)."
    )
    insecure: bool = Field(
        default=False,
        description="Accept unsigned commands and skip replay checks. Bench tests ONLY.",
    )
    counter_store_path: Path | None = Field(
        default=None,
        description="JSON file holding the replay high-water mark (required unless insecure).",
    )
    clock_skew_tolerance_s: float = Field(
        default=5.0, ge=0.0, le=3600.0, description="Allowed issuer/drone wall-clock skew, s."
    )
    max_command_age_s: float = Field(
        default=30.0, gt=0.0, le=3600.0, description="Oldest command accepted (beyond skew), s."
    )

    @model_validator(mode="after")
    def _check_secure(self) -> SigningConfig:
        if self.insecure:
            _log.warning(
                "SigningConfig.insecure=true: GCS command signatures and replay checks are OFF. "
                "Anyone on the network can command this drone. Bench tests only!"
            )
            return self
        missing = [
            name
            for name in ("gcs_public_key_path", "counter_store_path")
            if getattr(self, name) is None
        ]
        if missing:
            raise ValueError(
                f"{' and '.join(missing)} required when insecure is false (signing is on)"
            )
        return self
