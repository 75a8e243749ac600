"""The demo's per-drone summary, computed from the services' JSONL flight recorder files.

Each service writes ``<uav_id>-<UTC stamp>-<n>.jsonl`` (see ``mapof_service.mission.recorder``):
a ``mission`` header, ``transition`` records and one ``tick`` record per control tick with the
drone's local position (``x_m``, ``y_m``), state and MAPOF region (``sigma``). Tick times are the
services' monotonic clocks; on one machine these are the same clock (Linux ``CLOCK_MONOTONIC``),
so tracks of different drones can be aligned in time.

The *mission window* of a drone runs from its first ``avoiding`` transition to its arrival (or
its last tick). Within it: path length (sum of horizontal steps), minimum separation (horizontal
centre distance to every other drone at the same instant, linearly interpolated), minimum
obstacle clearance (centre distance to each static obstacle minus its radius), force switches
(changes of ``sigma`` between consecutive ticks) and time (window length).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mapof_service.core.geometry import Obstacle, Vec2
from mapof_service.mission.recorder import read_records


@dataclass(slots=True)
class Transition:
    """One state transition of a service."""

    t_s: float
    from_state: str
    to_state: str
    reason: str


@dataclass(slots=True)
class DroneTrack:
    """What one drone's flight logs say, in time order (several files after a restart)."""

    uav_id: str
    times_s: list[float] = field(default_factory=list)
    xs_m: list[float] = field(default_factory=list)
    ys_m: list[float] = field(default_factory=list)
    states: list[str] = field(default_factory=list)
    sigmas: list[int | None] = field(default_factory=list)
    speeds_m_s: list[float] = field(default_factory=list)
    period_errors_ms: list[float] = field(default_factory=list)
    """How late each tick started against the 20 Hz schedule, ms (the recorder's field)."""
    transitions: list[Transition] = field(default_factory=list)
    goal: Vec2 | None = None
    files: list[Path] = field(default_factory=list)

    def window(self) -> tuple[float, float] | None:
        """(start, end) of the mission window, or ``None`` if it never avoided."""
        start = next((t.t_s for t in self.transitions if t.to_state == "avoiding"), None)
        if start is None:
            return None
        end = next(
            (t.t_s for t in self.transitions if t.to_state == "arrived" and t.t_s >= start),
            self.times_s[-1] if self.times_s else start,
        )
        return (start, end)

    def arrived(self) -> bool:
        """Whether the service reported arrival."""
        return any(t.to_state == "arrived" for t in self.transitions)

    def window_indices(self) -> range:
        """Indices of the ticks inside the mission window."""
        window = self.window()
        if window is None:
            return range(0)
        lo = bisect.bisect_left(self.times_s, window[0])
        hi = bisect.bisect_right(self.times_s, window[1])
        return range(lo, hi)

    def position_at(self, t_s: float) -> Vec2 | None:
        """Position linearly interpolated at ``t_s``, or ``None`` outside the recorded ticks."""
        times = self.times_s
        if not times or t_s < times[0] or t_s > times[-1]:
            return None
        index = bisect.bisect_left(times, t_s)
        if times[index] == t_s or index == 0:
            return Vec2(self.xs_m[index], self.ys_m[index])
        t0, t1 = times[index - 1], times[index]
        if t1 - t0 > 1.0:  # a gap (service restart): no honest interpolation
            return None
        f = (t_s - t0) / (t1 - t0)
        return Vec2(
            self.xs_m[index - 1] + f * (self.xs_m[index] - self.xs_m[index - 1]),
            self.ys_m[index - 1] + f * (self.ys_m[index] - self.ys_m[index - 1]),
        )

    def switch_points(self) -> list[Vec2]:
        """Positions where the MAPOF region changed inside the mission window."""
        points = []
        indices = self.window_indices()
        for i in indices[1:] if len(indices) else []:
            before, now = self.sigmas[i - 1], self.sigmas[i]
            if before is not None and now is not None and before != now:
                points.append(Vec2(self.xs_m[i], self.ys_m[i]))
        return points

    def path(self) -> list[Vec2]:
        """The positions of the mission window."""
        return [Vec2(self.xs_m[i], self.ys_m[i]) for i in self.window_indices()]


def flight_log_files(folder: Path, uav_id: str) -> list[Path]:
    """The flight logs of ``uav_id`` in ``folder``, oldest first."""
    return sorted(folder.glob(f"{uav_id}-*.jsonl"), key=lambda p: (p.stat().st_mtime, p.name))


def load_track(uav_id: str, paths: Sequence[Path]) -> DroneTrack:
    """Read ``paths`` (one drone's logs) into a :class:`DroneTrack`."""
    track = DroneTrack(uav_id, files=list(paths))
    ticks: list[dict[str, Any]] = []
    for path in paths:
        for record in read_records(path):
            kind = record.get("type")
            if kind == "tick" and record.get("x_m") is not None:
                ticks.append(record)
            elif kind == "transition":
                track.transitions.append(
                    Transition(
                        float(record["t_s"]),
                        str(record.get("from")),
                        str(record.get("to")),
                        str(record.get("reason", "")),
                    )
                )
            elif kind == "mission" and record.get("goal"):
                goal = record["goal"]
                track.goal = Vec2(float(goal[0]), float(goal[1]))
    ticks.sort(key=lambda r: float(r["t_s"]))
    track.transitions.sort(key=lambda t: t.t_s)
    for record in ticks:
        track.times_s.append(float(record["t_s"]))
        track.xs_m.append(float(record["x_m"]))
        track.ys_m.append(float(record["y_m"]))
        track.states.append(str(record.get("state")))
        sigma = record.get("sigma")
        track.sigmas.append(int(sigma) if sigma is not None else None)
        north, east = record.get("vn_m_s"), record.get("ve_m_s")
        track.speeds_m_s.append(
            math.hypot(float(north), float(east)) if north is not None and east is not None else 0.0
        )
        late = record.get("period_error_ms")
        track.period_errors_ms.append(float(late) if late is not None else 0.0)
    return track


#: Failsafes that fire on late data (FCU position or the service's own setpoint deadline).
LATE_DATA_FAILSAFES = ("fcu link lost", "downlink silent", "setpoint expired")


def late_data_failsafe(track: DroneTrack) -> tuple[Transition, float] | None:
    """The first failsafe on late data while flying, and how late the loop was around it.

    The lateness is the largest period error of the ticks from 0.3 s before to 0.1 s after the
    transition, ms; ``None`` if the drone never failed safe on late data.
    """
    for transition in track.transitions:
        if transition.from_state not in ("avoiding", "takeoff"):
            continue
        if not any(cause in transition.reason for cause in LATE_DATA_FAILSAFES):
            continue
        lo = bisect.bisect_left(track.times_s, transition.t_s - 0.3)
        hi = bisect.bisect_right(track.times_s, transition.t_s + 0.1)
        late = max(track.period_errors_ms[lo:hi], default=0.0)
        return transition, late
    return None


@dataclass(frozen=True, slots=True)
class DroneSummary:
    """The figures of one drone's flight."""

    uav_id: str
    arrived: bool
    path_length_m: float
    min_separation_m: float
    """Smallest horizontal distance to another drone (``inf`` alone), m."""
    nearest_drone: str | None
    closest_approach: tuple[Vec2, Vec2] | None
    """(own position, the nearest drone's position) at the minimum separation."""
    min_obstacle_clearance_m: float
    """Smallest distance to a static obstacle's edge (``inf`` without obstacles), m."""
    switches: int
    max_speed_m_s: float
    """Highest horizontal ground speed the autopilot reported in the window, m/s."""
    time_s: float
    """Mission window length (first avoiding to arrival), s; ``nan`` if it never avoided."""
    final_state: str
    final_reason: str
    late_failsafe: str | None = None
    """The first failsafe on late data (FCU position, setpoint deadline) and how late the
    service's own loop was around it, e.g. ``"fcu link lost ... (loop 336 ms late)"``."""


@dataclass(frozen=True, slots=True)
class FleetSummary:
    """Every drone's summary and the demo's verdict."""

    drones: list[DroneSummary]
    r_m: float
    failures: list[str]

    @property
    def success(self) -> bool:
        """Every drone arrived and no separation or clearance fell below r_m."""
        return not self.failures


def summarise_drone(
    track: DroneTrack, others: Sequence[DroneTrack], obstacles: Sequence[Obstacle]
) -> DroneSummary:
    """The figures of ``track`` against the other drones' tracks and the static obstacles."""
    indices = track.window_indices()
    path_m = 0.0
    separation_m = math.inf
    nearest: str | None = None
    closest: tuple[Vec2, Vec2] | None = None
    clearance_m = math.inf
    for step, i in enumerate(indices):
        x, y = track.xs_m[i], track.ys_m[i]
        if step > 0:
            path_m += math.hypot(x - track.xs_m[i - 1], y - track.ys_m[i - 1])
        for obstacle in obstacles:
            clearance_m = min(
                clearance_m, math.hypot(x - obstacle.x_m, y - obstacle.y_m) - obstacle.radius_m
            )
        for other in others:
            where = other.position_at(track.times_s[i])
            if where is None:
                continue
            gap_m = math.hypot(x - where.x, y - where.y)
            if gap_m < separation_m:
                separation_m, nearest = gap_m, other.uav_id
                closest = (Vec2(x, y), where)
    window = track.window()
    last = track.transitions[-1] if track.transitions else None
    # The last state while flying (before the demo's own land/stop at the end).
    flown = [t for t in track.transitions if t.to_state not in ("landing", "landed", "stopped")]
    final = flown[-1] if flown else last
    late = late_data_failsafe(track)
    return DroneSummary(
        uav_id=track.uav_id,
        arrived=track.arrived(),
        path_length_m=path_m,
        min_separation_m=separation_m,
        nearest_drone=nearest,
        closest_approach=closest,
        min_obstacle_clearance_m=clearance_m,
        switches=len(track.switch_points()),
        max_speed_m_s=max((track.speeds_m_s[i] for i in indices), default=0.0),
        time_s=(window[1] - window[0]) if window else math.nan,
        final_state=final.to_state if final else "-",
        final_reason=final.reason if final else "no flight log",
        late_failsafe=(
            f"{late[0].reason.split(':')[0]} (loop {late[1]:.0f} ms late)" if late else None
        ),
    )


def summarise(
    tracks: Sequence[DroneTrack], obstacles: Sequence[Obstacle], r_m: float
) -> FleetSummary:
    """Summaries of every drone and the list of failed demo criteria (empty = success)."""
    drones = []
    failures = []
    for track in tracks:
        others = [t for t in tracks if t is not track]
        summary = summarise_drone(track, others, obstacles)
        drones.append(summary)
        if not summary.arrived:
            failures.append(
                f"{track.uav_id} did not arrive ({summary.final_state}: {summary.final_reason})"
            )
        if summary.min_separation_m < r_m:
            failures.append(
                f"{track.uav_id} came {summary.min_separation_m:.2f} m from "
                f"{summary.nearest_drone}, below r_m = {r_m:g} m"
            )
        if summary.min_obstacle_clearance_m < r_m:
            failures.append(
                f"{track.uav_id} came {summary.min_obstacle_clearance_m:.2f} m from an obstacle, "
                f"below r_m = {r_m:g} m"
            )
    return FleetSummary(drones, r_m, failures)


def _metres(value: float) -> str:
    return f"{value:.2f}" if math.isfinite(value) else "-"


def format_summary(summary: FleetSummary) -> str:
    """The summary table and verdict as text."""
    header = (
        f"{'drone':<8}{'arrived':<9}{'path_m':>8}{'min_sep_m':>11}{'min_clear_m':>13}"
        f"{'switches':>10}{'max_v_m_s':>11}{'time_s':>8}  outcome before landing"
    )
    lines = [header]
    for d in summary.drones:
        time_text = f"{d.time_s:.1f}" if math.isfinite(d.time_s) else "-"
        lines.append(
            f"{d.uav_id:<8}{('yes' if d.arrived else 'NO'):<9}{d.path_length_m:>8.1f}"
            f"{_metres(d.min_separation_m):>11}{_metres(d.min_obstacle_clearance_m):>13}"
            f"{d.switches:>10}{d.max_speed_m_s:>11.2f}{time_text:>8}"
            f"  {d.final_state}: {d.final_reason}"
        )
    if summary.success:
        lines.append(
            f"OK: every drone arrived; separation and obstacle clearance stayed >= r_m = "
            f"{summary.r_m:g} m"
        )
    else:
        lines.append("FAILED: " + "; ".join(summary.failures))
    return "\n".join(lines)
