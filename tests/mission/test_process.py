"""`mapof-service run` as a real OS process: signed start over Zenoh, SIGTERM, clean exit."""

from __future__ import annotations

import asyncio
import signal
import sys
import time
from pathlib import Path

import yaml

from peers.wire import CommandVerb, MissionState
from tests.mission.conftest import Fleet

REPO = Path(__file__).resolve().parents[2]


async def test_run_process_sigterm_holds_publishes_stopped_and_exits(fleet: Fleet) -> None:
    """SIGTERM mid-flight: hold, a final 'stopped' state on the bus, exit code 0, no hang."""
    config = fleet.config("uav1", goal=(30.0, 0.0),
                          health_file_path=str(fleet.tmp_path / "health.json"))
    path = fleet.tmp_path / "uav1.yaml"
    path.write_text(yaml.safe_dump(config.model_dump(mode="json")))
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "mapof_service", "run", "--config", str(path),
        cwd=REPO, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
    )
    assert fleet.gcs is not None
    gcs = fleet.gcs

    def state() -> MissionState | None:
        for entry in gcs.entries():
            if entry.uav_id == "uav1":
                return entry.state.state
        return None

    try:
        deadline = time.monotonic() + 20
        while state() != MissionState.READY:
            assert time.monotonic() < deadline and process.returncode is None, state()
            await asyncio.sleep(0.05)
        results = await gcs.send(CommandVerb.START, ["uav1"], timeout_s=3.0)
        assert results[0].accepted, results
        while state() != MissionState.AVOIDING:
            assert time.monotonic() < deadline, state()
            await asyncio.sleep(0.05)
        (entry,) = [e for e in gcs.entries() if e.uav_id == "uav1"]
        assert entry.state.tick_rate_hz > 0  # loop statistics travel in the published state
        process.send_signal(signal.SIGTERM)
        assert await asyncio.wait_for(process.wait(), 15) == 0
    finally:
        if process.returncode is None:
            process.kill()
            await process.wait()
    assert process.stderr is not None
    log = (await process.stderr.read()).decode()
    assert "event=signal name=SIGTERM action=hold" in log
    assert "event=shutdown_action action=hold state=avoiding" in log
    assert "to_state=stopped" in log
    assert "event=loop_stats" in log and "period_error_p99_ms=" in log
    assert "event=autopilot_configured" in log
    assert state() == MissionState.STOPPED
    assert '"state":"stopped"' in (fleet.tmp_path / "health.json").read_text()
