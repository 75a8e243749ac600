"""The health file (written by the loop) and its check (``mapof-service health``)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from mapof_service import cli
from mapof_service.commands import health as health_command
from mapof_service.mission.health import (
    HealthFile,
    HealthRecord,
    check_health,
    default_health_path,
)

REPO_ROOT = Path(__file__).resolve().parents[1]


def _write_record(path: Path, **overrides: object) -> None:
    fields: dict[str, object] = {
        "pid": os.getpid(),
        "monotonic_s": time.monotonic(),
        "wall_time_unix_s": time.time(),
        "state": "flying",
        "tick": 7,
    }
    fields.update(overrides)
    path.write_text(json.dumps(fields))


def _run_command(*argv: str) -> int:
    parser = argparse.ArgumentParser()
    health_command.configure(parser)
    return health_command.run(parser.parse_args(list(argv)))


def test_update_writes_a_record_that_passes_the_check(tmp_path: Path) -> None:
    """update() writes pid, monotonic stamp, state and tick; check_health accepts it."""
    path = tmp_path / "run" / "health.json"  # the parent is created
    health = HealthFile(path)
    assert health.update("flying", 42)
    record = HealthRecord.model_validate_json(path.read_bytes())
    assert record.pid == os.getpid()
    assert record.state == "flying"
    assert record.tick == 42
    assert 0.0 <= time.monotonic() - record.monotonic_s < 60.0
    ok, message = check_health(path, max_age_s=5.0)
    assert ok, message
    assert "state flying" in message
    assert "tick 42" in message


def test_write_is_atomic_and_leaves_no_temporary_files(tmp_path: Path) -> None:
    """Each write goes through a temporary file renamed over the target: none is left behind."""
    path = tmp_path / "health.json"
    health = HealthFile(path, min_interval_s=0.0)
    for tick in range(50):
        assert health.update("flying", tick)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["health.json"]
    assert HealthRecord.model_validate_json(path.read_bytes()).tick == 49
    assert health.write_count == 50
    assert path.stat().st_mode & 0o777 == 0o644


def test_updates_are_rate_limited_except_state_changes(tmp_path: Path) -> None:
    """Within min_interval_s only a state change rewrites the file."""
    path = tmp_path / "health.json"
    health = HealthFile(path, min_interval_s=3600.0)
    assert health.update("waiting", 1)
    assert not health.update("waiting", 2)
    assert HealthRecord.model_validate_json(path.read_bytes()).tick == 1
    assert health.update("flying", 3)
    assert HealthRecord.model_validate_json(path.read_bytes()).state == "flying"
    assert health.write_count == 2


def test_mark_stopped_fails_the_check(tmp_path: Path) -> None:
    """After mark_stopped() the check reports the service stopped, even though the pid lives."""
    path = tmp_path / "health.json"
    health = HealthFile(path, min_interval_s=3600.0)
    health.update("flying", 5)
    assert health.mark_stopped(6)
    ok, message = check_health(path)
    assert not ok
    assert "stopped" in message


def test_stale_stamp_fails_the_check(tmp_path: Path) -> None:
    """A record older than max_age_s means the loop stalled."""
    path = tmp_path / "health.json"
    _write_record(path, monotonic_s=time.monotonic() - 30.0)
    ok, message = check_health(path, max_age_s=5.0)
    assert not ok
    assert "stalled" in message
    assert check_health(path, max_age_s=60.0)[0]


def test_stamp_from_the_future_fails_the_check(tmp_path: Path) -> None:
    """A stamp ahead of the monotonic clock (written before a reboot) is rejected."""
    path = tmp_path / "health.json"
    _write_record(path, monotonic_s=time.monotonic() + 3600.0)
    ok, message = check_health(path)
    assert not ok
    assert "another boot" in message


def test_dead_writer_fails_the_check(tmp_path: Path) -> None:
    """A fresh record whose writer process has exited is rejected."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait(timeout=30)
    path = tmp_path / "health.json"
    _write_record(path, pid=child.pid)
    ok, message = check_health(path)
    assert not ok
    assert "gone" in message


def test_missing_file_fails_the_check(tmp_path: Path) -> None:
    """No health file means no running service."""
    ok, message = check_health(tmp_path / "absent.json")
    assert not ok
    assert "no health file" in message


@pytest.mark.parametrize(
    ("content", "named"),
    [
        ("not json", "invalid health record"),
        ('{"pid": 1, "monotonic_s": 1.0, "wall_time_unix_s": 1.0, "state": "x"}', "tick"),
        (
            '{"pid": -4, "monotonic_s": 1.0, "wall_time_unix_s": 1.0, "state": "x", "tick": 1}',
            "pid",
        ),
    ],
)
def test_invalid_record_fails_the_check_naming_the_field(
    tmp_path: Path, content: str, named: str
) -> None:
    """A corrupt or incomplete record fails with a message naming the bad field."""
    path = tmp_path / "health.json"
    path.write_text(content)
    ok, message = check_health(path)
    assert not ok
    assert named in message


def test_bad_max_age_is_refused(tmp_path: Path) -> None:
    """check_health refuses a non-positive max_age_s, naming it."""
    with pytest.raises(ValueError, match="max_age_s"):
        check_health(tmp_path / "h.json", max_age_s=0.0)


def test_write_failure_is_counted_and_logged_not_raised(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """An unwritable location never raises into the loop: update() returns False and counts it."""
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    health = HealthFile(blocker / "health.json", min_interval_s=0.0)
    with caplog.at_level(logging.WARNING, logger="mapof_service.mission.health"):
        assert not health.update("flying", 1)
        assert not health.update("flying", 2)
    assert health.write_failure_count == 2
    assert health.write_count == 0
    assert "not-a-dir" in caplog.text
    assert len(caplog.records) == 1  # logging is rate-limited; the counter has every failure


def test_failed_write_is_retried_at_the_normal_rate(tmp_path: Path) -> None:
    """A failing write is not retried on every tick: the next attempt waits min_interval_s."""
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    health = HealthFile(blocker / "health.json", min_interval_s=3600.0)
    assert not health.update("flying", 1)
    assert not health.update("flying", 2)
    assert health.write_failure_count == 1


def test_default_path_honours_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """MAPOF_HEALTH_FILE overrides the default /run/mapof-service/health.json."""
    monkeypatch.delenv("MAPOF_HEALTH_FILE", raising=False)
    assert default_health_path() == Path("/run/mapof-service/health.json")
    monkeypatch.setenv("MAPOF_HEALTH_FILE", "/tmp/elsewhere.json")
    assert default_health_path() == Path("/tmp/elsewhere.json")


def test_command_exit_codes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """`mapof-service health` exits 0 on a fresh record, 1 on a stale/missing one, 2 on bad args."""
    path = tmp_path / "health.json"
    HealthFile(path).update("flying", 3)
    assert _run_command("--file", str(path)) == 0
    assert "ok:" in capsys.readouterr().out
    _write_record(path, monotonic_s=time.monotonic() - 10.0)
    assert _run_command("--file", str(path), "--max-age-s", "2") == 1
    assert "stalled" in capsys.readouterr().out
    assert _run_command("--file", str(path), "--max-age-s", "60") == 0
    assert _run_command("--file", str(path), "--max-age-s", "0") == 2
    monkeypatch.setenv("MAPOF_HEALTH_FILE", str(tmp_path / "absent.json"))
    assert _run_command() == 1
    assert "absent.json" in capsys.readouterr().out


def test_health_is_registered_in_the_cli() -> None:
    """`health` is a sub-command of mapof-service."""
    assert ("health", "health") in cli.COMMANDS


_WRITER = textwrap.dedent(
    """
    import sys, time
    from mapof_service.mission.health import HealthFile
    health = HealthFile(sys.argv[1], min_interval_s=0.0)
    tick = 0
    while True:
        health.update("flying", tick)
        tick += 1
        time.sleep(0.05)
    """
)


def _wait_for(path: Path, max_age_s: float, want_ok: bool, deadline_s: float) -> str:
    end = time.monotonic() + deadline_s
    while True:
        ok, message = check_health(path, max_age_s)
        if ok == want_ok or time.monotonic() > end:
            return message
        time.sleep(0.05)


def test_check_follows_a_live_then_stalled_then_killed_writer(tmp_path: Path) -> None:
    """Across processes: healthy while the writer ticks, unhealthy once it stalls or dies."""
    path = tmp_path / "health.json"
    writer = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(path)],
        cwd=REPO_ROOT,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
    )
    try:
        message = _wait_for(path, max_age_s=1.0, want_ok=True, deadline_s=30.0)
        assert check_health(path, 1.0)[0], message
        writer.send_signal(signal.SIGSTOP)  # a stalled loop: process alive, no more ticks
        message = _wait_for(path, max_age_s=1.0, want_ok=False, deadline_s=30.0)
        assert "stalled" in message
        writer.send_signal(signal.SIGCONT)
        message = _wait_for(path, max_age_s=1.0, want_ok=True, deadline_s=30.0)
        assert check_health(path, 1.0)[0], message
        writer.kill()
        writer.wait(timeout=30)
        ok, message = check_health(path, max_age_s=60.0)
        assert not ok
        assert "gone" in message
    finally:
        if writer.poll() is None:
            writer.kill()
            writer.wait(timeout=30)


def test_health_record_carries_the_bus_counters(tmp_path: Path) -> None:
    """The counters callable is read at each write and lands in the record."""
    health = HealthFile(tmp_path / "health.json", min_interval_s=0.0)
    assert health.update("avoiding", 3, lambda: {"state_received": 7, "state_oversized": 2})
    record = HealthRecord.model_validate_json((tmp_path / "health.json").read_bytes())
    assert record.counters == {"state_received": 7, "state_oversized": 2}
    ok, message = check_health(tmp_path / "health.json")
    assert ok and message.endswith("bus received 7 accepted 0 state_oversized 2")
