"""End to end: ``mapof-service demo`` as a process leaves nothing behind when stopped early."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(120)

ROOT = Path(__file__).resolve().parents[2]


def _processes_mentioning(text: str) -> list[int]:
    """Pids whose command line contains ``text`` (from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if text in cmdline:
            found.append(int(entry.name))
    return found


def _wait(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"not within {timeout_s:g} s: {what}")
        time.sleep(0.1)


@contextlib.contextmanager
def _reaped(out: Path) -> Iterator[None]:
    """On the way out (also on failure) SIGKILL whatever this test started under ``out``."""
    try:
        yield
    finally:
        for pid in _processes_mentioning(str(out)):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def _start_demo(out: Path) -> subprocess.Popen[bytes]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MAPOF_")}
    env["PYTHONPATH"] = str(ROOT)
    demo = subprocess.Popen(
        # crossing-2: two drones are enough to show that every service stops (the 4-drone
        # default would only add start-up time).
        [sys.executable, "-m", "mapof_service", "demo", "--out", str(out), "--ready-after", "0.5",
         "--no-plot", "--scenario", str(ROOT / "configs" / "fleet" / "crossing-2.yaml")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    # Flying: both services accepted the signed start and opened their flight logs.
    _wait(lambda: len(list((out / "logs").glob("*.jsonl"))) == 2 or demo.poll() is not None,
          40, "both drones started")
    assert demo.poll() is None, "the demo ended before flying"
    assert len(_processes_mentioning(str(out / "run" / "configs"))) == 2
    return demo


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_mid_flight_stops_every_service_and_exits_130(tmp_path: Path) -> None:
    """SIGINT while flying: the demo stops every service (they land), then exits 130."""
    out = tmp_path / "demo"
    with _reaped(out):
        demo = _start_demo(out)
        demo.send_signal(signal.SIGINT)
        assert demo.wait(40) == 130
        assert _processes_mentioning(str(out / "run" / "configs")) == []
    log = (out / "run" / "uav1.service.log").read_text(encoding="utf-8")
    assert "event=signal name=SIGTERM" in log and "to_state=stopped" in log


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="parent-death signal")
def test_killed_demo_leaves_no_service_running(tmp_path: Path) -> None:
    """SIGKILL of the demo itself: the guard's parent-death signal stops every service."""
    out = tmp_path / "demo"
    with _reaped(out):
        demo = _start_demo(out)
        demo.kill()
        demo.wait(10)
        _wait(lambda: not _processes_mentioning(str(out / "run" / "configs")), 20,
              "every service process gone")
