"""The example Zenoh configs in configs/zenoh parse with Zenoh and match the generator."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import zenoh

from peers.certs import acl_config
from peers.config import ZenohConfig, ZenohConfigError

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "zenoh"
SESSION_CONFIGS = sorted(p for p in CONFIGS.glob("*.json5") if not p.name.startswith("acl"))


@pytest.mark.parametrize("path", SESSION_CONFIGS, ids=lambda p: p.name)
def test_example_session_config_parses_and_accepts_overrides(path: Path) -> None:
    """Each example is valid Zenoh JSON5 and can be the base of a ZenohConfig with overrides.

    The plain (tcp) examples to other hosts need ``insecure`` and are refused without it.
    """
    zenoh.Config.from_file(str(path))
    plain = "secure" not in path.name
    if plain:
        with pytest.raises(ZenohConfigError, match="plain TCP to a non-loopback address"):
            ZenohConfig(config_file=path).to_zenoh_config()
    cfg = ZenohConfig(config_file=path, lease_ms=1234, insecure=plain).to_zenoh_config()
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == 1234
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False


def test_acl_example_is_what_the_generator_writes() -> None:
    """The ACL example equals acl_config for its fleet and ids, and Zenoh accepts it."""
    text = (CONFIGS / "acl-example.json5").read_text()
    body = re.sub(r"^//.*$", "", text, flags=re.M)
    assert json.loads(body) == acl_config("alpha", ["gcs"], ["uav1", "uav2"])
    zenoh.Config().insert_json5("access_control", body)


@pytest.mark.parametrize("name", ["drone-secure.json5", "gcs-secure.json5"])
def test_secure_examples_use_mtls_usrpwd_and_the_fleet_acl(name: str) -> None:
    """The secure examples refuse plain links, use mTLS and usrpwd, and carry the generated ACL."""
    cfg = zenoh.Config.from_file(str(CONFIGS / name))
    assert json.loads(cfg.get_json("transport/link/protocols")) == ["tls"]
    assert json.loads(cfg.get_json("transport/link/tls/enable_mtls")) is True
    assert json.loads(cfg.get_json("transport/auth/usrpwd/user"))
    acl, expected = json.loads(cfg.get_json("access_control")), acl_config(
        "alpha", ["gcs"], ["uav1", "uav2"])
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    for part in ("rules", "subjects"):
        assert [item["id"] for item in acl[part]] == [item["id"] for item in expected[part]]
