"""The demo's live progress: a table refreshed in place on a terminal, plain lines otherwise.

One row per drone: mission state, distance to its goal, nearest neighbour (id and distance),
altitude and ground speed, from the GCS's view of the fleet (the drones' published states).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TextIO

from mapof_service.core.frames import LocalFrame
from peers.wire import UavState


@dataclass(frozen=True, slots=True)
class ProgressRow:
    """One drone's line of the progress table."""

    uav_id: str
    state: str
    goal_distance_m: float
    nearest_id: str | None
    nearest_m: float
    alt_rel_m: float
    speed_m_s: float


def progress_rows(
    states: Mapping[str, UavState],
    goals: Mapping[str, tuple[float, float]],
    frame: LocalFrame,
) -> list[ProgressRow]:
    """The table rows for ``states`` (sorted by id); distances are horizontal, local metres."""
    where = {uav_id: frame.to_local(s.lat_deg, s.lon_deg) for uav_id, s in states.items()}
    rows = []
    for uav_id in sorted(goals):
        state = states.get(uav_id)
        if state is None:
            rows.append(ProgressRow(uav_id, "(not seen)", math.nan, None, math.nan, math.nan, 0.0))
            continue
        x, y = where[uav_id]
        goal = goals[uav_id]
        nearest_id, nearest_m = None, math.inf
        for other_id, (ox, oy) in where.items():
            if other_id != uav_id and math.hypot(ox - x, oy - y) < nearest_m:
                nearest_id, nearest_m = other_id, math.hypot(ox - x, oy - y)
        rows.append(
            ProgressRow(
                uav_id=uav_id,
                state=state.state.value,
                goal_distance_m=math.hypot(goal[0] - x, goal[1] - y),
                nearest_id=nearest_id,
                nearest_m=nearest_m,
                alt_rel_m=state.alt_rel_m,
                speed_m_s=math.hypot(state.velocity_north_m_s, state.velocity_east_m_s),
            )
        )
    return rows


def _number(value: float, digits: int = 1) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "-"


def format_rows(rows: list[ProgressRow], elapsed_s: float) -> list[str]:
    """The table as lines (header first)."""
    lines = [
        f"t={elapsed_s:5.1f}s  {'drone':<8}{'state':<12}{'to_goal_m':>10}{'nearest':>16}"
        f"{'alt_m':>7}{'speed_m_s':>10}"
    ]
    for row in rows:
        nearest = f"{row.nearest_id} {_number(row.nearest_m)}" if row.nearest_id else "-"
        lines.append(
            f"{'':9}{row.uav_id:<8}{row.state:<12}{_number(row.goal_distance_m):>10}"
            f"{nearest:>16}{_number(row.alt_rel_m):>7}{_number(row.speed_m_s, 2):>10}"
        )
    return lines


class ProgressDisplay:
    """Shows progress rows: redrawn in place on a TTY, else a line per drone on change/period.

    ``refresh_period_s`` bounds the TTY redraw rate; ``line_period_s`` the plain-line rate
    (plus one block whenever a drone's state changes).
    """

    def __init__(
        self,
        stream: TextIO,
        *,
        tty: bool | None = None,
        refresh_period_s: float = 0.25,
        line_period_s: float = 5.0,
    ) -> None:
        self.stream = stream
        self.tty = stream.isatty() if tty is None else tty
        self.refresh_period_s = refresh_period_s
        self.line_period_s = line_period_s
        self._started_s = time.monotonic()
        self._shown_s = -math.inf
        self._drawn_lines = 0
        self._last_states: dict[str, str] = {}

    def update(self, rows: list[ProgressRow]) -> None:
        """Show ``rows`` if due (rate-limited; state changes always show in plain mode)."""
        now_s = time.monotonic()
        states = {row.uav_id: row.state for row in rows}
        changed = states != self._last_states
        period = self.refresh_period_s if self.tty else self.line_period_s
        if not changed and now_s - self._shown_s < period:
            return
        self._shown_s = now_s
        self._last_states = states
        lines = format_rows(rows, now_s - self._started_s)
        if self.tty:
            if self._drawn_lines:
                self.stream.write(f"\x1b[{self._drawn_lines}F")
            self.stream.write("".join(f"\x1b[2K{line}\n" for line in lines))
            self._drawn_lines = len(lines)
        else:
            self.stream.write("\n".join(lines) + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        """Print a line below the table (the table is redrawn under it next time)."""
        self.stream.write(text + "\n")
        self.stream.flush()
        self._drawn_lines = 0
