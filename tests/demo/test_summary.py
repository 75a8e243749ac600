"""The demo summary computed from flight-recorder JSONL files (synthetic, hand-checkable logs)."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any

import pytest

from mapof_service.core.geometry import Obstacle
from mapof_service.demo.progress import ProgressDisplay, ProgressRow
from mapof_service.demo.summary import (
    flight_log_files,
    format_summary,
    load_track,
    summarise,
)


def _log(folder: Path, uav_id: str, points: list[tuple[float, float, float, int]]) -> Path:
    """A log: takeoff, avoiding at the first point, ticks (t, x, y, sigma), arrival at the last."""
    records: list[dict[str, Any]] = [
        {"type": "mission", "t_s": 0.0, "goal": [points[-1][1], points[-1][2]]},
        {"type": "transition", "t_s": 0.0, "from": "ready", "to": "takeoff", "reason": "start"},
        {"type": "transition", "t_s": points[0][0], "from": "takeoff", "to": "avoiding",
         "reason": "takeoff done"},
    ]
    for t, x, y, sigma in points:
        records.append({"type": "tick", "t_s": t, "state": "avoiding", "x_m": x, "y_m": y,
                        "vn_m_s": 0.0, "ve_m_s": 1.0, "sigma": sigma})
    records.append({"type": "transition", "t_s": points[-1][0], "from": "avoiding",
                    "to": "arrived", "reason": "arrived"})
    path = folder / f"{uav_id}-20260101T000000Z-1.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    return path


def test_figures_from_two_logs(tmp_path: Path) -> None:
    """Path length, time-aligned separation, obstacle clearance, switches and time per drone."""
    # uav1 flies east along y=0 at 1 m/s; uav2 flies west along y=4 at 1 m/s, half a tick later.
    _log(tmp_path, "uav1", [(float(t), float(t), 0.0, 1 if t < 5 else 2) for t in range(11)])
    _log(tmp_path, "uav2", [(t + 0.5, 10.0 - t, 4.0, 1) for t in range(11)])
    tracks = [load_track(u, flight_log_files(tmp_path, u)) for u in ("uav1", "uav2")]
    summary = summarise(tracks, [Obstacle(5.0, -3.0, 0.5)], r_m=2.0)
    one, two = summary.drones
    assert one.path_length_m == pytest.approx(10.0)
    assert one.time_s == pytest.approx(10.0)
    assert one.switches == 1 and two.switches == 0
    # At uav1's tick t = 5 uav2 is interpolated at x = 5.5: gap hypot(0.5, 4).
    assert one.min_separation_m == pytest.approx(math.hypot(0.5, 4.0))
    assert one.nearest_drone == "uav2"
    assert one.min_obstacle_clearance_m == pytest.approx(2.5)
    assert two.min_obstacle_clearance_m == pytest.approx(math.hypot(0.0, 7.0) - 0.5)
    assert summary.success and "OK: every drone arrived" in format_summary(summary)


def test_separation_below_r_m_fails_the_demo(tmp_path: Path) -> None:
    """A separation under r_m is a failure naming both drones and the distance."""
    _log(tmp_path, "uav1", [(float(t), float(t), 0.0, 1) for t in range(11)])
    _log(tmp_path, "uav2", [(float(t), 10.0 - t, 1.0, 1) for t in range(11)])
    tracks = [load_track(u, flight_log_files(tmp_path, u)) for u in ("uav1", "uav2")]
    summary = summarise(tracks, [], r_m=2.0)
    assert not summary.success
    assert any("uav1 came 1.00 m from uav2" in failure for failure in summary.failures)


def test_a_drone_without_arrival_fails_with_its_last_reason(tmp_path: Path) -> None:
    """A log without an arrival: the drone did not arrive, its last state/reason is reported."""
    path = _log(tmp_path, "uav1", [(float(t), float(t), 0.0, 1) for t in range(5)])
    lines = path.read_text(encoding="utf-8").splitlines()[:-1]
    lines.append(json.dumps({"type": "transition", "t_s": 4.0, "from": "avoiding",
                             "to": "holding", "reason": "stuck: no progress"}))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    summary = summarise([load_track("uav1", [path])], [], r_m=2.0)
    assert summary.failures == ["uav1 did not arrive (holding: stuck: no progress)"]


def test_progress_redraws_in_place_on_a_tty() -> None:
    """On a TTY the table is redrawn over itself (cursor up); otherwise it is appended."""
    row = ProgressRow("uav1", "avoiding", 12.3, "uav2", 7.5, 5.0, 2.0)
    tty = io.StringIO()
    display = ProgressDisplay(tty, tty=True, refresh_period_s=0.0)
    display.update([row])
    display.update([row])
    assert tty.getvalue().count("\x1b[2F") == 1 and "uav2 7.5" in tty.getvalue()
    plain = io.StringIO()
    display = ProgressDisplay(plain, tty=False, line_period_s=1e9)
    display.update([row])
    display.update([row])  # unchanged and not due: not repeated
    display.update([ProgressRow("uav1", "arrived", 0.4, "uav2", 9.0, 5.0, 0.0)])
    assert "\x1b[" not in plain.getvalue() and plain.getvalue().count("uav1") == 2


def test_stuck_drone_is_reported_as_held_by_the_stuck_detector(tmp_path: Path) -> None:
    """A drone the stuck detector held: the report says so and the demo exits non-zero."""
    from mapof_service.demo.runner import DemoOutcome, format_outcome

    path = _log(tmp_path, "uav1", [(float(t), float(t), 0.0, 1) for t in range(5)])
    lines = path.read_text(encoding="utf-8").splitlines()[:-1]
    lines.append(json.dumps({"type": "transition", "t_s": 4.0, "from": "avoiding",
                             "to": "holding", "reason": "stuck: no progress of 0.5 m"}))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    track = load_track("uav1", [path])
    outcome = DemoOutcome(
        summary=summarise([track], [], r_m=2.0), tracks=[track], plot_path=None,
        flight_log_dir=tmp_path, run_dir=tmp_path, elapsed_s=5.0, landed=True, error=None,
    )
    assert outcome.exit_code == 1
    assert "the stuck detector held uav1" in format_outcome(outcome)


def test_failsafe_on_late_data_is_reported_with_the_loops_lateness(tmp_path: Path) -> None:
    """An FCU-link failsafe: the report names it as late data and how late the loop started."""
    from mapof_service.demo.runner import DemoOutcome, format_outcome

    path = _log(tmp_path, "uav1", [(float(t), float(t), 0.0, 1) for t in range(5)])
    records = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()[:-1]]
    for record in records:
        if record["type"] == "tick":
            record["period_error_ms"] = 336.0 if record["t_s"] == 4.0 else 1.0
    records.append({"type": "transition", "t_s": 4.0, "from": "avoiding", "to": "failsafe",
                    "reason": "fcu link lost: setpoint zeroed, not commanding"})
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    track = load_track("uav1", [path])
    summary = summarise([track], [], r_m=2.0)
    assert summary.drones[0].late_failsafe == "fcu link lost (loop 336 ms late)"
    outcome = DemoOutcome(
        summary=summary, tracks=[track], plot_path=None, flight_log_dir=tmp_path,
        run_dir=tmp_path, elapsed_s=5.0, landed=True, error=None,
    )
    report = format_outcome(outcome)
    assert outcome.exit_code == 1
    assert "failsafes on late data, not the law" in report
    assert "uav1: fcu link lost (loop 336 ms late)" in report
