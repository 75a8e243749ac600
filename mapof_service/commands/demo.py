"""``mapof-service demo``: fly a simulated fleet through the real service, MAVSDK and Zenoh."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = (
    "Fly simulated copters (or ArduCopter SITL: --autopilot) on loopback through one "
    "mapof-service each, with a signing GCS."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the command's arguments."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--scenario",
        type=Path,
        metavar="FILE",
        help="fleet scenario YAML (default: the built-in one, = configs/fleet/demo.yaml)",
    )
    group.add_argument(
        "--drones",
        type=int,
        metavar="N",
        help="fly N drones (2-16) on the documented opposing-lanes layout (docs/demo.md)",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)"
    )
    parser.add_argument(
        "--ready-after",
        type=float,
        default=2.0,
        metavar="S",
        help="simulated boot time without a position estimate, s (ArduCopter: ~40)",
    )
    parser.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    parser.add_argument(
        "--web", action="store_true",
        help="serve the live fleet map during the flight (prints its URL; the gcs extra)",
    )
    parser.add_argument("--web-port", type=int, default=0,
                        help="with --web: port on 127.0.0.1 (default: a free one)")
    parser.add_argument("--web-linger", type=float, default=0.0, metavar="S",
                        help="with --web: keep the map up S seconds after the flight")
    parser.add_argument(
        "--output-mode",
        choices=("velocity", "position", "goto"),
        default="velocity",
        help="the services' output mode (docs/service.md; default velocity)",
    )
    sitl = parser.add_argument_group("real ArduCopter SITL instead of the built-in simulator")
    sitl.add_argument(
        "--autopilot",
        type=Path,
        metavar="PATH",
        help="the arducopter SITL binary (build/sitl/bin/arducopter): one instance per drone",
    )
    sitl.add_argument(
        "--autopilot-defaults",
        type=Path,
        metavar="FILE",
        help="SITL --defaults file (default: Tools/autotest/default_params/copter.parm of the "
        "binary's tree, if there)",
    )
    sitl.add_argument(
        "--autopilot-instance",
        type=int,
        default=0,
        metavar="N",
        help="SITL instance number of the first drone (-I; the k-th drone gets N+k; default 0)",
    )
    sitl.add_argument(
        "--autopilot-preload",
        type=Path,
        metavar="SO",
        help="LD_PRELOAD library for every SITL process (a loopback-only bind shim: SITL's "
        "RC-input UDP socket binds 0.0.0.0 otherwise; docs/demo.md)",
    )
    sitl.add_argument(
        "--autopilot-ready-timeout",
        type=float,
        default=180.0,
        metavar="S",
        help="how long every SITL drone may take to report ready, s (default 180)",
    )


def run(args: argparse.Namespace) -> int:
    """Run the demo; exit 0 only if every drone arrived and landed and nothing came below r_m."""
    import asyncio
    import logging
    import sys
    import warnings

    from mapof_service.extras import require_extra

    if not require_extra("sim", "demo") or (not args.no_plot and not require_extra("plot", "demo")):
        return 2
    if args.web and not require_extra("gcs", "demo --web"):
        return 2
    from mapof_service.core.law import PaperConditionWarning
    from mapof_service.demo.fleet import FleetOptions
    from mapof_service.demo.runner import format_outcome, run_demo
    from mapof_service.demo.scenario import (
        FleetScenarioError,
        default_scenario,
        load_fleet_scenario,
        opposing_lanes,
    )
    from mapof_service.demo.sitl import SitlOptions, check_binary, scheduling_note

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    warnings.simplefilter("ignore", PaperConditionWarning)
    if args.ready_after < 0:
        print(f"error: --ready-after must be >= 0, got {args.ready_after}", file=sys.stderr)
        return 2
    try:
        base = load_fleet_scenario(args.scenario) if args.scenario else default_scenario()
        scenario = opposing_lanes(args.drones, base) if args.drones is not None else base
    except FleetScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    autopilot = None
    if args.autopilot is not None:
        problem = check_binary(args.autopilot)
        defaults = args.autopilot_defaults
        if problem is None and defaults is not None and not defaults.is_file():
            problem = f"--autopilot-defaults {str(defaults)!r}: no such file"
        preload = args.autopilot_preload
        if problem is None and preload is not None and not preload.is_file():
            problem = f"--autopilot-preload {str(preload)!r}: no such file"
        if problem is None and not 0 <= args.autopilot_instance <= 200:
            problem = f"--autopilot-instance must be 0-200, got {args.autopilot_instance}"
        if problem is not None:
            print(f"error: {problem}", file=sys.stderr)
            return 2
        note = scheduling_note()
        if note is not None:
            print(f"warning: {note}", file=sys.stderr)
        autopilot = SitlOptions(
            binary=args.autopilot,
            defaults=args.autopilot_defaults,
            instance_base=args.autopilot_instance,
            ready_timeout_s=args.autopilot_ready_timeout,
            preload=preload,
        )
    options = FleetOptions(
        ready_after_s=args.ready_after, output_mode=args.output_mode, autopilot=autopilot,
        web_port=args.web_port if args.web else None, web_linger_s=args.web_linger,
    )
    outcome = asyncio.run(
        run_demo(scenario, args.out, options=options, plot=not args.no_plot, handle_signals=True)
    )
    print(format_outcome(outcome))
    if outcome.bad_config:
        return 2
    if outcome.error is not None and outcome.error.startswith("interrupted"):
        return 130
    return outcome.exit_code
