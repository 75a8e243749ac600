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
    import logging
    import sys

    from mapof_service.logs import configure_logging
    from mapof_service.mission.runner import run_from_config
    from mapof_service.preflight import load_checked_config
    from peers.config import ZenohConfigError
    from peers.keys import InvalidIdError
    from peers.session import SessionOpenError

    checked = load_checked_config(args.config)
    if checked.config is None:
        print(checked.errors, file=sys.stderr)
        return 2
    config = checked.config
    configure_logging(args.log_level or config.log_level, with_time=args.log_time)
    for note in checked.notes:
        logging.getLogger("mapof_service.config").info("config note: %s", note)
    try:
        return asyncio.run(run_from_config(config))
    except (SessionOpenError, ZenohConfigError, InvalidIdError) as exc:
        # The session could not be opened with this config (refused TLS material or
        # credentials, an endpoint that cannot be bound): one line, no traceback.
        print(f"error: {exc}", file=sys.stderr)
        return 2
