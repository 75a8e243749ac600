"""One-shot ``mapof-gcs VERB`` against real services in the documented topology.

The GCS listens, the drones connect to it (docs/deployment.md, "Fleet topology"): every one-shot
command opens a fresh listening session, so each service must reconnect to it while it waits
(the services' ``zenoh.reconnect_period_max_ms``, the GCS's ``discovery_s`` / ``expect``).
Two ``mapof-service run`` processes (in-process simulated vehicles, signed commands, real Zenoh
on loopback, free ports) and twenty ``mapof-gcs`` processes in a row.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from peers.signing import write_keypair
from peers.testing import free_tcp_port, loopback_zenoh_config

REPO = Path(__file__).resolve().parents[2]
FLEET = "oneshot"
ORIGIN = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_amsl_m": 488.0}
COMMANDS = 20


def _service_config(folder: Path, uav_id: str, index: int, gcs_port: int) -> Path:
    # The GCS is absent between commands: the services must not fail when it is.
    zenoh = loopback_zenoh_config(free_tcp_port(), [gcs_port], exit_on_failure=False)
    config = {
        "uav_id": uav_id,
        "fleet": FLEET,
        "fcu": {"kind": "simulated", "url": "sim://oneshot", "telemetry_max_age_s": 0.3},
        "simulated": {"start_x_m": 10.0 * index, "start_y_m": 0.0},
        "origin": ORIGIN,
        "goal": {"x_m": 30.0, "y_m": 0.0},
        "mapof": {"k_eta": 1.0, "k_g": 2.0, "k_zeta": 2.0, "r_m": 3.0, "r_d": 6.0,
                  "temp_target_distance_m": 8.0},
        "control": {"max_speed_m_s": 1.4},
        "zenoh": zenoh.model_dump(mode="json"),
        "signing": {"gcs_public_key_path": str(folder / "gcs.pub.pem"),
                    "counter_store_path": str(folder / f"{uav_id}.counter.json")},
        "recorder": {"enabled": False},
        "health_file_path": str(folder / f"{uav_id}.health"),
        "log_level": "INFO",
    }
    path = folder / f"{uav_id}.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def _wait_ready(health: Path, process: subprocess.Popen[bytes], timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert process.poll() is None, f"service exited with {process.returncode}"
        try:
            if json.loads(health.read_text()).get("state") == "ready":
                return
        except (OSError, ValueError):
            pass
        time.sleep(0.1)
    pytest.fail(f"{health.name}: service not ready within {timeout_s} s")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, int]]:
    folder = tmp_path_factory.mktemp("oneshot")
    write_keypair(folder / "gcs.key", folder / "gcs.pub.pem")
    gcs_port = free_tcp_port()
    processes = []
    try:
        for index, uav_id in enumerate(("uav1", "uav2")):
            config = _service_config(folder, uav_id, index, gcs_port)
            log = (folder / f"{uav_id}.log").open("wb")
            processes.append(subprocess.Popen(
                [sys.executable, "-m", "mapof_service", "run", "--config", str(config)],
                cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
            ))
        for uav_id, process in zip(("uav1", "uav2"), processes, strict=True):
            _wait_ready(folder / f"{uav_id}.health", process)
        yield folder, gcs_port
    finally:
        for process in processes:
            process.send_signal(signal.SIGTERM)
        for process in processes:
            try:
                process.wait(20)
            except subprocess.TimeoutExpired:
                process.kill()


def _one_shot(folder: Path, gcs_port: int, *args: str) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "peers.gcs", "--fleet", FLEET, "--gcs-id", "oneshot",
            "--listen", f"tcp/127.0.0.1:{gcs_port}", "--key", str(folder / "gcs.key"),
            "--counter-file", str(folder / "gcs.counter"), *args]
    return subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=60,
                          check=False)


def test_twenty_one_shot_commands_in_a_row_are_all_answered(fleet: tuple[Path, int]) -> None:
    """20 one-shot `mapof-gcs goal` in a row to a listening GCS: both services answer every one."""
    folder, gcs_port = fleet
    answered = []
    for number in range(COMMANDS):
        # Half discover the fleet (discovery_s), half name it (--expect); every one is fresh.
        how = ["--expect", "uav1,uav2"] if number % 2 else []
        done = _one_shot(folder, gcs_port, *how, "goal", "47.39774", "8.5460", "5")
        answered.append(done.returncode == 0 and "goal: 2/2 accepted" in done.stdout)
        assert "no drone found" not in done.stdout, (number, done.stdout, done.stderr)
    assert sum(answered) == COMMANDS, answered


def test_one_shot_status_sees_both_services_on_its_first_run(fleet: tuple[Path, int]) -> None:
    """`mapof-gcs --expect uav1,uav2 status --once` lists both services and exits 0."""
    folder, gcs_port = fleet
    done = _one_shot(folder, gcs_port, "--expect", "uav1,uav2", "status", "--once")
    assert done.returncode == 0, done.stdout + done.stderr
    rows = {line.split()[0] for line in done.stdout.splitlines()[1:] if line.strip()}
    assert rows == {"uav1", "uav2"}, done.stdout


def test_an_expected_drone_that_is_absent_is_reported_missing(fleet: tuple[Path, int]) -> None:
    """An expected drone that never appears is waited for (bounded) and reported as no answer."""
    folder, gcs_port = fleet
    done = _one_shot(folder, gcs_port, "--expect", "uav1,uav2,uav9", "--expect-timeout-s", "1",
                     "goal", "47.39774", "8.5460", "5")
    assert done.returncode == 1, done.stdout + done.stderr
    assert "uav9        no_answer" in done.stdout
    assert "uav1        accepted" in done.stdout and "uav2        accepted" in done.stdout


def test_the_documented_gcs_config_file_is_valid() -> None:
    """configs/gcs.yaml (TLS, usrpwd, expect) validates as GcsSettings and builds a Zenoh config."""
    from peers.gcs import GcsSettings

    settings = GcsSettings.model_validate(yaml.safe_load((REPO / "configs/gcs.yaml").read_text()))
    assert settings.expect == ["uav1", "uav2"] and settings.zenoh.tls is not None
    cfg = settings.zenoh.to_zenoh_config()
    assert json.loads(cfg.get_json("transport/link/protocols")) == ["tls"]
    assert json.loads(cfg.get_json("transport/auth/usrpwd/user")) == "gcs"
    assert json.loads(cfg.get_json("connect/retry"))["period_max_ms"] == 500


def test_one_shot_mission_from_a_qgc_plan_is_accepted_by_both(fleet: tuple[Path, int]) -> None:
    """`mapof-gcs mission good_v2.plan` (QGC v2, fences): both services accept its 3 waypoints."""
    folder, gcs_port = fleet
    plan = REPO / "tests" / "data" / "qgc" / "good_v2.plan"
    done = _one_shot(folder, gcs_port, "--expect", "uav1,uav2", "mission", str(plan))
    assert done.returncode == 0, done.stdout + done.stderr
    assert "mission: 2/2 accepted" in done.stdout
