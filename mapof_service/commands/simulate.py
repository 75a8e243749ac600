"""``mapof-service simulate``: fly a scenario (or a demo fleet file) and report per-drone metrics.

The law is ``--law``, else the file's ``control_law``, else ``mapof`` (the paper's law, so the
README's paper table stands). ``mapof`` and ``apf`` runs from ``starts`` on the paper's model use
the original single-UAV simulator (core/simulator.py); ``mapof_plus``, ``--dynamics copter`` and
``drones:`` fleets use the fleet simulation (core/fleet_sim.py), every drone on the law.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mapof_service.core.dynamics import SecondOrderParams
from mapof_service.core.fleet_sim import (
    DroneRun,
    FleetDrone,
    FleetLaw,
    VehicleModel,
    simulate_fleet,
)
from mapof_service.core.geometry import Vec2
from mapof_service.core.shortest_path import Disc, shortest_path_length
from mapof_service.core.simulator import AgentRun, AgentSpec, LawChoice, simulate
from mapof_service.scenario import Scenario, ScenarioError, load_scenario
from mapof_service.validation import InputFileError, read_yaml_mapping

HELP = "Simulate a scenario or a demo fleet file and print metrics per drone."
LAWS = ("mapof", "apf", "mapof_plus")
FLEET_TIME_STEP_S = 0.01
"""Time step of a demo fleet file's simulation, s (the fleet files carry no dynamics)."""


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the command's arguments."""
    parser.add_argument(
        "scenario",
        type=Path,
        help="scenario YAML (configs/scenarios/) or demo fleet file (configs/fleet/)",
    )
    parser.add_argument(
        "--law",
        choices=LAWS,
        default=None,
        help="the law every avoiding drone flies (default: the file's control_law, else mapof; "
        "apf: the classic additive field, for comparison)",
    )
    parser.add_argument(
        "--dynamics",
        choices=("paper", "copter"),
        default="paper",
        help="vehicle model: the paper's eqs. 9-10 (default) or core/copter.py's GUIDED model",
    )
    parser.add_argument("--plot", type=Path, metavar="PNG", help="write a figure like Fig. 3")
    parser.add_argument("--json", action="store_true", help="print only a JSON list of results")


@dataclass(frozen=True, slots=True)
class DroneResult:
    """The outcome for one drone (a start's run, or one drone of a fleet)."""

    start: Vec2
    goal: Vec2
    run: AgentRun | DroneRun
    """The drone's metrics and track (reached, path_length_m, min_clearance_m, switches, ...)."""
    moving_runs: list[AgentRun | DroneRun]
    """The run's moving obstacles (F1-only UAVs)."""
    shortest_path_m: float | None
    min_separation_m: float | None
    """Smallest centre distance to another drone or moving obstacle; None when alone."""


StartResult = DroneResult
"""The former name (one start's run)."""


def run_scenario(
    scenario: Scenario, law: str, dynamics: VehicleModel = "paper"
) -> list[DroneResult]:
    """Simulate every start of ``scenario`` (moving obstacles restart each run), then its fleet."""
    statics = scenario.static_obstacles()
    discs = [Disc(o.x_m, o.y_m, scenario.law.r_m + o.radius_m) for o in statics]
    moving = [
        FleetDrone(Vec2(*m.start), Vec2(*m.goal), f"moving{k + 1}", m.radius_m, avoids=False)
        for k, m in enumerate(scenario.moving_obstacles)
    ]
    results: list[DroneResult] = []
    for start_xy in scenario.starts:
        start, goal = Vec2(*start_xy), scenario.goal_point()
        shortest = None if moving else shortest_path_length(start, goal, discs)
        if law in ("mapof", "apf") and dynamics == "paper":
            results.append(_paper_run(scenario, LawChoice(law), start, goal, shortest))
        else:
            fleet = [FleetDrone(start, goal, "uav1"), *moving]
            results.extend(_fleet_runs(scenario, law, dynamics, fleet, discs, moving_known=True))
    if scenario.drones:
        fleet = [
            FleetDrone(Vec2(*d.start), Vec2(*d.goal), d.uav_id or f"uav{i + 1}", d.radius_m)
            for i, d in enumerate(scenario.drones)
        ] + moving
        results.extend(_fleet_runs(scenario, law, dynamics, fleet, discs, moving_known=False))
    return results


def _paper_run(
    scenario: Scenario, law: LawChoice, start: Vec2, goal: Vec2, shortest: float | None
) -> DroneResult:
    agents = [AgentSpec(start, goal, law)] + [
        AgentSpec(Vec2(*m.start), Vec2(*m.goal), LawChoice.ATTRACT, m.radius_m)
        for m in scenario.moving_obstacles
    ]
    runs = simulate(agents, scenario.static_obstacles(), scenario.law, scenario.dynamics)
    return DroneResult(
        start, goal, runs[0], list(runs[1:]), shortest, _sampled_separation(runs[0], runs[1:])
    )


def _sampled_separation(run: AgentRun, others: list[AgentRun]) -> float | None:
    # Both tracks are sampled at the same instants (every record interval, and the last point).
    if not others:
        return None
    return min(
        math.dist(a, b)
        for other in others
        for a, b in zip(run.trajectory, other.trajectory, strict=False)
    )


def _fleet_runs(
    scenario: Scenario,
    law: str,
    dynamics: VehicleModel,
    fleet: list[FleetDrone],
    discs: list[Disc],
    *,
    moving_known: bool,
) -> list[DroneResult]:
    if law == "apf":
        raise ScenarioError("--law apf flies only the starts of a scenario on the paper model")
    fleet_law: FleetLaw = "mapof_plus" if law == "mapof_plus" else "mapof"
    plus = scenario.mapof_plus
    if plus is not None and scenario.dynamics.max_speed_m_s is not None:
        plus = plus.model_copy(update={"max_speed_m_s": scenario.dynamics.max_speed_m_s})
    result = simulate_fleet(
        fleet, scenario.static_obstacles(), scenario.law, scenario.dynamics,
        law=fleet_law, plus=plus, vehicle=dynamics, record_interval_s=0.05,
    )
    moving_runs: list[AgentRun | DroneRun] = [r for r in result.runs if not r.drone.avoids]
    rows = []
    for run in result.runs:
        if not run.drone.avoids:
            continue
        drone = run.drone
        alone = len(result.runs) == 1
        shortest = (
            None if (moving_known and len(result.runs) > 1)
            else shortest_path_length(drone.start, drone.goal, discs)
        )
        separation = None if alone else run.min_separation_m
        rows.append(DroneResult(drone.start, drone.goal, run, moving_runs, shortest, separation))
    return rows


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else round(value, 4)


def _as_json(results: list[DroneResult]) -> str:
    rows = [
        {
            "start": list(r.start),
            "goal": list(r.goal),
            "reached": r.run.reached,
            "path_length_m": round(r.run.path_length_m, 4),
            "shortest_path_m": _finite(r.shortest_path_m),
            "min_clearance_m": _finite(r.run.min_clearance_m),
            "min_separation_m": _finite(r.min_separation_m),
            "switches": r.run.switches,
            "time_s": round(r.run.time_s, 3),
        }
        for r in results
    ]
    return json.dumps(rows, indent=2)


def _as_table(scenario: Scenario, law: str, dynamics: str, results: list[DroneResult]) -> str:
    header = (
        f"{'start':>18} {'goal':>16} {'reached':>7} {'path m':>8} {'shortest m':>10} "
        f"{'ratio':>6} {'min clear m':>11} {'min sep m':>9} {'switches':>8} {'time s':>7}"
    )
    lines = [f"{scenario.name} ({law}, {dynamics} model, r_m = {scenario.law.r_m} m)", header]
    for r in results:
        shortest = "-" if r.shortest_path_m is None else f"{r.shortest_path_m:.2f}"
        run = r.run
        ratio = "-" if r.shortest_path_m is None else f"{run.path_length_m / r.shortest_path_m:.3f}"
        separation = "-" if r.min_separation_m is None else f"{r.min_separation_m:.2f}"
        clearance = f"{run.min_clearance_m:.2f}" if math.isfinite(run.min_clearance_m) else "-"
        start = f"({r.start.x:.2f}, {r.start.y:.2f})"
        goal = f"({r.goal.x:.2f}, {r.goal.y:.2f})"
        lines.append(
            f"{start:>18} {goal:>16} {'yes' if run.reached else 'NO':>7} "
            f"{run.path_length_m:8.2f} {shortest:>10} {ratio:>6} {clearance:>11} {separation:>9} "
            f"{run.switches:8d} {run.time_s:7.2f}"
        )
    return "\n".join(lines)


def _plot(scenario: Scenario, law: str, results: list[DroneResult], path: Path) -> None:
    from mapof_service import plotting

    figure, axes = plotting.new_axes(f"{scenario.name}: {law}")
    plotting.draw_obstacles(axes, scenario.static_obstacles(), scenario.law.r_m, scenario.law.r_d)
    for index, r in enumerate(results):
        switches = [p.position for p in r.run.switch_points] if isinstance(r.run, AgentRun) else []
        plotting.draw_path(
            axes, r.run.trajectory, switches, f"UAV from ({r.start.x:.1f}, {r.start.y:.1f})",
            show_switch_label=index == 0,
        )
    if results:
        for k, moving in enumerate(results[0].moving_runs):
            plotting.draw_path(axes, moving.trajectory, [], f"moving obstacle {k + 1}")
    for goal in dict.fromkeys(r.goal for r in results):
        plotting.draw_goal(axes, goal)
    plotting.save(figure, axes, path)


def load_any(path: Path) -> Scenario:
    """A scenario file, or a demo fleet file (``fleet`` + ``origin`` keys) as a fleet scenario.

    A fleet file flies on the paper's model at its ``max_speed_m_s``, within its
    ``time_limit_s``, arriving within the service's default 0.5 m.
    """
    try:
        data = read_yaml_mapping(path)
    except InputFileError as error:
        raise ScenarioError(str(error)) from error
    if "origin" not in data or "starts" in data:
        return load_scenario(path)
    from mapof_service.demo.scenario import FleetScenarioError, load_fleet_scenario

    try:
        fleet = load_fleet_scenario(path)
    except FleetScenarioError as error:
        raise ScenarioError(str(error)) from error
    document: dict[str, Any] = {
        "name": fleet.name,
        "description": fleet.description,
        "law": fleet.mapof.model_dump(),
        "control_law": fleet.control_law,
        "mapof_plus": None if fleet.mapof_plus is None else fleet.mapof_plus.model_dump(),
        "dynamics": SecondOrderParams(
            mass_kg=0.619, k_d=3.0, dt_s=FLEET_TIME_STEP_S, t_max_s=fleet.time_limit_s,
            arrival_tolerance_m=0.5, max_speed_m_s=fleet.max_speed_m_s,
        ).model_dump(),
        "obstacles": [[o.x_m, o.y_m, o.radius_m] for o in fleet.obstacles],
        "drones": [{"start": d.start, "goal": d.goal, "uav_id": d.uav_id} for d in fleet.drones],
    }
    try:
        return Scenario.model_validate(document)
    except ValueError as error:
        raise ScenarioError(f"{path}: {error}") from error


def run(args: argparse.Namespace) -> int:
    """Run the command; exit 0 on success, 2 on a bad scenario file or a missing plot extra."""
    from mapof_service.extras import require_extra

    if args.plot is not None and not require_extra("plot", "simulate --plot"):
        return 2
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            scenario = load_any(args.scenario)
        except ScenarioError as error:
            print(error, file=sys.stderr)
            return 2
    for warning in caught:
        print(f"warning: {warning.message}", file=sys.stderr)
    law = args.law if args.law is not None else scenario.control_law
    try:
        results = run_scenario(scenario, law, args.dynamics)
    except ScenarioError as error:
        print(error, file=sys.stderr)
        return 2
    print(_as_json(results) if args.json else _as_table(scenario, law, args.dynamics, results))
    if args.plot is not None:
        _plot(scenario, law, results, args.plot)
        if not args.json:
            print(f"plot written to {args.plot}")
    return 0
