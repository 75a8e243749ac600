"""Router/client topology, a drone in a second OS process, and the mapof-gcs command line."""

from __future__ import annotations

import asyncio
import multiprocessing
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from peers.config import SigningConfig, ZenohConfig
from peers.gcs import CommandOutcome, GcsClient
from peers.session import close_session, open_session
from peers.testing import free_tcp_port, loopback_zenoh_config, make_state, run_test_drone_process
from peers.wire import CommandVerb, MissionState
from tests.peers.conftest import FLEET, Keys, open_drone, wait_for

REPO = Path(__file__).resolve().parents[2]


async def test_clients_through_a_router_exchange_states_and_commands(
    gcs_keys: Keys, port: int
) -> None:
    """Drones and GCS in client mode reach each other only through a Zenoh router."""
    router = await open_session(
        loopback_zenoh_config(port, [], mode="router").to_zenoh_config(), timeout_s=10.0)
    try:
        def client() -> ZenohConfig:
            return loopback_zenoh_config(None, [port], mode="client")

        async with (
            open_drone("uav1", client(), gcs_keys.signing("uav1")) as (b1, h1),
            open_drone("uav2", client(), gcs_keys.signing("uav2")) as (b2, _),
            GcsClient(client(), fleet=FLEET, gcs_id="g", signer=gcs_keys.signer()) as gcs,
        ):
            assert list(b1.session.info.routers_zid())
            await wait_for(lambda: gcs.alive_uavs == {"uav1", "uav2"}, what="liveliness")
            b1.publish_state(make_state(FLEET, "uav1"))
            await wait_for(lambda: "uav1" in b2.peer_table, what="state via router")
            results = await gcs.send(CommandVerb.HOLD, "all")
            assert [r.outcome for r in results] == [CommandOutcome.ACCEPTED] * 2
            assert len(h1.received) == 1
    finally:
        await close_session(router, timeout_s=3.0)


def _child_settings(keys: Keys, uav_id: str, connect: int) -> dict[str, object]:
    return {
        "fleet": FLEET,
        "uav_id": uav_id,
        "zenoh": loopback_zenoh_config(None, [connect]).model_dump(mode="json"),
        "signing": keys.signing(uav_id).model_dump(mode="json"),
    }


async def test_drone_in_a_spawned_process_publishes_and_obeys(gcs_keys: Keys, port: int) -> None:
    """A drone in another OS process (spawn) streams state and acks a signed command, then exits."""
    context = multiprocessing.get_context("spawn")
    async with GcsClient(loopback_zenoh_config(port, []), fleet=FLEET, gcs_id="g",
                         signer=gcs_keys.signer()) as gcs:
        child = context.Process(
            target=run_test_drone_process, args=(_child_settings(gcs_keys, "uav5", port),))
        child.start()
        try:
            await wait_for(lambda: "uav5" in gcs.peer_table, timeout_s=20.0, what="child state")
            (start,) = await gcs.send(CommandVerb.START, ["uav5"])
            assert start.outcome is CommandOutcome.ACCEPTED
            await wait_for(
                lambda: any(s.state is MissionState.TAKEOFF for s in
                            [e.state for e in gcs.entries()]),
                what="child publishing takeoff")
            (abort,) = await gcs.send(CommandVerb.ABORT, ["uav5"])
            assert abort.accepted
            await asyncio.to_thread(child.join, 15.0)
            assert child.exitcode == 0
            await wait_for(lambda: "uav5" not in gcs.alive_uavs, what="child token gone")
        finally:
            if child.is_alive():
                child.kill()
                child.join(5.0)


async def test_sigterm_closes_a_drone_process_cleanly(gcs_keys: Keys, port: int) -> None:
    """SIGTERM to a drone process closes its session and the process exits 0 (no hang)."""
    context = multiprocessing.get_context("spawn")
    async with GcsClient(loopback_zenoh_config(port, []), fleet=FLEET, gcs_id="g",
                         signer=None) as gcs:
        child = context.Process(
            target=run_test_drone_process, args=(_child_settings(gcs_keys, "uav6", port),))
        child.start()
        try:
            await wait_for(lambda: "uav6" in gcs.alive_uavs, timeout_s=20.0, what="child alive")
            assert child.pid is not None
            child.terminate()  # SIGTERM
            await asyncio.to_thread(child.join, 10.0)
            assert child.exitcode == 0
            await wait_for(lambda: "uav6" not in gcs.alive_uavs, what="token deleted")
        finally:
            if child.is_alive():
                child.kill()
                child.join(5.0)


def _spawn_test_drone(
    uav_id: str, listen: int, connect: list[int], keys: Keys
) -> subprocess.Popen[str]:
    argv = [sys.executable, "-m", "peers.testing", "drone", "--fleet", FLEET, "--uav-id", uav_id,
            "--listen", f"tcp/127.0.0.1:{listen}",
            "--public-key", str(keys.public_path),
            "--counter-store", str(keys.counter_dir / f"{uav_id}.hwm.json")]
    for port in connect:
        argv += ["--connect", f"tcp/127.0.0.1:{port}"]
    log = (keys.counter_dir / f"{uav_id}.log").open("w")
    return subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=log, text=True)


def _gcs(keys: Keys | None, ports: list[int], *args: str) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "peers.gcs", "--fleet", FLEET, "--gcs-id", "cli"]
    if keys is not None:
        argv += ["--key", str(keys.private_path),
                 "--counter-file", str(keys.counter_dir / "cli.ctr")]
    for port in ports:
        argv += ["--connect", f"tcp/127.0.0.1:{port}"]
    return subprocess.run([*argv, *args], cwd=REPO, capture_output=True, text=True, timeout=60,
                          check=False)


@pytest.fixture
def two_drones(gcs_keys: Keys) -> object:
    p1, p2 = free_tcp_port(), free_tcp_port()
    first = _spawn_test_drone("uav1", p1, [], gcs_keys)
    time.sleep(0.5)
    second = _spawn_test_drone("uav2", p2, [p1], gcs_keys)
    assert first.stdout is not None and second.stdout is not None
    for proc in (first, second):
        line = proc.stdout.readline() if proc.stdout else ""
        assert "running" in line, line
    yield [p1, p2]
    for proc in (first, second):
        proc.send_signal(signal.SIGTERM)
    for proc in (first, second):
        assert proc.wait(15) == 0


def test_gcs_start_prints_both_acks_and_exits_zero(gcs_keys: Keys, two_drones: list[int]) -> None:
    """`mapof-gcs start` against two running drones prints both acks and exits 0."""
    done = _gcs(gcs_keys, two_drones, "--targets", "uav1,uav2", "start")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "uav1        accepted [takeoff]" in done.stdout
    assert "uav2        accepted [takeoff]" in done.stdout
    assert "start: 2/2 accepted" in done.stdout


def test_gcs_exit_code_is_nonzero_when_a_target_does_not_answer(
    gcs_keys: Keys, two_drones: list[int]
) -> None:
    """A target that does not answer is listed and makes the exit code non-zero."""
    done = _gcs(gcs_keys, two_drones, "--targets", "uav1,uav9", "--timeout-s", "1", "hold")
    assert done.returncode == 1
    assert "uav9        no_answer" in done.stdout and "uav1        accepted" in done.stdout


def test_gcs_refused_command_shows_reason(gcs_keys: Keys, two_drones: list[int],
                                          tmp_path: Path) -> None:
    """Commands signed with the wrong key are listed as refused with the reason, exit 1."""
    from peers.signing import write_keypair

    write_keypair(tmp_path / "rogue.key", tmp_path / "rogue.pub")
    rogue = Keys(tmp_path / "rogue.key", tmp_path / "rogue.pub", tmp_path)
    done = _gcs(rogue, two_drones, "land")
    assert done.returncode == 1
    assert "refused [ready]: bad_signature" in done.stdout


def test_gcs_obstacles_goal_and_status(gcs_keys: Keys, two_drones: list[int],
                                       tmp_path: Path) -> None:
    """Obstacles from a YAML file and a goal are accepted; status --once lists both drones."""
    obstacles = tmp_path / "obstacles.yaml"
    obstacles.write_text("- {lat_deg: 47.0, lon_deg: 8.0, radius_m: 4.0}\n")
    done = _gcs(gcs_keys, two_drones, "obstacles", str(obstacles))
    assert done.returncode == 0, done.stdout + done.stderr
    done = _gcs(gcs_keys, two_drones, "goal", "47.1", "8.1", "12")
    assert done.returncode == 0, done.stdout + done.stderr
    done = _gcs(None, two_drones, "status", "--once")  # status needs no signing key
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("id") and "nearest_m" in lines[0]
    assert {line.split()[0] for line in lines[1:]} == {"uav1", "uav2"}


def test_gcs_bad_obstacle_file_names_the_item(gcs_keys: Keys, tmp_path: Path) -> None:
    """An obstacle file with a bad entry is an error naming the file and item (exit 2)."""
    obstacles = tmp_path / "bad.yaml"
    obstacles.write_text("- {lat_deg: 95.0, lon_deg: 8.0, radius_m: 4.0}\n")
    done = _gcs(gcs_keys, [free_tcp_port()], "obstacles", str(obstacles))
    assert done.returncode == 2
    assert "bad.yaml" in done.stderr and "item 0" in done.stderr and "lat_deg" in done.stderr


def test_gcs_unreachable_endpoint_is_an_error(gcs_keys: Keys) -> None:
    """A GCS that cannot connect exits 2 with an error instead of reporting an empty fleet."""
    done = _gcs(gcs_keys, [free_tcp_port()], "hold")
    assert done.returncode == 2 and "error" in done.stderr


def test_make_certs_cli(tmp_path: Path) -> None:
    """`mapof-gcs make-certs DIR --gcs gcs --drones uav1,uav2` writes the fleet material."""
    done = subprocess.run(
        [sys.executable, "-m", "peers.gcs", "make-certs", str(tmp_path / "m"), "--gcs", "gcs",
         "--drones", "uav1,uav2"], cwd=REPO, capture_output=True, text=True, timeout=60,
                          check=False)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "m" / "uav2.pem").is_file()
    assert (tmp_path / "m" / "gcs-command.pub.pem").is_file()


def test_insecure_signing_config_round_trips_to_child() -> None:
    """Signing settings survive the model_dump/validate trip used to configure child processes."""
    signing = SigningConfig(insecure=True)
    assert SigningConfig.model_validate(signing.model_dump(mode="json")) == signing
