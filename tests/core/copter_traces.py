"""Replay ArduCopter SITL fixtures (tests/data/ardupilot/*.csv) through core/copter.py.

Shared by tests/core/test_copter_calibration.py and, run as a module, prints the per-trace
figures of docs/simulator.md: ``python -m tests.core.copter_traces``.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

from mapof_service.core.copter import (
    TAKEOFF_SPOOL_UP_S,
    CopterLimits,
    CopterState,
    MotionCommand,
    reinitialise_controller,
    step,
)

FIXTURES = Path(__file__).resolve().parents[1] / "data" / "ardupilot"
"""Where the SITL fixtures live."""
REPLAY_DT_S = 0.0025
"""Model step of the replay, s (ArduCopter's 400 Hz loop)."""
LAND_ALT_LOW_M = 10.0
"""ArduCopter's LAND_ALT_LOW default, m: below it LAND descends at LAND_SPEED."""


@dataclass(frozen=True, slots=True)
class Row:
    """One fixture row: time, the command in force, the state SITL flew (ENU)."""

    t_s: float
    cmd: str
    cmd_e_m: float
    cmd_n_m: float
    cmd_u_m: float
    cmd_ve_m_s: float
    cmd_vn_m_s: float
    cmd_vu_m_s: float
    e_m: float
    n_m: float
    u_m: float
    ve_m_s: float
    vn_m_s: float
    vu_m_s: float


@dataclass(frozen=True, slots=True)
class Trace:
    """A fixture: its name, header fields, FCU parameters and rows."""

    path: Path
    name: str
    setting: str
    firmware: str
    params: dict[str, float]
    rows: list[Row]

    @property
    def limits(self) -> CopterLimits:
        """The model limits mapped from the trace's FCU parameters."""
        return CopterLimits.from_fcu_params(self.params)


def _number(text: str) -> float:
    return float(text) if text else math.nan


def load_trace(path: Path) -> Trace:
    """Parse one fixture CSV (``#`` header lines, then a CSV with a header row)."""
    header: dict[str, str] = {}
    lines = path.read_text().splitlines()
    body = []
    for line in lines:
        if line.startswith("#"):
            key, _, value = line[1:].partition(":")
            header[key.strip()] = value.strip()
        else:
            body.append(line)
    reader = csv.DictReader(body)
    numeric = [name for name in reader.fieldnames or () if name not in ("t_s", "cmd")]
    rows = [
        Row(t_s=float(r["t_s"]), cmd=r["cmd"], **{k: _number(r[k]) for k in numeric})
        for r in reader
    ]
    params = {}
    for item in header.get("params", "").split():
        name, _, value = item.partition("=")
        params[name] = float(value)
    return Trace(
        path=path,
        name=header.get("trace", path.stem),
        setting=header.get("setting", ""),
        firmware=header.get("firmware", ""),
        params=params,
        rows=rows,
    )


def all_traces() -> list[Trace]:
    """Every fixture, sorted by file name."""
    return [load_trace(p) for p in sorted(FIXTURES.glob("*.csv"))]


def command_for(
    row: Row, state: CopterState, hold_up_m: float, takeoff_s: float, trace: Trace
) -> MotionCommand:
    """The model command equivalent to what SITL was asked at ``row``."""
    if row.cmd == "velocity":
        return MotionCommand(
            horizontal="velocity",
            vertical="climb_rate",
            velocity_east_m_s=row.cmd_ve_m_s,
            velocity_north_m_s=row.cmd_vn_m_s,
            velocity_up_m_s=row.cmd_vu_m_s,
        )
    if row.cmd in ("position", "goto"):
        return MotionCommand(
            horizontal="position",
            vertical="altitude",
            east_m=row.cmd_e_m,
            north_m=row.cmd_n_m,
            up_m=row.cmd_u_m,
        )
    if row.cmd == "takeoff":
        if row.t_s - takeoff_s < TAKEOFF_SPOOL_UP_S:
            return MotionCommand(vertical="ground")
        return MotionCommand(
            horizontal="position",
            vertical="altitude",
            east_m=row.cmd_e_m,
            north_m=row.cmd_n_m,
            up_m=row.cmd_u_m,
        )
    if row.cmd == "land":
        land_speed = trace.params.get("LAND_SPEED", 50.0) / 100.0
        descent = trace.limits.descent_rate_m_s
        rate = descent if state.up_m > LAND_ALT_LOW_M else land_speed
        return MotionCommand(
            horizontal="position",
            vertical="climb_rate",
            east_m=row.cmd_e_m,
            north_m=row.cmd_n_m,
            velocity_up_m_s=-rate,
        )
    if row.cmd == "brake":
        return MotionCommand(horizontal="brake", vertical="altitude", up_m=hold_up_m)
    return MotionCommand(vertical="ground")


def replay(trace: Trace, limits: CopterLimits | None = None) -> list[CopterState]:
    """The model's state at every row time, driven by the trace's commands."""
    limits = limits or trace.limits
    first, second = trace.rows[0], trace.rows[1]
    span = max(second.t_s - first.t_s, 1e-3)
    state = CopterState(  # the acceleration from the first two rows: traces may start moving
        east_m=first.e_m,
        north_m=first.n_m,
        up_m=max(0.0, first.u_m),
        velocity_east_m_s=first.ve_m_s,
        velocity_north_m_s=first.vn_m_s,
        velocity_up_m_s=first.vu_m_s,
        accel_east_m_s2=(second.ve_m_s - first.ve_m_s) / span,
        accel_north_m_s2=(second.vn_m_s - first.vn_m_s) / span,
    )
    out = [state]
    hold_up_m = first.u_m
    previous = first.cmd
    previous_cmd = ""
    takeoff_s = math.inf
    for row, following in zip(trace.rows, trace.rows[1:], strict=False):
        if row.cmd == "brake" and previous != "brake":
            hold_up_m = state.up_m
            state = reinitialise_controller(state)
        previous = row.cmd
        if row.cmd == "takeoff" and previous_cmd != "takeoff":
            takeoff_s = row.t_s
        previous_cmd = row.cmd
        command = command_for(row, state, hold_up_m, takeoff_s, trace)
        span = following.t_s - row.t_s
        if span <= 0.0:
            out.append(state)
            continue
        steps = max(1, round(span / REPLAY_DT_S))
        for _ in range(steps):
            state = step(state, command, span / steps, limits)
        out.append(state)
    return out


@dataclass(frozen=True, slots=True)
class Fit:
    """How well the model predicts one trace."""

    position_rms_m: float
    position_max_m: float
    velocity_rms_m_s: float
    velocity_max_m_s: float
    rise_sitl_s: float | None
    """SITL's time to 90 % of the trace's step (None: not a step trace)."""
    rise_model_s: float | None


def _rise_time(
    trace: Trace, values: list[float], times: list[float], start: float, end: float
) -> float | None:
    """Time from the step command to 90 % of the change from ``start`` to ``end``."""
    step_index = _step_index(trace)
    if step_index is None:
        return None
    goal = start + 0.9 * (end - start)
    rising = end > start
    for index in range(step_index, len(values)):
        if (values[index] >= goal) if rising else (values[index] <= goal):
            if index == step_index:
                return 0.0
            # Linear interpolation between the rows around the crossing (rows are 50 ms apart).
            before, after = values[index - 1], values[index]
            fraction = (goal - before) / (after - before) if after != before else 1.0
            crossing = times[index - 1] + fraction * (times[index] - times[index - 1])
            return crossing - times[step_index]
    return math.inf


def _step_index(trace: Trace) -> int | None:
    """Row index where the trace's step command first applies."""
    rows = trace.rows
    if trace.name in ("velocity_step_up", "velocity_step_down", "velocity_reversal"):
        for index in range(1, len(rows)):
            if rows[index].cmd_vn_m_s != rows[index - 1].cmd_vn_m_s:
                return index
    if trace.name == "position_step":
        for index in range(1, len(rows)):
            if rows[index].cmd_e_m != rows[index - 1].cmd_e_m:
                return index
    if trace.name == "brake":
        return next(i for i, r in enumerate(rows) if r.cmd == "brake")
    if trace.name == "takeoff":
        return next(i for i, r in enumerate(rows) if r.cmd == "takeoff")
    return None


def _step_signal(trace: Trace, states: list[CopterState] | None) -> list[float]:
    rows = trace.rows
    if trace.name == "position_step":
        return [r.e_m for r in rows] if states is None else [s.east_m for s in states]
    if trace.name == "takeoff":
        return [r.u_m for r in rows] if states is None else [s.up_m for s in states]
    return [r.vn_m_s for r in rows] if states is None else [s.velocity_north_m_s for s in states]


def rise_times(trace: Trace, states: list[CopterState]) -> tuple[float | None, float | None]:
    """(SITL, model) time to 90 % of the step, s; (None, None) for non-step traces."""
    index = _step_index(trace)
    if index is None:
        return None, None
    times = [r.t_s for r in trace.rows]
    sitl = _step_signal(trace, None)
    model = _step_signal(trace, states)
    start = sitl[index]
    rows = trace.rows
    if trace.name == "position_step":
        end = rows[index].cmd_e_m
    elif trace.name == "takeoff":
        end = rows[index].cmd_u_m
    elif trace.name == "brake":
        end = 0.0
    else:
        end = rows[index].cmd_vn_m_s
    return (
        _rise_time(trace, sitl, times, start, end),
        _rise_time(trace, model, times, start, end),
    )


def fit(trace: Trace, limits: CopterLimits | None = None) -> Fit:
    """Replay ``trace`` and compare the model with SITL (3-D position and velocity errors)."""
    states = replay(trace, limits)
    position_errors = []
    velocity_errors = []
    for row, state in zip(trace.rows, states, strict=True):
        if trace.name == "land" and row.u_m < 0.3:
            break  # touchdown: the land detector and the ground take over
        position_errors.append(
            math.dist((row.e_m, row.n_m, row.u_m), (state.east_m, state.north_m, state.up_m))
        )
        velocity_errors.append(
            math.dist(
                (row.ve_m_s, row.vn_m_s, row.vu_m_s),
                (state.velocity_east_m_s, state.velocity_north_m_s, state.velocity_up_m_s),
            )
        )
    sitl_rise, model_rise = rise_times(trace, states)
    return Fit(
        position_rms_m=math.sqrt(sum(e * e for e in position_errors) / len(position_errors)),
        position_max_m=max(position_errors),
        velocity_rms_m_s=math.sqrt(sum(e * e for e in velocity_errors) / len(velocity_errors)),
        velocity_max_m_s=max(velocity_errors),
        rise_sitl_s=sitl_rise,
        rise_model_s=model_rise,
    )


def _format(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def main() -> None:
    """Print the per-trace calibration table (markdown) for docs/simulator.md."""
    print(
        "| setting | trace | pos RMS (m) | pos max (m) | vel RMS (m/s) | vel max (m/s) "
        "| 90 % SITL (s) | 90 % model (s) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for trace in all_traces():
        result = fit(trace)
        print(
            f"| {trace.setting} | {trace.name} | {result.position_rms_m:.3f} "
            f"| {result.position_max_m:.2f} | {result.velocity_rms_m_s:.3f} "
            f"| {result.velocity_max_m_s:.2f} | {_format(result.rise_sitl_s)} "
            f"| {_format(result.rise_model_s)} |"
        )


if __name__ == "__main__":
    main()
