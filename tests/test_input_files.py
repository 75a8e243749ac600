"""Bad files and configs: one clear error each, check-config runs every static check run does."""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import pytest
import yaml

from mapof_service.cli import main
from mapof_service.validation import InputFileError, read_yaml_document, read_yaml_mapping
from peers import certs

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
LAUGHS = "".join(
    [
        "a: &a ['lol','lol','lol','lol','lol','lol','lol','lol','lol']\n",
        *(
            f"{chr(98 + i)}: &{chr(98 + i)} [" + ",".join([f"*{chr(97 + i)}"] * 9) + "]\n"
            for i in range(8)
        ),
    ]
)


@pytest.fixture(scope="module")
def material(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The field1 fleet's material (make-certs), as an installer would put it on a drone."""
    root = tmp_path_factory.mktemp("installed")
    certs.generate(root / "fleet", fleet="field1", gcs_id="gcs", drone_ids=["uav1", "uav2"])
    return root


def _installed(material: Path, name: str, tmp_path: Path) -> Path:
    """A shipped config with its /etc and /var paths pointing at the generated material."""
    text = (CONFIGS / name).read_text()
    text = text.replace("/etc/mapof-service/fleet", str(material / "fleet"))
    text = text.replace("/var/lib/mapof-service", str(tmp_path))
    path = tmp_path / name
    path.write_text(text)
    return path


def _write(tmp_path: Path, data: dict[str, object], name: str = "c.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _sim_config() -> dict[str, object]:
    loaded = read_yaml_mapping(CONFIGS / "sim.yaml")
    return loaded


@pytest.mark.parametrize("name", ["uav1.yaml", "uav2.yaml", "sim.yaml"])
def test_shipped_configs_pass_check_config_without_a_warning(
    name: str, material: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Installed with their material, the shipped configs check clean: no error, no warning."""
    assert main(["check-config", str(_installed(material, name, tmp_path))]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("ok: ") and "largest safe" in captured.out
    assert "warning" not in (captured.out + captured.err).lower()
    assert captured.err == ""


@pytest.mark.parametrize("name", ["uav1.yaml", "uav2.yaml"])
def test_shipped_drone_configs_use_mtls_usrpwd_and_the_acl(name: str) -> None:
    """The field configs use TLS endpoints with mTLS, usrpwd and an ACL file, never plain TCP."""
    from mapof_service.config import load_config

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper-condition note
        config = load_config(CONFIGS / name)
    zenoh = config.zenoh
    assert zenoh.tls is not None and zenoh.tls.enable_mtls and zenoh.tls.tls_only
    assert zenoh.usrpwd is not None and zenoh.usrpwd.password_file_path is not None
    assert zenoh.acl_file_path is not None and not zenoh.insecure
    endpoints = zenoh.listen_endpoints + zenoh.connect_endpoints
    assert endpoints and all(endpoint.startswith("tls/") for endpoint in endpoints)


def test_billion_laughs_is_refused_at_once(tmp_path: Path) -> None:
    """An alias bomb is refused at its first alias, in well under a second, naming the file."""
    path = tmp_path / "laughs.yaml"
    path.write_text(LAUGHS)
    started = time.perf_counter()
    with pytest.raises(InputFileError, match=r"laughs\.yaml: line 2: alias \*a refused"):
        read_yaml_document(path)
    assert time.perf_counter() - started < 1.0  # generous: a refusal, not an expansion


def test_file_size_is_bounded(tmp_path: Path) -> None:
    """A YAML file over the byte limit is refused without being parsed."""
    path = tmp_path / "big.yaml"
    path.write_bytes(b"a: 1\n" + b"#" * (2 << 20))
    with pytest.raises(InputFileError, match="larger than the 1048576 bytes"):
        read_yaml_document(path)


def test_non_utf8_and_duplicate_keys_name_the_file_and_key(tmp_path: Path) -> None:
    """Latin-1 bytes and a repeated key (top level or nested) are errors naming file and key."""
    latin = tmp_path / "latin.yaml"
    latin.write_bytes("uav_id: caf\xe9\n".encode("latin-1"))
    with pytest.raises(InputFileError, match=r"latin\.yaml: not UTF-8 text \(byte 0xe9"):
        read_yaml_document(latin)
    twice = tmp_path / "twice.yaml"
    twice.write_text("control:\n  rate_hz: 20\n  rate_hz: 50\n")
    with pytest.raises(InputFileError, match=r"twice\.yaml: line 3: duplicate key 'rate_hz'"):
        read_yaml_document(twice)


@pytest.mark.parametrize("command", ["check-config", "run"])
@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (LAUGHS.encode(), "alias *a refused"),
        (b"uav_id: caf\xe9\n", "not UTF-8 text"),
        (b"uav_id: a\nuav_id: b\n", "duplicate key 'uav_id'"),
    ],
    ids=["billion-laughs", "latin-1", "duplicate-key"],
)
def test_bad_files_are_one_error_in_check_config_and_run(
    command: str, content: bytes, expected: str, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """check-config and run exit 2 with one line naming the file; no traceback."""
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    argv = ["check-config", str(path)] if command == "check-config" else ["run", "--config",
                                                                           str(path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err and str(path) in err and "Traceback" not in err


def _broken(case: str, tmp_path: Path) -> dict[str, object]:
    data = _sim_config()
    if case == "reserved-id":
        data["uav_id"] = "gcs"
    elif case == "missing-key":
        data["signing"] = {"gcs_public_key_path": str(tmp_path / "nowhere.pem"),
                           "counter_store_path": str(tmp_path / "counters.json")}
    elif case == "malformed-key":
        bad = tmp_path / "bad.pem"
        bad.write_text("-----BEGIN PUBLIC KEY-----\nnot base64\n-----END PUBLIC KEY-----\n")
        data["signing"] = {"gcs_public_key_path": str(bad),
                           "counter_store_path": str(tmp_path / "counters.json")}
    elif case == "bogus-endpoint":
        data["zenoh"] = {"connect_endpoints": ["bogus"]}
    elif case == "plain-tcp":
        data["zenoh"] = {"connect_endpoints": ["tcp/10.0.0.1:7447"]}
    elif case == "goal-in-obstacle":
        data["obstacles"] = [{"x_m": 19.0, "y_m": -1.0, "radius_m": 0.5}]
    return data


@pytest.mark.parametrize("command", ["check-config", "run"])
@pytest.mark.parametrize(
    ("case", "expected"),
    [
        ("reserved-id", "uav_id: Value error, 'gcs' is reserved"),
        ("missing-key", "signing.gcs_public_key_path="),
        ("malformed-key", "signing.gcs_public_key_path="),
        ("bogus-endpoint", "zenoh.connect_endpoints: Value error, 'bogus' is not a Zenoh endpoint"),
        ("plain-tcp", "'tcp/10.0.0.1:7447' is plain TCP to a non-loopback address"),
        ("goal-in-obstacle", "goal: goal (20, -1) m lies inside the security circle of obstacle 0"),
    ],
)
def test_check_config_refuses_what_run_would(
    command: str, case: str, expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each static fault is exit 2 with the key named, in check-config and in run alike."""
    path = _write(tmp_path, _broken(case, tmp_path))
    argv = ["check-config", str(path)] if command == "check-config" else ["run", "--config",
                                                                           str(path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err, err
    assert "Traceback" not in err


def test_plain_tcp_to_another_host_is_allowed_only_with_insecure(tmp_path: Path) -> None:
    """zenoh.insecure: true lets a bench network use plain TCP (check-config passes)."""
    data = _sim_config()
    data["zenoh"] = {"connect_endpoints": ["tcp/10.0.0.1:7447"], "insecure": True}
    assert main(["check-config", str(_write(tmp_path, data))]) == 0


def test_simulate_refuses_an_unbounded_step_count(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """dt_s 1e-9 with t_max_s 1e12 is refused at once, naming the step limit."""
    scenario = read_yaml_mapping(CONFIGS / "scenarios" / "paper_test2.yaml")
    scenario["dynamics"] = {**scenario["dynamics"], "dt_s": 1e-9, "t_max_s": 1e12}
    path = _write(tmp_path, scenario, "huge.yaml")
    started = time.perf_counter()
    assert main(["simulate", str(path)]) == 2
    assert time.perf_counter() - started < 5.0
    err = capsys.readouterr().err
    assert "limit of 2000000 steps" in err and "dynamics" in err


def test_simulate_refuses_a_billion_laughs_scenario(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An alias bomb as a scenario file is one error, not gigabytes."""
    path = tmp_path / "laughs.yaml"
    path.write_text(LAUGHS)
    assert main(["simulate", str(path)]) == 2
    assert "alias *a refused" in capsys.readouterr().err


def test_make_certs_lists_every_file_it_wrote(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """make-certs prints one line per file written, and every file in the folder is listed."""
    from peers.gcs import main as gcs_main

    out_dir = tmp_path / "fleet"
    assert gcs_main(["make-certs", str(out_dir), "--drones", "uav1,uav2"]) == 0
    out = capsys.readouterr().out
    written = sorted(out_dir.iterdir())
    assert len(written) == 15
    for path in written:
        assert str(path) in out, path
    assert f"wrote {len(written)} files" in out


def test_run_with_a_session_that_cannot_open_is_one_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A connect endpoint nobody listens on (exit_on_failure) ends run with exit 2, no traceback."""
    from peers.testing import free_tcp_port

    data = _sim_config()
    data["zenoh"] = {"connect_endpoints": [f"tcp/127.0.0.1:{free_tcp_port()}"],
                     "listen_endpoints": [], "exit_on_failure": True, "connect_timeout_ms": 500}
    data["health_file_path"] = str(tmp_path / "health.json")
    data["recorder"] = {"enabled": False}
    assert main(["run", "--config", str(_write(tmp_path, data))]) == 2
    err = capsys.readouterr().err
    assert "error: zenoh.open failed" in err and "Traceback" not in err
