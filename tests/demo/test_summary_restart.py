"""The demo summary joins one drone's recorder files: a killed service and its adopted leg."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest

from mapof_service.demo.summary import flight_log_files, load_track, summarise


def _write(path: Path, records: list[dict[str, Any]], mtime_s: float) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    os.utime(path, (mtime_s, mtime_s))


def _tick(t: float, x: float, state: str, sigma: int | None) -> dict[str, Any]:
    return {"type": "tick", "t_s": t, "state": state, "x_m": x, "y_m": 0.0,
            "vn_m_s": 0.0, "ve_m_s": 1.0, "sigma": sigma}


def _transition(t: float, old: str, new: str, reason: str) -> dict[str, Any]:
    return {"type": "transition", "t_s": t, "from": old, "to": new, "reason": reason}


def test_a_killed_service_and_its_adopted_leg_form_one_track(tmp_path: Path) -> None:
    """Files of a refused start, a killed flight and the adopted leg join into one arrived track."""
    header = {"type": "mission", "t_s": 0.0, "goal": [15.0, 0.0]}
    # A start refused at arming: header and transitions, no ticks.
    _write(tmp_path / "uav1-20260101T000000Z-1.jsonl", [
        header, _transition(0.0, "ready", "takeoff", "start"),
        _transition(0.1, "takeoff", "ready", "start failed: COMMAND_DENIED"),
    ], 1000.0)
    # The flight: avoiding from t = 10, SIGKILLed at t = 15 (x = 5).
    _write(tmp_path / "uav1-20260101T000010Z-2.jsonl", [
        header, _transition(9.0, "ready", "takeoff", "start"),
        _transition(10.0, "takeoff", "avoiding", "takeoff done"),
        *(_tick(10.0 + k, float(k), "avoiding", 1) for k in range(6)),
    ], 1015.0)
    # The restarted service (its own counter restarts at 1): adopted at x = 7.5, resumed, arrived.
    _write(tmp_path / "uav1-20260101T000018Z-1.jsonl", [
        header, _transition(18.0, "connecting", "holding", "adopted in the air after a restart"),
        _tick(18.0, 7.5, "holding", None), _tick(19.0, 7.5, "holding", None),
        _transition(20.0, "holding", "avoiding", "resume by the GCS"),
        *(_tick(20.0 + k, 7.5 + k, "avoiding", 1) for k in range(8)),
        _transition(27.0, "avoiding", "arrived", "arrived"),
    ], 1030.0)
    paths = flight_log_files(tmp_path, "uav1")
    assert [p.name for p in paths] == [  # oldest first (by time written, not by name)
        "uav1-20260101T000000Z-1.jsonl", "uav1-20260101T000010Z-2.jsonl",
        "uav1-20260101T000018Z-1.jsonl",
    ]
    track = load_track("uav1", paths)
    assert track.files == paths and track.arrived()
    (summary,) = summarise([track], [], r_m=2.0).drones
    assert summary.arrived and summary.final_state == "arrived"
    # 0 -> 5 flown, 5 -> 7.5 while no service ran (the chord), 7.5 -> 14.5 after the resume.
    assert summary.path_length_m == pytest.approx(14.5)
    assert summary.time_s == pytest.approx(17.0)
    assert track.position_at(16.5) is None  # no interpolation across the restart gap
