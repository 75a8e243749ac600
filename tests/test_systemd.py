"""sd_notify client against a fake NOTIFY_SOCKET (a Unix datagram socket bound by the test)."""

from __future__ import annotations

import logging
import os
import re
import shlex
import shutil
import socket
import subprocess
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from mapof_service.mission.systemd import SystemdNotifier


@pytest.fixture
def manager_socket(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    """A bound datagram socket standing in for systemd's notification socket."""
    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(2.0)
    try:
        yield sock, str(path)
    finally:
        sock.close()


def _receive(sock: socket.socket) -> str:
    return sock.recv(4096).decode()


def test_ready_watchdog_status_stopping_reach_the_manager(
    manager_socket: tuple[socket.socket, str],
) -> None:
    """READY=1, WATCHDOG=1, STATUS=… and STOPPING=1 arrive as one datagram each, in order."""
    sock, path = manager_socket
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "5000000"})
    assert notifier.enabled
    assert notifier.ready()
    assert notifier.watchdog()
    assert notifier.status("flying: 12.5 m to goal")
    assert notifier.stopping()
    assert [_receive(sock) for _ in range(4)] == [
        "READY=1",
        "WATCHDOG=1",
        "STATUS=flying: 12.5 m to goal",
        "STOPPING=1",
    ]
    assert notifier.sent_count == 4
    assert notifier.send_failure_count == 0
    notifier.close()


def test_abstract_namespace_socket_is_supported() -> None:
    """A NOTIFY_SOCKET starting with '@' addresses the Linux abstract namespace."""
    name = f"mapof-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    sock.settimeout(2.0)
    try:
        notifier = SystemdNotifier({"NOTIFY_SOCKET": "@" + name})
        assert notifier.ready()
        assert _receive(sock) == "READY=1"
    finally:
        sock.close()


def test_watchdog_interval_is_half_of_watchdog_usec(
    manager_socket: tuple[socket.socket, str],
) -> None:
    """WATCHDOG_USEC=5 s gives the recommended 2.5 s ping interval."""
    _, path = manager_socket
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "5000000"})
    assert notifier.watchdog_interval_s == pytest.approx(2.5)


def test_watchdog_of_another_pid_is_not_ours(manager_socket: tuple[socket.socket, str]) -> None:
    """WATCHDOG_PID naming another process (inherited env) disables watchdog pings."""
    sock, path = manager_socket
    notifier = SystemdNotifier(
        {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "5000000", "WATCHDOG_PID": str(os.getpid() + 1)}
    )
    assert notifier.watchdog_interval_s is None
    assert not notifier.watchdog()
    own = SystemdNotifier(
        {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "5000000", "WATCHDOG_PID": str(os.getpid())}
    )
    assert own.watchdog_interval_s == pytest.approx(2.5)
    assert own.watchdog()
    assert _receive(sock) == "WATCHDOG=1"


def test_no_watchdog_configured_sends_no_ping(manager_socket: tuple[socket.socket, str]) -> None:
    """Without WATCHDOG_USEC the interval is None and watchdog() sends nothing."""
    sock, path = manager_socket
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path})
    assert notifier.watchdog_interval_s is None
    assert not notifier.watchdog()
    assert not notifier.watchdog_if_due(now_s=100.0)
    assert notifier.ready()
    assert _receive(sock) == "READY=1"  # the first datagram is READY: no ping went before it


def test_without_notify_socket_everything_is_a_no_op(monkeypatch: pytest.MonkeyPatch) -> None:
    """Not under systemd (NOTIFY_SOCKET unset): calls return False and open no socket."""
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    monkeypatch.setenv("WATCHDOG_USEC", "5000000")
    notifier = SystemdNotifier()
    assert not notifier.enabled
    assert notifier.watchdog_interval_s is None
    assert not notifier.ready()
    assert not notifier.watchdog()
    assert not notifier.status("x")
    assert not notifier.stopping()
    assert notifier.sent_count == 0
    assert notifier._sock is None


def test_reads_os_environ_by_default(
    manager_socket: tuple[socket.socket, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """SystemdNotifier() takes NOTIFY_SOCKET and WATCHDOG_USEC from the process environment."""
    sock, path = manager_socket
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    notifier = SystemdNotifier()
    assert notifier.watchdog_interval_s == pytest.approx(1.0)
    assert notifier.ready()
    assert _receive(sock) == "READY=1"


def test_watchdog_if_due_paces_pings(manager_socket: tuple[socket.socket, str]) -> None:
    """watchdog_if_due() pings on the first call, then only once the interval has passed."""
    sock, path = manager_socket
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"})
    sent = [notifier.watchdog_if_due(now_s=t) for t in (10.0, 10.5, 10.99, 11.0, 11.5, 12.2)]
    assert sent == [True, False, False, True, False, True]
    assert [_receive(sock) for _ in range(3)] == ["WATCHDOG=1"] * 3


def test_status_text_is_kept_on_one_line(manager_socket: tuple[socket.socket, str]) -> None:
    """A multi-line status is joined into one line (a newline would start a new field)."""
    sock, path = manager_socket
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path})
    notifier.status("holding\nREADY=1")
    assert _receive(sock) == "STATUS=holding READY=1"


def test_extend_timeout_sends_microseconds(manager_socket: tuple[socket.socket, str]) -> None:
    """extend_timeout(30) asks for 30 000 000 µs more start-up time."""
    sock, path = manager_socket
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path})
    assert notifier.extend_timeout(30.0)
    assert _receive(sock) == "EXTEND_TIMEOUT_USEC=30000000"
    with pytest.raises(ValueError, match="duration_s"):
        notifier.extend_timeout(0)


def test_malformed_field_is_refused(manager_socket: tuple[socket.socket, str]) -> None:
    """notify() refuses a field without '=' or with a newline, naming it."""
    _, path = manager_socket
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path})
    with pytest.raises(ValueError, match="'READY'"):
        notifier.notify("READY")
    with pytest.raises(ValueError, match="one KEY=VALUE line"):
        notifier.notify("A=1\nB=2")


def test_unreachable_manager_is_counted_and_logged_not_raised(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A send to a missing socket returns False, bumps the failure counter and logs a warning."""
    notifier = SystemdNotifier({"NOTIFY_SOCKET": str(tmp_path / "gone.sock")})
    with caplog.at_level(logging.WARNING, logger="mapof_service.mission.systemd"):
        assert not notifier.ready()
        assert not notifier.status("still running")
    assert notifier.send_failure_count == 2
    assert notifier.sent_count == 0
    assert "gone.sock" in caplog.text
    assert len(caplog.records) == 1  # logging is rate-limited; the counter has every failure


@pytest.mark.parametrize(
    ("environ", "named"),
    [
        ({"NOTIFY_SOCKET": "relative/notify"}, "NOTIFY_SOCKET='relative/notify'"),
        ({"NOTIFY_SOCKET": "vsock:2:1234"}, "NOTIFY_SOCKET='vsock:2:1234'"),
        ({"NOTIFY_SOCKET": "/run/x", "WATCHDOG_USEC": "soon"}, "WATCHDOG_USEC='soon'"),
        ({"NOTIFY_SOCKET": "/run/x", "WATCHDOG_USEC": "0"}, "WATCHDOG_USEC='0'"),
        (
            {"NOTIFY_SOCKET": "/run/x", "WATCHDOG_USEC": "5000000", "WATCHDOG_PID": "me"},
            "WATCHDOG_PID='me'",
        ),
    ],
)
def test_malformed_environment_is_a_clear_error(environ: dict[str, str], named: str) -> None:
    """A malformed NOTIFY_SOCKET/WATCHDOG_USEC/WATCHDOG_PID raises ValueError naming it."""
    with pytest.raises(ValueError, match=named.replace("(", r"\(")):
        SystemdNotifier(environ)


# --- the unit file -------------------------------------------------------------------------

UNIT_FILE = Path(__file__).resolve().parents[1] / "configs" / "systemd" / "mapof-service.service"
EXEC_START = "/opt/mapof-service/venv/bin/mapof-service run --config /etc/mapof-service/uav.yaml"


def _unit_entries() -> dict[str, list[tuple[str, str]]]:
    """Section → [(key, value)] of the unit file, in order (keys may repeat)."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current: list[tuple[str, str]] | None = None
    for raw in UNIT_FILE.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            current = sections.setdefault(line.strip("[]"), [])
            continue
        assert current is not None, f"entry outside a section: {line!r}"
        key, _, value = line.partition("=")
        current.append((key.strip(), value.strip()))
    return sections


def _values(section: str, key: str) -> list[str]:
    return [v for k, v in _unit_entries()[section] if k == key]


def test_unit_is_a_notify_service_with_watchdog_and_restart() -> None:
    """Type=notify, a WatchdogSec, Restart=on-failure and the documented ExecStart."""
    assert _values("Service", "Type") == ["notify"]
    assert _values("Service", "NotifyAccess") == ["main"]
    assert _values("Service", "Restart") == ["on-failure"]
    (watchdog,) = _values("Service", "WatchdogSec")
    assert watchdog.endswith("s")
    assert 1.0 <= float(watchdog[:-1]) <= 30.0
    assert _values("Service", "ExecStart") == [EXEC_START]
    assert _values("Install", "WantedBy") == ["multi-user.target"]


def test_unit_runs_as_dedicated_user_with_serial_access() -> None:
    """User mapof in group dialout; the sandbox keeps the UART and USB-serial devices."""
    assert _values("Service", "User") == ["mapof"]
    assert "dialout" in " ".join(_values("Service", "SupplementaryGroups")).split()
    assert _values("Service", "PrivateDevices") in ([], ["no"])
    allowed = _values("Service", "DeviceAllow")
    for device in ("char-ttyAMA rw", "char-ttyUSB rw", "char-ttyACM rw"):
        assert device in allowed
    assert _values("Service", "EnvironmentFile") == ["-/etc/mapof-service/mapof-service.env"]


def test_unit_health_file_lives_in_its_runtime_directory() -> None:
    """MAPOF_HEALTH_FILE points into the unit's RuntimeDirectory (a tmpfs the service may write)."""
    (runtime_dir,) = _values("Service", "RuntimeDirectory")
    health = [v for v in _values("Service", "Environment") if v.startswith("MAPOF_HEALTH_FILE=")]
    assert health == [f"MAPOF_HEALTH_FILE=/run/{runtime_dir}/health.json"]


def _verifiable_copy(tmp_path: Path) -> Path:
    """The unit with ExecStart pointed at a stub, so systemd-analyze can check the rest."""
    stub = tmp_path / "mapof-service"
    stub.write_text("#!/bin/sh\n")
    stub.chmod(0o755)
    unit = tmp_path / "mapof-service.service"
    unit.write_text(
        UNIT_FILE.read_text().replace("/opt/mapof-service/venv/bin/mapof-service", str(stub))
    )
    return unit


def _systemd_analyze() -> str:
    path = shutil.which("systemd-analyze")
    if path is None:
        pytest.skip("systemd-analyze is not installed on this machine")
    return path


def test_systemd_analyze_verify_accepts_the_unit(tmp_path: Path) -> None:
    """systemd-analyze verify reports no error and no unknown or ignored key."""
    result = subprocess.run(
        [_systemd_analyze(), "verify", "--man=no", str(_verifiable_copy(tmp_path))],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "ignoring" not in output.lower(), output
    assert "unknown" not in output.lower(), output


def test_systemd_analyze_security_exposure_is_low(tmp_path: Path) -> None:
    """The sandbox keeps systemd's exposure score at 'OK' level (≤ 2.5 of 10)."""
    result = subprocess.run(
        [_systemd_analyze(), "security", "--offline=yes", str(_verifiable_copy(tmp_path))],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    output = result.stdout + result.stderr
    match = re.search(r"Overall exposure level for \S+: ([0-9.]+)", output)
    assert match is not None, output
    print(f"systemd exposure level: {match.group(1)}")
    assert float(match.group(1)) <= 2.5, output


def test_unit_exec_start_parses_with_the_cli() -> None:
    """The unit's ExecStart arguments are a valid `mapof-service` command line."""
    from mapof_service import cli

    program, *argv = shlex.split(EXEC_START)
    assert program.endswith("/mapof-service")
    args = cli.build_parser().parse_args(argv)
    assert args.command == "run"
