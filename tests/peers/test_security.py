"""Transport security on real Zenoh sessions: mTLS, usrpwd, ACL (material from peers.certs)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
import zenoh

from peers import keys
from peers.certs import generate
from peers.config import SigningConfig, TlsConfig, UsrPwdConfig, ZenohConfig
from peers.gcs import CommandOutcome, GcsClient
from peers.session import SessionOpenError, close_session, open_session
from peers.signing import CommandSigner, load_private_key
from peers.testing import free_tcp_port, loopback_zenoh_config, make_state
from peers.wire import CommandVerb
from tests.peers.conftest import FLEET, open_drone, wait_for


@pytest.fixture(scope="module")
def fleet_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fleet")
    generate(out, fleet=FLEET, gcs_id="gcs", drone_ids=["uav1", "uav2"])
    return out


@pytest.fixture(scope="module")
def rogue_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rogue")
    generate(out, fleet=FLEET, gcs_id="gcs", drone_ids=["uav1", "uav2"])
    return out


def _tls(folder: Path, node: str, **kwargs: object) -> TlsConfig:
    return TlsConfig(
        root_ca_certificate_path=folder / "ca.pem",
        certificate_path=folder / f"{node}.pem",
        private_key_path=folder / f"{node}.key",
        **kwargs,  # type: ignore[arg-type]
    )


def _tls_config(
    listen: int | None, connect: list[int], tls: TlsConfig | None, **extra: object
) -> ZenohConfig:
    return loopback_zenoh_config(listen, connect, scheme="tls", tls=tls, **extra)


def _signing(folder: Path, uav_id: str, tmp: Path) -> SigningConfig:
    return SigningConfig(
        gcs_public_key_path=folder / "gcs-command.pub.pem",
        counter_store_path=tmp / f"{uav_id}.hwm.json",
    )


async def _open(config: ZenohConfig) -> zenoh.Session:
    return await open_session(config.to_zenoh_config(), timeout_s=15.0)


def test_generated_material_is_complete_and_private_keys_are_owner_only(fleet_dir: Path) -> None:
    """make-certs writes CA, node certs (CN = id), signing keys, users and ACL; keys are 0600."""
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    for name in ("ca.pem", "gcs.pem", "uav1.pem", "uav2.pem", "gcs-command.pub.pem",
                 "users.txt", "acl.json5"):
        assert (fleet_dir / name).is_file(), name
    cert = x509.load_pem_x509_certificate((fleet_dir / "uav1.pem").read_bytes())
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "uav1"
    for name in ("ca.key", "uav1.key", "gcs-command.key", "users.txt"):
        assert (fleet_dir / name).stat().st_mode & 0o077 == 0, name


def test_generate_refuses_to_overwrite_a_ca(fleet_dir: Path) -> None:
    """Re-running into a folder with a CA is refused unless --overwrite."""
    with pytest.raises(ValueError, match="overwrite"):
        generate(fleet_dir, fleet=FLEET, gcs_id="gcs", drone_ids=["uav1"])


async def test_mtls_accepts_fleet_certificate_and_refuses_others(
    fleet_dir: Path, rogue_dir: Path
) -> None:
    """A fleet certificate connects; a rogue CA, no client certificate and plain TCP do not."""
    port = free_tcp_port()
    listener = await _open(_tls_config(port, [], _tls(fleet_dir, "uav1")))
    try:
        good = await _open(_tls_config(None, [port], _tls(fleet_dir, "gcs")))
        links = list(good.info.links())
        assert [link.auth_identifier for link in links] == ["uav1"]
        await close_session(good, timeout_s=3.0)
        for name, config in [
            ("rogue CA", _tls_config(None, [port], _tls(rogue_dir, "gcs"),
                                     connect_timeout_ms=1000)),
            ("no client cert", _tls_config(None, [port], _tls(fleet_dir, "gcs", enable_mtls=False),
                                           connect_timeout_ms=1000)),
            ("plain tcp", loopback_zenoh_config(None, [port], connect_timeout_ms=1000)),
        ]:
            with pytest.raises(SessionOpenError):
                session = await _open(config)
                await close_session(session, timeout_s=3.0)
                pytest.fail(f"{name} was accepted")
    finally:
        await close_session(listener, timeout_s=3.0)


async def test_usrpwd_refuses_wrong_and_missing_credentials(fleet_dir: Path) -> None:
    """With a users dictionary, the right password connects; a wrong or missing one is refused."""
    port = free_tcp_port()
    users = UsrPwdConfig(dictionary_file_path=fleet_dir / "users.txt")
    listener = await _open(loopback_zenoh_config(port, [], usrpwd=users))
    password = (fleet_dir / "gcs.password").read_text().strip()
    try:
        good = await _open(loopback_zenoh_config(
            None, [port], mode="client",
            usrpwd=UsrPwdConfig(user="gcs", password=password)))  # type: ignore[arg-type]
        assert list(good.info.routers_zid()) or list(good.info.peers_zid())
        await close_session(good, timeout_s=3.0)
        for usrpwd in [UsrPwdConfig(user="gcs", password="wrong"), None]:  # type: ignore[arg-type]
            with pytest.raises(SessionOpenError):
                session = await _open(loopback_zenoh_config(
                    None, [port], mode="client", connect_timeout_ms=1000, usrpwd=usrpwd))
                await close_session(session, timeout_s=3.0)
                pytest.fail(f"credentials {usrpwd!r} were accepted")
    finally:
        await close_session(listener, timeout_s=3.0)


@pytest.mark.parametrize("acl_enabled", [True, False], ids=["acl", "control-without-acl"])
async def test_acl_drops_spoofed_state_and_non_gcs_command_queries(
    fleet_dir: Path, tmp_path: Path, acl_enabled: bool
) -> None:
    """With the generated ACL, uav2 cannot publish as uav3 nor query uav1's commands; GCS can.

    The control run without the ACL shows the same spoof and query do get through otherwise.
    """
    import json

    acl = json.loads((fleet_dir / "acl.json5").read_text())
    acl["enabled"] = acl_enabled
    port = free_tcp_port()
    drone_config = _tls_config(port, [], _tls(fleet_dir, "uav1"),
                               overrides={"access_control": acl})
    async with open_drone("uav1", drone_config, _signing(fleet_dir, "uav1", tmp_path)) as (bus, h):
        uav2 = await _open(_tls_config(None, [port], _tls(fleet_dir, "uav2"),
                                       overrides={"access_control": acl}))
        signer = CommandSigner(load_private_key(fleet_dir / "gcs-command.key"))
        try:
            async with GcsClient(
                _tls_config(None, [port], _tls(fleet_dir, "gcs"),
                            overrides={"access_control": acl}),
                fleet=FLEET, gcs_id="gcs", signer=signer,
            ) as gcs:
                await wait_for(lambda: bus.gcs_present is True, what="gcs token")
                own = make_state(FLEET, "uav2", seq=1)
                spoof = make_state(FLEET, "uav3", seq=1)
                uav2.put(keys.uav_state(FLEET, "uav3"), spoof.model_dump_json().encode())
                uav2.put(keys.uav_state(FLEET, "uav2"), own.model_dump_json().encode())
                await wait_for(lambda: "uav2" in bus.peer_table, what="uav2's own state")
                await asyncio.sleep(0.3)
                assert ("uav3" in bus.peer_table) is not acl_enabled
                assert bus.counters["state_received"] == (1 if acl_enabled else 2)

                command = gcs.build_command(CommandVerb.HOLD, ["uav1"])
                payload = command.model_dump_json().encode()

                def drone_query() -> list[object]:
                    return list(uav2.get(keys.uav_cmd(FLEET, "uav1"), payload=payload,
                                         timeout=1.0))

                replies = await asyncio.to_thread(drone_query)
                if acl_enabled:
                    assert replies == [] and h.received == []
                    (result,) = await gcs.send_command(command)
                    assert result.outcome is CommandOutcome.ACCEPTED
                    assert len(h.received) == 1
                else:
                    assert len(replies) == 1 and len(h.received) == 1
        finally:
            await close_session(uav2, timeout_s=3.0)
