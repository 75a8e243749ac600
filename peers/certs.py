"""Generate a fleet's security material into a folder (``mapof-gcs make-certs`` / ``python -m``).

Writes, for a GCS id and a list of drone ids (see docs/security.md for the procedure)::

    ca.pem, ca.key                 fleet CA (ECDSA P-256, self-signed; keep ca.key offline)
    <id>.pem, <id>.key             one certificate per node, CN = its id, signed by the CA
    gcs-command.key                Ed25519 key that signs GCS commands (GCS only)
    gcs-command.pub.pem            its public key (copy to every drone)
    users.txt                      usrpwd dictionary (`user:password` lines, listeners)
    <id>.password                  each node's own usrpwd password
    acl.json5                      access_control section: each drone publishes only under its
                                   own keys, only the GCS queries commands

Private keys are written with mode 0600. Example::

    python -m peers.certs fleet-secrets --fleet alpha --gcs gcs --drones uav1,uav2 \
        --san 10.0.0.1 --san gcs.local
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import json
import os
import secrets
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from peers import keys
from peers.signing import write_keypair

HELP = "generate a fleet CA, node certificates, command-signing key, usrpwd and ACL files"

_VALIDITY_DAYS = 3650


def _write_private(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    pem = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as out:
        out.write(pem)


def _write_secret_text(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as out:
        out.write(text)


def _san_entries(node_id: str, extra: Sequence[str]) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = [x509.DNSName(node_id), x509.DNSName("localhost"),
                                     x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
    for value in extra:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(value)))
        except ValueError:
            names.append(x509.DNSName(value))
    return names


def make_ca(common_name: str) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A self-signed CA key and certificate."""
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    now = dt.datetime.now(dt.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(days=1))
        .not_valid_after(now + dt.timedelta(days=_VALIDITY_DAYS))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True, content_commitment=False, key_encipherment=False,
                data_encipherment=False, key_agreement=False, key_cert_sign=True,
                crl_sign=True, encipher_only=False, decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return key, cert


def make_node_cert(
    node_id: str,
    ca_key: ec.EllipticCurvePrivateKey,
    ca_cert: x509.Certificate,
    extra_sans: Sequence[str] = (),
) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A node key and certificate (CN = ``node_id``; client and server auth) signed by the CA."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = dt.datetime.now(dt.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, node_id)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(days=1))
        .not_valid_after(now + dt.timedelta(days=_VALIDITY_DAYS))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.SubjectAlternativeName(_san_entries(node_id, extra_sans)),
                       critical=False)
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                   ExtendedKeyUsageOID.CLIENT_AUTH]),
            critical=False,
        )
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
            critical=False,
        )
        .sign(ca_key, hashes.SHA256())
    )
    return key, cert


def _subject_ids(nodes: Sequence[str]) -> list[str]:
    return [f"{kind}_{node}" for node in nodes for kind in ("node", "user")]


def acl_config(fleet: str, gcs_ids: Sequence[str], drone_ids: Sequence[str]) -> dict[str, Any]:
    """The Zenoh ``access_control`` section for a fleet (subjects by certificate CN and user).

    Default deny. Every node may subscribe and watch liveliness in the fleet namespace. A drone
    may publish its own state, hold its own token, serve and answer its own command queryable.
    Only GCS subjects may query command queryables and publish the obstacle map.
    """
    root = f"{keys.ROOT}/{fleet}"
    everyone = [*gcs_ids, *drone_ids]
    rules: list[dict[str, Any]] = [
        {
            "id": "read_fleet",
            "messages": ["declare_subscriber", "declare_liveliness_subscriber",
                         "liveliness_query"],
            "flows": ["ingress", "egress"],
            "permission": "allow",
            "key_exprs": [f"{root}/**"],
        },
        {
            # What this node sends out is already limited by the ingress rules of the receiver;
            # egress is open inside the namespace so replies and samples can leave.
            "id": "egress_fleet",
            "messages": ["put", "delete", "query", "reply", "declare_queryable",
                         "liveliness_token"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": [f"{root}/**"],
        },
        {
            "id": "gcs_commands",
            "messages": ["query", "put"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [keys.all_uav_cmds(fleet), keys.obstacles(fleet)],
        },
    ]
    policies: list[dict[str, Any]] = [
        {"rules": ["read_fleet", "egress_fleet"], "subjects": _subject_ids(everyone)},
        {"rules": ["gcs_commands"], "subjects": _subject_ids(gcs_ids)},
    ]
    for gcs_id in gcs_ids:
        rules.append({
            "id": f"own_{gcs_id}",
            "messages": ["liveliness_token"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [keys.gcs_alive(fleet, gcs_id)],
        })
        policies.append({"rules": [f"own_{gcs_id}"], "subjects": _subject_ids([gcs_id])})
    for drone_id in drone_ids:
        rules.append({
            "id": f"own_{drone_id}",
            "messages": ["put", "delete", "liveliness_token", "declare_queryable", "reply"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [
                keys.uav_state(fleet, drone_id),
                keys.uav_status(fleet, drone_id),
                keys.uav_cmd(fleet, drone_id),
                keys.uav_alive(fleet, drone_id),
            ],
        })
        policies.append({"rules": [f"own_{drone_id}"], "subjects": _subject_ids([drone_id])})
    # Attributes inside one subject are ANDed by Zenoh, so certificate CN and usrpwd user are
    # separate subjects; a policy names both.
    subjects = [
        subject
        for node in everyone
        for subject in (
            {"id": f"node_{node}", "cert_common_names": [node]},
            {"id": f"user_{node}", "usernames": [node]},
        )
    ]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def generate(
    out_dir: Path,
    *,
    fleet: str,
    gcs_id: str,
    drone_ids: Sequence[str],
    extra_sans: Sequence[str] = (),
    overwrite: bool = False,
) -> dict[str, Path]:
    """Write the fleet's material into ``out_dir``; return every path written, by name."""
    keys.validate_id("fleet", fleet)
    keys.validate_id("gcs", gcs_id)
    for drone_id in drone_ids:
        keys.validate_uav_id(drone_id, "drones")
    if len(set(drone_ids)) != len(drone_ids) or gcs_id in drone_ids:
        raise ValueError(f"ids must be unique: gcs={gcs_id!r} drones={list(drone_ids)!r}")
    out_dir.mkdir(parents=True, exist_ok=True)
    if (out_dir / "ca.key").exists() and not overwrite:
        raise ValueError(f"{str(out_dir)!r} already holds a CA (ca.key); pass --overwrite")
    written: dict[str, Path] = {}

    def record(name: str, path: Path) -> Path:
        written[name] = path
        return path

    ca_key, ca_cert = make_ca(f"mapof fleet {fleet} CA")
    _write_private(record("ca_key", out_dir / "ca.key"), ca_key)
    record("ca", out_dir / "ca.pem").write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
    users = []
    for node_id in [gcs_id, *drone_ids]:
        key, cert = make_node_cert(node_id, ca_key, ca_cert, extra_sans)
        _write_private(record(f"{node_id}_key", out_dir / f"{node_id}.key"), key)
        record(f"{node_id}_certificate", out_dir / f"{node_id}.pem").write_bytes(
            cert.public_bytes(serialization.Encoding.PEM)
        )
        password = secrets.token_urlsafe(18)
        _write_secret_text(
            record(f"{node_id}_password", out_dir / f"{node_id}.password"), password + "\n"
        )
        users.append(f"{node_id}:{password}")
    _write_secret_text(record("users", out_dir / "users.txt"), "\n".join(users) + "\n")
    write_keypair(
        record("command_key", out_dir / "gcs-command.key"),
        record("command_public_key", out_dir / "gcs-command.pub.pem"),
    )
    acl = acl_config(fleet, [gcs_id], list(drone_ids))
    record("acl", out_dir / "acl.json5").write_text(json.dumps(acl, indent=2) + "\n")
    return written


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the generator's arguments to ``parser``."""
    parser.add_argument("out_dir", type=Path, help="folder to write into")
    parser.add_argument("--fleet", dest="certs_fleet", default="default", help="fleet namespace")
    parser.add_argument("--gcs", default="gcs", help="GCS id (certificate CN)")
    parser.add_argument("--drones", required=True, help="comma-separated drone ids")
    parser.add_argument("--san", action="append", default=[],
                        help="extra subject alternative name (IP or DNS) on every certificate")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing CA")


def run(args: argparse.Namespace) -> int:
    """Generate the material; print what was written. Returns the exit code."""
    drones = [d for d in args.drones.split(",") if d]
    try:
        paths = generate(args.out_dir, fleet=args.certs_fleet, gcs_id=args.gcs,
                         drone_ids=drones, extra_sans=args.san, overwrite=args.overwrite)
    except ValueError as exc:
        print(f"make-certs: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {len(paths)} files for gcs={args.gcs} drones={','.join(drones)} into "
          f"{args.out_dir}:")
    for name, path in paths.items():
        print(f"  {name:<24}{path}")
    print("keep ca.key offline; copy gcs-command.pub.pem (never gcs-command.key) to the drones")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m peers.certs``."""
    parser = argparse.ArgumentParser(prog="python -m peers.certs", description=HELP)
    configure(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
