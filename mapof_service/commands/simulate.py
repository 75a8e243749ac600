"""``mapof-service simulate``: fly a scenario file with the paper's model and report the metrics."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

from mapof_service.core.geometry import Vec2
from mapof_service.core.shortest_path import Disc, shortest_path_length
from mapof_service.core.simulator import AgentRun, AgentSpec, LawChoice, simulate
from mapof_service.scenario import Scenario, ScenarioError, load_scenario

HELP = "Simulate a scenario (the paper's model, eqs. 9-10) and print metrics per start."


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the command's arguments."""
    parser.add_argument("scenario", type=Path, help="scenario YAML file (configs/scenarios/)")
    parser.add_argument(
        "--law",
        choices=[LawChoice.MAPOF.value, LawChoice.APF.value],
        default=LawChoice.MAPOF.value,
        help="control law of the avoiding UAV (apf: the classic additive field, for comparison)",
    )
    parser.add_argument("--plot", type=Path, metavar="PNG", help="write a figure like Fig. 3")
    parser.add_argument("--json", action="store_true", help="print only a JSON list of results")


@dataclass(frozen=True, slots=True)
class StartResult:
    """The outcome of one run from one start."""

    start: Vec2
    run: AgentRun
    moving_runs: list[AgentRun]
    shortest_path_m: float | None


def run_scenario(scenario: Scenario, law: LawChoice) -> list[StartResult]:
    """Simulate every start of ``scenario`` with ``law``; moving obstacles restart each run."""
    goal = scenario.goal_point()
    statics = scenario.static_obstacles()
    discs = [Disc(o.x_m, o.y_m, scenario.law.r_m + o.radius_m) for o in statics]
    results = []
    for start_xy in scenario.starts:
        start = Vec2(*start_xy)
        agents = [AgentSpec(start, goal, law)] + [
            AgentSpec(Vec2(*m.start), Vec2(*m.goal), LawChoice.ATTRACT, m.radius_m)
            for m in scenario.moving_obstacles
        ]
        runs = simulate(agents, statics, scenario.law, scenario.dynamics)
        shortest = None if scenario.moving_obstacles else shortest_path_length(start, goal, discs)
        results.append(StartResult(start, runs[0], runs[1:], shortest))
    return results


def _as_json(results: list[StartResult]) -> str:
    rows = [
        {
            "start": list(r.start),
            "reached": r.run.reached,
            "path_length_m": round(r.run.path_length_m, 4),
            "shortest_path_m": None if r.shortest_path_m is None else round(r.shortest_path_m, 4),
            "min_clearance_m": round(r.run.min_clearance_m, 4),
            "switches": r.run.switches,
            "time_s": round(r.run.time_s, 3),
        }
        for r in results
    ]
    return json.dumps(rows, indent=2)


def _as_table(scenario: Scenario, law: LawChoice, results: list[StartResult]) -> str:
    header = (
        f"{'start':>18} {'reached':>7} {'path m':>8} {'shortest m':>10} {'ratio':>6} "
        f"{'min clear m':>11} {'switches':>8} {'time s':>7}"
    )
    lines = [f"{scenario.name} ({law.value}, r_m = {scenario.law.r_m} m)", header]
    for r in results:
        shortest = "-" if r.shortest_path_m is None else f"{r.shortest_path_m:.2f}"
        ratio = (
            "-" if r.shortest_path_m is None else f"{r.run.path_length_m / r.shortest_path_m:.3f}"
        )
        start = f"({r.start.x:.2f}, {r.start.y:.2f})"
        lines.append(
            f"{start:>18} {'yes' if r.run.reached else 'NO':>7} {r.run.path_length_m:8.2f} "
            f"{shortest:>10} {ratio:>6} {r.run.min_clearance_m:11.2f} {r.run.switches:8d} "
            f"{r.run.time_s:7.2f}"
        )
    return "\n".join(lines)


def _plot(scenario: Scenario, law: LawChoice, results: list[StartResult], path: Path) -> None:
    from mapof_service import plotting

    figure, axes = plotting.new_axes(f"{scenario.name}: {law.value}")
    plotting.draw_obstacles(axes, scenario.static_obstacles(), scenario.law.r_m, scenario.law.r_d)
    for index, r in enumerate(results):
        plotting.draw_path(
            axes,
            r.run.trajectory,
            [s.position for s in r.run.switch_points],
            f"UAV from ({r.start.x:.1f}, {r.start.y:.1f})",
            show_switch_label=index == 0,
        )
        for k, moving in enumerate(r.moving_runs):
            if index == 0:
                plotting.draw_path(axes, moving.trajectory, [], f"moving obstacle {k + 1}")
    plotting.draw_goal(axes, scenario.goal_point())
    plotting.save(figure, axes, path)


def run(args: argparse.Namespace) -> int:
    """Run the command; exit 0 on success, 2 on a bad scenario file or a missing plot extra."""
    from mapof_service.extras import require_extra

    if args.plot is not None and not require_extra("plot", "simulate --plot"):
        return 2
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            scenario = load_scenario(args.scenario)
        except ScenarioError as error:
            print(error, file=sys.stderr)
            return 2
    for warning in caught:
        print(f"warning: {warning.message}", file=sys.stderr)
    law = LawChoice(args.law)
    results = run_scenario(scenario, law)
    print(_as_json(results) if args.json else _as_table(scenario, law, results))
    if args.plot is not None:
        _plot(scenario, law, results, args.plot)
        if not args.json:
            print(f"plot written to {args.plot}")
    return 0
