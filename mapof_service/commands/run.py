"""``mapof-service run --config FILE``: the companion-computer service (until SIGTERM/SIGINT)."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "Run the collision-avoidance service for one drone (until SIGTERM/SIGINT)."


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the command's arguments."""
    parser.add_argument("--config", type=Path, required=True, help="service YAML config")
    parser.add_argument("--log-level", choices=["DEBUG", "INFO", "WARNING", "ERROR"],
                        help="override the config's log_level")
    parser.add_argument("--log-time", action="store_true",
                        help="prefix log lines with a timestamp (journald adds its own)")


def run(args: argparse.Namespace) -> int:
    """Load the config (exit 2 on errors, printed like check-config) and run the service."""
    import asyncio
    import sys

    from pydantic import ValidationError

    from mapof_service.commands.check_config import format_errors
    from mapof_service.config import ConfigFileError, load_config
    from mapof_service.logs import configure_logging
    from mapof_service.mission.runner import run_from_config

    try:
        config = load_config(args.config)
    except ConfigFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ValidationError as exc:
        print(format_errors(args.config, exc), file=sys.stderr)
        return 2
    configure_logging(args.log_level or config.log_level, with_time=args.log_time)
    return asyncio.run(run_from_config(config))
