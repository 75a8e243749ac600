"""The demo flight: start the fleet, signed start, watch, land, summarise, plot.

:func:`run_demo` is what ``mapof-service demo`` runs; the end-to-end tests call it too.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import shutil
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from mapof_service.demo.fleet import DemoFleet, FleetConfigError, FleetError, FleetOptions
from mapof_service.demo.plot import plot_flight
from mapof_service.demo.progress import ProgressDisplay, progress_rows
from mapof_service.demo.scenario import FleetScenario
from mapof_service.demo.summary import (
    DroneTrack,
    FleetSummary,
    flight_log_files,
    format_summary,
    load_track,
    summarise,
)
from peers.wire import CommandVerb, MissionState, UavState

_log = logging.getLogger(__name__)

S = MissionState

#: States in which a drone is still on its way (the demo keeps watching).
FLYING_STATES = frozenset({S.TAKEOFF, S.AVOIDING})
#: States from which the demo's final ``land`` is accepted.
LANDABLE_STATES = frozenset({S.TAKEOFF, S.AVOIDING, S.ARRIVED, S.HOLDING, S.STOOD_DOWN, S.FAILSAFE})


@dataclass(frozen=True, slots=True)
class DemoOutcome:
    """What a demo run produced."""

    summary: FleetSummary
    tracks: list[DroneTrack]
    plot_path: Path | None
    flight_log_dir: Path
    run_dir: Path
    elapsed_s: float
    landed: bool
    """Every drone ended on the ground, disarmed."""
    error: str | None
    """Why the flight was cut short (``None`` if it ran to the end)."""
    bad_config: bool = False
    """The scenario was refused before anything flew (``error`` says why)."""

    @property
    def exit_code(self) -> int:
        """0 only if the flight ran to the end, every drone arrived and landed, nothing < r_m."""
        return 0 if self.summary.success and self.landed and self.error is None else 1


@dataclass(slots=True)
class _SignalCancel:
    signum: int
    task: asyncio.Task[bool]
    received: bool = False

    def __call__(self) -> None:
        # A second signal cancels again: DemoFleet's synchronous last resort still cleans up.
        self.received = True
        self.task.cancel()


def _cancel_on_signals(task: asyncio.Task[bool]) -> list[_SignalCancel]:
    loop = asyncio.get_running_loop()
    handlers = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        handler = _SignalCancel(int(signum), task)
        loop.add_signal_handler(signum, handler)
        handlers.append(handler)
    return handlers


def prepare_output(out_dir: Path) -> tuple[Path, Path]:
    """Create ``out_dir``; empty its ``run/`` folder and old ``logs/*.jsonl``; return both."""
    run_dir = out_dir / "run"
    log_dir = out_dir / "logs"
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    log_dir.mkdir(parents=True, exist_ok=True)
    for old in log_dir.glob("*.jsonl"):
        old.unlink()
    return run_dir, log_dir


async def fly_fleet(
    fleet: DemoFleet,
    display: ProgressDisplay,
    *,
    ready_timeout_s: float,
) -> bool:
    """READY → signed start → watch until nobody flies → land all → wait landed and disarmed.

    Returns whether every drone ended landed and disarmed.
    """
    scenario = fleet.scenario
    goals = {d.uav_id: d.goal for d in scenario.drones}

    def show(states: dict[str, UavState]) -> None:
        display.update(progress_rows(states, goals, fleet.frame))

    await fleet.wait_states(S.READY, ready_timeout_s, on_poll=show)
    display.message(f"all {len(goals)} drones READY: sending a signed start")
    await fleet.command(CommandVerb.START)
    try:
        await fleet.wait_until(
            lambda states: all(
                uav_id in states and states[uav_id].state not in FLYING_STATES | {S.READY}
                for uav_id in goals
            ),
            scenario.time_limit_s,
            "every drone done flying",
            on_poll=show,
        )
    except FleetError as exc:
        display.message(f"stopped watching: {exc}")
    states = fleet.states()
    not_arrived = sorted(u for u in goals if u not in states or states[u].state is not S.ARRIVED)
    if not_arrived:
        display.message(f"not arrived: {', '.join(not_arrived)}")
    landable = [u for u, s in sorted(states.items()) if s.state in LANDABLE_STATES]
    if landable:
        display.message(f"landing {', '.join(landable)}")
        await fleet.command(CommandVerb.LAND, landable)
    try:
        await fleet.wait_until(
            lambda st: all(
                u in st and st[u].state is S.LANDED and not st[u].armed for u in landable
            ),
            60.0,
            "landed and disarmed",
            on_poll=show,
        )
    except FleetError as exc:
        display.message(str(exc))
        return False
    final = fleet.states()
    return all(u in final and not final[u].armed for u in goals)


async def run_demo(
    scenario: FleetScenario,
    out_dir: Path,
    *,
    options: FleetOptions | None = None,
    stream: TextIO | None = None,
    tty: bool | None = None,
    plot: bool = True,
    handle_signals: bool = False,
) -> DemoOutcome:
    """Fly ``scenario`` end to end; logs, configs and the PNG go under ``out_dir``.

    With ``handle_signals`` (the command line), SIGINT and SIGTERM cancel the flight: the fleet
    shuts down cleanly and the outcome reports the interruption (summary of what was flown).
    """
    stream = stream if stream is not None else sys.stdout
    options = options or FleetOptions()
    run_dir, log_dir = prepare_output(out_dir)
    display = ProgressDisplay(stream, tty=tty)
    started_s = time.monotonic()
    error: str | None = None
    bad_config = False
    landed = False
    vehicles = (
        f"ArduCopter SITL instances ({options.autopilot.binary})"
        if options.autopilot is not None
        else "simulated copters"
    )
    display.message(
        f"demo '{scenario.name}': {len(scenario.drones)} {vehicles}, one mapof-service "
        f"process each, GCS on loopback; output in {out_dir}"
    )

    async def flight() -> bool:
        async with DemoFleet(scenario, run_dir, log_dir, options) as fleet:
            if options.web_port is None:
                return await fly_fleet(fleet, display, ready_timeout_s=options.ready_timeout_s)
            from peers.gcs import GcsOrigin
            from peers.web import WebMap

            origin = scenario.origin
            web_map = WebMap(
                fleet.gcs, port=options.web_port,
                origin=GcsOrigin(lat_deg=origin.lat_deg, lon_deg=origin.lon_deg,
                                 alt_amsl_m=origin.alt_amsl_m),
            )
            await web_map.start()
            display.message(f"fleet map: {web_map.url}")
            try:
                landed = await fly_fleet(fleet, display, ready_timeout_s=options.ready_timeout_s)
                if options.web_linger_s > 0:
                    display.message(f"map stays up {options.web_linger_s:.0f} s")
                    await asyncio.sleep(options.web_linger_s)
                return landed
            finally:
                await web_map.close()

    task = asyncio.create_task(flight(), name="demo-flight")
    signals = _cancel_on_signals(task) if handle_signals else []
    try:
        landed = await task
    except FleetConfigError as exc:
        error, bad_config = str(exc), True
    except FleetError as exc:
        error = str(exc)
        display.message(f"error: {exc}")
    except asyncio.CancelledError:
        if not signals or not any(s.received for s in signals):
            raise
        error = "interrupted by a signal: every service stopped, every simulator stopped"
        display.message("interrupted: the fleet was shut down")
    finally:
        loop = asyncio.get_running_loop()
        for handler in signals:
            loop.remove_signal_handler(handler.signum)
    elapsed_s = time.monotonic() - started_s
    tracks = [
        load_track(d.uav_id, flight_log_files(log_dir, d.uav_id)) for d in scenario.drones
    ]
    summary = summarise(tracks, scenario.static_obstacles(), scenario.mapof.r_m)
    plot_path = None
    if plot and any(t.times_s for t in tracks):
        plot_path = plot_flight(
            out_dir / "demo.png",
            tracks,
            scenario.static_obstacles(),
            r_m=scenario.mapof.r_m,
            r_d=scenario.mapof.r_d,
            title=(
                f"{scenario.name}: "
                f"{'ArduCopter SITL' if options.autopilot else 'simulated ArduCopters'} flown by "
                "mapof-service (MAVSDK + Zenoh)"
            ),
            summary=summary,
        )
    return DemoOutcome(
        summary=summary,
        tracks=tracks,
        plot_path=plot_path,
        flight_log_dir=log_dir,
        run_dir=run_dir,
        elapsed_s=elapsed_s,
        landed=landed,
        error=error,
        bad_config=bad_config,
    )


def host_cpu_pressure() -> str:
    """The kernel's CPU pressure (share of time tasks waited for a CPU), for the report."""
    try:
        line = Path("/proc/pressure/cpu").read_text(encoding="utf-8").splitlines()[0]
        fields = dict(part.split("=") for part in line.split()[1:])
        return f"CPU pressure {float(fields['avg60']):.0f} % over the last minute"
    except (OSError, IndexError, KeyError, ValueError):
        return f"load average {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else "?"


def format_outcome(outcome: DemoOutcome) -> str:
    """The end-of-demo report: summary table, verdict, where the files are."""
    if outcome.bad_config:
        return f"error: {outcome.error}"
    lines = [format_summary(outcome.summary)]
    if not outcome.landed:
        lines.append("NOT every drone ended landed and disarmed")
    if outcome.error is not None:
        lines.append(f"flight cut short: {outcome.error.splitlines()[0]}")
    stuck = [
        d.uav_id for d in outcome.summary.drones if not d.arrived and "stuck" in d.final_reason
    ]
    if stuck:
        lines.append(
            f"the stuck detector held {', '.join(stuck)} (no progress while not giving way to "
            "moving peers: a standoff, a goal held by a hovering peer, or the paper's law's "
            "symmetric deadlock; see docs/demo.md)"
        )
    late = [
        f"{d.uav_id}: {d.late_failsafe}"
        for d in outcome.summary.drones
        if not d.arrived and d.late_failsafe is not None
    ]
    if late:
        lines.append(
            "failsafes on late data, not the law (the services' loops or their simulated "
            f"FCUs were not scheduled in time: a loaded host; {host_cpu_pressure()}): "
            + "; ".join(late)
        )
    lines.append(
        f"flight logs: {outcome.flight_log_dir}  (service logs, configs: {outcome.run_dir})"
    )
    if outcome.plot_path is not None:
        lines.append(f"plot: {outcome.plot_path}")
    elapsed = outcome.elapsed_s
    lines.append(f"demo time {elapsed:.0f} s" if math.isfinite(elapsed) else "")
    return "\n".join(lines)
